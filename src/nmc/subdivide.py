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
Loop positions are, per level, the product with the level's sparse matrix (:func:`loop_matrices`),
each row summed from 0.0 over its columns in ascending order.

The per-element work runs in numba kernels (compiled on first use, cached on disk): edges by a
counting sort on their lower end, every output written once in place.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from nmc.errors import ConfigError, MeshError
from nmc.kernels import numba_kernel

if TYPE_CHECKING:
    import scipy.sparse as sp

#: Subdivision levels above this are refused (4^8 = 65,536 faces per coarse face).
MAX_LEVELS = 8

#: Bound on corner and vertex indices inside the edge kernel (int32 scratch arrays).
_INT32 = 2**31 - 1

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
        For each vertex, one coarse face that contains it (the lowest-numbered candidate; -1
        for a coarse vertex no face uses). Computed on first use.
    barycentric : (N, 3) float64
        Parametric barycentric coordinates of each vertex in ``coarse_face`` (exact dyadic
        rationals; the midpoint rule's position). Computed on first use.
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
    level_sizes: tuple[int, ...]
    parents: np.ndarray
    scheme: str = "midpoint"
    first_slot: np.ndarray | None = field(default=None, repr=False, compare=False)
    """(N,) int64: per vertex, the lowest slot ``3 * face + corner`` that holds it (coarse
    vertices, -1 where none) or the edge it splits (new vertices, faces of the level below)."""
    _operator: sp.csr_matrix | None = field(default=None, repr=False, compare=False)
    _parametric: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def levels(self) -> int:
        return len(self.level_sizes) - 1

    def _coarse_parametric(self) -> tuple[np.ndarray, np.ndarray]:
        if self._parametric is None:
            object.__setattr__(self, "_parametric", _parametric_kernel(
                self.first_slot, np.asarray(self.level_sizes, dtype=np.int64)))
        return self._parametric

    @property
    def coarse_face(self) -> np.ndarray:
        """(N,) int64, see the class docstring."""
        return self._coarse_parametric()[0]

    @property
    def barycentric(self) -> np.ndarray:
        """(N, 3) float64, see the class docstring."""
        return self._coarse_parametric()[1]

    @property
    def operator(self) -> sp.csr_matrix:
        """(N, V_c) sparse map with ``vertices == operator @ coarse_vertices`` (built on first use).

        Midpoint: from the barycentric coordinates. Loop: the product of the level matrices.
        """
        if self._operator is None:
            n0 = self.level_sizes[0]
            if self.scheme == "loop":
                import scipy.sparse as sp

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
        Indices in ``0..n_vertices - 1``.
    n_vertices : int

    Returns
    -------
    edges : (E, 2) int64
        ``edges[e] = (a, b)`` with ``a <= b``, rows sorted by ``(a, b)``, no repeats.
    face_edge : (F, 3) int64
        Index into ``edges`` of the face edges (b, c), (c, a), (a, b): the edge opposite each
        corner.
    """
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"faces must be an (F, 3) array, got shape {f.shape}")
    if 3 * len(f) >= _INT32 or n_vertices >= _INT32:
        raise MeshError(f"{len(f)} faces on {n_vertices} vertices exceed the 2^31 - 1 corners "
                        "the edge kernel indexes")
    if len(f) and (f.min() < 0 or f.max() >= n_vertices):
        raise MeshError(f"face indices must lie in 0..{n_vertices - 1}, found "
                        f"{f.min()}..{f.max()}; pass the mesh's vertex count")
    out = np.empty((3 * len(f), 2), dtype=np.int64)
    ne, face_edge = _edges_kernel(f, int(n_vertices), out)
    return out[:ne].copy(), face_edge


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
    if 3 * len(faces) * 4 ** max(levels - 1, 0) >= _INT32 or len(vertices) >= _INT32:
        raise MeshError(f"{len(faces)} faces subdivided {levels} times exceed the 2^31 - 1 "
                        "corners the edge kernel indexes; use fewer levels")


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
    fe = np.ascontiguousarray(face_edge, dtype=np.int64).ravel()
    if len(fe) and (fe.min() < 0 or fe.max() >= n_edges):
        raise MeshError(f"face_edge must index 0..{n_edges - 1}, found {fe.min()}..{fe.max()}")
    return _slots_kernel(fe, int(n_edges), np.empty(int(n_edges), dtype=np.int64))


def _loop_matrix(f: np.ndarray, n: int, edges: np.ndarray, face_edge: np.ndarray) -> sp.csr_matrix:
    """One level of Loop's rules as a sparse (n + E, n) matrix (see the module docstring)."""
    _, data, indices, indptr = _loop_kernel(np.ascontiguousarray(f, dtype=np.int64).ravel(), n,
                                            np.ascontiguousarray(edges, dtype=np.int64),
                                            *edge_slots(face_edge, len(edges)),
                                            np.zeros((n, 3)), True)
    import scipy.sparse as sp

    return sp.csr_matrix((data, indices, indptr), shape=(n + len(edges), n))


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
    n0, f0 = len(v), len(f)
    # Outputs are written in place. Every level-(l+1) edge halves a level-l edge or lies inside
    # a level-l face, so E_{l+1} <= 2 E_l + 3 F_l (equal without repeated corners or faces).
    if levels:
        buf = np.empty((3 * f0, 2), dtype=np.int64)
        ne0, face_edge = _edges_kernel(f, n0, buf)
    cap, ne, nf = n0, (ne0 if levels else 0), f0
    for _ in range(levels):
        cap, ne, nf = cap + ne, 2 * ne + 3 * nf, 4 * nf
    first_slot = np.empty(cap, dtype=np.int64)
    parents = np.empty((cap - n0, 2), dtype=np.int64)
    _first_slot_kernel(f.ravel(), first_slot[:n0])
    if scheme == "midpoint":
        pos = np.empty((cap, 3))
        pos[:n0] = v
    level_sizes = [n0]
    n = n0
    for level in range(levels):
        if level == 0:
            parents[:ne0] = buf[:ne0]
            ne = ne0
        else:
            ne, face_edge = _edges_kernel(f, n, parents[n - n0:])
            if ne < 0:  # pragma: no cover - excluded by the bound above
                raise MeshError("internal error: more edges than 2 E + 3 F")
        edges = parents[n - n0:n - n0 + ne]
        first, second, interior = _slots_kernel(face_edge.ravel(), ne, first_slot[n:n + ne])
        f_next = _split_kernel(f, n, face_edge)
        if scheme == "loop":
            v = _loop_kernel(f.ravel(), n, edges, first, second, interior, v, False)[0]
        else:
            _midpoint_kernel(pos, n, edges)
        f = f_next
        n += ne
        level_sizes.append(n)
    if scheme == "midpoint":
        v = pos if n == cap else pos[:n].copy()
    if n < cap:  # repeated corners or faces: fewer edges than the bound
        first_slot, parents = first_slot[:n].copy(), parents[:n - n0].copy()
    return Subdivision(vertices=v, faces=f, level_sizes=tuple(level_sizes), parents=parents,
                       scheme=scheme, first_slot=first_slot)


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
    import scipy.sparse as sp  # the operators only: subdividing needs no scipy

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
    return _ring_kernel(edges, int(n_vertices))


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
        ``|vertices[i] - vertices[j]|`` aligned with ``indices``, as
        ``sqrt((dx^2 + dy^2) + dz^2)``.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    ptr = np.ascontiguousarray(indptr, dtype=np.int64)
    idx = np.ascontiguousarray(indices, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or len(ptr) != len(v) + 1:
        raise MeshError(f"edge_lengths needs (N, 3) vertices and N + 1 indptr, got {v.shape} "
                        f"and {ptr.shape}")
    if ptr[0] != 0 or ptr[-1] != len(idx) or np.any(np.diff(ptr) < 0):
        raise MeshError("indptr must rise from 0 to len(indices)")
    if len(idx) and (idx.min() < 0 or idx.max() >= len(v)):
        raise MeshError(f"indices must lie in 0..{len(v) - 1}")
    return _edge_lengths_kernel(v, ptr, idx)


# --- numba kernels --------------------------------------------------------------------------------
# Compiled on first call (``cache=True``), so importing this module does not import numba; each
# one the decoder uses has a bit-identical numpy twin (nmc.kernels_numpy, nmc.kernels). Every
# float expression is written in the order of the numpy/scipy formulation it replaces (the
# module docstring's rules; scipy's CSR product sums each row from 0.0 in column order), so the
# results are bit-identical to it.


@numba_kernel
def _edges_kernel(f, n, edges):  # pragma: no cover - numba
    """Sorted unique edges of faces ``f``, written to ``edges[:E]``: E (-1 if ``edges`` is too
    short), and the edge opposite each corner (F, 3).

    Half-edges are bucketed by their lower end (counting sort), each bucket sorted by the upper
    end, and equal neighbours in a bucket share one edge id: the ids follow the key (lo, hi).
    """
    nf = f.shape[0]
    start = np.zeros(n + 1, dtype=np.int64)
    for i in range(nf):
        for k in range(3):
            a, b = f[i, (k + 1) % 3], f[i, (k + 2) % 3]
            start[min(a, b) + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    hi = np.empty(3 * nf, dtype=np.int32)  # half the traffic of int64 (callers keep 3F < 2^31)
    slot = np.empty(3 * nf, dtype=np.int32)
    for i in range(nf):
        for k in range(3):
            a, b = f[i, (k + 1) % 3], f[i, (k + 2) % 3]
            lo = min(a, b)
            hi[fill[lo]] = max(a, b)
            slot[fill[lo]] = 3 * i + k
            fill[lo] += 1
    face_edge = np.empty(3 * nf, dtype=np.int64)
    ne = 0
    for lo in range(n):
        s, e = start[lo], start[lo + 1]
        if e - s > 16:
            order = np.argsort(hi[s:e])
            hi[s:e] = hi[s:e][order]
            slot[s:e] = slot[s:e][order]
        else:  # insertion sort: buckets hold about twice the valence
            for p in range(s + 1, e):
                h, sl = hi[p], slot[p]
                q = p - 1
                while q >= s and hi[q] > h:
                    hi[q + 1], slot[q + 1] = hi[q], slot[q]
                    q -= 1
                hi[q + 1], slot[q + 1] = h, sl
        prev = -1
        for p in range(s, e):
            if hi[p] != prev:
                prev = hi[p]
                if ne == edges.shape[0]:
                    return -1, face_edge.reshape(nf, 3)
                edges[ne, 0], edges[ne, 1] = lo, prev
                ne += 1
            face_edge[slot[p]] = ne - 1
    return ne, face_edge.reshape(nf, 3)


@numba_kernel
def _slots_kernel(fe, ne, first):  # pragma: no cover - numba
    """First (written to ``first`` (E,)) and second slot (-1 unless interior) and interiority
    per edge; ``fe`` is (3F,)."""
    first[:] = -1
    second = np.full(ne, -1, dtype=np.int64)
    count = np.zeros(ne, dtype=np.int64)
    for s in range(fe.shape[0]):
        e = fe[s]
        if count[e] == 0:
            first[e] = s
        elif count[e] == 1:
            second[e] = s
        count[e] += 1
    interior = count == 2
    for e in range(ne):
        if not interior[e]:
            second[e] = -1
    return first, second, interior


@numba_kernel
def _first_slot_kernel(flat, slot):  # pragma: no cover - numba
    """Write the lowest slot holding each vertex (-1 where none) to ``slot``; ``flat`` is (3F,)."""
    slot[:] = -1
    for s in range(flat.shape[0]):
        if slot[flat[s]] < 0:
            slot[flat[s]] = s


@numba_kernel
def _split_kernel(f, n, face_edge):  # pragma: no cover - numba
    """Child faces (4F, 3) of a 1-to-4 split (module docstring), new vertex ``n + face_edge``."""
    nf = f.shape[0]
    out = np.empty((4 * nf, 3), dtype=np.int64)
    for i in range(nf):
        a, b, c = f[i, 0], f[i, 1], f[i, 2]
        mbc, mca, mab = n + face_edge[i, 0], n + face_edge[i, 1], n + face_edge[i, 2]
        out[4 * i, 0], out[4 * i, 1], out[4 * i, 2] = a, mab, mca
        out[4 * i + 1, 0], out[4 * i + 1, 1], out[4 * i + 1, 2] = mab, b, mbc
        out[4 * i + 2, 0], out[4 * i + 2, 1], out[4 * i + 2, 2] = mca, mbc, c
        out[4 * i + 3, 0], out[4 * i + 3, 1], out[4 * i + 3, 2] = mab, mbc, mca
    return out


@numba_kernel
def _parametric_kernel(first_slot, level_sizes):  # pragma: no cover - numba
    """Coarse face (N,) and barycentrics (N, 3) of every vertex from its ``first_slot``.

    A coarse vertex is the one-hot corner of its slot. A vertex of level l + 1 is the midpoint
    of its edge's two corners in the slot's level-l face, whose corners in the coarse ancestor
    come from walking the child digits of the face index (two bits per level, coarsest first)
    in integers scaled by ``2^l``: every barycentric is a dyadic rational, so the floats are
    exact.
    """
    n = first_slot.shape[0]
    coarse = np.empty(n, dtype=np.int64)
    bary = np.zeros((n, 3))
    corner = np.empty((3, 3), dtype=np.int64)
    scratch = np.empty((3, 3), dtype=np.int64)
    for i in range(level_sizes[0]):
        coarse[i] = first_slot[i] // 3 if first_slot[i] >= 0 else -1
        if first_slot[i] >= 0:
            bary[i, first_slot[i] % 3] = 1.0
    for level in range(level_sizes.shape[0] - 1):
        scale = 2.0 ** (level + 1)
        for v in range(level_sizes[level], level_sizes[level + 1]):
            face, k = first_slot[v] // 3, first_slot[v] % 3
            corner[:] = 0
            for j in range(3):
                corner[j, j] = 1
            for t in range(level - 1, -1, -1):
                digit = (face >> (2 * t)) & 3
                for j in range(3):
                    a, b, c = corner[0, j], corner[1, j], corner[2, j]
                    if digit == 0:
                        scratch[0, j], scratch[1, j], scratch[2, j] = 2 * a, a + b, c + a
                    elif digit == 1:
                        scratch[0, j], scratch[1, j], scratch[2, j] = a + b, 2 * b, b + c
                    elif digit == 2:
                        scratch[0, j], scratch[1, j], scratch[2, j] = c + a, b + c, 2 * c
                    else:
                        scratch[0, j], scratch[1, j], scratch[2, j] = a + b, b + c, c + a
                corner[:] = scratch
            k1, k2 = (k + 1) % 3, (k + 2) % 3
            for j in range(3):
                bary[v, j] = (corner[k1, j] + corner[k2, j]) / scale
            coarse[v] = face >> (2 * level)
    return coarse, bary


@numba_kernel
def _midpoint_kernel(pos, n, edges):  # pragma: no cover - numba
    """Write ``pos[n + e] = 0.5 * (pos[a] + pos[b])`` for every edge ``e = (a, b)``."""
    for e in range(edges.shape[0]):
        a, b = edges[e, 0], edges[e, 1]
        for j in range(3):
            pos[n + e, j] = 0.5 * (pos[a, j] + pos[b, j])


@numba_kernel
def _ring_kernel(edges, n):  # pragma: no cover - numba
    """CSR one-ring (indptr (n + 1,), indices (2E,)) of sorted edges, neighbours ascending."""
    indptr = np.zeros(n + 1, dtype=np.int64)
    for e in range(edges.shape[0]):
        indptr[edges[e, 0] + 1] += 1
        indptr[edges[e, 1] + 1] += 1
    for i in range(n):
        indptr[i + 1] += indptr[i]
    fill = indptr[:-1].copy()
    indices = np.empty(2 * edges.shape[0], dtype=np.int64)
    # lower neighbours first (edges with b == i, a ascending), then the upper ones
    for e in range(edges.shape[0]):
        b = edges[e, 1]
        indices[fill[b]] = edges[e, 0]
        fill[b] += 1
    for e in range(edges.shape[0]):
        a = edges[e, 0]
        indices[fill[a]] = edges[e, 1]
        fill[a] += 1
    return indptr, indices


@numba_kernel
def _edge_lengths_kernel(v, indptr, indices):  # pragma: no cover - numba
    out = np.empty(indices.shape[0])
    for i in range(indptr.shape[0] - 1):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            dx, dy, dz = v[i, 0] - v[j, 0], v[i, 1] - v[j, 1], v[i, 2] - v[j, 2]
            out[k] = np.sqrt((dx * dx + dy * dy) + dz * dz)
    return out


@numba_kernel
def _loop_kernel(corners, n, edges, first, second, interior, v, build):  # pragma: no cover
    """One level of Loop's rules: positions (n + E, 3) of ``v`` (n, 3), and if ``build`` the
    level matrix (n + E, n) in canonical CSR (data, indices, indptr; empty otherwise).

    Row ``r`` lists its columns ascending with repeated columns merged, each merged weight summed
    in the order (vertex itself, edges as lower end, edges as upper end) for even rows and
    (a, b, c, d) for odd ones; its position is summed from 0.0 over that list, as scipy's CSR
    product does.
    """
    ne = edges.shape[0]
    valence = np.zeros(n, dtype=np.int64)
    fixed = np.zeros(n, dtype=np.bool_)
    for e in range(ne):
        a, b = edges[e, 0], edges[e, 1]
        valence[a] += 1
        valence[b] += 1
        if not interior[e]:
            fixed[a] = True
            fixed[b] = True
    # CSR one-ring of the level, neighbours ascending (a self edge (i, i) lists i twice)
    rptr = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        rptr[i + 1] = rptr[i] + valence[i]
    fill = rptr[:-1].copy()
    nbr = np.empty(2 * ne, dtype=np.int64)
    for e in range(ne):
        nbr[fill[edges[e, 1]]] = edges[e, 0]
        fill[edges[e, 1]] += 1
    for e in range(ne):
        nbr[fill[edges[e, 0]]] = edges[e, 1]
        fill[edges[e, 0]] += 1
    cap = n + 6 * ne if build else 0
    data = np.empty(cap)
    ind = np.empty(cap, dtype=np.int64)
    ptr = np.zeros(n + ne + 1 if build else 0, dtype=np.int64)
    out = np.empty((n + ne, 3))
    width = 4
    for i in range(n):
        width = max(width, valence[i] + 1)
    cols = np.empty(width, dtype=np.int64)
    ws = np.empty(width)
    p = 0
    for r in range(n + ne):
        m = 0
        if r < n:  # even vertex: (1 - k beta) v + beta * neighbours (beta = 0: fixed)
            k = valence[r]
            beta = 3.0 / 16.0 if k == 3 else 3.0 / (8.0 * max(k, 1))
            if fixed[r] or k == 0:
                beta = 0.0
            j, end = rptr[r], rptr[r + 1]
            while j < end and nbr[j] < r:
                cols[m], ws[m] = nbr[j], beta
                m += 1
                j += 1
            w = 1.0 - k * beta
            while j < end and nbr[j] == r:
                w += beta
                j += 1
            cols[m], ws[m] = r, w
            m += 1
            while j < end:
                cols[m], ws[m] = nbr[j], beta
                m += 1
                j += 1
        else:  # odd vertex of edge e = (a, b): midpoint, or 3/8 (a + b) + 1/8 (c + d)
            e = r - n
            cols[0], cols[1], ws[0], ws[1] = edges[e, 0], edges[e, 1], 0.5, 0.5
            m = 2
            if interior[e]:
                cols[2], cols[3] = corners[first[e]], corners[second[e]]
                ws[0], ws[1], ws[2], ws[3] = 0.375, 0.375, 0.125, 0.125
                m = 4
            for q in range(1, m):  # stable insertion sort by column
                c, w = cols[q], ws[q]
                t = q - 1
                while t >= 0 and cols[t] > c:
                    cols[t + 1], ws[t + 1] = cols[t], ws[t]
                    t -= 1
                cols[t + 1], ws[t + 1] = c, w
            q, kept = 0, 0
            while q < m:  # merge repeated columns
                c, w = cols[q], ws[q]
                q += 1
                while q < m and cols[q] == c:
                    w += ws[q]
                    q += 1
                cols[kept], ws[kept] = c, w
                kept += 1
            m = kept
        s0 = s1 = s2 = 0.0
        for q in range(m):
            c, w = cols[q], ws[q]
            s0 += w * v[c, 0]
            s1 += w * v[c, 1]
            s2 += w * v[c, 2]
            if build:
                data[p], ind[p] = w, c
                p += 1
        out[r, 0], out[r, 1], out[r, 2] = s0, s1, s2
        if build:
            ptr[r + 1] = p
    return out, data[:p].copy(), ind[:p].copy(), ptr
