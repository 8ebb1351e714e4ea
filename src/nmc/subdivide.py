"""Midpoint subdivision of the coarse mesh, and the one-ring graph of the result.

Implements the subdivision step of §3.3 ("Generating Training Data") of *Mesh Compression with
Quantized Neural Displacement Fields*: every edge is split at its midpoint and every face into four,
``s`` times, so that ``|F_subdivided| = 4^s |F_coarse|``. The encoder and the decoder run exactly
this code on the same coarse mesh, so the subdivided connectivity is never stored.

Numbering (fixed by sorted keys, never by hash order)::

    level l+1 vertices = level l vertices, then one new vertex per level-l edge,
                         edges ordered by the key (min(a, b), max(a, b)) ascending

    face f = (a, b, c) of level l becomes faces 4f .. 4f+3 of level l+1:

                 c
                / \\
             mca---mbc          4f+0 = (a,   mab, mca)
              / \\ / \\          4f+1 = (mab, b,   mbc)
             a--mab--b          4f+2 = (mca, mbc, c)
                                4f+3 = (mab, mbc, mca)

so the 4^s faces of level s that descend from coarse face j are the contiguous block
``j * 4^s .. (j + 1) * 4^s - 1``. New positions are the exact float64 midpoints ``0.5 * (va + vb)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from nmc.errors import ConfigError, MeshError

#: Subdivision levels above this are refused (4^8 = 65,536 faces per coarse face).
MAX_LEVELS = 8


@dataclass(frozen=True)
class Subdivision:
    """Result of :func:`subdivide`.

    Attributes
    ----------
    vertices : (N, 3) float64
        Subdivided vertex positions (coarse vertices first, then each level's edge midpoints).
    faces : (F_c * 4^s, 3) int64
        Subdivided faces; children of coarse face ``j`` are the block ``j*4^s .. (j+1)*4^s - 1``.
    coarse_face : (N,) int64
        For each vertex, one coarse face that contains it (the lowest-numbered candidate).
    barycentric : (N, 3) float64
        Barycentric coordinates of each vertex in ``coarse_face`` (exact dyadic rationals).
    operator : scipy.sparse.csr_matrix, shape (N, V_c)
        Linear map with ``vertices == operator @ coarse_vertices`` (up to float rounding).
    parents : (N - V_c, 2) int64
        The two endpoints of the edge each new vertex splits (``parents[i]`` belongs to vertex
        ``V_c + i``); both are vertices of a coarser level.
    level_sizes : tuple of int
        Vertex count of levels 0..s; the first ``level_sizes[l]`` vertices with the faces of level
        ``l`` form the level-``l`` mesh.
    """

    vertices: np.ndarray
    faces: np.ndarray
    coarse_face: np.ndarray
    barycentric: np.ndarray
    operator: sp.csr_matrix
    level_sizes: tuple[int, ...]
    parents: np.ndarray

    @property
    def levels(self) -> int:
        return len(self.level_sizes) - 1


def unique_edges(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges of a triangle mesh in sorted-key order.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    edges : (E, 2) int64
        ``edges[e] = (a, b)`` with ``a < b``, rows sorted by ``(a, b)``.
    face_edge : (F, 3) int64
        Index into ``edges`` of the face edges (b, c), (c, a), (a, b): the edge opposite each
        corner.
    """
    f = np.asarray(faces, dtype=np.int64)
    half = np.stack([f[:, [1, 2]], f[:, [2, 0]], f[:, [0, 1]]], axis=1).reshape(-1, 2)
    lo = half.min(axis=1)
    hi = half.max(axis=1)
    key = lo * np.int64(n_vertices) + hi
    uniq, inverse = np.unique(key, return_inverse=True)
    edges = np.stack([uniq // n_vertices, uniq % n_vertices], axis=1)
    return edges, inverse.reshape(-1, 3)


def _check(vertices: np.ndarray, faces: np.ndarray, levels: int) -> None:
    if not isinstance(levels, (int, np.integer)) or levels < 0 or levels > MAX_LEVELS:
        raise ConfigError(
            f"subdivision levels must be an integer in 0..{MAX_LEVELS}, got {levels!r}"
        )
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise MeshError(f"subdivision needs a non-empty (F, 3) face array, got shape {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(
            f"face indices must lie in 0..{len(vertices) - 1}, found {faces.min()}..{faces.max()}"
        )


def subdivide(vertices: np.ndarray, faces: np.ndarray, levels: int) -> Subdivision:
    """Midpoint-subdivide a triangle mesh ``levels`` times.

    Parameters
    ----------
    vertices : (V_c, 3) float
        Coarse vertex positions.
    faces : (F_c, 3) int
        Coarse faces.
    levels : int
        Number of subdivisions ``s`` (0 returns the coarse mesh itself).

    Returns
    -------
    Subdivision
        See the class; the result depends only on ``(vertices, faces, levels)``.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    _check(v, f, levels)
    n_coarse, n_coarse_faces = len(v), len(f)

    # Barycentric coordinates of each face corner with respect to its coarse ancestor face.
    corner_bary = np.broadcast_to(np.eye(3), (n_coarse_faces, 3, 3)).copy()
    level_sizes = [n_coarse]
    # Coarse vertices: the lowest-numbered incident face, one-hot barycentric.
    first_face = np.full(n_coarse, -1, dtype=np.int64)
    first_corner = np.zeros(n_coarse, dtype=np.int64)
    flat = f.ravel()
    order = np.argsort(flat, kind="stable")  # stable: lowest face index first per vertex
    vids = flat[order]
    starts = np.r_[0, np.flatnonzero(np.diff(vids)) + 1]
    first_face[vids[starts]] = order[starts] // 3
    first_corner[vids[starts]] = order[starts] % 3
    coarse_face = [first_face]
    bary = np.zeros((n_coarse, 3))
    referenced = first_face >= 0
    bary[np.flatnonzero(referenced), first_corner[referenced]] = 1.0
    barys = [bary]
    parents = [np.zeros((0, 2), dtype=np.int64)]

    for level in range(levels):
        n = len(v)
        edges, face_edge = unique_edges(f, n)
        mid = n + face_edge  # (F, 3): new vertex opposite each corner
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        mbc, mca, mab = mid[:, 0], mid[:, 1], mid[:, 2]

        # Barycentrics of the new vertices: the lowest-numbered face holding each edge.
        e_flat = face_edge.ravel()
        order = np.argsort(e_flat, kind="stable")
        starts = np.r_[0, np.flatnonzero(np.diff(e_flat[order])) + 1]
        slot = order[starts]  # first (face, corner) slot per edge, edges in sorted order
        face_of_edge, corner_of_edge = slot // 3, slot % 3
        ends = np.stack([(corner_of_edge + 1) % 3, (corner_of_edge + 2) % 3], axis=1)
        cb = corner_bary[face_of_edge]  # (E, 3, 3)
        rows = np.arange(len(slot))
        new_bary = 0.5 * (cb[rows, ends[:, 0]] + cb[rows, ends[:, 1]])
        coarse_face.append(face_of_edge >> (2 * level))
        barys.append(new_bary)

        parents.append(edges)
        v = np.vstack([v, 0.5 * (v[edges[:, 0]] + v[edges[:, 1]])])
        children = np.stack(
            [
                np.stack([a, mab, mca], axis=1),
                np.stack([mab, b, mbc], axis=1),
                np.stack([mca, mbc, c], axis=1),
                np.stack([mab, mbc, mca], axis=1),
            ],
            axis=1,
        )  # (F, 4, 3)
        ba, bb, bc = corner_bary[:, 0], corner_bary[:, 1], corner_bary[:, 2]
        bab, bbc, bca = 0.5 * (ba + bb), 0.5 * (bb + bc), 0.5 * (bc + ba)
        corner_bary = np.stack(
            [
                np.stack([ba, bab, bca], axis=1),
                np.stack([bab, bb, bbc], axis=1),
                np.stack([bca, bbc, bc], axis=1),
                np.stack([bab, bbc, bca], axis=1),
            ],
            axis=1,
        ).reshape(-1, 3, 3)
        f = children.reshape(-1, 3)
        level_sizes.append(len(v))

    cf = np.concatenate(coarse_face)
    bc = np.concatenate(barys)
    operator = _operator(faces=np.asarray(faces, dtype=np.int64), coarse_face=cf, bary=bc,
                         n_coarse=n_coarse)
    return Subdivision(
        vertices=v,
        faces=f,
        coarse_face=cf,
        barycentric=bc,
        operator=operator,
        level_sizes=tuple(level_sizes),
        parents=np.concatenate(parents),
    )


def _operator(faces: np.ndarray, coarse_face: np.ndarray, bary: np.ndarray,
              n_coarse: int) -> sp.csr_matrix:
    n = len(coarse_face)
    rows = np.repeat(np.arange(n), 3)
    safe = np.maximum(coarse_face, 0)
    cols = faces[safe].ravel()
    data = bary.ravel()
    # Unreferenced coarse vertices (no face) map to themselves.
    lone = np.flatnonzero(coarse_face < 0)
    keep = data != 0
    rows, cols, data = rows[keep], cols[keep], data[keep]
    rows = np.concatenate([rows, lone])
    cols = np.concatenate([cols, lone])
    data = np.concatenate([data, np.ones(len(lone))])
    op = sp.csr_matrix((data, (rows, cols)), shape=(n, n_coarse))
    op.sum_duplicates()
    op.sort_indices()
    return op


def one_ring(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """One-ring neighbourhoods as a CSR adjacency with sorted neighbour ids.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    indptr : (n_vertices + 1,) int64
    indices : (2E,) int64
        Neighbours of vertex ``i`` are ``indices[indptr[i]:indptr[i+1]]``, ascending.
    """
    edges, _ = unique_edges(faces, n_vertices)
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    indptr = np.zeros(n_vertices + 1, dtype=np.int64)
    np.add.at(indptr, src + 1, 1)
    return np.cumsum(indptr), dst.astype(np.int64)


def edge_lengths(vertices: np.ndarray, indptr: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Length of every CSR edge ``(i, indices[k])``.

    Parameters
    ----------
    vertices : (N, 3) float
    indptr : (N + 1,) int
    indices : (K,) int

    Returns
    -------
    (K,) float64
        ``|vertices[i] - vertices[j]|`` aligned with ``indices``.
    """
    src = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))
    return np.linalg.norm(vertices[src] - vertices[indices], axis=1)
