"""Preparing a mesh for SSP decimation (paper §3.1; spec docs/ssp.md §2).

Successive self-parameterization needs an edge- and vertex-manifold, consistently oriented mesh
without degenerate faces. This module turns an input mesh into one::

    input (V, F) --clean (degenerate/duplicate faces, unreferenced vertices)-->
    --split non-manifold vertices--> --weld coincident vertices (topology-checked collapses)-->
    manifold mesh, closed with the infinity vertex (Connectivity)

and keeps the maps back to the input (:class:`Prepared`).
"""

from __future__ import annotations

import logging
from collections import namedtuple
from dataclasses import dataclass

import numpy as np

from nmc.decimate.collapse import LoopSettings, run_collapses
from nmc.decimate.qslim import (
    COST_ZERO_LENGTH,
    check_manifold,
    check_vertex_fans,
    close_boundaries,
    edge_flaps,
)
from nmc.errors import EmptyMeshError, MeshError, NonManifoldError
from nmc.mesh.core import Mesh
from nmc.mesh.inspect import clean_mesh

log = logging.getLogger(__name__)

#: Closed faces (F + B, 3) and edge flaps of a working mesh (:mod:`nmc.decimate.qslim`).
Connectivity = namedtuple("Connectivity", "closed edges emap ef ei")


def clean_for_decimation(vertices: np.ndarray, faces: np.ndarray):
    """Drop degenerate (repeated index) and duplicate faces and unreferenced vertices.

    ``vertices`` (V, 3) and ``faces`` (F, 3) are checked (non-empty, indices in range, finite
    referenced coordinates), then cleaned by :func:`nmc.mesh.inspect.clean_mesh` with index-only
    degeneracy. Returns ``(vertices (V', 3) float64, faces (F', 3) int64, vertex_ids (V',),
    face_ids (F',))``: the kept vertices and the renumbered faces, in input order, and the input
    index of each (a duplicate group keeps its first face).
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        raise EmptyMeshError("the mesh has no vertices or no faces; nothing to decimate")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(
            f"face indices must lie in 0..{len(v) - 1}, found {f.min()}..{f.max()}"
        )
    referenced = np.zeros(len(v), dtype=bool)
    referenced[f.ravel()] = True
    if not np.all(np.isfinite(v[referenced])):
        raise MeshError("vertex coordinates contain NaN or infinity; fix the input mesh")
    out, report = clean_mesh(Mesh(v, f), area_rel_tol=None)
    return out.vertices, out.faces, report.kept_vertices, report.kept_faces


def split_nonmanifold_vertices(faces: np.ndarray, n_vertices: int
                               ) -> tuple[np.ndarray, np.ndarray]:
    """Give every fan of faces around a vertex its own vertex.

    Parameters
    ----------
    faces : (F, 3) int64
        Edge-manifold, consistently oriented faces.
    n_vertices : int

    Returns
    -------
    faces : (F, 3) int64
        The same faces; corners in the second, third, ... fan of a vertex use new vertices.
    source : (V', 3) int64
        Original vertex of every vertex (``source[:V]`` is the identity); positions are copied.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    a = f.ravel()  # corner k = 3 face + c sits at a[k]; half-edge k runs a[k] -> b[k]
    b = f[:, [1, 2, 0]].ravel()
    n = np.int64(n_vertices)
    key = a * n + b
    order = np.argsort(key)
    want = b * n + a
    pos = np.minimum(np.searchsorted(key[order], want), len(key) - 1)
    has = key[order][pos] == want
    h = np.flatnonzero(has)
    g = order[pos[has]]  # twin half-edge b -> a

    def nxt(k):
        return (k // 3) * 3 + (k % 3 + 1) % 3

    # Corners at a: h and nxt(g); corners at b: nxt(h) and g. They belong to the same fan.
    rows = np.concatenate([h, nxt(h)])
    cols = np.concatenate([nxt(g), g])
    m = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(len(a), len(a)))
    _, fan_of = connected_components(m, directed=False)
    pair = np.stack([a, fan_of], axis=1)
    uniq, inv = np.unique(pair, axis=0, return_inverse=True)
    inv = inv.ravel()
    first = np.r_[True, uniq[1:, 0] != uniq[:-1, 0]]
    new_id = np.where(first, uniq[:, 0], 0)
    extra = np.flatnonzero(~first)
    new_id[extra] = n_vertices + np.arange(len(extra))
    source = np.concatenate([np.arange(n_vertices), uniq[extra, 0]])
    return new_id[inv].reshape(-1, 3), source



def connectivity(v: np.ndarray, f: np.ndarray, vids: np.ndarray) -> Connectivity:
    """Manifold checks, the infinity-vertex closure and edge flaps of a cleaned mesh.

    Parameters
    ----------
    v : (V, 3) float64
    f : (F, 3) int64
    vids : (V,) int64
        Input index of every vertex, for error messages.

    Raises
    ------
    NonManifoldError
        For non-manifold edges or vertices, or inconsistent orientation.
    """
    nv = len(v)
    check_manifold(f, nv, vertex_ids=vids)
    closed, _nb = close_boundaries(f, nv)
    edges, emap, ef, ei = edge_flaps(closed, nv + 1)
    bad = np.empty(5, dtype=np.int64)
    nbad = check_vertex_fans(closed, nv, emap, ef, bad)
    if nbad:
        raise NonManifoldError(
            f"the mesh has {nbad} non-manifold vertices (faces around them form more than one "
            f"fan), e.g. vertices {[int(i) for i in vids[bad[:min(nbad, 5)]]]} of the input; "
            "split them first"
        )
    return Connectivity(closed, edges, emap, ef, ei)


#: Result of :func:`weld_coincident`: the kept vertex and face indices, the welded faces in
#: kept-vertex numbering, the kept-vertex index of every vertex (its survivor, at the same
#: position), and the number of welds.
Weld = namedtuple("Weld", "keep_v keep_f faces fine_of n")


def weld_coincident(v: np.ndarray, f: np.ndarray, conn: Connectivity, settings: LoopSettings
                    ) -> Weld | None:
    """Collapse every edge with coincident endpoints that the link condition allows.

    ``settings`` supplies the patch size cap (the cost, targets and SSP flag are overridden);
    the edge flaps of ``conn`` are used up. Returns None if there is no such edge.
    """
    nv, nf = len(v), len(f)
    edges = conn.edges
    a = edges[:, 0]
    b = np.minimum(edges[:, 1], nv - 1)
    zero = (edges[:, 1] < nv) & np.all(v[a] == v[b], axis=1)
    if not np.any(zero):
        return None
    x = np.vstack([v, np.full((1, 3), np.inf)])
    q = np.zeros((nv + 1, 10))
    weld = settings._replace(mode=COST_ZERO_LENGTH, target_faces=-1, target_vertices=-1,
                             do_ssp=False)
    faces_end = run_collapses(x, conn, nf, q, weld, quiet=True).faces
    keep_f = np.flatnonzero(faces_end[:nf, 0] >= 0)
    fw = faces_end[keep_f]
    keep_v = np.unique(fw.ravel())
    remap = np.full(nv + 1, -1, dtype=np.int64)
    remap[keep_v] = np.arange(len(keep_v))
    # Survivor of every vertex: through the corners of surviving faces, else by position.
    fine_of = np.full(nv, -1, dtype=np.int64)
    fine_of[f[keep_f].ravel()] = remap[fw.ravel()]
    lost = np.flatnonzero(fine_of < 0)
    if len(lost):
        _, inv = np.unique(np.vstack([v[keep_v], v[lost]]), axis=0, return_inverse=True)
        inv = inv.ravel()
        first = np.full(inv.max() + 1, -1, dtype=np.int64)
        first[inv[: len(keep_v)][::-1]] = np.arange(len(keep_v))[::-1]
        fine_of[lost] = first[inv[len(keep_v):]]
    n = int(nv - len(keep_v))
    log.info("welded %d coincident vertex pairs before decimation (%d edges of zero length)",
             n, int(zero.sum()))
    return Weld(keep_v, keep_f, remap[fw], fine_of, n)


@dataclass
class Prepared:
    """A mesh ready for the collapse loop, and its relation to the input.

    Attributes
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    vertex_ids : (V,) int64
        Input vertex of every vertex.
    face_ids : (F,) int64
        Input face of every face.
    input_to_fine : (V_in,) int64
        Vertex of every input vertex (-1 for unreferenced ones).
    conn : Connectivity
    welded : int
        Coincident-vertex edges collapsed.
    split : int
        Vertex copies added at non-manifold vertices.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_ids: np.ndarray
    face_ids: np.ndarray
    input_to_fine: np.ndarray
    conn: Connectivity
    welded: int
    split: int


def prepare(v: np.ndarray, f: np.ndarray, vids: np.ndarray, fids: np.ndarray, n_input: int, *,
            split_vertices: bool, weld: LoopSettings | None) -> Prepared:
    """Split non-manifold vertices (if ``split_vertices``) and weld (if ``weld``) a cleaned mesh.

    Parameters
    ----------
    v, f, vids, fids
        The output of :func:`clean_for_decimation`.
    n_input : int
        V_in, the number of input vertices.
    split_vertices : bool
    weld : LoopSettings or None
        Loop settings whose patch cap the weld uses, or None to skip welding.

    Raises
    ------
    NonManifoldError
        For non-manifold edges, inconsistent orientation, or non-manifold vertices when
        ``split_vertices`` is false.
    """
    nv = len(v)
    check_manifold(f, nv, vertex_ids=vids)
    input_to_fine = np.full(n_input, -1, dtype=np.int64)
    input_to_fine[vids] = np.arange(nv)
    n_split = 0
    try:
        conn = connectivity(v, f, vids)
    except NonManifoldError:
        if not split_vertices:
            raise
        f, src = split_nonmanifold_vertices(f, nv)
        n_split = len(src) - nv
        log.info("split %d non-manifold vertex fans into separate vertices", n_split)
        v, vids = v[src], vids[src]
        conn = connectivity(v, f, vids)
    welded = 0
    if weld is not None:
        w = weld_coincident(v, f, conn, weld)
        if w is not None:
            f, welded = w.faces, w.n
            input_to_fine = np.where(input_to_fine >= 0, w.fine_of[np.maximum(input_to_fine, 0)],
                                     -1)
            v, vids, fids = v[w.keep_v], vids[w.keep_v], fids[w.keep_f]
            conn = connectivity(v, f, vids)
    return Prepared(v, f, vids, fids, input_to_fine, conn, welded, n_split)
