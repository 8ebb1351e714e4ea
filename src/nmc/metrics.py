"""Reconstruction metrics: point-to-mesh distance, normal error and Hausdorff distance (paper §4).

The paper (§4, "To evaluate the quality of a surface's reconstruction") measures

* ``d_pm(A, B) = d_{A->B} + d_{B->A}``, where ``d_{A->B}`` is the mean distance from 1M area-uniform
  samples on A to their closest points on the surface of B;
* ``d_norm``: the mean angle, in degrees, between the normal at each of those samples and the normal
  at its closest point, averaged over both directions;

with every mesh normalized so that the largest side of its bounding box is 1. This module follows
the project's exact definition:

* **Frame.** Both meshes are mapped into the frame of the *original*: the bounding box of the
  vertices that the original's faces use is centred and scaled to largest side 1
  (:func:`nmc.mesh.bbox_frame`). The reconstruction is not renormalized by its own box.
* **Samples.** ``samples`` area-uniform points per direction from ``igl.random_points_on_mesh``;
  the original's samples use ``seed``, the reconstruction's ``seed + 1``.
* **Closest points.** Exact point-to-triangle distances through one ``igl.AABB`` per mesh, queried
  in chunks of ``chunk`` points so that memory stays bounded. Queries are issued in Morton
  (Z-curve) order of their positions, so that consecutive queries walk the same tree nodes (about
  3x faster than the sampler's random order on 1M samples); the results are returned in the
  caller's order and do not depend on it.
* **Normals.** The face normal of the sampled face against the face normal of the closest face.
  ``oriented=True`` (default) takes ``arccos(n_a . n_b)`` in [0°, 180°]; ``oriented=False`` takes
  ``arccos(|n_a . n_b|)`` in [0°, 90°], for reconstructions whose winding is not consistent with
  the original's.
* **Hausdorff.** The largest sampled distance over both directions (a lower bound of the true
  Hausdorff distance that converges with the sample count).
* **Degenerate faces.** Faces whose area is zero to working precision (twice the area at most
  ``DEGENERATE_REL`` times the squared longest edge) have no normal. They are left out of both the
  sampling (they carry no area anyway) and the closest-point search; every point of such a face
  lies on a segment or point that its neighbours share in a connected mesh, so distances are
  unchanged there, and no normal can be NaN.

All distances are returned in the normalized frame; the ``*_x1e4`` values of
:meth:`Metrics.to_json_dict` are those times 10^4, as in the paper's tables.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import igl
import numpy as np

from nmc.errors import (
    ConfigError,
    EmptyMeshError,
    InvalidCoordinatesError,
    InvalidFaceIndexError,
)
from nmc.mesh.core import Frame, Mesh, bbox_frame
from nmc.mesh.morton import morton_order

__all__ = [
    "DEGENERATE_REL",
    "MORTON_BITS",
    "DirectedMetrics",
    "Metrics",
    "SurfaceIndex",
    "ReferenceEvaluator",
    "evaluate",
    "face_normals",
    "morton_order",
]

log = logging.getLogger(__name__)

DEGENERATE_REL = 1e-14
"""A face is degenerate when ``|cross(e1, e2)| <= DEGENERATE_REL * longest_edge**2``."""

DEFAULT_CHUNK = 250_000
"""Closest-point queries per AABB call: about 250k x (8 + 8 + 24) bytes of outputs."""

MORTON_BITS = 10
"""Bits per axis of the Morton code that orders closest-point queries (a 1024^3 grid)."""


@dataclass(frozen=True)
class DirectedMetrics:
    """Distances and normal angles from the samples of one mesh to the surface of the other.

    Attributes
    ----------
    mean_dist : float
        Mean Euclidean distance, in the original's normalized frame.
    max_dist : float
        Largest sampled distance.
    mean_angle_deg : float
        Mean angle between the face normals at a sample and at its closest point, in degrees.
    n_samples : int
    """

    mean_dist: float
    max_dist: float
    mean_angle_deg: float
    n_samples: int


@dataclass(frozen=True)
class Metrics:
    """Two-sided reconstruction error, in the original's normalized frame (largest bbox side 1).

    Attributes
    ----------
    d_pm : float
        ``orig_to_recon.mean_dist + recon_to_orig.mean_dist`` (a sum, as in the paper).
    d_norm_deg : float
        Mean of the two directed mean normal angles, degrees.
    hausdorff : float
        ``max(orig_to_recon.max_dist, recon_to_orig.max_dist)``.
    orig_to_recon, recon_to_orig : DirectedMetrics
        The directed parts.
    oriented : bool
        Whether normal angles were measured with orientation (see the module docstring).
    """

    d_pm: float
    d_norm_deg: float
    hausdorff: float
    orig_to_recon: DirectedMetrics
    recon_to_orig: DirectedMetrics
    oriented: bool = True

    def to_json_dict(self) -> dict[str, float]:
        """The three headline numbers: ``d_pm_x1e4``, ``d_norm_deg``, ``hausdorff_x1e4``."""
        return {
            "d_pm_x1e4": float(self.d_pm * 1e4),
            "d_norm_deg": float(self.d_norm_deg),
            "hausdorff_x1e4": float(self.hausdorff * 1e4),
        }


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit face normals and a mask of the faces that have one.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    normals : (F, 3) float64
        ``cross(v1 - v0, v2 - v0)`` normalized; rows of degenerate faces are 0 (never NaN).
    valid : (F,) bool
        False for faces that are degenerate (see :data:`DEGENERATE_REL`).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2, e3 = p1 - p0, p2 - p0, p2 - p1
    cross = np.cross(e1, e2)
    norm = np.linalg.norm(cross, axis=1)
    longest2 = np.maximum.reduce(
        [np.einsum("ij,ij->i", e, e) for e in (e1, e2, e3)]
    )
    valid = np.isfinite(norm) & (norm > DEGENERATE_REL * longest2) & (norm > 0)
    normals = np.zeros_like(cross)
    normals[valid] = cross[valid] / norm[valid, None]
    return normals, valid


class SurfaceIndex:
    """One mesh in a given frame, ready for sampling and closest-point queries.

    Degenerate faces are dropped (module docstring); the AABB tree is built once.

    Parameters
    ----------
    mesh : Mesh
    frame : Frame
        The frame to place the mesh in (the original's, for both meshes of a comparison).
    what : str
        Name used in error messages ("original", "reconstruction").
    """

    def __init__(self, mesh: Mesh, frame: Frame, what: str = "mesh") -> None:
        if mesh.n_faces == 0 or mesh.n_vertices == 0:
            raise EmptyMeshError(f"the {what} has no faces: nothing to measure")
        if mesh.faces.min() < 0 or mesh.faces.max() >= mesh.n_vertices:
            raise InvalidFaceIndexError(
                f"the {what} has face indices outside [0, {mesh.n_vertices}); fix the mesh file"
            )
        v = np.ascontiguousarray(frame.apply(mesh.vertices))
        if not np.isfinite(v).all():
            raise InvalidCoordinatesError(f"the {what} has NaN or infinite vertex coordinates")
        normals, valid = face_normals(v, mesh.faces)
        if not valid.any():
            raise EmptyMeshError(
                f"every face of the {what} has zero area: it has no surface to measure"
            )
        n_dropped = int((~valid).sum())
        if n_dropped:
            log.debug("%s: %d degenerate faces left out of the metric", what, n_dropped)
        self.what = what
        self.vertices = v
        self.faces = np.ascontiguousarray(mesh.faces[valid])
        self.normals = np.ascontiguousarray(normals[valid])
        self.n_degenerate = n_dropped
        self.tree = igl.AABB()
        self.tree.init(self.vertices, self.faces)

    def sample(self, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """``n`` area-uniform points and the unit normals of the faces they lie on.

        Returns
        -------
        points : (n, 3) float64
        normals : (n, 3) float64
        """
        _b, fi, x = igl.random_points_on_mesh(int(n), self.vertices, self.faces, int(seed))
        return np.ascontiguousarray(x), self.normals[fi]

    def closest(
        self, points: np.ndarray, chunk: int = DEFAULT_CHUNK
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance to, and unit face normal at, the closest surface point of each query.

        Parameters
        ----------
        points : (N, 3) float64
        chunk : int
            Queries per AABB call (bounds the temporary memory).

        Returns
        -------
        dist : (N,) float64
        normals : (N, 3) float64
        """
        points = np.asarray(points, dtype=np.float64)
        n = len(points)
        order = morton_order(points, MORTON_BITS)
        dist = np.empty(n, dtype=np.float64)
        fidx = np.empty(n, dtype=np.int64)
        for s in range(0, n, chunk):
            rows = order[s : s + chunk]
            p = np.ascontiguousarray(points[rows])
            sq, idx, _c = self.tree.squared_distance(self.vertices, self.faces, p)
            dist[rows] = np.sqrt(np.maximum(sq, 0.0))
            fidx[rows] = idx
        return dist, self.normals[fidx]


def _angles_deg(na: np.ndarray, nb: np.ndarray, oriented: bool) -> np.ndarray:
    dot = np.einsum("ij,ij->i", na, nb)
    if not oriented:
        dot = np.abs(dot)
    return np.degrees(np.arccos(np.clip(dot, -1.0, 1.0)))


def _directed(
    points: np.ndarray, normals: np.ndarray, target: SurfaceIndex, oriented: bool, chunk: int
) -> DirectedMetrics:
    dist, tn = target.closest(points, chunk)
    ang = _angles_deg(normals, tn, oriented)
    return DirectedMetrics(
        mean_dist=float(dist.mean()),
        max_dist=float(dist.max()),
        mean_angle_deg=float(ang.mean()),
        n_samples=int(len(points)),
    )


def _check_samples(samples: int) -> int:
    if int(samples) != samples or samples < 1:
        raise ConfigError(f"samples must be a positive integer, got {samples!r}")
    return int(samples)


class ReferenceEvaluator:
    """The original mesh prepared once, to evaluate many reconstructions against it.

    Builds the original's frame, AABB tree and samples (with their normals) once; each
    :meth:`evaluate` then only indexes and samples the reconstruction. ``evaluate(orig, recon)``
    is ``ReferenceEvaluator(orig).evaluate(recon)``.

    Parameters
    ----------
    original : Mesh
    samples : int
        Samples per direction.
    seed : int
        The original's samples use ``seed``, every reconstruction's ``seed + 1``.
    oriented : bool
        Oriented (default) or unoriented normal angles.
    chunk : int
        Closest-point queries per AABB call.
    """

    def __init__(
        self,
        original: Mesh,
        *,
        samples: int = 1_000_000,
        seed: int = 0,
        oriented: bool = True,
        chunk: int = DEFAULT_CHUNK,
    ) -> None:
        self.samples = _check_samples(samples)
        if chunk < 1:
            raise ConfigError(f"chunk must be >= 1, got {chunk}")
        self.seed = int(seed)
        self.oriented = bool(oriented)
        self.chunk = int(chunk)
        self.frame = bbox_frame(original.vertices, original.faces)
        self.index = SurfaceIndex(original, self.frame, "original")
        self.points, self.normals = self.index.sample(self.samples, self.seed)

    def evaluate(self, recon: Mesh) -> Metrics:
        """Metrics of ``recon`` against the original (see the module docstring)."""
        r = SurfaceIndex(recon, self.frame, "reconstruction")
        a = _directed(self.points, self.normals, r, self.oriented, self.chunk)
        rp, rn = r.sample(self.samples, self.seed + 1)
        b = _directed(rp, rn, self.index, self.oriented, self.chunk)
        return Metrics(
            d_pm=a.mean_dist + b.mean_dist,
            d_norm_deg=0.5 * (a.mean_angle_deg + b.mean_angle_deg),
            hausdorff=max(a.max_dist, b.max_dist),
            orig_to_recon=a,
            recon_to_orig=b,
            oriented=self.oriented,
        )


def evaluate(original: Mesh, recon: Mesh, **options) -> Metrics:
    """Two-sided d_pm, d_norm and Hausdorff distance of ``recon`` against ``original``.

    Parameters
    ----------
    original : Mesh
        Defines the frame (bounding box of its used vertices scaled to largest side 1).
    recon : Mesh
        Any triangle mesh; vertex count and order are irrelevant.
    **options
        ``samples`` (per direction, area-uniform; the paper uses 1,000,000), ``seed`` (of the
        original's samples; the reconstruction's use ``seed + 1``), ``oriented`` (``True``:
        angles between oriented face normals, in [0°, 180°]; ``False``: the unoriented angle
        ``arccos|n_a . n_b|`` in [0°, 90°]) and ``chunk`` (closest-point queries per AABB call,
        bounding memory), as :class:`ReferenceEvaluator` takes them.

    Returns
    -------
    Metrics
    """
    return ReferenceEvaluator(original, **options).evaluate(recon)
