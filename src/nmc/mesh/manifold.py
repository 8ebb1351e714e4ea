"""Splitting non-manifold meshes into manifold, consistently oriented pieces.

Successive self-parameterization flattens one-rings onto the plane, so the encoder's decimation
(:mod:`nmc.decimate`) needs an edge- and vertex-manifold, consistently oriented mesh (paper,
Sec. 3.1, and limitation 3 of Sec. 5, which proposes to "partition the mesh by splitting it along
such edges and compress the components independently"). This module implements that partition;
:mod:`nmc.mesh.cracks` closes the resulting seams again after decoding, and
:mod:`nmc.mesh.repair` combines the split with the clean-up steps in the order compress needs.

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

The crack-closing names (:func:`close_cracks`, :func:`crack_width`, :func:`boundary_vertices`,
:class:`CrackConfig`, :class:`CrackReport`) live in :mod:`nmc.mesh.cracks` and are re-exported
here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nmc.errors import ConfigError, InvalidFaceIndexError, NonManifoldError
from nmc.mesh._edges import edge_groups as _edge_groups
from nmc.mesh.core import Mesh
from nmc.mesh.cracks import (
    CrackConfig,
    CrackReport,
    boundary_vertices,
    close_cracks,
    crack_width,
)

__all__ = [
    "CrackConfig",
    "CrackReport",
    "ManifoldConfig",
    "ManifoldInfo",
    "SplitMap",
    "boundary_vertices",
    "close_cracks",
    "crack_width",
    "make_manifold",
    "split_nonmanifold",
]


# ---------------------------------------------------------------------------------------------
# data classes
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ManifoldConfig:
    """Options of :func:`split_nonmanifold`."""

    drop_duplicate_faces: bool = True
    """Drop faces whose vertex set repeats an earlier face (else each copy gets its own fan)."""
    orient: bool = True
    """Make the winding consistent per component (flip the minority)."""
    non_orientable: Literal["split", "raise"] = "split"
    """What to do with a non-orientable component: cut it along the conflicting edges, or raise
    :class:`~nmc.errors.NonManifoldError`."""
    max_fix_rounds: int = 16
    """Rounds of the fallback that detaches faces still sharing an output edge with a pair."""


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
def _add_pair(out, npairs, hh, alive, j, jn):  # pragma: no cover - numba
    """Write half-edges ``hh[j], hh[jn]`` as pair ``npairs`` of ``out``, retire both; npairs + 1."""
    out[npairs, 0] = hh[j]
    out[npairs, 1] = hh[jn]
    alive[j] = False
    alive[jn] = False
    return npairs + 1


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
                npairs = _add_pair(out, npairs, hh, alive, j, jn)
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
                    npairs = _add_pair(out, npairs, hh, alive, j, jn)
                    changed = True
    return out[:npairs]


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
