"""SSP ground-truth remesh and the training data of the displacement field.

Implements §3.3 ("Generating Training Data") of *Mesh Compression with Quantized Neural
Displacement Fields*: decimate the original with QSlim + successive self-parameterization
(:mod:`nmc.decimate`), midpoint-subdivide the coarse mesh ``s`` times (:mod:`nmc.subdivide`), and
map every subdivided vertex p through the bijection f_SSP onto the original surface. The targets
are f(p); the displacements F(p) = f(p) - p are what the network learns::

    original --SSP decimate--> coarse (QSlim positions)
                                  |  subdivide s times: p = S @ coarse_vertices,
                                  |  each p = (coarse face g, barycentric beta)
                                  v
              f(p) = coarse->fine SSP map of (g, beta)   (exactly on the original surface)

The decoder only knows the (possibly quantized) coarse positions, so :func:`training_data` can
replace p by ``S @ decoded_coarse_vertices`` while keeping f(p) at the same (g, beta).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmc.decimate.query import coarse_to_fine, fine_points
from nmc.decimate.ssp import Decimation, SSPConfig, decimate
from nmc.errors import ConfigError, GeometryError
from nmc.mesh.core import Mesh
from nmc.subdivide import Subdivision, edge_lengths, one_ring, subdivide


@dataclass(frozen=True)
class RemeshResult:
    """Result of :func:`ssp_remesh`.

    Attributes
    ----------
    coarse : Mesh
        The decimated mesh at its QSlim positions.
    subdivision : Subdivision
        Midpoint subdivision of ``coarse``; ``subdivision.vertices`` are the points p.
    targets : (N, 3) float64
        f(p): the SSP image of every subdivided vertex, on the original surface.
    displacements : (N, 3) float64
        ``targets - subdivision.vertices``.
    target_face : (N,) int64
        Input face (index into the mesh passed to :func:`ssp_remesh`) holding each target.
    target_barycentric : (N, 3) float64
        Barycentric coordinates of each target in the input face's corner order.
    decimation : Decimation
        The decimation record (coarse mesh, collapse records, maps to the cleaned input).
    worst_clamp : float
        Largest negative barycentric clamped by the map.
    """

    coarse: Mesh
    subdivision: Subdivision
    targets: np.ndarray
    displacements: np.ndarray
    target_face: np.ndarray
    target_barycentric: np.ndarray
    decimation: Decimation
    worst_clamp: float

    def level(self, level: int, mapped: bool = True) -> Mesh:
        """The level-``level`` mesh, at SSP images (``mapped``) or at subdivided positions."""
        sub = self.subdivision
        if not 0 <= level <= sub.levels:
            raise ConfigError(f"level must lie in 0..{sub.levels}, got {level}")
        n = sub.level_sizes[level]
        faces = subdivide(self.coarse.vertices, self.coarse.faces, level).faces
        pts = self.targets if mapped else sub.vertices
        return Mesh(pts[:n], faces)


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
               progress: bool = True, config: SSPConfig | None = None) -> RemeshResult:
    """Decimate with SSP, subdivide, and map every subdivided vertex onto the original.

    Parameters
    ----------
    mesh : Mesh
        The original (manifold, consistently oriented; holes and several components are fine).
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
    RemeshResult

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


def remesh_from_decimation(dec: Decimation, subdivisions: int) -> RemeshResult:
    """Subdivide an existing SSP decimation ``s`` times and map every vertex onto the original.

    The decimation is the expensive part of :func:`ssp_remesh`; this reuses one for several
    subdivision levels (e.g. a sweep over ``s``).

    Parameters
    ----------
    dec : Decimation
        Result of :func:`nmc.decimate.decimate` on the original mesh.
    subdivisions : int
        Number of midpoint subdivisions s.

    Returns
    -------
    RemeshResult

    Raises
    ------
    GeometryError
        If the SSP map fails its tolerance.
    """
    coarse = Mesh(dec.vertices, dec.faces)
    sub = subdivide(coarse.vertices, coarse.faces, subdivisions)
    mapped = coarse_to_fine(dec, sub.coarse_face, sub.barycentric)
    targets = fine_points(dec, mapped.face, mapped.barycentric)
    input_face = dec.fine_face_ids[mapped.face]
    # Corner order of the cleaned face equals that of the input face (same rows, renumbered).
    return RemeshResult(
        coarse=coarse,
        subdivision=sub,
        targets=targets,
        displacements=targets - sub.vertices,
        target_face=input_face,
        target_barycentric=mapped.barycentric,
        decimation=dec,
        worst_clamp=mapped.worst_clamp,
    )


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
