"""Mesh inspection (topology and validity counts) and cleaning.

The compression pipeline needs an edge-manifold input: successive self-parameterization flattens
one-rings onto the plane (paper, Sec. 3.1, and the limitations in Sec. 5), so ``nmc inspect``
reports what stands in the way (non-manifold edges and vertices, boundaries, degenerate and
duplicate faces) before an encode is attempted, and what compress will do about each
(:func:`compress_notes`: compress repairs its input itself, see :mod:`nmc.mesh.repair`).
:func:`clean_mesh` removes the removable part and returns index maps that relate its output to
its input; :func:`nmc.mesh.repair.repair` is the entry point that combines it with the manifold
split.

Definitions (all counts are exact, vectorized numpy; no per-element Python loops)
------------------------------------------------------------------------------------
- *unreferenced vertex*: used by no face.
- *degenerate face*: has a repeated vertex index, or a zero area; a face counts as zero-area when
  ``|(b - a) x (c - a)| <= area_rel_tol * d**2``, with ``d`` the diagonal of the bounding box of
  the referenced vertices and ``area_rel_tol`` = :data:`DEGENERATE_AREA_REL_TOL` by default
  (a few float64 rounding steps of a collinear or coincident triple, well below any real face).
- *duplicate face*: same vertex set as an earlier face (in either winding); counted as the copies
  beyond the first.
- *duplicate vertex*: bit-identical position to an earlier vertex (``-0.0 == 0.0``); copies beyond
  the first.
- edges come from the faces that have 3 distinct indices. *boundary edge*: used by 1 face;
  *non-manifold edge*: used by more than 2 faces.
- *non-manifold vertex*: its faces form more than one fan, i.e. more than one group connected
  through edges incident to the vertex (two cones touching at their apex give one).
- *inconsistent winding*: some edge used by exactly 2 faces is traversed in the same direction by
  both.
- *components*: connected through shared vertices (scipy.sparse.csgraph), unreferenced vertices
  excluded. *edge components*: faces with 3 distinct indices connected through shared edges (any
  number of faces per edge); two parts that touch only at a vertex count twice here.
- *signed volume*: of the faces with 3 distinct indices; on a closed, consistently wound
  surface it is positive when the faces are counter-clockwise seen from outside.
- ``is_closed``: no boundary edge; ``is_manifold``: no non-manifold edge or vertex;
  ``is_watertight``: closed and manifold (every edge used by exactly 2 faces and every vertex a
  single fan). Winding consistency is reported separately.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nmc.mesh._edges import edge_groups
from nmc.mesh.core import Mesh

__all__ = [
    "DEGENERATE_AREA_REL_TOL",
    "CleanReport",
    "MeshReport",
    "clean_mesh",
    "compress_notes",
    "describe_file",
    "format_report",
    "inspect_file",
    "inspect_mesh",
]

#: Relative tolerance for zero-area faces: ``|cross| <= tol * bbox_diagonal**2``.
DEGENERATE_AREA_REL_TOL = 1e-14

#: How many offending edges / vertices a report lists.
SAMPLE_SIZE = 10


@dataclass
class MeshReport:
    """Counts and flags describing a mesh (see the module docstring for the definitions)."""

    n_vertices: int
    n_faces: int
    n_referenced_vertices: int
    n_unreferenced_vertices: int
    n_degenerate_faces: int
    n_repeated_index_faces: int
    n_zero_area_faces: int
    n_duplicate_faces: int
    n_duplicate_vertices: int
    n_edges: int
    n_boundary_edges: int
    n_nonmanifold_edges: int
    nonmanifold_edge_sample: list[tuple[int, int]]
    n_nonmanifold_vertices: int
    nonmanifold_vertex_sample: list[int]
    n_components: int
    n_edge_components: int
    n_inconsistent_edges: int
    inconsistent_winding: bool
    euler_characteristic: int
    signed_volume: float
    bbox_min: list[float] | None
    bbox_max: list[float] | None
    is_closed: bool
    is_manifold: bool
    is_watertight: bool
    area_rel_tol: float
    source: str | None = None
    load_seconds: float | None = None
    inspect_seconds: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready dict (plain ints, floats, bools, lists, strings)."""
        d = asdict(self)
        d["nonmanifold_edge_sample"] = [list(e) for e in self.nonmanifold_edge_sample]
        return d


@dataclass
class CleanReport:
    """What :func:`clean_mesh` changed, with the index maps.

    Attributes
    ----------
    vertex_map : (V_in,) int64
        New index of each input vertex; a merged duplicate maps to the new index of the vertex it
        was merged into; -1 where the vertex was removed.
    face_map : (F_in,) int64
        New index of each input face, -1 where it was removed.
    kept_faces : (F_out,) int64
        Input index of each output face (the inverse of ``face_map``).
    kept_vertices : (V_out,) int64
        Input index of each output vertex.
    """

    n_vertices_in: int
    n_faces_in: int
    n_vertices_out: int
    n_faces_out: int
    n_merged_vertices: int
    n_removed_unreferenced: int
    n_removed_degenerate: int
    n_removed_duplicate_faces: int
    vertex_map: np.ndarray = field(repr=False)
    face_map: np.ndarray = field(repr=False)
    kept_faces: np.ndarray = field(repr=False)
    kept_vertices: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        """JSON-ready summary (the index maps are left out)."""
        return {
            k: v for k, v in asdict(self).items()
            if k not in ("vertex_map", "face_map", "kept_faces", "kept_vertices")
        }  # fmt: skip


# ---------------------------------------------------------------------------------------------
# array helpers
# ---------------------------------------------------------------------------------------------


def _first_of_rows(a: np.ndarray) -> np.ndarray:
    """For each row of a (N, k) array, the index of the first row equal to it, (N,) int64."""
    n = len(a)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort(a.T[::-1])  # stable: equal rows stay in index order
    s = a[order]
    new_group = np.ones(n, dtype=bool)
    new_group[1:] = np.any(s[1:] != s[:-1], axis=1)
    group_first = order[new_group]
    gid = np.cumsum(new_group) - 1
    rep = np.zeros(n, dtype=np.int64)
    rep[order] = group_first[gid]
    return rep


def _bbox_diag(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    if len(vertices) == 0:
        return None
    if len(faces):
        used = np.zeros(len(vertices), dtype=bool)
        used[faces.ravel()] = True
        v = vertices[used]
    else:
        v = vertices
    return v.min(axis=0), v.max(axis=0)


def _degenerate_masks(vertices, faces, area_rel_tol):
    """(repeated-index mask, zero-area mask), each (F,) bool."""
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    rep = (a == b) | (b == c) | (a == c)
    bb = None if area_rel_tol is None else _bbox_diag(vertices, faces)
    if bb is None or len(faces) == 0:
        return rep, np.zeros(len(faces), dtype=bool)
    d2 = float(np.sum((bb[1] - bb[0]) ** 2))
    pa = vertices[a]
    cr = np.cross(vertices[b] - pa, vertices[c] - pa)
    area2 = np.sqrt(np.einsum("ij,ij->i", cr, cr))
    zero = (area2 <= area_rel_tol * d2) & ~rep
    return rep, zero


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Sum of signed tetrahedron volumes (origin, a, b, c): > 0 for a closed outward surface."""
    if len(faces) == 0:
        return 0.0
    c = vertices[faces[:, 0]].mean(axis=0)  # centring keeps the sum well conditioned
    a, b, d = (vertices[faces[:, k]] - c for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


# ---------------------------------------------------------------------------------------------
# inspection
# ---------------------------------------------------------------------------------------------


def inspect_mesh(mesh: Mesh, *, area_rel_tol: float = DEGENERATE_AREA_REL_TOL) -> MeshReport:
    """Count the properties of a mesh that matter for compression.

    Parameters
    ----------
    mesh : Mesh
        vertices (V, 3) float64, faces (F, 3) int64 (indices must be valid).
    area_rel_tol : float
        Zero-area tolerance relative to the squared bounding-box diagonal.

    Returns
    -------
    MeshReport
    """
    t0 = time.perf_counter()
    V, F = mesh.vertices, mesh.faces
    nv, nf = len(V), len(F)

    used = np.zeros(nv, dtype=bool)
    used[F.ravel()] = True
    n_ref = int(used.sum())

    rep, zero = _degenerate_masks(V, F, area_rel_tol)
    n_dup_faces = nf - int(np.count_nonzero(_first_of_rows(np.sort(F, axis=1)) ==
                                            np.arange(nf)))
    n_dup_verts = nv - int(np.count_nonzero(_first_of_rows(V + 0.0) == np.arange(nv)))

    # --- edges from faces with 3 distinct indices ---
    good = np.flatnonzero(~rep)
    Fg = F[good]
    ng = len(Fg)
    # half-edge h = 3 * g + k goes from corner k to corner k + 1
    order, starts, cnt, _, u, w = edge_groups(Fg, nv)
    start = np.zeros(len(order), dtype=bool)
    start[starts] = True
    n_edges = len(starts)
    n_boundary = int(np.count_nonzero(cnt == 1))
    nm = cnt > 2
    n_nm_edges = int(np.count_nonzero(nm))
    h_nm = order[starts[nm][:SAMPLE_SIZE]]
    nm_sample = [(int(a), int(b)) for a, b in zip(np.minimum(u[h_nm], w[h_nm]),
                                                   np.maximum(u[h_nm], w[h_nm]))]

    # winding: on 2-face edges the two half-edges must run in opposite directions
    sign = np.where(u < w, 1, -1)[order]
    if len(order):
        ssum = np.add.reduceat(sign, starts)
        n_incons = int(np.count_nonzero((cnt == 2) & (np.abs(ssum) == 2)))
    else:
        n_incons = 0

    # non-manifold vertices: corners around a vertex linked across shared edges
    n_nm_verts, nm_vsample, n_edge_comp = 0, [], 0
    if ng:
        h = order  # half-edges sorted by edge
        hf, hk = h // 3, h % 3
        cu = 3 * hf + hk  # corner at the half-edge's origin u
        cw = 3 * hf + (hk + 1) % 3  # corner at its end w
        u_is_lo = (u < w)[h]
        c_lo = np.where(u_is_lo, cu, cw)
        c_hi = np.where(u_is_lo, cw, cu)
        same = ~start[1:]  # consecutive sorted half-edges on the same edge
        src = np.concatenate([c_lo[:-1][same], c_hi[:-1][same]])
        dst = np.concatenate([c_lo[1:][same], c_hi[1:][same]])
        ncorner = 3 * ng
        g = coo_matrix((np.ones(len(src), dtype=np.int8), (src, dst)), shape=(ncorner, ncorner))
        _, lab = connected_components(g, directed=False)
        corner_vertex = Fg.ravel()
        pairs = np.sort(corner_vertex * np.int64(ncorner) + lab)
        first = np.ones(len(pairs), dtype=bool)
        first[1:] = pairs[1:] != pairs[:-1]
        fans = np.bincount(pairs[first] // ncorner, minlength=nv)
        bad_v = np.flatnonzero(fans > 1)
        fg = coo_matrix(
            (np.ones(int(same.sum()), dtype=np.int8), (hf[:-1][same], hf[1:][same])),
            shape=(ng, ng),
        )
        n_edge_comp = int(connected_components(fg, directed=False)[0])
        n_nm_verts = len(bad_v)
        nm_vsample = [int(x) for x in bad_v[:SAMPLE_SIZE]]

    # components through shared vertices
    if nf:
        a = np.concatenate([F[:, 0], F[:, 1]])
        b = np.concatenate([F[:, 1], F[:, 2]])
        adj = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(nv, nv))
        _, vlab = connected_components(adj, directed=False)
        n_comp = int(np.count_nonzero(np.bincount(vlab[used])))
    else:
        n_comp = 0

    bb = _bbox_diag(V, F)
    is_closed = nf > 0 and n_boundary == 0
    is_manifold = n_nm_edges == 0 and n_nm_verts == 0
    return MeshReport(
        n_vertices=nv,
        n_faces=nf,
        n_referenced_vertices=n_ref,
        n_unreferenced_vertices=nv - n_ref,
        n_degenerate_faces=int(np.count_nonzero(rep | zero)),
        n_repeated_index_faces=int(np.count_nonzero(rep)),
        n_zero_area_faces=int(np.count_nonzero(zero)),
        n_duplicate_faces=n_dup_faces,
        n_duplicate_vertices=n_dup_verts,
        n_edges=n_edges,
        n_boundary_edges=n_boundary,
        n_nonmanifold_edges=n_nm_edges,
        nonmanifold_edge_sample=nm_sample,
        n_nonmanifold_vertices=n_nm_verts,
        nonmanifold_vertex_sample=nm_vsample,
        n_components=n_comp,
        n_edge_components=n_edge_comp,
        n_inconsistent_edges=n_incons,
        inconsistent_winding=n_incons > 0,
        euler_characteristic=n_ref - n_edges + ng,
        signed_volume=_signed_volume(V, Fg),
        bbox_min=None if bb is None else [float(x) for x in bb[0]],
        bbox_max=None if bb is None else [float(x) for x in bb[1]],
        is_closed=bool(is_closed),
        is_manifold=bool(is_manifold),
        is_watertight=bool(is_closed and is_manifold),
        area_rel_tol=float(area_rel_tol),
        inspect_seconds=time.perf_counter() - t0,
    )


# ---------------------------------------------------------------------------------------------
# cleaning
# ---------------------------------------------------------------------------------------------


def size_change(before: Mesh, after: Mesh) -> dict[str, int]:
    """``n_vertices_in``, ``n_faces_in``, ``n_vertices_out``, ``n_faces_out``: the counts that
    every repair report starts with."""
    return {"n_vertices_in": before.n_vertices, "n_faces_in": before.n_faces,
            "n_vertices_out": after.n_vertices, "n_faces_out": after.n_faces}


def clean_mesh(
    mesh: Mesh,
    *,
    remove_unreferenced: bool = True,
    remove_degenerate: bool = True,
    remove_duplicate_faces: bool = True,
    merge_duplicate_vertices: bool = False,
    area_rel_tol: float | None = DEGENERATE_AREA_REL_TOL,
) -> tuple[Mesh, CleanReport]:
    """Remove what :func:`inspect_mesh` flags as removable, keeping the order of the rest.

    Steps, in this order: merge vertices with identical positions into the first one (merged
    copies are dropped), drop degenerate faces, drop faces whose vertex set repeats an earlier
    face (the first is kept), drop vertices no face uses. Surviving vertices and faces keep their
    relative order.

    Parameters
    ----------
    mesh : Mesh
    remove_unreferenced, remove_degenerate, remove_duplicate_faces, merge_duplicate_vertices : bool
        Enable each step.
    area_rel_tol : float or None
        Zero-area tolerance (see the module docstring); ``None``: only faces with a repeated
        vertex index are degenerate.

    Returns
    -------
    Mesh
        The cleaned mesh.
    CleanReport
        Counts, and the maps ``vertex_map`` (V_in,), ``face_map`` (F_in,), ``kept_faces``
        (F_out,), ``kept_vertices`` (V_out,).
    """
    V, F = mesh.vertices, mesh.faces
    nv, nf = len(V), len(F)
    rep_of = np.arange(nv, dtype=np.int64)
    n_merged = 0
    if merge_duplicate_vertices and nv:
        rep_of = _first_of_rows(V + 0.0)
        n_merged = int(np.count_nonzero(rep_of != np.arange(nv)))
    Fm = rep_of[F]

    keep_f = np.ones(nf, dtype=bool)
    n_degen = 0
    if remove_degenerate and nf:
        rep, zero = _degenerate_masks(V, Fm, area_rel_tol)
        bad = rep | zero
        n_degen = int(np.count_nonzero(bad))
        keep_f &= ~bad
    n_dupf = 0
    if remove_duplicate_faces and nf:
        idx = np.flatnonzero(keep_f)
        first = _first_of_rows(np.sort(Fm[idx], axis=1))
        dup = first != np.arange(len(idx))
        n_dupf = int(np.count_nonzero(dup))
        keep_f[idx[dup]] = False
    kept_faces = np.flatnonzero(keep_f)

    keep_v = rep_of == np.arange(nv)  # merged copies go
    n_unref = 0
    if remove_unreferenced:
        used = np.zeros(nv, dtype=bool)
        used[Fm[kept_faces].ravel()] = True
        n_unref = int(np.count_nonzero(keep_v & ~used))
        keep_v &= used
    kept_vertices = np.flatnonzero(keep_v)
    new_index = np.full(nv, -1, dtype=np.int64)
    new_index[kept_vertices] = np.arange(len(kept_vertices), dtype=np.int64)
    vertex_map = new_index[rep_of]
    face_map = np.full(nf, -1, dtype=np.int64)
    face_map[kept_faces] = np.arange(len(kept_faces), dtype=np.int64)

    out = Mesh(V[kept_vertices], new_index[Fm[kept_faces]])
    report = CleanReport(
        **size_change(mesh, out),
        n_merged_vertices=n_merged,
        n_removed_unreferenced=n_unref,
        n_removed_degenerate=n_degen,
        n_removed_duplicate_faces=n_dupf,
        vertex_map=vertex_map,
        face_map=face_map,
        kept_faces=kept_faces,
        kept_vertices=kept_vertices,
    )
    return out, report


# ---------------------------------------------------------------------------------------------
# text output and file entry points
# ---------------------------------------------------------------------------------------------


def _yn(b: bool) -> str:
    return "yes" if b else "no"


def format_report(report: MeshReport, repair_report=None) -> str:
    """Human-readable multi-line summary of a :class:`MeshReport` (for ``nmc inspect``).

    The closing notes say what compress will do (:func:`compress_notes`, which takes the
    optional ``repair_report``).
    """
    r = report
    lines = []
    if r.source:
        lines.append(f"mesh                 {r.source}")
    lines += [
        f"vertices             {r.n_vertices:,} ({r.n_unreferenced_vertices:,} unreferenced, "
        f"{r.n_duplicate_vertices:,} duplicate positions)",
        f"faces                {r.n_faces:,} ({r.n_degenerate_faces:,} degenerate: "
        f"{r.n_repeated_index_faces:,} repeated index, {r.n_zero_area_faces:,} zero area; "
        f"{r.n_duplicate_faces:,} duplicate)",
        f"edges                {r.n_edges:,} ({r.n_boundary_edges:,} boundary, "
        f"{r.n_nonmanifold_edges:,} non-manifold)",
    ]
    if r.nonmanifold_edge_sample:
        s = ", ".join(f"({a}, {b})" for a, b in r.nonmanifold_edge_sample)
        lines.append(f"  non-manifold edges e.g. {s}")
    lines.append(f"non-manifold verts   {r.n_nonmanifold_vertices:,}")
    if r.nonmanifold_vertex_sample:
        lines.append(f"  e.g. {', '.join(map(str, r.nonmanifold_vertex_sample))}")
    lines += [
        f"components           {r.n_components:,} by shared vertices, "
        f"{r.n_edge_components:,} by shared edges",
        "winding              "
        + (f"inconsistent on {r.n_inconsistent_edges:,} edges" if r.inconsistent_winding
           else "consistent"),
        f"euler characteristic {r.euler_characteristic:,}",
    ]
    if r.is_closed and not r.inconsistent_winding:
        side = "outward" if r.signed_volume > 0 else "inward (faces are clockwise from outside)"
        lines.append(f"orientation          {side}; signed volume {r.signed_volume:.6g}")
    if r.bbox_min is not None and r.bbox_max is not None:
        size = [hi - lo for lo, hi in zip(r.bbox_min, r.bbox_max, strict=True)]
        lines.append(
            "bbox                 "
            + "[" + ", ".join(f"{x:.6g}" for x in r.bbox_min) + "] .. ["
            + ", ".join(f"{x:.6g}" for x in r.bbox_max) + "] (size "
            + " x ".join(f"{x:.6g}" for x in size) + ")"
        )
    lines.append(
        f"closed: {_yn(r.is_closed)}   manifold: {_yn(r.is_manifold)}   "
        f"watertight: {_yn(r.is_watertight)}"
    )
    lines += [f"note: {a}" for a in compress_notes(r, repair_report)]
    return "\n".join(lines)


def _n(count: int, one: str, many: str | None = None) -> str:
    """'1 face', '3 faces' (or the given plural), with thousands separators."""
    return f"{count:,} " + (one if count == 1 else (many or one + "s"))


def compress_notes(report: MeshReport, repair_report=None) -> list[str]:
    """What ``nmc compress`` will do about the problems a report shows, one sentence each.

    compress repairs its input itself (:func:`nmc.mesh.repair.repair` with the default
    :class:`~nmc.mesh.repair.RepairConfig`): it drops repeated-index and duplicate faces and
    unreferenced vertices, orients every component consistently, and splits non-manifold edges
    and vertices into manifold pieces whose seams the decoder closes again. It does not merge
    vertices that merely share a position, and it keeps zero-area faces with distinct corners.

    Parameters
    ----------
    report : MeshReport
    repair_report : RepairReport, optional
        The result of ``repair`` on the same mesh; with it the split and flip counts are
        compress's own (dropping duplicate faces first can leave fewer non-manifold edges than
        ``report`` counts), without it the sentences give no counts.
    """
    r = report
    notes = []
    if r.n_nonmanifold_edges or r.n_nonmanifold_vertices or r.inconsistent_winding:
        if repair_report is None:
            notes.append(
                "compress will orient the faces consistently and split non-manifold edges and "
                "vertices into manifold pieces; the decoder closes the seams again; nothing to do"
            )
        else:
            m = repair_report.manifold
            done = []
            what = [_n(k, one, many) for k, one, many in (
                (m.n_nonmanifold_edges, "non-manifold edge", None),
                (m.n_split_vertices, "vertex", "vertices")) if k]
            if what:
                done.append(
                    f"split the {' and '.join(what)} into manifold pieces "
                    f"({_n(m.n_added_vertices, 'vertex copy', 'vertex copies')} added; the "
                    "decoder closes the seams again)"
                )
            if m.n_flipped_faces:
                done.append(f"flip {_n(m.n_flipped_faces, 'face')} to a consistent winding")
            if m.n_orientation_cuts:
                done.append(f"cut {_n(m.n_orientation_cuts, 'edge')} of non-orientable parts")
            if done:
                notes.append(f"compress will {'; '.join(done)}; nothing to do")
    dropped = []
    if r.n_repeated_index_faces:
        dropped.append(_n(r.n_repeated_index_faces, "face") + " with a repeated vertex")
    if r.n_duplicate_faces:
        dropped.append(_n(r.n_duplicate_faces, "duplicate face"))
    if r.n_unreferenced_vertices:
        dropped.append(_n(r.n_unreferenced_vertices, "unreferenced vertex",
                          "unreferenced vertices"))
    if dropped:
        notes.append(f"compress will drop the {', '.join(dropped)}")
    if r.n_zero_area_faces:
        notes.append(f"compress keeps the {_n(r.n_zero_area_faces, 'zero-area face')} "
                     "with distinct corners")
    if r.n_duplicate_vertices:
        notes.append(
            f"{_n(r.n_duplicate_vertices, 'vertex repeats', 'vertices repeat')} the position "
            "of an earlier one; compress does not weld them, so faces that meet only through "
            "such copies stay apart; export the mesh with shared vertices to compress it as "
            "one surface"
        )
    return notes


def inspect_file(path: str | os.PathLike, **load_kwargs) -> MeshReport:
    """Load a mesh file with :func:`nmc.mesh.io.load_mesh` and inspect it.

    Returns
    -------
    MeshReport
        With ``source`` set to the path and ``load_seconds`` to the load time.

    Raises
    ------
    NMCError
        Whatever :func:`~nmc.mesh.io.load_mesh` raises for a bad file.
    """
    from nmc.mesh.io import load_mesh

    t0 = time.perf_counter()
    mesh = load_mesh(path, **load_kwargs)
    t_load = time.perf_counter() - t0
    report = inspect_mesh(mesh)
    report.source = str(path)
    report.load_seconds = t_load
    return report


def describe_file(path: str | os.PathLike, *, as_json: bool = False) -> str:
    """Text for ``nmc inspect MESH [--json]``: the formatted report, or its JSON.

    When the mesh is not manifold or not consistently wound, compress's repair
    (:func:`nmc.mesh.repair.repair`) is run too, so that the notes give its counts; the JSON then
    has them under ``"repair"``. The JSON's ``"notes"`` are the text's notes.
    """
    from nmc.mesh.io import load_mesh
    from nmc.mesh.repair import repair

    t0 = time.perf_counter()
    mesh = load_mesh(path)
    t_load = time.perf_counter() - t0
    report = inspect_mesh(mesh)
    report.source = str(path)
    report.load_seconds = t_load
    rr = None
    if not report.is_manifold or report.inconsistent_winding:
        rr = repair(mesh)[1]
    if as_json:
        d = report.to_dict()
        d["notes"] = compress_notes(report, rr)
        if rr is not None:
            d["repair"] = rr.to_dict()
        return json.dumps(d, indent=2)
    return format_report(report, rr)
