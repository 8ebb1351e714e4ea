"""Closing the seams that :func:`nmc.mesh.manifold.split_nonmanifold` cut, after decoding.

Paper, Sec. 5 (limitation 3: compress the manifold pieces of a non-manifold mesh independently).

The neural codec reconstructs a *remeshed* surface: SSP decimation collapses boundary edges too,
so the original seam vertices do not survive in the coarse mesh, and the two sides of a seam are
sampled at different points; an index map from the split mesh back to its input means nothing to
that decoder. What the decoder has is the reconstructed surface, whose every point lies within
the reconstruction error ``eps`` of the original; the seam sides therefore lie within about
``2 eps`` of each other (a fin's border hangs next to the sheet it was cut from, or two borders
face each other). So the seams are closed geometrically, in two steps:

1. *Snap.* Each boundary vertex moves onto the closest point of a *non-local* face (no vertex in
   common with the vertex's one-ring) within a tolerance ``tol``: fully when that face's sheet
   stays put (none of its vertices is on a boundary), half-way when the other side is a border
   that moves too. This is repeated a few times (Gauss-Jacobi); two facing borders converge to a
   common polyline (at the fixed point each border's vertices lie on the other border).
2. *Stitch.* A border edge whose two ends now lie on a sheet still cuts straight through the
   sheet's bumps between them (a gap of the order of ``eps`` when the error is rough at the
   sheet's vertex spacing). The edge is followed across the sheet (samples and bisection on the
   closest face), a vertex is inserted, on the sheet, wherever it passes from one sheet face to the
   next, and the border face is replaced by a fan over these vertices. Every new border segment
   then has both ends on the boundary of one planar sheet face, so it lies in that face: the gap
   closes up to the bisection accuracy. Faces with two such border edges are left unfanned.

No vertex moves farther than ``tol`` and none ends farther from the original than the surface it
lands on. ``tol`` must exceed the crack width (``2 eps`` suffices) and stay below the length of
the reconstruction's edges; the encoder knows ``eps`` (it evaluates its own decoder) and stores
``tol`` with the network. The tests split a sheet with a fin, SSP-remesh the pieces, give each
piece its own smooth or per-vertex error ``eps`` and measure the crack (:func:`crack_width`):
about ``eps`` before, below ``0.2 eps`` after (what is left is where a fin's end meets the sheet's
own border; stitched segments are at ``1e-2 eps`` or less).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix

from nmc.errors import ConfigError
from nmc.mesh._edges import edge_groups as _edge_groups

__all__ = ["CrackConfig", "CrackReport", "boundary_vertices", "close_cracks", "crack_width"]


@dataclass(frozen=True)
class CrackConfig:
    """Options of :func:`close_cracks`."""

    iterations: int = 4
    """Snapping rounds; a crack between two moving borders shrinks by about half per round when
    the borders are not parallel, and closes in one round when they are."""
    exclude_rings: int = 1
    """Faces touching this many rings around a vertex are its own sheet and never targets (1:
    faces with a vertex in the one-ring)."""
    stitch: bool = True
    """After snapping, fan each border face whose edge now lies on a foreign sheet, with a new
    vertex wherever the edge passes from one face of the sheet to the next, so that the border
    follows the sheet exactly (no gap over rough sheets)."""


@dataclass
class CrackReport:
    """What :func:`close_cracks` did.

    Attributes
    ----------
    n_boundary_vertices : int
    n_snapped : int
        Boundary vertices moved at least once.
    max_move : float
        Largest total displacement of a vertex.
    n_inserted : int
        Vertices added by stitching.
    n_fanned_faces : int
        Border faces replaced by fans.
    """

    n_boundary_vertices: int
    n_snapped: int
    max_move: float
    n_inserted: int = 0
    n_fanned_faces: int = 0


# ---------------------------------------------------------------------------------------------
# numba kernels
# ---------------------------------------------------------------------------------------------


@njit(cache=True)
def _dot3(u, v):  # pragma: no cover - numba
    """``(u0 v0 + u1 v1) + u2 v2``, each operation rounded (``u @ v`` is BLAS, which may fuse)."""
    return (u[0] * v[0] + u[1] * v[1]) + u[2] * v[2]


@njit(cache=True)
def _closest_on_triangle(p, a, b, c):  # pragma: no cover - numba
    """Closest point to p on triangle abc (Voronoi-region case analysis)."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = _dot3(ab, ap)
    d2 = _dot3(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return a.copy()
    bp = p - b
    d3 = _dot3(ab, bp)
    d4 = _dot3(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return b.copy()
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0 and d1 - d3 > 0.0:  # (a zero-length ab skips)
        return a + (d1 / (d1 - d3)) * ab
    cp = p - c
    d5 = _dot3(ab, cp)
    d6 = _dot3(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return c.copy()
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0 and d2 - d6 > 0.0:
        return a + (d2 / (d2 - d6)) * ac
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0 and (d4 - d3) + (d5 - d6) > 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b + w * (c - b)
    den = va + vb + vc
    if den == 0.0:  # degenerate triangle: fall back to its vertices
        return a.copy()
    v = vb / den
    w = vc / den
    return a + ab * v + ac * w


@njit(cache=True)
def _mark_locals(owners, local_ptr, local_v, mark, value):  # pragma: no cover - numba
    """Set ``mark`` to ``value`` on the local sets of the vertices ``owners`` (-1 = none)."""
    for o in owners:
        if o >= 0:
            for j in range(local_ptr[o], local_ptr[o + 1]):
                mark[local_v[j]] = value


@njit(cache=True)
def _nearest_face(p, lo, hi, cand_face, faces, verts, mark):  # pragma: no cover - numba
    """Closest candidate face ``cand_face[lo:hi]`` to p with no marked vertex.

    Returns (face or -1, closest point (p itself if none), distance (inf if none)); the first
    face wins a tie.
    """
    bf = -1
    bd = np.inf
    bx = p.copy()
    for j in range(lo, hi):
        f = cand_face[j]
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        if mark[a] or mark[b] or mark[c]:
            continue
        x = _closest_on_triangle(p, verts[a], verts[b], verts[c])
        d = np.sqrt(((x - p) ** 2).sum())
        if d < bd:
            bd = d
            bf = f
            bx = x
    return bf, bx, bd


@njit(cache=True)
def _closest_nonlocal(points, owners, cand_ptr, cand_face, faces, verts, local_ptr, local_v,
                      n_vertices, moving):  # pragma: no cover - numba
    """For each query point: closest point on a candidate face sharing no vertex with its locals.

    owners : (Q, 2) vertex ids whose local sets are excluded (-1 = none).
    Returns (Q, 3) closest points, (Q,) distances (inf if none), (Q,) bool target-face-moves.
    """
    q = len(points)
    best = np.empty((q, 3))
    dist = np.full(q, np.inf)
    tmov = np.zeros(q, dtype=np.bool_)
    mark = np.zeros(n_vertices, dtype=np.bool_)
    for i in range(q):
        _mark_locals(owners[i], local_ptr, local_v, mark, True)
        f, x, d = _nearest_face(points[i], cand_ptr[i], cand_ptr[i + 1], cand_face, faces, verts,
                                mark)
        best[i] = x
        dist[i] = d
        if f >= 0:
            tmov[i] = moving[faces[f, 0]] or moving[faces[f, 1]] or moving[faces[f, 2]]
        _mark_locals(owners[i], local_ptr, local_v, mark, False)
    return best, dist, tmov


@njit(cache=True)
def _stitch_points(ends, owners, cand_ptr, cand_face, faces, verts, local_ptr, local_v,
                   n_vertices, tol, n_samples):  # pragma: no cover - numba
    """Points where each edge's projection onto foreign faces passes from one face to the next.

    ends : (E, 2, 3) segment ends; owners : (E, 2) their vertices (local sets excluded).
    Returns CSR (E + 1,) offsets and (K, 3) points, in order from the first end to the second.
    """
    ne = len(ends)
    cap = 0
    for e in range(ne):
        cap += 4 * n_samples[e]
    pts = np.empty((cap, 3))
    ptr = np.zeros(ne + 1, dtype=np.int64)
    mark = np.zeros(n_vertices, dtype=np.bool_)
    k = 0
    for e in range(ne):
        _mark_locals(owners[e], local_ptr, local_v, mark, True)
        p0 = ends[e, 0]
        d = ends[e, 1] - p0
        lo = cand_ptr[e]
        hi = cand_ptr[e + 1]
        m = n_samples[e]
        fprev, _, dprev = _nearest_face(p0, lo, hi, cand_face, faces, verts, mark)
        tprev = 0.0
        for s in range(1, m + 1):
            tc = s / m
            fc, _, dc = _nearest_face(p0 + tc * d, lo, hi, cand_face, faces, verts, mark)
            if fc >= 0 and fprev >= 0 and dc <= tol and dprev <= tol:
                # Every face change between tprev and tc, in order (several faces may be crossed
                # within one sample step).
                a0 = tprev
                fa = fprev
                for _rep in range(16):
                    if fa == fc or k >= len(pts):
                        break
                    a = a0
                    b = tc
                    for _ in range(30):
                        mid = 0.5 * (a + b)
                        fm, _, _ = _nearest_face(p0 + mid * d, lo, hi, cand_face, faces, verts,
                                                 mark)
                        if fm == fa:
                            a = mid
                        else:
                            b = mid
                    fb, xb, _ = _nearest_face(p0 + b * d, lo, hi, cand_face, faces, verts, mark)
                    pts[k] = xb
                    k += 1
                    fa = fb
                    a0 = b
            fprev = fc
            dprev = dc
            tprev = tc
        ptr[e + 1] = k
        _mark_locals(owners[e], local_ptr, local_v, mark, False)
    return ptr, pts[:k]


# ---------------------------------------------------------------------------------------------
# geometric crack closing
# ---------------------------------------------------------------------------------------------


def boundary_vertices(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Boundary vertices and boundary edges (edges used by exactly one face).

    ``faces`` (F, 3) int index ``0..n_vertices - 1``. Returns the sorted (B,) int64 boundary
    vertices and the (E_b, 2) int64 boundary edges, each oriented as its face winds it.
    """
    bv, e, _ = _boundary(faces, n_vertices)
    return bv, e


def _boundary(faces: np.ndarray, n_vertices: int):
    """(boundary vertices, (E_b, 2) edges in winding order, (E_b,) owning face)."""
    f = np.asarray(faces, dtype=np.int64)
    order, starts, counts, _, u, w = _edge_groups(f, n_vertices)
    h = order[starts[counts == 1]]
    e = np.stack([u[h], w[h]], axis=1)
    return np.unique(e.ravel()), e, h // 3


def _local_sets(faces: np.ndarray, nv: int, rings: int):
    """CSR of the vertices within ``rings`` edges of each vertex (itself included)."""
    f = np.asarray(faces, dtype=np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2], np.arange(nv)])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0], np.arange(nv)])
    adj = coo_matrix((np.ones(len(a), dtype=np.int32), (a, b)), shape=(nv, nv)).tocsr()
    adj = ((adj + adj.T) > 0).astype(np.int32)
    reach = adj
    for _ in range(rings - 1):
        reach = ((reach @ adj) > 0).astype(np.int32)
    reach = reach.tocsr()
    reach.sort_indices()
    return reach.indptr.astype(np.int64), reach.indices.astype(np.int64)


def _candidates(points: np.ndarray, verts: np.ndarray, faces: np.ndarray, radius: float):
    """CSR of the faces whose bounding sphere comes within ``radius`` of each point.

    Each point's faces are in ascending face index (not the KD-tree's traversal order), so the
    first-wins tie rule of :func:`_nearest_face` picks the lowest face index: a written rule an
    independent decoder can follow (docs/format.md §8.2).
    """
    from scipy.spatial import cKDTree

    cen = verts[faces].mean(axis=1)
    rad = np.sqrt(((verts[faces] - cen[:, None, :]) ** 2).sum(axis=2)).max(axis=1)
    r = radius + float(rad.max())
    pairs = cKDTree(points).sparse_distance_matrix(cKDTree(cen), r, output_type="ndarray")
    i = pairs["i"].astype(np.int64)
    j = pairs["j"].astype(np.int64)
    o = np.lexsort((j, i))
    ptr = np.zeros(len(points) + 1, dtype=np.int64)
    np.cumsum(np.bincount(i, minlength=len(points)), out=ptr[1:])
    return ptr, j[o]


def close_cracks(vertices: np.ndarray, faces: np.ndarray, tol: float,
                 config: CrackConfig | None = None, *, candidates: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, CrackReport]:
    """Snap boundary vertices onto nearby foreign surface so that split seams close.

    Parameters
    ----------
    vertices : (V, 3) float
        The decoded surface (all pieces in one array).
    faces : (F, 3) int
    tol : float
        Largest gap to close, in the units of ``vertices``; keep it below the length of the
        surface's edges (see the module docstring).
    config : CrackConfig, optional
    candidates : (V,) bool, optional
        Restrict snapping to these vertices (e.g. those near a stored seam); by default every
        boundary vertex.

    Returns
    -------
    vertices : (V', 3) float64
        The input vertices (seam vertices moved), then the vertices inserted by stitching.
    faces : (F', 3) int64
        The input faces, less the border faces that were fanned, then the fans.
    CrackReport
    """
    cfg = config or CrackConfig()
    if not tol > 0:
        raise ConfigError(f"tol must be positive, got {tol!r}")
    x0 = np.array(vertices, dtype=np.float64, copy=True)
    f = np.asarray(faces, dtype=np.int64).copy()
    nv = len(x0)
    bverts, bedges, bface = _boundary(f, nv)
    if candidates is not None:
        bverts = bverts[np.asarray(candidates, dtype=bool)[bverts]]
    if len(bverts) == 0 or len(f) == 0:
        return x0, f, CrackReport(len(bverts), 0, 0.0, 0, 0)
    lptr, lv = _local_sets(f, nv, max(1, cfg.exclude_rings))
    moving = np.zeros(nv, dtype=bool)
    moving[bverts] = True
    owners = np.stack([bverts, np.full(len(bverts), -1)], axis=1)
    x = x0.copy()
    snapped = np.zeros(len(bverts), dtype=bool)
    on_sheet = np.zeros(nv, dtype=bool)
    for it in range(cfg.iterations + 1):
        ptr, cand = _candidates(x[bverts], x, f, tol)
        best, dist, tmov = _closest_nonlocal(x[bverts], owners, ptr, cand, f, x, lptr, lv, nv,
                                             moving)
        hit = dist <= tol
        if it == cfg.iterations or not hit.any():
            on_sheet[bverts] = hit & ~tmov & (dist <= 1e-9 * tol)
            break
        step = np.where(tmov, 0.5, 1.0)[:, None]
        hv = bverts[hit]
        x[hv] = x[hv] + step[hit] * (best[hit] - x[hv])
        snapped |= hit
    move = np.sqrt(((x[bverts] - x0[bverts]) ** 2).sum(axis=1))
    n_new = n_fanned = 0
    if cfg.stitch:
        x, f, n_new, n_fanned = _stitch(x, f, bedges, bface, on_sheet, lptr, lv, tol)
    return x, f, CrackReport(len(bverts), int(snapped.sum()), float(move.max()), n_new,
                             n_fanned)


def _stitch(x, f, bedges, bface, on_sheet, lptr, lv, tol):
    """Fan border faces whose edge lies on a foreign sheet, adding a vertex at each face change."""
    nv = len(x)
    sel = np.flatnonzero(on_sheet[bedges[:, 0]] & on_sheet[bedges[:, 1]])
    # A face with two such edges is left alone (it would need a two-sided fan).
    sel = sel[np.bincount(bface[sel], minlength=len(f))[bface[sel]] == 1]
    if len(sel) == 0:
        return x, f, 0, 0
    e = bedges[sel]
    ends = np.stack([x[e[:, 0]], x[e[:, 1]]], axis=1)
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)
    mid = ends.mean(axis=1)
    ptr, cand = _candidates(mid, x, f, tol + 0.5 * float(length.max()))
    el = np.linalg.norm(x[f] - x[np.roll(f, 1, axis=1)], axis=2)
    h = float(np.median(el))
    n_samples = np.clip(np.ceil(4 * length / max(h, 1e-300)).astype(np.int64), 4, 256)
    pptr, pts = _stitch_points(ends, e, ptr, cand, f, x, lptr, lv, nv, tol, n_samples)
    k = np.diff(pptr)
    use = k > 0
    if not use.any():
        return x, f, 0, 0
    sel, e, pptr_u, k = sel[use], e[use], pptr[:-1][use], k[use]
    face_id = bface[sel]
    fr = f[face_id]
    # Opposite corner: the face vertex that is neither edge end.
    c = fr.sum(axis=1) - e[:, 0] - e[:, 1]
    new_idx = nv + np.arange(int(k.sum()), dtype=np.int64)
    take = np.repeat(pptr_u, k) + (np.arange(int(k.sum())) - np.repeat(np.cumsum(k) - k, k))
    x = np.vstack([x, pts[take]])
    # Chains a, p1 .. pk, b per edge, flattened; fan faces (chain[i], chain[i + 1], c).
    m = k + 2
    chain = np.empty(int(m.sum()), dtype=np.int64)
    start = np.cumsum(m) - m
    chain[start] = e[:, 0]
    chain[start + m - 1] = e[:, 1]
    inner = np.ones(len(chain), dtype=bool)
    inner[start] = False
    inner[start + m - 1] = False
    chain[inner] = new_idx
    nf_e = m - 1
    first = np.repeat(start, nf_e) + (np.arange(int(nf_e.sum())) - np.repeat(np.cumsum(nf_e) -
                                                                            nf_e, nf_e))
    fan = np.stack([chain[first], chain[first + 1], np.repeat(c, nf_e)], axis=1)
    keep = np.ones(len(f), dtype=bool)
    keep[face_id] = False
    return x, np.vstack([f[keep], fan]), int(k.sum()), int(len(face_id))


def crack_width(vertices: np.ndarray, faces: np.ndarray, radius: float, *,
                samples_per_edge: int = 5, exclude_rings: int = 1) -> float:
    """Largest distance from a seam edge to the nearest foreign surface.

    Points spread along every boundary edge (``samples_per_edge`` per edge, ends included) are
    measured against faces sharing no vertex with the edge ends' ``exclude_rings``
    neighbourhoods. A boundary edge is a *seam edge* when both its ends have foreign surface
    within ``radius``; other boundary edges (true borders, or borders that only meet another sheet
    at one end) are ignored. Choose ``radius`` above the expected crack and below the edge length.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    radius : float

    Returns
    -------
    float
        0.0 when there is no seam edge.
    """
    x = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    nv = len(x)
    _, be = boundary_vertices(f, nv)
    if len(be) == 0:
        return 0.0
    t = np.linspace(0.0, 1.0, max(2, samples_per_edge))
    pts = (x[be[:, 0]][:, None, :] * (1 - t)[None, :, None]
           + x[be[:, 1]][:, None, :] * t[None, :, None]).reshape(-1, 3)
    owners = np.repeat(be, len(t), axis=0)
    lptr, lv = _local_sets(f, nv, max(1, exclude_rings))
    ptr, cand = _candidates(pts, x, f, radius)
    _, dist, _ = _closest_nonlocal(pts, owners, ptr, cand, f, x, lptr, lv, nv,
                                   np.zeros(nv, dtype=bool))
    d = dist.reshape(len(be), len(t))
    seam = (d[:, 0] <= radius) & (d[:, -1] <= radius)
    if not seam.any():
        return 0.0
    return float(d[seam].max())
