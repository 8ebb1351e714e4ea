"""QSlim building blocks: connectivity, quadrics, edge cost and placement, and the priority queue.

These are the pieces of the QSlim edge-collapse decimation (Garland & Heckbert, 1997) that the
successive self-parameterization of :mod:`nmc.decimate.ssp` runs on (§3.1 "Successive
Self-Parameterization" and §3.3 "Generating Training Data" of *Mesh Compression with Quantized
Neural Displacement Fields*). Everything is flat arrays; the hot kernels are numba ``@njit``.

Closed working mesh::

    vertices 0 .. V-1          the (cleaned) input vertices
    vertex   V                 the "infinity vertex" shared by every boundary loop
    faces    0 .. F-1          the input faces (ids are permanent during decimation)
    faces    F .. F+B-1        one phony face (j, i, V) per boundary half-edge i -> j

Edge-flap layout (all int64)::

    edges   (E, 2)   unique undirected edges, rows (min, max) in ascending key order
    emap    (3*Ft,)  emap[3*f + c] = edge opposite corner c of face f
    ef, ei  (E, 2)   the two faces of each edge, and the corner of each that is opposite the edge

Quadric rows (V+1, 10): ``a00 a01 a02 a11 a12 a22 b0 b1 b2 c`` with
``Q(x) = x^T A x + 2 b^T x + c``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nmc.errors import NonManifoldError

#: Cost modes of :func:`edge_cost`.
COST_QSLIM = 0
COST_MIDPOINT = 1
COST_ZERO_LENGTH = 2


# --- connectivity -----------------------------------------------------------------------------


def close_boundaries(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, int]:
    """Append one phony face per boundary half-edge, joining it to the infinity vertex.

    Parameters
    ----------
    faces : (F, 3) int64
        Edge-manifold, consistently oriented faces.
    n_vertices : int
        V; the infinity vertex gets index V.

    Returns
    -------
    closed : (F + B, 3) int64
        The input faces followed by the phony faces ``(j, i, V)`` for every boundary half-edge
        ``i -> j``, in (face, corner) order.
    n_boundary : int
        B, the number of boundary edges.
    """
    f = np.asarray(faces, dtype=np.int64)
    src = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    dst = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    # Order half-edges by (face, corner) so the phony faces come out in a fixed order.
    order = np.arange(len(f) * 3).reshape(3, -1).T.ravel()
    src, dst = src[order], dst[order]
    n = np.int64(n_vertices + 1)
    key = np.minimum(src, dst) * n + np.maximum(src, dst)
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    bnd = counts[inv] == 1
    phony = np.stack([dst[bnd], src[bnd], np.full(int(bnd.sum()), n_vertices)], axis=1)
    return np.concatenate([f, phony.astype(np.int64)]), int(bnd.sum())


def check_manifold(faces: np.ndarray, n_vertices: int, max_report: int = 5,
                   vertex_ids: np.ndarray | None = None) -> None:
    """Raise :class:`NonManifoldError` unless the faces are edge-manifold and consistently oriented.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int
    max_report : int
        How many offending edges to name in the message.
    vertex_ids : (V,) int, optional
        Input index of every vertex, so that the message names the caller's vertices.
    """
    ids = np.arange(n_vertices) if vertex_ids is None else np.asarray(vertex_ids)
    f = np.asarray(faces, dtype=np.int64)
    src = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    dst = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    n = np.int64(n_vertices)

    checks = (
        (np.minimum(src, dst) * n + np.maximum(src, dst), 2,
         "non-manifold edges (shared by more than two faces), e.g. input vertex pairs {}; SSP "
         "decimation needs an edge-manifold mesh: split those edges or remove the extra faces "
         "first"),
        (src * n + dst, 1,
         "edges used twice in the same direction (inconsistent orientation or a non-orientable "
         "surface), e.g. {}; orient the faces consistently first"),
    )
    for keys, most, problem in checks:
        uniq, counts = np.unique(keys, return_counts=True)
        bad = uniq[counts > most]
        if len(bad):
            pairs = [(int(ids[k // n]), int(ids[k % n])) for k in bad[:max_report]]
            raise NonManifoldError(f"the mesh has {len(bad)} " + problem.format(pairs))


def edge_flaps(faces: np.ndarray, n_vertices: int):
    """Unique edges, corner-to-edge map and edge-to-face flaps of a closed manifold mesh.

    Parameters
    ----------
    faces : (Ft, 3) int64
        Closed (every edge in exactly two faces, once in each direction) triangle mesh.
    n_vertices : int
        Number of vertices, the infinity vertex included.

    Returns
    -------
    edges : (E, 2) int64
    emap : (3 * Ft,) int64
    ef : (E, 2) int64
    ei : (E, 2) int64
        See the module docstring. ``ef[e, 0]`` is the face in which the edge runs min -> max.
    """
    f = np.asarray(faces, dtype=np.int64)
    nf = len(f)
    # Half-edge opposite corner c of face f, at flat position 3 f + c.
    a = f[:, [1, 2, 0]].ravel()
    b = f[:, [2, 0, 1]].ravel()
    n = np.int64(n_vertices)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * n + hi
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    if np.any(counts != 2):
        bad = np.flatnonzero(counts != 2)[:5]
        pairs = [(int(k // n), int(k % n)) for k in uniq[bad]]
        raise NonManifoldError(
            f"after closing the boundaries with the infinity vertex, {int(np.sum(counts != 2))} "
            f"edges are not shared by exactly two faces (e.g. {pairs}); this happens at "
            "non-manifold (bowtie) boundary vertices: split them first"
        )
    edges = np.stack([uniq // n, uniq % n], axis=1)
    emap = inv.astype(np.int64)
    forward = a < b
    slot = np.where(forward, 0, 1)
    ef = np.full((len(uniq), 2), -1, dtype=np.int64)
    ei = np.full((len(uniq), 2), -1, dtype=np.int64)
    flat = np.arange(3 * nf)
    ef[emap, slot] = flat // 3
    ei[emap, slot] = flat % 3
    if np.any(ef < 0):
        bad = np.flatnonzero((ef < 0).any(axis=1))[:5]
        raise NonManifoldError(
            f"{int(np.sum((ef < 0).any(axis=1)))} edges appear twice in the same direction, "
            f"e.g. {[tuple(int(x) for x in edges[i]) for i in bad]}; orient the faces consistently"
        )
    return edges, emap, ef, ei


@njit(cache=True, error_model="numpy")
def corner_of(faces, f, v):
    """Corner (0, 1, 2) of vertex ``v`` in face ``f``, or -1."""
    for c in range(3):
        if faces[f, c] == v:
            return c
    return -1


@njit(cache=True, error_model="numpy")
def fan(v, f0, faces, emap, ef, out):
    """Faces around vertex ``v`` in circulation order, starting at face ``f0`` (which holds ``v``).

    Returns the number of faces written to ``out``, or -1 if the walk does not close within
    ``len(out)`` steps (non-manifold or corrupted connectivity).
    """
    n = 0
    f = f0
    c = corner_of(faces, f, v)
    if c < 0:
        return -1
    edge = emap[3 * f + (c + 1) % 3]
    while True:
        if n >= out.shape[0]:
            return -1
        out[n] = f
        n += 1
        g = ef[edge, 0]
        if g == f:
            g = ef[edge, 1]
        if g == f0:
            break
        cg = corner_of(faces, g, v)
        if cg < 0:
            return -1
        e1 = emap[3 * g + (cg + 1) % 3]
        e2 = emap[3 * g + (cg + 2) % 3]
        edge = e2 if e1 == edge else e1
        f = g
    return n


@njit(cache=True, error_model="numpy")
def check_vertex_fans(faces, n_real_vertices, emap, ef, out_bad):
    """Count vertices whose incident faces form more than one fan (interior bowties).

    Writes up to ``len(out_bad)`` such vertex ids and returns how many there are in total.
    """
    nft = faces.shape[0]
    deg = np.zeros(n_real_vertices, dtype=np.int64)
    first = np.full(n_real_vertices, -1, dtype=np.int64)
    for f in range(nft):
        for c in range(3):
            v = faces[f, c]
            if v < n_real_vertices:
                deg[v] += 1
                if first[v] < 0:
                    first[v] = f
    buf = np.empty(nft + 1, dtype=np.int64)
    nbad = 0
    for v in range(n_real_vertices):
        if first[v] < 0:
            continue
        m = fan(v, first[v], faces, emap, ef, buf[: deg[v] + 1])
        if m != deg[v]:
            if nbad < out_bad.shape[0]:
                out_bad[nbad] = v
            nbad += 1
    return nbad


# --- quadrics ---------------------------------------------------------------------------------


def vertex_quadrics(vertices: np.ndarray, faces: np.ndarray, n_faces: int,
                    regularizer: float) -> np.ndarray:
    """Point-to-plane quadrics of every vertex (§3.2 of the SSP spec).

    Parameters
    ----------
    vertices : (V, 3) float64
        Real vertices (the infinity vertex is not included).
    faces : (F + B, 3) int64
        Closed faces; rows ``>= n_faces`` are phony faces ``(j, i, V)``.
    n_faces : int
        F, the number of real faces.
    regularizer : float
        Weight w of the per-vertex pull ``w |x - X_v|^2``.

    Returns
    -------
    (V + 1, 10) float64
        The last row (infinity vertex) is zero; edges to it get infinite cost explicitly.
    """
    x = np.asarray(vertices, dtype=np.float64)
    nv = len(x)
    real = faces[:n_faces]
    p0, p1, p2 = x[real[:, 0]], x[real[:, 1]], x[real[:, 2]]
    cr = np.cross(p1 - p0, p2 - p0)
    omega = np.linalg.norm(cr, axis=1)
    ok = omega > 0
    nrm = np.zeros_like(cr)
    nrm[ok] = cr[ok] / omega[ok, None]
    q_face = _plane_quadrics(nrm, np.einsum("ij,ij->i", nrm, p0), np.where(ok, omega, 0.0))
    q = np.zeros((nv + 1, 10))
    for c in range(3):
        for j in range(10):
            q[:, j] += np.bincount(real[:, c], weights=q_face[:, j], minlength=nv + 1)
    # Boundary edges: a plane through the edge, perpendicular to the adjacent real face.
    phony = faces[n_faces:]
    if len(phony):
        j_, i_ = phony[:, 0], phony[:, 1]  # boundary half-edge i -> j of a real face
        # Normal of the real face across the edge: find it through a half-edge lookup.
        key_real = _half_edge_keys(real, nv + 1)
        order = np.argsort(key_real)
        want = i_ * np.int64(nv + 1) + j_
        pos = order[np.searchsorted(key_real, want, sorter=order)]
        fr = pos // 3
        t = x[j_] - x[i_]
        ell = np.linalg.norm(t, axis=1)
        m = np.cross(nrm[fr], t)
        mn = np.linalg.norm(m, axis=1)
        good = (mn > 0) & (ell > 0)
        m[good] /= mn[good, None]
        m[~good] = 0.0
        qb = _plane_quadrics(m, np.einsum("ij,ij->i", m, x[i_]), np.where(good, ell**2, 0.0))
        for j in range(10):
            q[:, j] += np.bincount(i_, weights=qb[:, j], minlength=nv + 1)
            q[:, j] += np.bincount(j_, weights=qb[:, j], minlength=nv + 1)
    w = float(regularizer)
    q[:nv, 0] += w
    q[:nv, 3] += w
    q[:nv, 5] += w
    q[:nv, 6:9] += -w * x
    q[:nv, 9] += w * np.einsum("ij,ij->i", x, x)
    return q


def _half_edge_keys(faces: np.ndarray, n: int) -> np.ndarray:
    a = faces.ravel()
    b = faces[:, [1, 2, 0]].ravel()
    return a * np.int64(n) + b


def _plane_quadrics(n: np.ndarray, d: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rows of ``w (n.x - d)^2`` in the 10-entry layout; n (K, 3), d (K,), w (K,)."""
    q = np.empty((len(n), 10))
    q[:, 0] = w * n[:, 0] * n[:, 0]
    q[:, 1] = w * n[:, 0] * n[:, 1]
    q[:, 2] = w * n[:, 0] * n[:, 2]
    q[:, 3] = w * n[:, 1] * n[:, 1]
    q[:, 4] = w * n[:, 1] * n[:, 2]
    q[:, 5] = w * n[:, 2] * n[:, 2]
    q[:, 6:9] = -(w * d)[:, None] * n
    q[:, 9] = w * d * d
    return q


# --- cost and placement -----------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def edge_cost(mode, a, b, inf_vertex, x, q, out_p):
    """Cost of collapsing edge (a, b) and the placement of the merged vertex.

    Parameters
    ----------
    mode : int
        ``COST_QSLIM`` (quadric error at the optimal point), ``COST_MIDPOINT`` (edge length at
        the midpoint) or ``COST_ZERO_LENGTH`` (0 for coincident endpoints, else +inf).
    out_p : (3,) float64
        Receives the placement.

    Returns
    -------
    float
        The cost; +inf for edges to the infinity vertex and for non-finite values.
    """
    if a == inf_vertex or b == inf_vertex:
        out_p[0] = 0.0
        out_p[1] = 0.0
        out_p[2] = 0.0
        return np.inf
    if mode == COST_MIDPOINT:
        dx = x[a, 0] - x[b, 0]
        dy = x[a, 1] - x[b, 1]
        dz = x[a, 2] - x[b, 2]
        for i in range(3):
            out_p[i] = 0.5 * (x[a, i] + x[b, i])
        return np.sqrt(dx * dx + dy * dy + dz * dz)
    if mode == COST_ZERO_LENGTH:
        for i in range(3):
            out_p[i] = x[a, i]
        if x[a, 0] == x[b, 0] and x[a, 1] == x[b, 1] and x[a, 2] == x[b, 2]:
            return 0.0
        return np.inf
    a00 = q[a, 0] + q[b, 0]
    a01 = q[a, 1] + q[b, 1]
    a02 = q[a, 2] + q[b, 2]
    a11 = q[a, 3] + q[b, 3]
    a12 = q[a, 4] + q[b, 4]
    a22 = q[a, 5] + q[b, 5]
    b0 = q[a, 6] + q[b, 6]
    b1 = q[a, 7] + q[b, 7]
    b2 = q[a, 8] + q[b, 8]
    c = q[a, 9] + q[b, 9]
    # p = -A^{-1} b by a 3x3 Cholesky factorization: backward stable for the SPD quadric even
    # when it is rank one plus the tiny regularizer (a flat region), where the adjugate is not.
    l00 = np.sqrt(a00)
    l10 = a01 / l00
    l20 = a02 / l00
    l11 = np.sqrt(a11 - l10 * l10)
    l21 = (a12 - l20 * l10) / l11
    l22 = np.sqrt(a22 - l20 * l20 - l21 * l21)
    y0 = -b0 / l00
    y1 = (-b1 - l10 * y0) / l11
    y2 = (-b2 - l20 * y0 - l21 * y1) / l22
    pz = y2 / l22
    py = (y1 - l21 * pz) / l11
    px = (y0 - l10 * py - l20 * pz) / l00
    cost = (
        a00 * px * px + a11 * py * py + a22 * pz * pz
        + 2.0 * (a01 * px * py + a02 * px * pz + a12 * py * pz)
        + 2.0 * (b0 * px + b1 * py + b2 * pz) + c
    )
    if not np.isfinite(cost) or not (np.isfinite(px) and np.isfinite(py) and np.isfinite(pz)):
        out_p[0] = 0.0
        out_p[1] = 0.0
        out_p[2] = 0.0
        return np.inf
    out_p[0] = px
    out_p[1] = py
    out_p[2] = pz
    return cost


# --- priority queue (indexed binary min-heap on (cost, edge)) ---------------------------------
#
# Every live edge has exactly one entry; ``pos[e]`` is its slot (-1: not in the heap). Updating an
# edge's cost moves its entry in place, so the heap never holds stale entries and stays at most
# E long. Ties in cost break by the smaller edge id, the order of the reference method's
# (cost, edge, timestamp) heap with lazy deletion.


@njit(cache=True, error_model="numpy", inline="always")
def _before(c1, e1, c2, e2):
    return c1 < c2 or (c1 == c2 and e1 < e2)


@njit(cache=True, error_model="numpy", inline="always")
def _put(hc, he, pos, i, cost, edge):
    """Write the entry (cost, edge) into slot ``i``."""
    hc[i] = cost
    he[i] = edge
    pos[edge] = i


@njit(cache=True, error_model="numpy")
def _sift_up(hc, he, pos, i):
    """Move the entry in slot ``i`` towards the root until its parent comes before it."""
    c = hc[i]
    e = he[i]
    while i > 0:
        p = (i - 1) >> 1
        if not _before(c, e, hc[p], he[p]):
            break
        _put(hc, he, pos, i, hc[p], he[p])
        i = p
    _put(hc, he, pos, i, c, e)


@njit(cache=True, error_model="numpy")
def _sift_down(hc, he, pos, n, i):
    """Move the entry in slot ``i`` towards the leaves until no child of it comes before it."""
    c = hc[i]
    e = he[i]
    while True:
        m = 2 * i + 1
        if m >= n:
            break
        if m + 1 < n and _before(hc[m + 1], he[m + 1], hc[m], he[m]):
            m += 1
        if not _before(hc[m], he[m], c, e):
            break
        _put(hc, he, pos, i, hc[m], he[m])
        i = m
    _put(hc, he, pos, i, c, e)


@njit(cache=True, error_model="numpy")
def heap_build(hc, he, pos, n):
    """Heapify the first ``n`` entries in place and fill ``pos``."""
    for i in range(n):
        pos[he[i]] = i
    for i in range(n // 2 - 1, -1, -1):
        _sift_down(hc, he, pos, n, i)


@njit(cache=True, error_model="numpy")
def heap_set(hc, he, pos, n, edge, cost):
    """Insert ``edge`` with ``cost`` or change its cost; returns the new size."""
    i = pos[edge]
    if i < 0:
        hc[n] = cost
        he[n] = edge
        _sift_up(hc, he, pos, n)
        return n + 1
    old = hc[i]
    hc[i] = cost
    if cost < old:
        _sift_up(hc, he, pos, i)
    else:
        _sift_down(hc, he, pos, n, i)
    return n


@njit(cache=True, error_model="numpy")
def heap_remove(hc, he, pos, n, edge):
    """Remove ``edge`` if it is in the heap; returns the new size."""
    i = pos[edge]
    if i < 0:
        return n
    pos[edge] = -1
    n -= 1
    if i == n:
        return n
    _put(hc, he, pos, i, hc[n], he[n])
    # The last entry moved into slot i may belong above or below it.
    if i > 0 and _before(hc[i], he[i], hc[(i - 1) >> 1], he[(i - 1) >> 1]):
        _sift_up(hc, he, pos, i)
    else:
        _sift_down(hc, he, pos, n, i)
    return n


@njit(cache=True, error_model="numpy")
def heap_pop(hc, he, pos, n):
    """Remove the top entry (read ``hc[0]``, ``he[0]`` first); returns the new size."""
    return heap_remove(hc, he, pos, n, he[0])
