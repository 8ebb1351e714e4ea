"""The greedy edge-collapse loop of successive self-parameterization (paper §3.1).

QSlim pops the cheapest edge; each collapse is checked (link condition, patch size), flattened
jointly before and after (:mod:`nmc.decimate.flatten`), recorded and applied; the edges around the
merged vertex are re-costed (spec docs/ssp.md §4). The kernels are numba ``@njit``; their state is
grouped in named tuples of arrays and one structured counter record, so that the Python driver
:func:`run_collapses` can stop and resume them in chunks (progress bars, callbacks).

State::

    WorkMesh       closed working mesh (qslim module docstring): x (V+1, 3), faces (Ft, 3),
                   edges (E, 2), emap (3 Ft,), ef, ei (E, 2), q (V+1, 10); collapsed faces and
                   edges hold -1
    Queue          per-edge cost (E,), placement (E, 3), stamp (E,) (-1: dead), visit (E,), and
                   the indexed heap hc, he, pos (E,)
    RecordBuffers  the collapse records (CSR, ssp module docstring), grown between chunks
    LOOP_STATE     counters: records, record labels and faces written, heap size, faces and
                   vertices left, status, attempts
"""

from __future__ import annotations

import logging
import time
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from nmc.decimate.flatten import (
    R_LARGE,
    R_LINK,
    R_SMALL,
    R_TOPO,
    REJECT_NAMES,
    Patch,
    flatten,
    new_workspace,
)
from nmc.decimate.qslim import edge_cost, fan, heap_build, heap_pop, heap_remove, heap_set

log = logging.getLogger(__name__)

STATUS_RUNNING, STATUS_REACHED, STATUS_STALLED = 0, 1, 2

#: Counters of the loop, one record (``np.zeros(1, LOOP_STATE)``).
LOOP_STATE = np.dtype([
    ("n_records", np.int64),        # records written
    ("n_labels", np.int64),         # record label rows written (label_off[n_records])
    ("n_record_faces", np.int64),   # record face rows written (face_off[n_records])
    ("heap_size", np.int64),
    ("faces_left", np.int64),       # real faces not collapsed
    ("vertices_left", np.int64),    # real vertices not collapsed
    ("status", np.int64),           # STATUS_*
    ("attempts", np.int64),         # collapses tried
])

WorkMesh = namedtuple("WorkMesh", "x faces edges emap ef ei q n_real_faces inf_v")
Queue = namedtuple("Queue", "cost place stamp visit hc he pos")
RecordBuffers = namedtuple("RecordBuffers",
                           "label_off labels uv new_uv b face_off face_ids face_local")

#: Fixed inputs of the loop: cost ``mode`` (qslim ``COST_*``), targets (-1: none), whether to
#: flatten and record (``do_ssp``), the patch size cap and the flattening :class:`Limits`.
LoopSettings = namedtuple("LoopSettings",
                          "mode target_faces target_vertices do_ssp max_patch limits")

#: Work arrays of one collapse attempt: the fans of s and d (``fs``, ``fd``), their neighbour sets
#: (``ns``, ``nd``), the pre faces, the local vertices (``loc``), the local patch (``lf``, ``post``,
#: ``lpos``, ``pnew``), a placement buffer, the two edges a collapse merges away (``killed``) and
#: the solver :class:`Workspace`.
Scratch = namedtuple("Scratch", "fs fd ns nd pre loc lf post lpos pnew ptmp killed ws")

#: Outcome of one attempt: ``code`` 0 (collapsed) or a rejection code, and the fan sizes of the
#: two endpoints before the collapse (``n_fan_s``, ``n_fan_d``; 0 when rejected).
Attempt = namedtuple("Attempt", "code n_fan_s n_fan_d")


@njit(cache=True, error_model="numpy")
def _sort_small(a, n):
    for i in range(1, n):
        v = a[i]
        j = i - 1
        while j >= 0 and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


@njit(cache=True, error_model="numpy")
def _unique_sorted(a, n):
    if n == 0:
        return 0
    m = 1
    for i in range(1, n):
        if a[i] != a[m - 1]:
            a[m] = a[i]
            m += 1
    return m


@njit(cache=True, error_model="numpy")
def _find(a, n, v):
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    if lo < n and a[lo] == v:
        return lo
    return -1


@njit(cache=True, error_model="numpy")
def _new_scratch(max_patch):
    maxfan = 4 * max_patch + 8
    return Scratch(
        np.empty(maxfan, dtype=np.int64), np.empty(maxfan, dtype=np.int64),
        np.empty(2 * maxfan, dtype=np.int64), np.empty(2 * maxfan, dtype=np.int64),
        np.empty(2 * maxfan, dtype=np.int64), np.empty(6 * maxfan, dtype=np.int64),
        np.empty((max_patch, 3), dtype=np.int64), np.empty((max_patch, 3), dtype=np.int64),
        np.empty((max_patch, 3)), np.empty(3), np.empty(3), np.empty(2, dtype=np.int64),
        new_workspace(max_patch),
    )


@njit(cache=True, error_model="numpy")
def _ring(v, fan_faces, n_fan, faces, out):
    """Sorted unique vertices other than ``v`` of ``fan_faces[:n_fan]`` into ``out``; count."""
    n = 0
    for t in range(n_fan):
        f = fan_faces[t]
        for c in range(3):
            u = faces[f, c]
            if u != v:
                out[n] = u
                n += 1
    _sort_small(out, n)
    return _unique_sorted(out, n)


@njit(cache=True, error_model="numpy")
def _link_condition(ns, nns, nd, nnd):
    """Whether the sorted neighbour sets of s and d share exactly the two flap apexes."""
    if nns < 2 or nnd < 2 or (nns == 3 and nnd == 3):
        return False
    common = 0
    i = 0
    j = 0
    while i < nns and j < nnd:
        if ns[i] == nd[j]:
            common += 1
            i += 1
            j += 1
        elif ns[i] < nd[j]:
            i += 1
        else:
            j += 1
    return common == 2


@njit(cache=True, error_model="numpy")
def _pre_faces(fs, n_fan_s, fd, n_fan_d, n_real_faces, pre):
    """Real faces of ``fs[:n_fan_s]`` and ``fd[:n_fan_d]``, unique and ascending, into ``pre``.

    Returns their count.
    """
    npre = 0
    for t in range(n_fan_s):
        if fs[t] < n_real_faces:
            pre[npre] = fs[t]
            npre += 1
    for t in range(n_fan_d):
        if fd[t] < n_real_faces:
            pre[npre] = fd[t]
            npre += 1
    _sort_small(pre, npre)
    return _unique_sorted(pre, npre)


@njit(cache=True, error_model="numpy")
def _local_vertices(faces, pre, npre, loc):
    """Vertices of the faces ``pre[:npre]``, unique and ascending, into ``loc``; their count."""
    nl = 0
    for t in range(npre):
        for c in range(3):
            loc[nl] = faces[pre[t], c]
            nl += 1
    _sort_small(loc, nl)
    return _unique_sorted(loc, nl)


@njit(cache=True, error_model="numpy")
def _local_patch(x, faces, pre, npre, loc, k, s, d, lf, post, lpos):
    """Number the pre faces ``pre[:npre]`` by their vertices ``loc[:k]``; returns (b0, b1, n_post).

    Fills ``lpos`` with the local positions, ``lf`` with the pre faces and ``post`` with the post
    faces (pre faces without both b0 and b1, b1 relabelled to b0).
    """
    b0 = _find(loc, k, s)
    b1 = _find(loc, k, d)
    for t in range(k):
        v = loc[t]
        lpos[t, 0] = x[v, 0]
        lpos[t, 1] = x[v, 1]
        lpos[t, 2] = x[v, 2]
    npost = 0
    for t in range(npre):
        hb0 = False
        hb1 = False
        for c in range(3):
            li = _find(loc, k, faces[pre[t], c])
            lf[t, c] = li
            hb0 = hb0 or li == b0
            hb1 = hb1 or li == b1
        if not (hb0 and hb1):
            for c in range(3):
                post[npost, c] = b0 if lf[t, c] == b1 else lf[t, c]
            npost += 1
    return b0, b1, npost


@njit(cache=True, error_model="numpy")
def _write_record(patch, new_slot, phi, loc, pre, state, rec):
    """Append the collapse record of ``patch`` with the solution ``phi``.

    ``loc[:k]`` are the global labels of the local vertices, ``pre[:n_pre]`` the pre face ids.
    """
    st = state[0]
    r = st.n_records
    o = st.n_labels
    for t in range(patch.k):
        rec.labels[o + t] = loc[t]
        rec.uv[o + t, 0] = phi[2 * t]
        rec.uv[o + t, 1] = phi[2 * t + 1]
    rec.new_uv[r, 0] = phi[2 * new_slot]
    rec.new_uv[r, 1] = phi[2 * new_slot + 1]
    rec.b[r, 0] = patch.b0
    rec.b[r, 1] = patch.b1
    of = st.n_record_faces
    for t in range(patch.n_pre):
        rec.face_ids[of + t] = pre[t]
        for c in range(3):
            rec.face_local[of + t, c] = patch.faces[t, c]
    st.n_records = r + 1
    st.n_labels = o + patch.k
    st.n_record_faces = of + patch.n_pre
    rec.label_off[r + 1] = o + patch.k
    rec.face_off[r + 1] = of + patch.n_pre


@njit(cache=True, error_model="numpy")
def _attempt(e, mesh, queue, state, rec, cfg, sc):
    """Try to collapse edge ``e``; returns an :data:`Attempt`.

    On success ``sc.killed`` receives the two side edges that the collapse merged away, and
    ``sc.fs``/``sc.fd`` hold the fans of the two endpoints before it.
    """
    inf_v = mesh.inf_v
    nrf = mesh.n_real_faces
    faces = mesh.faces
    edges = mesh.edges
    ef = mesh.ef
    # Scratch arrays read out of the tuple once per attempt.
    fs = sc.fs
    fd = sc.fd
    ns = sc.ns
    nd = sc.nd
    pre = sc.pre
    loc = sc.loc
    pnew = sc.pnew
    s = min(edges[e, 0], edges[e, 1])
    d = max(edges[e, 0], edges[e, 1])
    if d == inf_v or s == d or s < 0:
        return Attempt(R_TOPO, 0, 0)
    f1 = ef[e, 0]
    f2 = ef[e, 1]
    nfs = fan(s, f1, faces, mesh.emap, ef, fs)
    nfd = fan(d, f1, faces, mesh.emap, ef, fd)
    if nfs < 0 or nfd < 0:
        return Attempt(R_LARGE, 0, 0)
    # Neighbour sets and the link condition.
    nns = _ring(s, fs, nfs, faces, ns)
    nnd = _ring(d, fd, nfd, faces, nd)
    if not _link_condition(ns, nns, nd, nnd):
        return Attempt(R_LINK, 0, 0)
    s_bnd = ns[nns - 1] == inf_v
    d_bnd = nd[nnd - 1] == inf_v
    edge_bnd = f1 >= nrf or f2 >= nrf
    npre = _pre_faces(fs, nfs, fd, nfd, nrf, pre)
    if npre <= 2:
        return Attempt(R_SMALL, 0, 0)
    if npre > cfg.max_patch:
        return Attempt(R_LARGE, 0, 0)
    p0 = queue.place[e, 0]
    p1 = queue.place[e, 1]
    p2 = queue.place[e, 2]
    pnew[0] = p0
    pnew[1] = p1
    pnew[2] = p2
    if cfg.do_ssp:
        k = _local_vertices(faces, pre, npre, loc)
        if k > cfg.max_patch:
            return Attempt(R_LARGE, 0, 0)
        lf = sc.lf
        post = sc.post
        lpos = sc.lpos
        b0, b1, npost = _local_patch(mesh.x, faces, pre, npre, loc, k, s, d, lf, post, lpos)
        patch = Patch(k, lf, npre, post, npost, lpos, pnew, b0, b1, s_bnd, d_bnd, edge_bnd)
        ws = sc.ws
        res = flatten(patch, cfg.limits, ws)
        if res.code != 0:
            return Attempt(res.code, 0, 0)
        _write_record(patch, res.new_slot, ws.phi_best, loc, pre, state, rec)
    _collapse(e, s, d, mesh, queue.stamp, fd, nfd, sc.killed)
    x = mesh.x
    q = mesh.q
    x[s, 0] = p0
    x[s, 1] = p1
    x[s, 2] = p2
    x[d, 0] = p0
    x[d, 1] = p1
    x[d, 2] = p2
    for j in range(10):
        q[s, j] += q[d, j]
    n_killed = 0
    if f1 < nrf:
        n_killed += 1
    if f2 < nrf:
        n_killed += 1
    st = state[0]
    st.faces_left -= n_killed
    st.vertices_left -= 1
    return Attempt(0, nfs, nfd)


@njit(cache=True, error_model="numpy")
def _collapse(e, s, d, mesh, stamp, fd, nfd, killed):
    """Collapse edge e = (s, d) into s: kill its two faces and the two d-side edges.

    ``fd[:nfd]`` is the fan of d. Dead edges get ``stamp`` -1; the two killed side edges are
    written to ``killed``.
    """
    faces = mesh.faces
    edges = mesh.edges
    emap = mesh.emap
    ef = mesh.ef
    ei = mesh.ei
    for side in range(2):
        f = ef[e, side]
        cs = -1
        cd = -1
        for c in range(3):
            if faces[f, c] == s:
                cs = c
            elif faces[f, c] == d:
                cd = c
        keep = emap[3 * f + cd]  # edge (s, apex), opposite d
        kill = emap[3 * f + cs]  # edge (d, apex), opposite s
        g = ef[kill, 0]
        gi = ei[kill, 0]
        if g == f:
            g = ef[kill, 1]
            gi = ei[kill, 1]
        if ef[keep, 0] == f:
            ef[keep, 0] = g
            ei[keep, 0] = gi
        else:
            ef[keep, 1] = g
            ei[keep, 1] = gi
        emap[3 * g + gi] = keep
        edges[kill, 0] = -1
        edges[kill, 1] = -1
        stamp[kill] = -1
        killed[side] = kill
        ef[kill, 0] = -1
        ef[kill, 1] = -1
    fa = ef[e, 0]
    fb = ef[e, 1]
    for c in range(3):
        faces[fa, c] = -1
        faces[fb, c] = -1
    edges[e, 0] = -1
    edges[e, 1] = -1
    stamp[e] = -1
    ef[e, 0] = -1
    ef[e, 1] = -1
    for t in range(nfd):
        f = fd[t]
        if faces[f, 0] < 0:
            continue
        for c in range(3):
            if faces[f, c] == d:
                faces[f, c] = s
        for c in range(3):
            ed = emap[3 * f + c]
            if edges[ed, 0] == d:
                edges[ed, 0] = s
            if edges[ed, 1] == d:
                edges[ed, 1] = s


@njit(cache=True, error_model="numpy")
def _pop_valid(queue, state):
    """Pop the cheapest live edge of finite cost; -1 if there is none."""
    st = state[0]
    hc = queue.hc
    he = queue.he
    stamp = queue.stamp
    while st.heap_size > 0:
        if hc[0] == np.inf:
            break
        ce = he[0]
        st.heap_size = heap_pop(hc, he, queue.pos, st.heap_size)
        if stamp[ce] >= 0:
            return ce
    return -1


@njit(cache=True, error_model="numpy")
def _refresh(mesh, queue, state, cfg, sc, done, survivor):
    """Re-cost every live edge of the faces around the two endpoints of a collapse.

    ``done`` is its :data:`Attempt` (the fan sizes of ``sc.fs`` and ``sc.fd``). Edges whose
    endpoints did not change and whose queued entry is current are skipped: re-pushing the same
    (cost, edge) would not change the pop order.
    """
    st = state[0]
    inf_v = mesh.inf_v
    edges = mesh.edges
    faces = mesh.faces
    emap = mesh.emap
    x = mesh.x
    q = mesh.q
    fs = sc.fs
    fd = sc.fd
    ptmp = sc.ptmp
    visit = queue.visit
    ecost = queue.cost
    eplace = queue.place
    hc = queue.hc
    he = queue.he
    hpos = queue.pos
    mode = cfg.mode
    nfs = done.n_fan_s
    nfd = done.n_fan_d
    tag = st.attempts
    for t in range(nfs + nfd):
        f = fs[t] if t < nfs else fd[t - nfs]
        if faces[f, 0] < 0:
            continue
        for c in range(3):
            ed = emap[3 * f + c]
            if visit[ed] == tag:
                continue
            visit[ed] = tag
            ea = edges[ed, 0]
            eb = edges[ed, 1]
            if ea != survivor and eb != survivor and (ecost[ed] < np.inf or ea == inf_v
                                                      or eb == inf_v):
                continue
            cost = edge_cost(mode, edges[ed, 0], edges[ed, 1], inf_v, x, q, ptmp)
            ecost[ed] = cost
            eplace[ed, 0] = ptmp[0]
            eplace[ed, 1] = ptmp[1]
            eplace[ed, 2] = ptmp[2]
            st.heap_size = heap_set(hc, he, hpos, st.heap_size, ed, cost)


@njit(cache=True, error_model="numpy")
def _run(mesh, queue, state, rej, rec, cfg, max_collapses):
    """Greedy collapse loop; runs at most ``max_collapses`` successful collapses and returns.

    All state lives in the arguments, so the caller may call again to continue (progress bars).
    ``rej`` (len(REJECT_NAMES),) int64 counts rejected attempts by reason.
    """
    sc = _new_scratch(cfg.max_patch)
    st = state[0]
    done = 0
    while done < max_collapses:
        if cfg.target_faces >= 0 and st.faces_left <= cfg.target_faces:
            st.status = STATUS_REACHED
            return
        if cfg.target_vertices >= 0 and st.vertices_left <= cfg.target_vertices:
            st.status = STATUS_REACHED
            return
        e = _pop_valid(queue, state)
        if e < 0:
            st.status = STATUS_STALLED
            return
        st.attempts += 1
        survivor = min(mesh.edges[e, 0], mesh.edges[e, 1])
        res = _attempt(e, mesh, queue, state, rec, cfg, sc)
        if res.code > 0:
            rej[res.code] += 1
            queue.cost[e] = np.inf  # back into the queue at +inf until a neighbour refreshes it
            st.heap_size = heap_set(queue.hc, queue.he, queue.pos, st.heap_size, e, np.inf)
            continue
        for t in range(2):
            st.heap_size = heap_remove(queue.hc, queue.he, queue.pos, st.heap_size,
                                       sc.killed[t])
        done += 1
        _refresh(mesh, queue, state, cfg, sc, res, survivor)


@njit(cache=True, error_model="numpy")
def _initial_costs(mode, mesh, queue):
    """Cost and placement of every edge, and the heap over all of them."""
    ptmp = np.empty(3)
    edges = mesh.edges
    x = mesh.x
    q = mesh.q
    ecost = queue.cost
    eplace = queue.place
    hc = queue.hc
    he = queue.he
    ne = edges.shape[0]
    for ed in range(ne):
        c = edge_cost(mode, edges[ed, 0], edges[ed, 1], mesh.inf_v, x, q, ptmp)
        ecost[ed] = c
        eplace[ed, 0] = ptmp[0]
        eplace[ed, 1] = ptmp[1]
        eplace[ed, 2] = ptmp[2]
        hc[ed] = c
        he[ed] = ed
    heap_build(hc, he, queue.pos, ne)


# --- driver -----------------------------------------------------------------------------------

_COMPILED = False


@dataclass
class LoopResult:
    """What :func:`run_collapses` leaves behind.

    Attributes
    ----------
    records : RecordBuffers
        Capacity-sized; the first ``n_records`` records (``n_labels`` label rows,
        ``n_record_faces`` face rows) are written. Length-1 dummies without SSP.
    n_records, n_labels, n_record_faces : int
    status : int
        ``STATUS_REACHED`` or ``STATUS_STALLED``.
    rejections : (len(REJECT_NAMES),) int64
        Rejected attempts by reason (entry 0 unused).
    faces : (Ft, 3) int64
        Working faces at the end; collapsed ones hold -1.
    x : (V + 1, 3) float64
        Working positions at the end (collapsed vertices sit at their survivor's).
    timings : dict
        ``setup_s``, ``compile_s``, ``loop_s`` and ``attempts``.
    """

    records: RecordBuffers
    n_records: int
    n_labels: int
    n_record_faces: int
    status: int
    rejections: np.ndarray
    faces: np.ndarray
    x: np.ndarray
    timings: dict


def _grow(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` extended to ``n`` rows (new rows uninitialized, or zero for offset arrays)."""
    fill = np.zeros if a.ndim == 1 and a.dtype == np.int64 else np.empty
    return np.concatenate([a, fill((n - len(a),) + a.shape[1:], a.dtype)])


def _reserve(rec: RecordBuffers, state: np.ndarray, chunk: int, max_patch: int) -> RecordBuffers:
    """Room for ``chunk`` more records of up to ``max_patch`` labels and faces each."""
    st = state[0]
    nrec = int(st["n_records"])
    if nrec + chunk + 1 > len(rec.label_off) - 1:
        grow = nrec + 2 * chunk + 2
        rec = rec._replace(label_off=_grow(rec.label_off, grow + 1),
                           face_off=_grow(rec.face_off, grow + 1),
                           new_uv=_grow(rec.new_uv, grow), b=_grow(rec.b, grow))
    need = int(max(st["n_labels"], st["n_record_faces"])) + chunk * max_patch
    if need > len(rec.labels):
        cap = max(need, 2 * len(rec.labels))
        rec = rec._replace(labels=_grow(rec.labels, cap), uv=_grow(rec.uv, cap),
                           face_ids=_grow(rec.face_ids, cap),
                           face_local=_grow(rec.face_local, cap))
    return rec


def _record_buffers(n_records: int, do_ssp: bool) -> RecordBuffers:
    lab_cap = max(16 * n_records, 1024) if do_ssp else 1
    nr = n_records if do_ssp else 1
    return RecordBuffers(
        label_off=np.zeros(nr + 1 if do_ssp else 1, dtype=np.int64),
        labels=np.empty(lab_cap, dtype=np.int32),
        uv=np.empty((lab_cap, 2)),
        new_uv=np.empty((nr, 2)),
        b=np.empty((nr, 2), dtype=np.int16),
        face_off=np.zeros(nr + 1 if do_ssp else 1, dtype=np.int64),
        face_ids=np.empty(lab_cap, dtype=np.int32),
        face_local=np.empty((lab_cap, 3), dtype=np.int8),
    )


def run_collapses(x: np.ndarray, conn, n_faces: int, q: np.ndarray, settings: LoopSettings, *,
                  progress: bool = False, callback=None, t0: float | None = None,
                  quiet: bool = False, stops: tuple[int, ...] = (),
                  on_stop=None) -> LoopResult:
    """Run the greedy loop to its target on a closed working mesh.

    The loop is deterministic and its target only decides when it ends, so pausing it at a
    larger vertex count and going on leaves exactly what a run to that count leaves: with
    ``stops`` (vertex counts above ``settings.target_vertices``; vertex targets only),
    ``on_stop(count, LoopResult)`` receives that state at each count, largest first, and the
    loop then goes on to the next one.

    Parameters
    ----------
    x : (V + 1, 3) float64
        Positions, the infinity vertex (last row, +inf) included; copied.
    conn : Connectivity
        ``closed`` (copied) and the edge flaps, which the loop updates in place.
    n_faces : int
        F, the number of real faces (rows of ``conn.closed`` below F).
    q : (V + 1, 10) float64
        Vertex quadrics; updated in place.
    settings : LoopSettings
    progress : bool
        Show a tqdm progress bar.
    callback : callable, optional
        Called as ``callback(n_collapses_done, n_collapses_expected)`` between chunks.
    t0 : float, optional
        ``time.perf_counter()`` at the start of the caller's setup, for ``timings["setup_s"]``.
    quiet : bool
        Do not log a warning when the loop stalls before its target.
    stops : tuple of int
        Vertex counts at which ``on_stop`` sees the loop's state (faces and positions copied).
    on_stop : callable, optional
    """
    global _COMPILED
    if stops and (settings.target_vertices < 0 or settings.target_faces >= 0
                  or min(stops) <= settings.target_vertices or on_stop is None):
        raise ValueError("stops need on_stop and a vertex target below every stop")
    t0 = time.perf_counter() if t0 is None else t0
    nv = len(x) - 1
    nf = n_faces
    ne = len(conn.edges)
    mesh = WorkMesh(x.copy(), conn.closed.copy(), conn.edges, conn.emap, conn.ef, conn.ei, q, nf,
                    nv)
    queue = Queue(cost=np.empty(ne), place=np.empty((ne, 3)), stamp=np.zeros(ne, dtype=np.int64),
                  visit=np.full(ne, -1, dtype=np.int64), hc=np.empty(ne),
                  he=np.empty(ne, dtype=np.int64), pos=np.full(ne, -1, dtype=np.int64))
    tc = time.perf_counter()
    _initial_costs(settings.mode, mesh, queue)
    t_init = time.perf_counter() - tc
    state = np.zeros(1, dtype=LOOP_STATE)
    st = state[0]
    st["heap_size"] = ne
    st["faces_left"] = nf
    st["vertices_left"] = nv
    rej = np.zeros(len(REJECT_NAMES), dtype=np.int64)
    tv, tf = settings.target_vertices, settings.target_faces
    expected = max(nv - tv, 0) if tv >= 0 else max((nf - tf) // 2, 0)
    do_ssp = bool(settings.do_ssp)
    rec = _record_buffers(expected + 16, do_ssp)
    chunk = 4096
    bar = None
    if progress:
        from nmc.progress import progress_bar as tqdm

        bar = tqdm(total=expected, desc="SSP decimation", unit="collapse", leave=False)
    t_setup = time.perf_counter() - t0
    t_loop = 0.0
    t_compile = 0.0
    first = True
    for stop in [*sorted(set(stops), reverse=True), None]:
        leg = settings if stop is None else settings._replace(target_vertices=stop)
        if st["status"] == STATUS_REACHED:  # a stop was reached: go on to this leg's target
            st["status"] = STATUS_RUNNING
        while st["status"] == STATUS_RUNNING:
            if do_ssp:
                rec = _reserve(rec, state, chunk, settings.max_patch)
            before = int(st["vertices_left"])
            ts = time.perf_counter()
            cold = first and not _COMPILED
            _run(mesh, queue, state, rej, rec, leg, 1 if cold else chunk)
            dt = time.perf_counter() - ts
            if cold:
                t_compile = dt
            else:
                t_loop += dt
            first = False
            _COMPILED = True
            if bar is not None:
                bar.update(before - int(st["vertices_left"]))
            if callback is not None:
                callback(nv - int(st["vertices_left"]), expected)
        if stop is not None:
            on_stop(stop, _result(rec, st, rej.copy(), mesh.faces.copy(), mesh.x.copy(),
                                  _timings(t_setup + t_init, t_compile, t_loop, st)))
    if bar is not None:
        bar.close()
    if st["status"] == STATUS_STALLED and not quiet:
        log.warning(
            "SSP decimation stopped early at %d vertices / %d faces (target not reached): no "
            "valid collapse left; rejections %s", int(st["vertices_left"]), int(st["faces_left"]),
            {REJECT_NAMES[i]: int(rej[i]) for i in range(1, len(REJECT_NAMES)) if rej[i]},
        )
    return _result(rec, st, rej, mesh.faces, mesh.x,
                   _timings(t_setup + t_init, t_compile, t_loop, st))


def _timings(setup_s: float, compile_s: float, loop_s: float, st) -> dict:
    """The ``LoopResult.timings`` of a run so far."""
    return {"setup_s": setup_s, "compile_s": compile_s, "loop_s": loop_s,
            "attempts": int(st["attempts"])}


def _result(rec, st, rej, faces, x, timings) -> LoopResult:
    """The loop's state as a :class:`LoopResult` (records written so far stay unchanged: later
    collapses only append, and a grown buffer is a new array)."""
    return LoopResult(records=rec, n_records=int(st["n_records"]), n_labels=int(st["n_labels"]),
                      n_record_faces=int(st["n_record_faces"]), status=int(st["status"]),
                      rejections=rej, faces=faces, x=x, timings=timings)
