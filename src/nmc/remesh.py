"""SSP remeshing: the one remesh front end of every encoder, and the field's training data.

Implements §3.3 ("Generating Training Data") of *Mesh Compression with Quantized Neural
Displacement Fields*: decimate the original with QSlim + successive self-parameterization
(:mod:`nmc.decimate`), subdivide the coarse mesh ``s`` times (:mod:`nmc.subdivide`), and map every
subdivided vertex p through the bijection f_SSP onto the original surface. The targets are f(p);
the displacements F(p) = f(p) - p are what the codecs code::

    original --SSP decimate--> coarse (QSlim positions)
                                  |  optionally: code the base mesh (nmc.basemesh) and go on
                                  |  from the *decoded* base mesh, as the decoder will
                                  |  subdivide s times: p = S @ coarse_vertices,
                                  |  each p = (coarse face g, barycentric beta)
                                  v
              f(p) = coarse->fine SSP map of (g, beta)   (exactly on the original surface)

:func:`remesh_from_decimation` is the one routine that subdivides and maps (with or without a
coded base mesh). :class:`Remesher` is the front end: it takes the input through
:func:`nmc.prepare.prepare_input` (validate, unit frame, manifold), caches decimations and
remeshes by configuration, and is what ``nmc compress`` and ``nmc remesh`` use. :func:`ssp_remesh`
runs the same routine on a mesh that is already manifold, in that mesh's own frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from nmc.basemesh import CodedBaseMesh, code_base_mesh
from nmc.decimate.query import coarse_to_fine, fine_points
from nmc.decimate.ssp import Decimation, SSPConfig, decimate, decimate_ladder
from nmc.errors import ConfigError, GeometryError
from nmc.mesh.core import Mesh
from nmc.prepare import Prepared, prepare_input
from nmc.subdivide import Subdivision, edge_lengths, one_ring, subdivide

__all__ = [
    "Remesh",
    "RemeshResult",
    "Remesher",
    "TrainingData",
    "remesh_from_decimation",
    "ssp_remesh",
    "training_data",
]


@dataclass(frozen=True)
class Remesh:
    """A subdivided base mesh and the SSP image of every subdivided vertex.

    Attributes
    ----------
    coarse : Mesh
        The mesh that was subdivided: the decoded base mesh when one was coded, else the
        decimated mesh at its QSlim positions.
    subdivision : Subdivision
        Subdivision of ``coarse``; ``subdivision.vertices`` are the points p.
    targets : (N, 3) float64
        f(p): the image of every subdivided vertex on the original surface (SSP, or along the
        base normal for ``targets="normal"`` of :meth:`Remesher.remesh`).
    target_face : (N,) int64 or None
        Face (of the mesh that was decimated) holding each SSP target; None for normal targets.
    target_barycentric : (N, 3) float64 or None
        Barycentric coordinates of each SSP target in that face's corner order.
    decimation : Decimation
        The decimation record (coarse mesh, collapse records, maps to the cleaned input).
    worst_clamp : float
        Largest negative barycentric clamped by the map.
    coded : CodedBaseMesh or None
        The coded base mesh (``coded.data`` is the BASE_MESH payload), if one was coded.
    coarse_vertices, subdivisions : int
        The configuration (requested coarse size, s).
    decimate_seconds : float
        Seconds of the SSP decimation run this remesh was built from (one run may make several
        coarse sizes, :meth:`Remesher.prefetch`; 0 when not measured).
    """

    coarse: Mesh
    subdivision: Subdivision
    targets: np.ndarray
    target_face: np.ndarray | None
    target_barycentric: np.ndarray | None
    decimation: Decimation
    worst_clamp: float
    coded: CodedBaseMesh | None = None
    coarse_vertices: int = 0
    subdivisions: int = 0
    decimate_seconds: float = 0.0

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) subdivided positions p."""
        return self.subdivision.vertices

    @property
    def displacements(self) -> np.ndarray:
        """(N, 3) ``targets - positions``."""
        return self.targets - self.subdivision.vertices

    def level(self, level: int, mapped: bool = True) -> Mesh:
        """The level-``level`` mesh, at the targets (``mapped``) or at subdivided positions."""
        sub = self.subdivision
        if not 0 <= level <= sub.levels:
            raise ConfigError(f"level must lie in 0..{sub.levels}, got {level}")
        n = sub.level_sizes[level]
        faces = subdivide(self.coarse.vertices, self.coarse.faces, level).faces
        pts = self.targets if mapped else sub.vertices
        return Mesh(pts[:n], faces)


#: The former name of :class:`Remesh`.
RemeshResult = Remesh


@dataclass(frozen=True)
class TrainingData:
    """Per-vertex training pairs of the displacement field.

    Attributes
    ----------
    positions : (N, 3) float64
        p: subdivided coarse positions (from the decoded base mesh if one was given).
    targets : (N, 3) float64
        f(p) on the original surface.
    displacements : (N, 3) float64
        ``targets - positions``.
    indptr : (N + 1,) int64
    indices : (K,) int64
        One-ring neighbours in CSR form, ascending within each row.
    edge_lengths : (K,) float64
        ``|p_i - p_j|`` aligned with ``indices``.
    faces : (F, 3) int64
        Subdivided faces.
    """

    positions: np.ndarray
    targets: np.ndarray
    displacements: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    edge_lengths: np.ndarray
    faces: np.ndarray


def ssp_remesh(mesh: Mesh, coarse_vertices: int, subdivisions: int, *, cost: str = "qslim",
               progress: bool = True, config: SSPConfig | None = None) -> Remesh:
    """Decimate with SSP, subdivide, and map every subdivided vertex onto ``mesh``.

    The mesh is used as it is, in its own frame: give a manifold, consistently oriented mesh
    (holes and several components are fine), e.g. :attr:`nmc.prepare.Prepared.unit`; an input
    straight from a file goes through :class:`Remesher` instead.

    Parameters
    ----------
    mesh : Mesh
    coarse_vertices : int
        Target vertex count of the coarse mesh.
    subdivisions : int
        Number of midpoint subdivisions s.
    cost : {"qslim", "midpoint"}
    progress : bool
        Show a progress bar during decimation.
    config : SSPConfig, optional

    Returns
    -------
    Remesh

    Raises
    ------
    NonManifoldError
        If the mesh is not manifold.
    GeometryError
        If the SSP map fails its tolerance.
    """
    dec = decimate(mesh.vertices, mesh.faces, target_vertices=coarse_vertices, cost=cost,
                   config=config, progress=progress)
    return remesh_from_decimation(dec, subdivisions)


def remesh_from_decimation(dec: Decimation, subdivisions: int, coded: CodedBaseMesh | None = None,
                           scheme: str = "midpoint") -> Remesh:
    """Subdivide a decimation's coarse mesh (or its decoded base mesh) and map every vertex.

    The decimation is the expensive part of :func:`ssp_remesh`; this reuses one for several
    subdivision levels and base-mesh codings.

    Parameters
    ----------
    dec : Decimation
        Result of :func:`nmc.decimate.decimate` on the original mesh.
    subdivisions : int
        Number of subdivisions s.
    coded : CodedBaseMesh, optional
        The coarse mesh after coding and decoding (:func:`nmc.basemesh.code_base_mesh`): the
        decoded mesh is subdivided, and its points are related to the SSP parameterization
        through the decoded-to-original face correspondence.
    scheme : str
        Subdivision position rule (:func:`nmc.subdivide.subdivide`); the SSP images are those of
        the parametric positions under either rule.

    Returns
    -------
    Remesh

    Raises
    ------
    GeometryError
        If the SSP map fails its tolerance.
    """
    if coded is None:
        coarse = Mesh(dec.vertices, dec.faces)
        sub = subdivide(coarse.vertices, coarse.faces, subdivisions, scheme)
        face, bary = sub.coarse_face, sub.barycentric
    else:
        coarse = Mesh(coded.vertices, coded.faces)
        sub = subdivide(coded.vertices, coded.faces, subdivisions, scheme)
        face, bary = coded.to_original_barycentric(sub.coarse_face, sub.barycentric)
    mapped = coarse_to_fine(dec, face, bary)
    targets = fine_points(dec, mapped.face, mapped.barycentric)
    # Corner order of the cleaned face equals that of the input face (same rows, renumbered).
    return Remesh(coarse=coarse, subdivision=sub, targets=targets,
                  target_face=dec.fine_face_ids[mapped.face],
                  target_barycentric=mapped.barycentric, decimation=dec,
                  worst_clamp=mapped.worst_clamp, coded=coded,
                  coarse_vertices=len(dec.vertices), subdivisions=subdivisions)


class Remesher:
    """SSP remeshes of one input (in its unit frame), cached by configuration.

    The input goes through :func:`nmc.prepare.prepare_input` once. Decimation is the expensive
    step; it is run once per coarse vertex count and shared by every subdivision level and
    base-mesh quantization tried on it, and :meth:`prefetch` makes several counts in one run of
    the greedy loop (each larger count is a state the run to the smallest passes through).

    Parameters
    ----------
    mesh : Mesh or Prepared
        The input mesh in its own units, or its :class:`~nmc.prepare.Prepared` form.
    progress : bool
        Show progress bars during decimation.
    cost : {"qslim", "midpoint"}
        Decimation cost (:func:`nmc.decimate.decimate`).
    config : SSPConfig, optional

    Attributes
    ----------
    prepared : Prepared
        The validated input; ``mesh`` (its own units), ``frame``, ``unit`` (the manifold input in
        the unit frame: what is decimated), ``split`` (whether non-manifold edges or vertices
        were split: the decoder then closes the seams) and ``manifold_info`` are its fields.
    """

    def __init__(self, mesh: Mesh | Prepared, progress: bool = False, *, cost: str = "qslim",
                 config: SSPConfig | None = None) -> None:
        self.prepared = prepare_input(mesh)
        p = self.prepared
        self.mesh, self.frame, self.unit = p.mesh, p.frame, p.unit
        self.split, self.manifold_info = p.split, p.manifold_info
        self.progress = progress
        self.cost = cost
        self.config = config
        self._decimations: dict[int, tuple[Any, float]] = {}
        self._remeshes: dict[tuple, Remesh] = {}

    def decimation(self, coarse_vertices: int):
        """``(Decimation, seconds)``: the SSP decimation to ``coarse_vertices`` (cached)."""
        n = int(coarse_vertices)
        self.prefetch([n])
        return self._decimations[n]

    def prefetch(self, counts) -> None:
        """Decimate to every coarse vertex count in ``counts`` not cached yet, in one run of the
        greedy loop (:func:`nmc.decimate.decimate_ladder`); each is cached with the run's
        seconds."""
        todo = sorted({int(c) for c in counts} - set(self._decimations))
        if not todo:
            return
        t0 = time.perf_counter()
        decs = decimate_ladder(self.unit.vertices, self.unit.faces, todo, cost=self.cost,
                               config=self.config, progress=self.progress)
        seconds = time.perf_counter() - t0
        for n, dec in decs.items():
            self._decimations[n] = (dec, seconds)

    def clear_remeshes(self) -> None:
        """Forget the cached remeshes (large: subdivisions and targets); decimations stay."""
        self._remeshes.clear()

    def keep_only(self, coarse_vertices: int, subdivisions: int) -> None:
        """Forget the cached remeshes of every other (coarse size, depth); decimations stay."""
        for key in [k for k in self._remeshes if k[:2] != (coarse_vertices, subdivisions)]:
            del self._remeshes[key]

    def remesh(self, coarse_vertices: int, subdivisions: int, base_coding: str | None = "draco",
               base_bits: int = 11, targets: str = "ssp", scheme: str = "midpoint") -> Remesh:
        """Decimate, code the base mesh, subdivide the decoded base and map every vertex.

        ``base_coding=None`` codes no base mesh: the QSlim positions are subdivided (``nmc
        remesh``). ``targets="ssp"`` keeps the SSP images (the paper's); ``"normal"`` moves each
        one to where the vertex's normal line meets the original (:mod:`nmc.targets`). ``scheme``
        is the subdivision's position rule (:func:`nmc.subdivide.subdivide`).
        """
        if targets not in ("ssp", "normal"):
            raise ConfigError(f"targets must be 'ssp' or 'normal', got {targets!r}")
        key = (coarse_vertices, subdivisions, base_coding,
               base_bits if base_coding in ("draco", "predictive") else 0, targets, scheme)
        if key in self._remeshes:
            return self._remeshes[key]
        if targets == "normal":
            from nmc.targets import normal_targets

            rm = self.remesh(coarse_vertices, subdivisions, base_coding, base_bits, "ssp",
                             scheme)
            pts, _ = normal_targets(rm.subdivision, rm.targets, self.unit)
            rm = replace(rm, targets=pts, target_face=None, target_barycentric=None)
            self._remeshes[key] = rm
            return rm
        if not 0 <= subdivisions <= 6:
            raise ConfigError(f"subdivisions must be in 0..6, got {subdivisions}")
        dec, seconds = self.decimation(coarse_vertices)
        twin = next((r for k, r in self._remeshes.items() if k[:-1] == key[:-1]), None)
        if twin is not None:  # the other scheme: same base mesh, same parametric SSP images
            sub = subdivide(twin.coarse.vertices, twin.coarse.faces, subdivisions, scheme)
            rm = replace(twin, subdivision=sub)
        else:
            coded = None if base_coding is None else code_base_mesh(dec.vertices, dec.faces,
                                                                    base_coding, base_bits)
            rm = remesh_from_decimation(dec, subdivisions, coded, scheme)
        rm = replace(rm, coarse_vertices=coarse_vertices, decimate_seconds=seconds)
        self._remeshes[key] = rm
        return rm


def training_data(result: RemeshResult, coarse_vertices: np.ndarray | None = None
                  ) -> TrainingData:
    """Assemble (p, f(p)) pairs, one-ring CSR and edge lengths for the displacement field.

    Parameters
    ----------
    result : RemeshResult
    coarse_vertices : (Vc, 3) float, optional
        Decoded (e.g. quantized) coarse positions, in the order and with the connectivity of
        ``result.coarse``. If given, p becomes ``operator @ coarse_vertices``; the targets stay at
        the same SSP images, so the field learns to correct the decoded base mesh.

    Returns
    -------
    TrainingData
    """
    sub = result.subdivision
    if coarse_vertices is None:
        p = sub.vertices
    else:
        cv = np.asarray(coarse_vertices, dtype=np.float64)
        if cv.shape != result.coarse.vertices.shape:
            raise GeometryError(
                f"decoded coarse vertices have shape {cv.shape}, expected "
                f"{result.coarse.vertices.shape} (same vertices, same order as the coarse mesh)"
            )
        p = np.asarray(sub.operator @ cv)
    n = len(p)
    indptr, indices = one_ring(sub.faces, n)
    lengths = edge_lengths(p, indptr, indices)
    return TrainingData(
        positions=p,
        targets=result.targets,
        displacements=result.targets - p,
        indptr=indptr,
        indices=indices,
        edge_lengths=lengths,
        faces=sub.faces,
    )
