"""Splitting non-manifold meshes into manifold, consistently oriented pieces, and welding back.

Successive self-parameterization flattens one-rings onto the plane, so the encoder's decimation
(:mod:`nmc.decimate`) needs an edge- and vertex-manifold, consistently oriented mesh (paper,
Sec. 3.1, and limitation 3 of Sec. 5, which proposes to "partition the mesh by splitting it along
such edges and compress the components independently"). This module implements that partition and
the two ways of closing the resulting seams again after decoding.

Splitting (:func:`split_nonmanifold`, :func:`make_manifold`)
------------------------------------------------------------
1. Faces with a repeated vertex index are dropped, and so are faces whose vertex set repeats an
   earlier face (they are what :func:`nmc.decimate.clean_for_decimation` drops anyway).
2. *Orientation.* Faces are connected through edges used by exactly two faces; a breadth-first
   search assigns every face a flip bit so that each such edge is traversed in opposite directions.
   Per connected component the assignment that flips fewer faces is kept (a consistently wound
   input is never touched). A non-orientable component (a Moebius strip) has edges whose two faces
   cannot agree; those edges are cut (their two faces stop sharing the edge), or, with
   ``ManifoldConfig(non_orientable="raise")``, :class:`~nmc.errors.NonManifoldError` is raised.
3. *Edges with more than two faces.* The faces around such an edge are sorted by the angle of
   their third vertex about the edge axis. Faces next to each other in that order, traversing the
   edge in opposite directions, are paired: first the pairs that enclose a solid wedge (the
   normals point away from the wedge between them), then, on what is left, the remaining adjacent
   opposite pairs. Paired faces never cross each other. A face left without a partner gets its own
   copy of the edge (it becomes a boundary edge).
4. *Vertices.* The corners of the faces around a vertex are linked across every paired edge. Each
   connected group of corners (a fan) becomes one output vertex, so a vertex whose faces form
   several fans (a bowtie, two cones touching at their apex, the ends of a split edge) is
   duplicated once per fan. If an output edge still has more than two faces (a face that belongs to
   the same fans as a pair at both ends of a non-manifold edge), that face's links at the edge's
   ends are removed and the labelling is repeated.

The result is edge- and vertex-manifold and consistently oriented; it may have new boundary edges
(only where a non-manifold edge had an odd number of faces or a Moebius cut was made). Splits that
create no boundary (solids touching along an edge or at a vertex) leave no crack to close: the
decoded pieces just touch again to within the reconstruction error.
:class:`SplitMap` records, for every output vertex and face, the input vertex and face it came
from, and which faces were flipped. Output vertices are ordered by their input vertex, so all copies
of one input vertex are consecutive.

Welding (two designs, for the two situations a decoder can be in)
-----------------------------------------------------------------
*Index welding* (:func:`weld`, :func:`merge_groups`, :func:`encode_weld_groups`,
:func:`decode_weld_groups`). A weld group is the set of output vertices that copy one input
vertex. When the decoder reconstructs vertices that correspond one-to-one to the split mesh (a
connectivity-preserving codec, a lossless path, or groups mapped onto any vertex set the decoder
has), setting every copy to the group mean removes every crack exactly. The groups cost a few bytes
per split vertex (varints of gaps, see :func:`encode_weld_groups`).

*Geometric crack closing* (:func:`close_cracks`). The neural codec reconstructs a *remeshed*
surface: SSP decimation collapses boundary edges too, so the original seam vertices do not survive
in the coarse mesh, and the two sides of a seam are sampled at different points. Index groups of
the original resolution mean nothing to that decoder (:func:`restrict_groups` maps them onto the
coarse vertices that do survive, which closes the seam only at those few points). What the decoder
has is the reconstructed surface, whose every point lies within the reconstruction error ``eps``
of the original; the seam sides therefore lie within about ``2 eps`` of each other (a fin's border
hangs next to the sheet it was cut from, or two borders face each other). So the seams are closed
geometrically, in two steps:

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

from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nmc.bitstream.primitives import decode_varints, encode_varints
from nmc.errors import ConfigError, CorruptFileError, InvalidFaceIndexError, NonManifoldError
from nmc.mesh.core import Mesh

__all__ = [
    "WELD_FORMAT_VERSION",
    "CrackConfig",
    "CrackReport",
    "ManifoldConfig",
    "ManifoldInfo",
    "SplitMap",
    "WeldGroups",
    "boundary_vertices",
    "close_cracks",
    "crack_width",
    "decode_weld_groups",
    "encode_weld_groups",
    "make_manifold",
    "merge_groups",
    "restrict_groups",
    "split_nonmanifold",
    "weld",
]

#: Version byte at the start of :func:`encode_weld_groups` output.
WELD_FORMAT_VERSION = 1


# ---------------------------------------------------------------------------------------------
# data classes
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ManifoldConfig:
    """Options of :func:`split_nonmanifold`.

    Attributes
    ----------
    drop_duplicate_faces : bool
        Drop faces whose vertex set repeats an earlier face (else each copy gets its own fan).
    orient : bool
        Make the winding consistent per component (flip the minority).
    non_orientable : {"split", "raise"}
        What to do with a non-orientable component: cut it along the conflicting edges, or raise
        :class:`~nmc.errors.NonManifoldError`.
    max_fix_rounds : int
        Rounds of the fallback that detaches faces still sharing an output edge with a pair.
    """

    drop_duplicate_faces: bool = True
    orient: bool = True
    non_orientable: str = "split"
    max_fix_rounds: int = 16


@dataclass(frozen=True)
class WeldGroups:
    """Groups of vertex indices that must end up at one position (CSR layout).

    Attributes
    ----------
    offsets : (G + 1,) int64
        Group ``g`` is ``members[offsets[g]:offsets[g + 1]]``; every group has at least 2 members.
    members : (M,) int64
        Vertex indices, ascending within a group; no index is in two groups.
    """

    offsets: np.ndarray
    members: np.ndarray

    @property
    def n_groups(self) -> int:
        return int(len(self.offsets) - 1)

    def group_of(self) -> np.ndarray:
        """(M,) int64: the group of each entry of ``members``."""
        return np.repeat(np.arange(self.n_groups, dtype=np.int64), np.diff(self.offsets))

    def as_lists(self) -> list[list[int]]:
        """The groups as Python lists (for tests and messages)."""
        return [self.members[a:b].tolist() for a, b in zip(self.offsets[:-1], self.offsets[1:],
                                                           strict=True)]


@dataclass
class SplitMap:
    """How the output of :func:`split_nonmanifold` relates to its input.

    Attributes
    ----------
    vertex_source : (V_out,) int64
        Input vertex of each output vertex, non-decreasing (copies are consecutive).
    face_source : (F_out,) int64
        Input face of each output face.
    flipped : (F_out,) bool
        True where the output face has the opposite winding of its input face.
    n_input_vertices : int
    n_input_faces : int
    """

    vertex_source: np.ndarray
    face_source: np.ndarray
    flipped: np.ndarray
    n_input_vertices: int
    n_input_faces: int

    def groups(self) -> WeldGroups:
        """Weld groups: output vertices copying one input vertex (groups of 2 or more only)."""
        return _groups_from_labels(self.vertex_source)


@dataclass
class ManifoldInfo:
    """What :func:`make_manifold` changed.

    Attributes
    ----------
    n_nonmanifold_edges : int
        Input edges with more than two faces.
    n_split_edges : int
        Input edges whose faces ended up on more than one output edge.
    n_split_vertices : int
        Input vertices that got more than one copy.
    n_added_vertices : int
        Extra copies (output vertices minus referenced input vertices).
    n_flipped_faces : int
    n_orientation_cuts : int
        Two-face edges cut because their component is not orientable.
    n_unpaired_faces : int
        Faces left without a partner at a non-manifold edge.
    n_dropped_faces : int
        Repeated-index and duplicate faces removed.
    n_fix_rounds : int
        Rounds of the fallback (0 for ordinary input).
    split_map : SplitMap
    """

    n_nonmanifold_edges: int
    n_split_edges: int
    n_split_vertices: int
    n_added_vertices: int
    n_flipped_faces: int
    n_orientation_cuts: int
    n_unpaired_faces: int
    n_dropped_faces: int
    n_fix_rounds: int
    split_map: SplitMap = field(repr=False)

    def to_dict(self) -> dict:
        """JSON-ready counts (the map is left out)."""
        return {k: int(v) for k, v in self.__dict__.items() if k != "split_map"}


@dataclass(frozen=True)
class CrackConfig:
    """Options of :func:`close_cracks`.

    Attributes
    ----------
    iterations : int
        Snapping rounds; a crack between two moving borders shrinks by about half per round when
        the borders are not parallel, and closes in one round when they are.
    exclude_rings : int
        Faces touching this many rings around a vertex are its own sheet and never targets (1:
        faces with a vertex in the one-ring).
    stitch : bool
        After snapping, fan each border face whose edge now lies on a foreign sheet, with a new
        vertex wherever the edge passes from one face of the sheet to the next, so that the
        border follows the sheet exactly (no gap over rough sheets).
    """

    iterations: int = 4
    exclude_rings: int = 1
    stitch: bool = True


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
def _orient_bfs(n, indptr, nbr, parity, link_id, n_links):  # pragma: no cover - numba
    """Flip bits making every link consistent, the BFS component of each node, conflicting links."""
    flip = np.full(n, -1, dtype=np.int8)
    comp = np.full(n, -1, dtype=np.int64)
    conflict = np.zeros(n_links, dtype=np.bool_)
    queue = np.empty(n, dtype=np.int64)
    nc = 0
    for s in range(n):
        if flip[s] >= 0:
            continue
        flip[s] = 0
        comp[s] = nc
        head = 0
        tail = 1
        queue[0] = s
        while head < tail:
            a = queue[head]
            head += 1
            for j in range(indptr[a], indptr[a + 1]):
                b = nbr[j]
                want = flip[a] ^ parity[j]
                if flip[b] < 0:
                    flip[b] = want
                    comp[b] = nc
                    queue[tail] = b
                    tail += 1
                elif flip[b] != want:
                    conflict[link_id[j]] = True
        nc += 1
    return flip, comp, conflict


@njit(cache=True)
def _pair_fans(starts, counts, he_sorted, faces, verts, lo_of_edge, hi_of_edge):  # pragma: no cover
    """Pair the faces around each non-manifold edge by angle (see the module docstring, step 3).

    Returns (P, 2) half-edge pairs; unpaired half-edges are simply absent.
    """
    total = 0
    for i in range(len(counts)):
        total += counts[i] // 2
    out = np.empty((total, 2), dtype=np.int64)
    npairs = 0
    cmax = 0
    for i in range(len(counts)):
        if counts[i] > cmax:
            cmax = counts[i]
    ang = np.empty(cmax)
    sgn = np.empty(cmax, dtype=np.int64)
    hid = np.empty(cmax, dtype=np.int64)
    alive = np.empty(cmax, dtype=np.bool_)
    for i in range(len(counts)):
        c = counts[i]
        s0 = starts[i]
        lo = lo_of_edge[i]
        hi = hi_of_edge[i]
        d0 = verts[hi, 0] - verts[lo, 0]
        d1 = verts[hi, 1] - verts[lo, 1]
        d2 = verts[hi, 2] - verts[lo, 2]
        dn = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if dn > 0:
            d0 /= dn
            d1 /= dn
            d2 /= dn
        else:
            d0, d1, d2 = 0.0, 0.0, 1.0
        # e1: perpendicular to d, e2 = d x e1.
        if abs(d0) < 0.9:
            t0, t1, t2 = 1.0, 0.0, 0.0
        else:
            t0, t1, t2 = 0.0, 1.0, 0.0
        dot = t0 * d0 + t1 * d1 + t2 * d2
        e10, e11, e12 = t0 - dot * d0, t1 - dot * d1, t2 - dot * d2
        en = np.sqrt(e10 * e10 + e11 * e11 + e12 * e12)
        e10 /= en
        e11 /= en
        e12 /= en
        e20 = d1 * e12 - d2 * e11
        e21 = d2 * e10 - d0 * e12
        e22 = d0 * e11 - d1 * e10
        for j in range(c):
            h = he_sorted[s0 + j]
            f = h // 3
            k = h % 3
            a = faces[f, k]
            o = faces[f, (k + 2) % 3]
            r0 = verts[o, 0] - verts[lo, 0]
            r1 = verts[o, 1] - verts[lo, 1]
            r2 = verts[o, 2] - verts[lo, 2]
            ang[j] = np.arctan2(r0 * e20 + r1 * e21 + r2 * e22, r0 * e10 + r1 * e11 + r2 * e12)
            sgn[j] = 1 if a == lo else -1
            hid[j] = h
        order = np.argsort(ang[:c])
        sg = sgn[:c][order].copy()
        hh = hid[:c][order].copy()
        for j in range(c):
            alive[j] = True
        # Pass 1: solid wedges (a face running hi -> lo, then one running lo -> hi).
        for j in range(c):
            jn = (j + 1) % c
            if jn == j:
                break
            if alive[j] and alive[jn] and sg[j] == -1 and sg[jn] == 1:
                out[npairs, 0] = hh[j]
                out[npairs, 1] = hh[jn]
                npairs += 1
                alive[j] = False
                alive[jn] = False
        # Pass 2: neighbours among the rest, opposite directions, until nothing changes.
        changed = True
        while changed:
            changed = False
            for j in range(c):
                if not alive[j]:
                    continue
                jn = (j + 1) % c
                while jn != j and not alive[jn]:
                    jn = (jn + 1) % c
                if jn == j:
                    break
                if sg[j] != sg[jn]:
                    out[npairs, 0] = hh[j]
                    out[npairs, 1] = hh[jn]
                    npairs += 1
                    alive[j] = False
                    alive[jn] = False
                    changed = True
    return out[:npairs]


@njit(cache=True)
def _closest_on_triangle(p, a, b, c):  # pragma: no cover - numba
    """Closest point to p on triangle abc (Voronoi-region case analysis)."""
    ab = b - a
    ac = c - a
    ap = p - a
    d1 = ab @ ap
    d2 = ac @ ap
    if d1 <= 0.0 and d2 <= 0.0:
        return a.copy()
    bp = p - b
    d3 = ab @ bp
    d4 = ac @ bp
    if d3 >= 0.0 and d4 <= d3:
        return b.copy()
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return a + (d1 / (d1 - d3)) * ab
    cp = p - c
    d5 = ab @ cp
    d6 = ac @ cp
    if d6 >= 0.0 and d5 <= d6:
        return c.copy()
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return a + (d2 / (d2 - d6)) * ac
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b + w * (c - b)
    den = va + vb + vc
    if den == 0.0:  # degenerate triangle: fall back to its vertices
        return a.copy()
    v = vb / den
    w = vc / den
    return a + ab * v + ac * w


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
        for t in range(2):
            o = owners[i, t]
            if o >= 0:
                for j in range(local_ptr[o], local_ptr[o + 1]):
                    mark[local_v[j]] = True
        p = points[i]
        for j in range(cand_ptr[i], cand_ptr[i + 1]):
            f = cand_face[j]
            a = faces[f, 0]
            b = faces[f, 1]
            c = faces[f, 2]
            if mark[a] or mark[b] or mark[c]:
                continue
            x = _closest_on_triangle(p, verts[a], verts[b], verts[c])
            dd = np.sqrt(((x - p) ** 2).sum())
            if dd < dist[i]:
                dist[i] = dd
                best[i] = x
                tmov[i] = moving[a] or moving[b] or moving[c]
        for t in range(2):
            o = owners[i, t]
            if o >= 0:
                for j in range(local_ptr[o], local_ptr[o + 1]):
                    mark[local_v[j]] = False
    return best, dist, tmov


@njit(cache=True)
def _nearest_face(p, lo, hi, cand_face, faces, verts, mark):  # pragma: no cover - numba
    """Closest unmarked candidate face to p: (face or -1, closest point, distance)."""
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
        for t in range(2):
            o = owners[e, t]
            for j in range(local_ptr[o], local_ptr[o + 1]):
                mark[local_v[j]] = True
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
        for t in range(2):
            o = owners[e, t]
            for j in range(local_ptr[o], local_ptr[o + 1]):
                mark[local_v[j]] = False
    return ptr, pts[:k]


# ---------------------------------------------------------------------------------------------
# splitting
# ---------------------------------------------------------------------------------------------


def _check_input(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    v, f = mesh.vertices, mesh.faces
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise InvalidFaceIndexError(
            f"face indices must lie in 0..{len(v) - 1}, found {f.min()}..{f.max()}; "
            "fix the mesh file"
        )
    return v, f


def _edge_groups(faces: np.ndarray, nv: int):
    """Half-edges sorted by undirected edge: (order, starts, counts, edge_of_half_edge, u, w)."""
    u = faces.ravel()
    w = faces[:, [1, 2, 0]].ravel()
    key = np.minimum(u, w) * np.int64(max(nv, 1)) + np.maximum(u, w)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.ones(len(ks), dtype=bool)
    start[1:] = ks[1:] != ks[:-1]
    starts = np.flatnonzero(start)
    counts = np.diff(np.append(starts, len(ks)))
    edge_sorted = np.cumsum(start) - 1
    edge_of = np.empty(len(ks), dtype=np.int64)
    edge_of[order] = edge_sorted
    return order, starts, counts, edge_of, u, w


def _first_rows(a: np.ndarray) -> np.ndarray:
    """Ascending indices of the first occurrence of each distinct row of a (N, k) int array."""
    order = np.lexsort(a.T[::-1])  # stable: equal rows keep their index order
    s = a[order]
    new = np.ones(len(a), dtype=bool)
    new[1:] = np.any(s[1:] != s[:-1], axis=1)
    return np.sort(order[new])


def _corner_links(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner-to-corner links of paired half-edges (h1 runs a -> b, h2 runs b -> a)."""
    h1, h2 = pairs[:, 0], pairs[:, 1]
    f1, k1 = h1 // 3, h1 % 3
    f2, k2 = h2 // 3, h2 % 3
    src = np.concatenate([3 * f1 + k1, 3 * f1 + (k1 + 1) % 3])
    dst = np.concatenate([3 * f2 + (k2 + 1) % 3, 3 * f2 + k2])
    return src, dst


def _label_corners(pairs: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Output vertex of each corner (3F,), and the input vertex of each output vertex."""
    nc = 3 * len(faces)
    src, dst = _corner_links(pairs)
    g = coo_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(nc, nc))
    ncomp, lab = connected_components(g, directed=False)
    corner_vertex = faces.ravel()
    # Order the fans by (input vertex, first corner) so copies are consecutive and stable.
    first_corner = np.empty(ncomp, dtype=np.int64)
    first_corner[lab[::-1]] = np.arange(nc - 1, -1, -1, dtype=np.int64)  # last write wins
    comp_vertex = corner_vertex[first_corner]
    order = np.lexsort((first_corner, comp_vertex))
    rank = np.empty(ncomp, dtype=np.int64)
    rank[order] = np.arange(ncomp, dtype=np.int64)
    return rank[lab], comp_vertex[order]


def split_nonmanifold(mesh: Mesh, config: ManifoldConfig | None = None
                      ) -> tuple[Mesh, SplitMap]:
    """Split a mesh into an edge- and vertex-manifold, consistently oriented one.

    Parameters
    ----------
    mesh : Mesh
        vertices (V, 3) float64, faces (F, 3) int64; anything goes topologically.
    config : ManifoldConfig, optional

    Returns
    -------
    Mesh
        (V_out, 3) vertices (copies of input positions), (F_out, 3) faces.
    SplitMap
        Input vertex / face of each output vertex / face, and the flipped faces.

    Raises
    ------
    InvalidFaceIndexError
        For a face index outside the vertex array.
    NonManifoldError
        For a non-orientable component when ``config.non_orientable == "raise"``.
    ConfigError
        For an unknown ``non_orientable`` value.
    """
    out, smap, _ = _split(mesh, config or ManifoldConfig())
    return out, smap


def _split(mesh: Mesh, cfg: ManifoldConfig):
    if cfg.non_orientable not in ("split", "raise"):
        raise ConfigError(
            f"non_orientable must be 'split' or 'raise', got {cfg.non_orientable!r}"
        )
    V, F = _check_input(mesh)
    nv, nf_in = len(V), len(F)
    ok = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])
    keep = np.flatnonzero(ok)
    if cfg.drop_duplicate_faces and len(keep):
        keep = keep[_first_rows(np.sort(F[keep], axis=1))]
    f = F[keep].copy()
    nf = len(f)
    stats = {"n_dropped_faces": nf_in - nf, "n_orientation_cuts": 0, "n_fix_rounds": 0}
    if nf == 0:
        smap = SplitMap(np.zeros(0, np.int64), keep.astype(np.int64), np.zeros(0, bool), nv,
                        nf_in)
        stats.update(n_nonmanifold_edges=0, n_flipped_faces=0, n_unpaired_faces=0)
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64)), smap, stats

    order, starts, counts, edge_of, u, w = _edge_groups(f, nv)
    # --- two-face edges: orientation links ---
    two = counts == 2
    ha = order[starts[two]]
    hb = order[starts[two] + 1]
    same_dir = u[ha] == u[hb]
    flip = np.zeros(nf, dtype=bool)
    cut = np.zeros(len(ha), dtype=bool)
    if cfg.orient and len(ha):
        fa, fb = ha // 3, hb // 3
        lid = np.arange(len(ha), dtype=np.int64)
        src = np.concatenate([fa, fb])
        dst = np.concatenate([fb, fa])
        par = np.concatenate([same_dir, same_dir]).astype(np.int8)
        lid2 = np.concatenate([lid, lid])
        o = np.argsort(src, kind="stable")
        indptr = np.zeros(nf + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=nf), out=indptr[1:])
        fl, comp, conflict = _orient_bfs(nf, indptr, dst[o], par[o], lid2[o], len(ha))
        fl = fl.astype(bool)
        # Per component keep the assignment that flips fewer faces.
        ncomp = int(comp.max()) + 1
        n_fl = np.bincount(comp, weights=fl, minlength=ncomp)
        size = np.bincount(comp, minlength=ncomp)
        invert = n_fl * 2 > size
        flip = fl ^ invert[comp]
        cut = conflict
        if cut.any():
            if cfg.non_orientable == "raise":
                bad = np.flatnonzero(cut)[:5]
                pairs = [(int(u[ha[i]]), int(w[ha[i]])) for i in bad]
                raise NonManifoldError(
                    f"the mesh has {int(np.unique(comp[fa[cut]]).size)} non-orientable "
                    f"component(s) ({int(cut.sum())} edges cannot be oriented consistently, e.g. "
                    f"vertex pairs {pairs}); use ManifoldConfig(non_orientable='split') to cut "
                    "them open"
                )
            stats["n_orientation_cuts"] = int(cut.sum())
    elif len(ha):
        cut = same_dir.copy()  # without orienting, inconsistent pairs cannot be kept
    if flip.any():
        # Swapping corners 1 and 2 reverses the face; its half-edge k becomes half-edge 2 - k.
        f[flip] = f[flip][:, [0, 2, 1]]
        u = f.ravel()
        w = f[:, [1, 2, 0]].ravel()

        def remap(h):
            fh = h // 3
            return np.where(flip[fh], 3 * fh + 2 - h % 3, h)

        order, ha, hb = remap(order), remap(ha), remap(hb)
    # Kept links now run in opposite directions (all _corner_links needs).
    pairs2 = np.stack([ha[~cut], hb[~cut]], axis=1)

    # --- edges with more than two faces ---
    nm = np.flatnonzero(counts > 2)
    stats["n_nonmanifold_edges"] = len(nm)
    if len(nm):
        lo_e = np.minimum(u[order[starts[nm]]], w[order[starts[nm]]])
        hi_e = np.maximum(u[order[starts[nm]]], w[order[starts[nm]]])
        pnm = _pair_fans(starts[nm].astype(np.int64), counts[nm].astype(np.int64),
                         order.astype(np.int64), f, V, lo_e.astype(np.int64),
                         hi_e.astype(np.int64))
        pairs = np.concatenate([pairs2, pnm]) if len(pnm) else pairs2
        stats["n_unpaired_faces"] = int(counts[nm].sum() - 2 * len(pnm))
    else:
        pairs = pairs2
        stats["n_unpaired_faces"] = 0
    stats["n_flipped_faces"] = int(flip.sum())

    # --- fans -> output vertices; detach faces that still make a non-manifold edge ---
    paired = np.zeros(3 * nf, dtype=bool)
    for _round in range(cfg.max_fix_rounds + 1):
        lab, vsrc = _label_corners(pairs, f)
        g = lab.reshape(-1, 3)
        bad_faces = _bad_output_faces(g, pairs, paired)
        if len(bad_faces) == 0:
            break
        if _round == cfg.max_fix_rounds:
            raise NonManifoldError(
                f"{len(bad_faces)} faces still share output edges after {cfg.max_fix_rounds} "
                "rounds of detaching; this mesh needs manual repair (remove the faces around "
                f"input faces {keep[bad_faces[:5]].tolist()})"
            )
        stats["n_fix_rounds"] += 1
        detach = np.zeros(nf, dtype=bool)
        detach[bad_faces] = True
        keep_pair = ~(detach[pairs[:, 0] // 3] | detach[pairs[:, 1] // 3])
        pairs = pairs[keep_pair]

    smap = SplitMap(
        vertex_source=vsrc.astype(np.int64),
        face_source=keep.astype(np.int64),
        flipped=flip,
        n_input_vertices=nv,
        n_input_faces=nf_in,
    )
    return Mesh(V[vsrc], g), smap, stats


def _bad_output_faces(g: np.ndarray, pairs: np.ndarray, paired: np.ndarray) -> np.ndarray:
    """Faces on output edges that are non-manifold: > 2 faces, or 2 faces in the same direction.

    Of the faces on such an edge, those whose half-edge there is unpaired are returned (all of
    them when every face on it is paired, which cannot happen for a valid pairing).
    """
    nvo = int(g.max()) + 1
    order, starts, counts, _, u, w = _edge_groups(g, nvo)
    paired[:] = False
    paired[pairs.ravel()] = True
    bad_edge = counts > 2
    two = np.flatnonzero(counts == 2)
    same = u[order[starts[two]]] == u[order[starts[two] + 1]]
    bad_edge[two[same]] = True
    if not bad_edge.any():
        return np.zeros(0, dtype=np.int64)
    be = np.flatnonzero(bad_edge)
    idx = np.repeat(starts[be], counts[be]) + (
        np.arange(counts[be].sum()) - np.repeat(np.cumsum(counts[be]) - counts[be], counts[be]))
    hs = order[idx]
    un = hs[~paired[hs]]
    if len(un) == 0:
        un = hs
    return np.unique(un // 3)


def make_manifold(mesh: Mesh, config: ManifoldConfig | None = None
                  ) -> tuple[Mesh, ManifoldInfo]:
    """:func:`split_nonmanifold` with counts of what was split.

    Parameters
    ----------
    mesh : Mesh
    config : ManifoldConfig, optional

    Returns
    -------
    Mesh
        Edge- and vertex-manifold, consistently oriented.
    ManifoldInfo
        Counts, and the :class:`SplitMap` in ``info.split_map``.
    """
    out, smap, st = _split(mesh, config or ManifoldConfig())
    ncopy = np.bincount(smap.vertex_source, minlength=smap.n_input_vertices)
    n_split_v = int(np.count_nonzero(ncopy > 1))
    n_added = int(len(smap.vertex_source) - np.count_nonzero(ncopy))
    # Split edges: input edges (by source vertices) that map to more than one output edge.
    n_split_e = 0
    if out.n_faces:
        src = smap.vertex_source
        a = out.faces.ravel()
        b = out.faces[:, [1, 2, 0]].ravel()
        nvi = np.int64(max(smap.n_input_vertices, 1))
        nvo = np.int64(max(out.n_vertices, 1))
        in_key = np.minimum(src[a], src[b]) * nvi + np.maximum(src[a], src[b])
        out_key = np.minimum(a, b) * nvo + np.maximum(a, b)
        _, first = np.unique(out_key, return_index=True)  # an output edge has one input edge
        _, per_in = np.unique(in_key[first], return_counts=True)
        n_split_e = int(np.count_nonzero(per_in > 1))
    info = ManifoldInfo(
        n_nonmanifold_edges=st["n_nonmanifold_edges"],
        n_split_edges=n_split_e,
        n_split_vertices=n_split_v,
        n_added_vertices=n_added,
        n_flipped_faces=st["n_flipped_faces"],
        n_orientation_cuts=st["n_orientation_cuts"],
        n_unpaired_faces=st["n_unpaired_faces"],
        n_dropped_faces=st["n_dropped_faces"],
        n_fix_rounds=st["n_fix_rounds"],
        split_map=smap,
    )
    return out, info


# ---------------------------------------------------------------------------------------------
# index welding
# ---------------------------------------------------------------------------------------------


def _groups_from_labels(labels: np.ndarray) -> WeldGroups:
    """Groups of indices with equal label (only labels used 2+ times), sorted by first member."""
    labels = np.asarray(labels, dtype=np.int64)
    if len(labels) == 0:
        return WeldGroups(np.zeros(1, np.int64), np.zeros(0, np.int64))
    order = np.argsort(labels, kind="stable")  # ascending index within equal labels
    ls = labels[order]
    start = np.ones(len(ls), dtype=bool)
    start[1:] = ls[1:] != ls[:-1]
    st = np.flatnonzero(start)
    cnt = np.diff(np.append(st, len(ls)))
    multi = cnt > 1
    members = order[np.repeat(multi, cnt)]
    sizes = cnt[multi]
    G = len(sizes)
    off = np.zeros(G + 1, dtype=np.int64)
    np.cumsum(sizes, out=off[1:])
    rank = np.empty(G, dtype=np.int64)
    go = np.argsort(members[off[:-1]], kind="stable")
    rank[go] = np.arange(G)
    o = np.argsort(np.repeat(rank, sizes), kind="stable")
    new_off = np.zeros(G + 1, dtype=np.int64)
    np.cumsum(sizes[go], out=new_off[1:])
    return WeldGroups(new_off, members[o].astype(np.int64))


def weld(vertices: np.ndarray, groups: WeldGroups) -> np.ndarray:
    """Set every member of a group to the mean position of the group.

    Parameters
    ----------
    vertices : (V, D) float
    groups : WeldGroups
        Indices into ``vertices``.

    Returns
    -------
    (V, D) float64
        A copy with the groups welded.
    """
    v = np.array(vertices, dtype=np.float64, copy=True)
    if groups.n_groups == 0:
        return v
    if groups.members.max() >= len(v) or groups.members.min() < 0:
        raise ConfigError(
            f"weld groups refer to vertex {int(groups.members.max())} but there are only "
            f"{len(v)} vertices; the groups belong to another mesh"
        )
    gid = groups.group_of()
    flat = v.reshape(len(v), -1)
    sums = np.zeros((groups.n_groups, flat.shape[1]))
    np.add.at(sums, gid, flat[groups.members])
    mean = sums / np.diff(groups.offsets)[:, None]
    flat[groups.members] = mean[gid]
    return v


def merge_groups(vertices: np.ndarray, faces: np.ndarray, groups: WeldGroups
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge each group into one vertex (at the group mean): undoes a split.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    groups : WeldGroups

    Returns
    -------
    vertices : (V', 3) float64
        The first member of each group stands for the group; other members are removed.
    faces : (F, 3) int64
        Renumbered.
    vertex_map : (V,) int64
        New index of each old vertex.
    """
    v = weld(vertices, groups)
    n = len(v)
    rep = np.arange(n, dtype=np.int64)
    if groups.n_groups:
        firsts = groups.members[groups.offsets[:-1]]
        rep[groups.members] = firsts[groups.group_of()]
    keep = rep == np.arange(n)
    new = np.cumsum(keep) - 1
    vmap = new[rep]
    return v[keep], vmap[np.asarray(faces, dtype=np.int64)], vmap


def restrict_groups(groups: WeldGroups, labels: np.ndarray) -> WeldGroups:
    """Express groups over another vertex set whose vertex ``i`` stands for old vertex labels[i].

    For example, the coarse vertices of a decimation descend from fine vertices
    (``Decimation.fine_vertex_ids[Decimation.vertex_labels]``): the coarse copies of one input
    vertex form a group. Entries of ``labels`` not in any group, and groups with fewer than two
    labelled vertices, are dropped.

    Parameters
    ----------
    groups : WeldGroups
    labels : (N,) int
        Old vertex index of each new vertex.

    Returns
    -------
    WeldGroups
        Over 0..N-1.
    """
    labels = np.asarray(labels, dtype=np.int64)
    top = int(max(labels.max(initial=-1), groups.members.max(initial=-1))) + 1
    gof = np.full(top, -1, dtype=np.int64)
    gof[groups.members] = groups.group_of()
    g = gof[labels]
    sel = np.flatnonzero(g >= 0)
    lab = np.full(len(labels), -1, dtype=np.int64)
    lab[sel] = g[sel]
    # Unique negative labels for ungrouped vertices keep them out of every group.
    lab[lab < 0] = -1 - np.arange(int(np.count_nonzero(lab < 0)))
    return _groups_from_labels(lab)


# --- compact storage --------------------------------------------------------------------------


def _varint_encode(values: np.ndarray) -> bytes:
    """Unsigned LEB128 of each value of a (N,) non-negative int64 array, concatenated."""
    return encode_varints(values)


def _varint_decode(data: bytes) -> np.ndarray:
    """Inverse of :func:`_varint_encode`; every varint at most 9 bytes (63 bits)."""
    return decode_varints(data, what="weld groups")[0]


def encode_weld_groups(groups: WeldGroups | SplitMap) -> bytes:
    """Store weld groups compactly.

    Layout, all unsigned LEB128 varints::

        version (= WELD_FORMAT_VERSION), G,
        G gaps      first[g] - first[g-1] - 1   (first[-1] = -1; groups sorted by first member),
        G sizes     size[g] - 2,
        sum(size - 1) gaps   member[i] - member[i-1] - 1 within each group.

    The groups of a :class:`SplitMap` (copies are consecutive) take about 3 bytes per group.

    Parameters
    ----------
    groups : WeldGroups or SplitMap

    Returns
    -------
    bytes
    """
    if isinstance(groups, SplitMap):
        groups = groups.groups()
    off, mem = groups.offsets, groups.members
    G = groups.n_groups
    if G == 0:
        return _varint_encode(np.array([WELD_FORMAT_VERSION, 0]))
    sizes = np.diff(off)
    firsts = mem[off[:-1]]
    if np.any(sizes < 2) or np.any(np.diff(firsts) <= 0) or firsts[0] < 0:
        raise ConfigError("weld groups must have 2+ members each and distinct first members")
    fg = np.diff(np.concatenate([[-1], firsts])) - 1
    inner_mask = np.ones(len(mem), dtype=bool)
    inner_mask[off[:-1]] = False
    inner = (mem[1:] - mem[:-1] - 1)[inner_mask[1:]]
    if np.any(inner < 0):
        raise ConfigError("weld group members must be strictly increasing within a group")
    vals = np.concatenate([[WELD_FORMAT_VERSION, G], fg, sizes - 2, inner])
    return _varint_encode(vals.astype(np.int64))


def decode_weld_groups(data: bytes, n_vertices: int) -> WeldGroups:
    """Inverse of :func:`encode_weld_groups`, validating every value.

    Parameters
    ----------
    data : bytes
    n_vertices : int
        Number of vertices the groups refer to (known to the decoder from its own data).

    Returns
    -------
    WeldGroups

    Raises
    ------
    CorruptFileError
        For a truncated or malformed stream, an unknown version, an index >= n_vertices, or a
        vertex in two groups. Memory use is bounded by a small multiple of ``len(data)`` and
        ``n_vertices``.
    """
    n_vertices = int(n_vertices)
    vals = _varint_decode(data)
    if len(vals) < 2:
        raise CorruptFileError("weld groups: the data is too short for its header")
    if vals[0] != WELD_FORMAT_VERSION:
        raise CorruptFileError(
            f"weld groups: format version {int(vals[0])} is not {WELD_FORMAT_VERSION}; the file "
            "is corrupt or from a newer encoder"
        )
    G = int(vals[1])
    rest = vals[2:]
    if G > n_vertices // 2 or 2 * G > len(rest):
        raise CorruptFileError(
            f"weld groups: {G} groups cannot fit {n_vertices} vertices / {len(data)} bytes"
        )
    fg, sz, inner = rest[:G], rest[G:2 * G], rest[2 * G:]
    if np.any(fg >= n_vertices) or np.any(sz > n_vertices):
        raise CorruptFileError("weld groups: a group index or size exceeds the vertex count")
    sizes = sz + 2
    total = int(sizes.sum())
    if total > n_vertices or len(inner) != total - G:
        raise CorruptFileError(
            f"weld groups: the groups announce {total} members but the data holds "
            f"{len(inner) + G}, or more than {n_vertices} vertices"
        )
    if np.any(inner >= n_vertices):
        raise CorruptFileError("weld groups: a member index exceeds the vertex count")
    firsts = np.cumsum(fg + 1) - 1  # G * n_vertices at most: no overflow
    if G and firsts[-1] >= n_vertices:
        raise CorruptFileError("weld groups: a member index exceeds the vertex count")
    offsets = np.zeros(G + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    steps = np.zeros(total, dtype=np.int64)
    is_first = np.zeros(total, dtype=bool)
    is_first[offsets[:-1]] = True
    steps[~is_first] = inner + 1
    gid = np.repeat(np.arange(G), sizes)
    cs = np.cumsum(steps)  # total * n_vertices at most
    members = firsts[gid] + cs - cs[offsets[:-1]][gid]
    if total and (members.max() >= n_vertices or members.min() < 0):
        raise CorruptFileError("weld groups: a member index exceeds the vertex count")
    if total and np.bincount(members, minlength=1).max() > 1:
        raise CorruptFileError("weld groups: a vertex belongs to two groups; the file is corrupt")
    return WeldGroups(offsets, members.astype(np.int64))


# ---------------------------------------------------------------------------------------------
# geometric crack closing
# ---------------------------------------------------------------------------------------------


def boundary_vertices(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Boundary vertices and boundary edges (edges used by exactly one face).

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    vertices : (B,) int64
        Sorted.
    edges : (E_b, 2) int64
        In face winding order.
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
    """CSR of the faces whose bounding sphere comes within ``radius`` of each point."""
    from scipy.spatial import cKDTree

    cen = verts[faces].mean(axis=1)
    rad = np.sqrt(((verts[faces] - cen[:, None, :]) ** 2).sum(axis=2)).max(axis=1)
    r = radius + float(rad.max())
    pairs = cKDTree(points).sparse_distance_matrix(cKDTree(cen), r, output_type="ndarray")
    i = pairs["i"].astype(np.int64)
    j = pairs["j"].astype(np.int64)
    o = np.argsort(i, kind="stable")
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
