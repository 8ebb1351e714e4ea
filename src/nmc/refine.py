"""Adaptive finest level: the last subdivision step kept only where it bends the surface.

Beyond the paper (whose decoded meshes are uniform, ``4^s`` times the coarse faces). A wavelet
file may carry ``w.rt`` (docs/format.md §6.6, format 1.5): after the displacements are added,
each vertex the last step inserted on an edge of level ``s - 1`` is kept only when it lies
farther than ``sqrt(w.rt)`` from the midpoint of its two parents; the faces of level ``s - 1``
are then split red-green style, by which of their three edge vertices are kept (one, two, three
or four triangles), so no crack opens: the decision belongs to the edge, and both faces of the
edge see it.

Why: at the finest level nearly every wavelet coefficient quantizes to zero (0.1 % non-zero on
armadillo at 16 KB, ``benchmarks/bm_face_cap.py``), so the last step mostly adds vertices on a
smooth, predicted surface. Where the surface is flat, they add faces and no shape; where it bends,
they carry the smooth surface between the coarser vertices. The encoder picks the threshold that
fills a face budget (:func:`threshold_for`), so a remesh one level deeper than the budget allows
uniformly still decodes within it, with its vertices where the surface curves.

Vertex numbering: the kept vertices in their level-``s`` order. Face order: by level-``s - 1``
face, each face's triangles as :data:`SPLITS` lists them.
"""

from __future__ import annotations

import numpy as np

from nmc.errors import ConfigError
from nmc.kernels import numba_kernel

__all__ = ["SPLITS", "chord_deviation", "refine", "refined_faces", "threshold_for"]

#: Triangles of a level-(s-1) face (a, b, c) by which edge vertices are kept: mask bit 0 = the
#: vertex on edge ab, bit 1 = on bc, bit 2 = on ca. Local corners: 0 a, 1 b, 2 c, 3 m_ab,
#: 4 m_bc, 5 m_ca. Mask 7 is the uniform step's four children, in their order (§5).
SPLITS: tuple[tuple[tuple[int, int, int], ...], ...] = (
    ((0, 1, 2),),
    ((0, 3, 2), (3, 1, 2)),
    ((1, 4, 0), (4, 2, 0)),
    ((3, 1, 4), (2, 0, 3), (2, 3, 4)),
    ((2, 5, 1), (5, 0, 1)),
    ((5, 0, 3), (1, 2, 5), (1, 5, 3)),
    ((4, 2, 5), (0, 1, 4), (0, 4, 5)),
    ((0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)),
)

_TABLE = np.full((8, 4, 3), -1, dtype=np.int64)
for _m, _tris in enumerate(SPLITS):
    _TABLE[_m, :len(_tris)] = _tris
_COUNT = np.array([len(t) for t in SPLITS], dtype=np.int64)


def chord_deviation(points: np.ndarray, parents: np.ndarray, lo: int, hi: int,
                    n_coarse: int) -> np.ndarray:
    """Squared distance of each vertex ``lo..hi-1`` from the midpoint of its parents.

    Parameters
    ----------
    points : (N, 3) float64
        Decoded level-``s`` positions (unit frame).
    parents : (N - n_coarse, 2) int64
        :attr:`nmc.subdivide.Subdivision.parents`.
    lo, hi : int
        The finest level's vertex range (``level_sizes[s - 1]``, ``level_sizes[s]``).
    n_coarse : int
        Vertices of level 0.

    Returns
    -------
    (hi - lo,) float64
        ``(e_x e_x + e_y e_y) + e_z e_z`` with ``e = P_i - 0.5 (P_p + P_q)``, in that order.
    """
    par = parents[lo - n_coarse:hi - n_coarse]
    e = points[lo:hi] - 0.5 * (points[par[:, 0]] + points[par[:, 1]])
    return e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2]


def _corners(faces: np.ndarray) -> np.ndarray:
    """(F/4, 6) local corners (a, b, c, m_ab, m_bc, m_ca) of each level-(s-1) face."""
    f = faces.reshape(-1, 4, 3)
    return np.stack([f[:, 0, 0], f[:, 1, 1], f[:, 2, 2], f[:, 0, 1], f[:, 1, 2], f[:, 0, 2]],
                    axis=1)


def refined_faces(faces: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Faces of the adaptive finest level, in level-``s`` vertex indices.

    Parameters
    ----------
    faces : (4 F, 3) int64
        Level-``s`` faces of the uniform step (children ``4f .. 4f+3`` of face ``f``).
    keep : (N,) bool
        Whether each level-``s`` vertex is kept (every vertex of a coarser level is).

    Returns
    -------
    (F', 3) int64
        By face ``f``, its triangles of :data:`SPLITS` for its mask.
    """
    if len(faces) % 4:
        raise ConfigError(f"refined_faces needs the 4 children of every face, got {len(faces)}")
    c = _corners(np.asarray(faces, dtype=np.int64))
    mask = keep[c[:, 3]].astype(np.int64) + 2 * keep[c[:, 4]] + 4 * keep[c[:, 5]]
    local = _TABLE[mask]  # (F, 4, 3), -1 past the face's count
    rows = np.arange(4)[None, :] < _COUNT[mask][:, None]
    tri = np.take_along_axis(c[:, None, :], np.maximum(local, 0).reshape(len(c), 1, 12),
                             axis=2).reshape(len(c), 4, 3)
    return tri[rows]


def refine(points: np.ndarray, faces: np.ndarray, level_sizes: tuple[int, ...],
           parents: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """The adaptive finest level of a decoded level-``s`` mesh (docs/format.md §6.6).

    Parameters
    ----------
    points : (N, 3) float64
        Level-``s`` positions, displacements added (unit frame, before seams are closed).
    faces : (4 F, 3) int64
        Level-``s`` faces.
    level_sizes : tuple of int
        Vertices of levels ``0..s`` (``s >= 1``).
    parents : (N - level_sizes[0], 2) int64
    threshold : float
        ``w.rt``: a finest-level vertex is kept when its :func:`chord_deviation` is above it.

    Returns
    -------
    points : (N', 3) float64
        The kept vertices, in their order.
    faces : (F', 3) int64
    """
    s = len(level_sizes) - 1
    if s < 1:
        raise ConfigError("the adaptive finest level needs at least one subdivision")
    if len(faces) % 4:
        raise ConfigError(f"refine needs the 4 children of every face, got {len(faces)}")
    points = np.ascontiguousarray(points, dtype=np.float64)
    keep, out = _refine_kernel(points, np.ascontiguousarray(faces, dtype=np.int64),
                               np.ascontiguousarray(parents, dtype=np.int64), level_sizes[s - 1],
                               level_sizes[s], level_sizes[0], float(threshold), _TABLE, _COUNT)
    return points[keep], out


def threshold_for(points: np.ndarray, faces: np.ndarray, level_sizes: tuple[int, ...],
                  parents: np.ndarray, max_faces: int) -> float | None:
    """The ``w.rt`` whose refined mesh has the most faces within ``max_faces``.

    None when the uniform level ``s`` fits (no refinement needed) or when even level ``s - 1``
    does not. Each kept edge vertex adds one triangle to every level-``s - 1`` face of its edge,
    so the count is ``F_{s-1}`` plus, over the kept vertices, their edges' face counts; vertices
    are kept in decreasing deviation, and the threshold is the deviation of the first one left
    out (ties at it are all left out).
    """
    s = len(level_sizes) - 1
    if s < 1 or len(faces) <= max_faces or len(faces) // 4 > max_faces:
        return None
    lo, hi = level_sizes[s - 1], level_sizes[s]
    dev = chord_deviation(points, parents, lo, hi, level_sizes[0])
    c = _corners(np.asarray(faces, dtype=np.int64))
    uses = np.bincount(c[:, 3:].ravel() - lo, minlength=hi - lo)  # faces of each vertex's edge
    order = np.argsort(-dev, kind="stable")
    total = len(c) + np.cumsum(uses[order])
    k = int(np.searchsorted(total, max_faces, side="right"))  # the first k fit
    return float(dev[order[k]]) if k < len(order) else 0.0


@numba_kernel
def _refine_kernel(p, faces, parents, lo, hi, v0, threshold, table, count):  # pragma: no cover
    """(keep (hi,) bool, faces (F', 3) int64 renumbered to the kept vertices): §6.6 in one pass
    (numpy twin: :func:`nmc.kernels_numpy._refine_kernel`)."""
    keep = np.ones(hi, dtype=np.bool_)
    for i in range(lo, hi):
        a = parents[i - v0, 0]
        b = parents[i - v0, 1]
        ex = p[i, 0] - 0.5 * (p[a, 0] + p[b, 0])
        ey = p[i, 1] - 0.5 * (p[a, 1] + p[b, 1])
        ez = p[i, 2] - 0.5 * (p[a, 2] + p[b, 2])
        keep[i] = ex * ex + ey * ey + ez * ez > threshold
    index = np.empty(hi, dtype=np.int64)
    n = 0
    for i in range(hi):
        index[i] = n if keep[i] else -1
        n += keep[i]
    nf = faces.shape[0] // 4
    mask = np.empty(nf, dtype=np.int64)
    total = 0
    for f in range(nf):
        m = keep[faces[4 * f, 1]] + 2 * keep[faces[4 * f + 1, 2]] + 4 * keep[faces[4 * f, 2]]
        mask[f] = m
        total += count[m]
    out = np.empty((total, 3), dtype=np.int64)
    corner = np.empty(6, dtype=np.int64)
    w = 0
    for f in range(nf):
        corner[0] = faces[4 * f, 0]
        corner[1] = faces[4 * f + 1, 1]
        corner[2] = faces[4 * f + 2, 2]
        corner[3] = faces[4 * f, 1]
        corner[4] = faces[4 * f + 1, 2]
        corner[5] = faces[4 * f, 2]
        m = mask[f]
        for t in range(count[m]):
            for k in range(3):
                out[w, k] = index[corner[table[m, t, k]]]
            w += 1
    return keep, out
