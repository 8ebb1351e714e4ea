"""Subdivision of the coarse mesh (midpoint or Loop), and the one-ring graph of the result.

Implements the subdivision step of §3.3 ("Generating Training Data") of *Mesh Compression with
Quantized Neural Displacement Fields*: every edge is split at its midpoint and every face into four,
``s`` times, so that ``|F_subdivided| = 4^s |F_coarse|``. The encoder and the decoder run exactly
this code on the same coarse mesh, so the subdivided connectivity is never stored.

Two position rules share that connectivity and numbering:

* ``"midpoint"`` (the paper's): new vertices at edge midpoints, old vertices fixed. The subdivided
  surface is the coarse mesh itself, flat inside every coarse face.
* ``"loop"`` (beyond the paper, for the explicit displacement coder): Loop's approximating rules
  at every level. A new vertex on an interior edge (a, b) with opposite corners c, d goes to
  ``3/8 (a + b) + 1/8 (c + d)``; an old interior vertex of valence n moves to
  ``(1 - n beta) v + beta * sum(neighbours)`` with ``beta = 3/16`` for n = 3 and ``3/(8n)``
  otherwise (Warren's weights). Boundary and non-manifold edges keep the midpoint and their
  endpoints stay fixed. Loop rounds sharp features off (a cube's edges and corners); the
  displacements then carry them, and the encoder also tries the midpoint rule. Elsewhere the
  surface is smooth, so displacements that quantize to zero leave a smooth surface rather than
  flat facets.

The barycentric coordinates (``coarse_face``, ``barycentric``) are parametric: the midpoint
rule's position in the coarse face, whatever the position rule. The SSP map uses them.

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
``j * 4^s .. (j + 1) * 4^s - 1``. Midpoint positions are the exact float64 ``0.5 * (va + vb)``;
Loop positions are one sparse matrix product per level, in a fixed summation order.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from nmc.errors import ConfigError, MeshError

#: Subdivision levels above this are refused (4^8 = 65,536 faces per coarse face).
MAX_LEVELS = 8

#: Position rules of :func:`subdivide`.
SCHEMES = ("midpoint", "loop")


@dataclass(frozen=True)
class Subdivision:
    """Result of :func:`subdivide`.

    Attributes
    ----------
    vertices : (N, 3) float64
        Subdivided vertex positions (coarse vertices first, then each level's new edge vertices),
        by the position rule ``scheme``.
    faces : (F_c * 4^s, 3) int64
        Subdivided faces; children of coarse face ``j`` are the block ``j*4^s .. (j+1)*4^s - 1``.
    coarse_face : (N,) int64
        For each vertex, one coarse face that contains it (the lowest-numbered candidate).
    barycentric : (N, 3) float64
        Parametric barycentric coordinates of each vertex in ``coarse_face`` (exact dyadic
        rationals; the midpoint rule's position).
    operator : scipy.sparse.csr_matrix, shape (N, V_c)
        Linear map with ``vertices == operator @ coarse_vertices`` (up to float rounding), built
        on first use (the wavelet coder never needs it; Loop's rows reach two coarse rings).
    parents : (N - V_c, 2) int64
        The two endpoints of the edge each new vertex splits (``parents[i]`` belongs to vertex
        ``V_c + i``); both are vertices of a coarser level.
    level_sizes : tuple of int
        Vertex count of levels 0..s; the first ``level_sizes[l]`` vertices with the faces of level
        ``l`` form the level-``l`` mesh.
    scheme : str
        ``"midpoint"`` or ``"loop"``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    coarse_face: np.ndarray
    barycentric: np.ndarray
    level_sizes: tuple[int, ...]
    parents: np.ndarray
    scheme: str = "midpoint"
    _operator: sp.csr_matrix | None = field(default=None, repr=False, compare=False)

    @property
    def levels(self) -> int:
        return len(self.level_sizes) - 1

    @property
    def operator(self) -> sp.csr_matrix:
        """(N, V_c) sparse map with ``vertices == operator @ coarse_vertices`` (built on first use).

        Midpoint: from the barycentric coordinates. Loop: the product of the level matrices.
        """
        if self._operator is None:
            n0 = self.level_sizes[0]
            if self.scheme == "loop":
                op = sp.identity(n0, format="csr")
                for m in loop_matrices(self):
                    op = (m @ op).tocsr()
            else:
                op = _operator(level_faces(self)[0], self.coarse_face, self.barycentric, n0)
            object.__setattr__(self, "_operator", op)
        return self._operator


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


def edge_slots(face_edge: np.ndarray, n_edges: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (face, corner) slots that hold each edge, as ``slot = 3 * face + corner``.

    Parameters
    ----------
    face_edge : (F, 3) int
        From :func:`unique_edges`: the edge opposite each corner.
    n_edges : int

    Returns
    -------
    first, second : (E,) int64
        The lowest and the next slot of each edge (``second`` is -1 unless the edge is interior).
    interior : (E,) bool
        Exactly two faces hold the edge.
    """
    slot_edge = face_edge.ravel()
    count = np.bincount(slot_edge, minlength=n_edges)
    order = np.argsort(slot_edge, kind="stable")
    start = np.r_[0, np.cumsum(count)[:-1]]
    interior = count == 2
    first = order[start]  # every edge has at least one slot
    second = np.where(interior, order[np.minimum(start + 1, len(order) - 1)], -1)
    return first, second, interior


def _loop_matrix(f: np.ndarray, n: int, edges: np.ndarray, face_edge: np.ndarray) -> sp.csr_matrix:
    """One level of Loop's rules as a sparse (n + E, n) matrix (see the module docstring)."""
    n_edges = len(edges)
    first, second, interior = edge_slots(face_edge, n_edges)
    corners = f.ravel()
    c = corners[first[interior]]
    d = corners[second[interior]]
    a, b = edges[:, 0], edges[:, 1]
    fixed = np.zeros(n, dtype=bool)  # ends of boundary and non-manifold edges
    fixed[a[~interior]] = True
    fixed[b[~interior]] = True
    # even vertices: (1 - k beta) v + beta * neighbours, fixed ones keep their position
    valence = np.bincount(np.concatenate([a, b]), minlength=n)
    beta = np.where(valence == 3, 3.0 / 16.0, 3.0 / (8.0 * np.maximum(valence, 1)))
    beta[fixed | (valence == 0)] = 0.0
    e_int = np.flatnonzero(interior)
    odd = n + np.arange(n_edges)
    rows = np.concatenate([np.arange(n), a, b,
                           odd[~interior], odd[~interior],
                           odd[e_int], odd[e_int], odd[e_int], odd[e_int]])
    cols = np.concatenate([np.arange(n), b, a, a[~interior], b[~interior],
                           a[e_int], b[e_int], c, d])
    data = np.concatenate([1.0 - valence * beta, beta[a], beta[b],
                           np.full(2 * (n_edges - len(e_int)), 0.5),
                           np.full(2 * len(e_int), 0.375), np.full(2 * len(e_int), 0.125)])
    m = sp.csr_matrix((data, (rows, cols)), shape=(n + n_edges, n))
    m.sum_duplicates()
    m.sort_indices()
    return m


def level_faces(sub: Subdivision) -> list[np.ndarray]:
    """Faces of every level 0..s, recovered from the finest (children ``4f .. 4f+3``)."""
    out = [sub.faces]
    f = sub.faces
    for _ in range(sub.levels):
        ch = f.reshape(-1, 4, 3)
        f = np.stack([ch[:, 0, 0], ch[:, 1, 1], ch[:, 2, 2]], axis=1)
        out.append(f)
    return out[::-1]


def loop_matrices(sub: Subdivision) -> list[sp.csr_matrix]:
    """Per level, the sparse (level_sizes[l+1], level_sizes[l]) map of Loop's rules."""
    out = []
    for lev, f in enumerate(level_faces(sub)[:-1]):
        n = sub.level_sizes[lev]
        edges, face_edge = unique_edges(f, n)
        out.append(_loop_matrix(f, n, edges, face_edge))
    return out


def subdivide(vertices: np.ndarray, faces: np.ndarray, levels: int,
              scheme: str = "midpoint") -> Subdivision:
    """Subdivide a triangle mesh ``levels`` times.

    Parameters
    ----------
    vertices : (V_c, 3) float
        Coarse vertex positions.
    faces : (F_c, 3) int
        Coarse faces.
    levels : int
        Number of subdivisions ``s`` (0 returns the coarse mesh itself).
    scheme : str
        Position rule, ``"midpoint"`` (the paper's) or ``"loop"`` (see the module docstring).

    Returns
    -------
    Subdivision
        See the class; the result depends only on ``(vertices, faces, levels, scheme)``.
    """
    if scheme not in SCHEMES:
        raise ConfigError(f"subdivision scheme must be one of {SCHEMES}, got {scheme!r}")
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
        if scheme == "loop":
            v = _loop_matrix(f, n, edges, face_edge) @ v
        else:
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
    return Subdivision(
        vertices=v,
        faces=f,
        coarse_face=cf,
        barycentric=bc,
        level_sizes=tuple(level_sizes),
        parents=np.concatenate(parents),
        scheme=scheme,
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
