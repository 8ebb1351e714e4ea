"""A valence-driven connectivity coder for oriented manifold meshes (docs/format.md §12.5).

The connectivity of a base mesh or a FULLRES mesh (paper §3.2 stores the coarse mesh as raw
floats; nmc codes it) as a stream that is smaller than Draco's edgebreaker on every mesh measured:
the faces are conquered one at a time across the *cut border* between the decoded and the
undecoded part, a set of loops of border vertices; each vertex's valence is coded when it first
appears, so that a face which closes a vertex's fan costs nothing, and what remains to code is
whether the face beyond the gate brings a new vertex (nearly always) or splits or merges loops
(rare: the focus moves to the border vertex with the fewest faces left, and each handle of the
surface costs one merge).

Holes are closed first: each boundary loop gets one *hole vertex*, joined to every edge of the
loop, and the decoder removes the hole vertices and their faces again. Every decision is one
binary symbol under an adaptive count model, coded with the rANS coder of §4.5 at precision 16.

The encoder takes meshes whose every edge has at most two faces, oriented opposite, whose every
vertex has one fan, and whose vertices have at least three faces once the holes are closed;
:func:`encode` raises :class:`ValenceError` on anything else (the caller then keeps Draco).

Reference implementation of §12.5: :func:`decode` is the decoder that spec describes, with a
plain-Python twin (:func:`nmc.kernels_numpy._valence_decode`) for one-off decodes.
"""

from __future__ import annotations

import numpy as np

from nmc.errors import CorruptFileError, GeometryError
from nmc.kernels import backend, numba_kernel

__all__ = ["MAGIC", "ValenceError", "decode", "encode"]

MAGIC = b"NMCV"
"""First four bytes of a valence stream (a Draco stream begins with ``DRACO``)."""
PRECISION = 16
"""rANS model precision P of every decision (total 2^16)."""
COUNT_LIMIT = 1024
"""An adaptive model halves its counts when their sum exceeds this."""
FOCUS_WINDOW = 64
"""Border nodes the focus choice looks at after a fan closes (the previous node and the ones
before it)."""
MAX_VERTICES = 1 << 26
"""Most vertices (hole vertices included) a valence stream may have."""
MAX_FACES = 1 << 27
"""Most faces (hole faces included) a valence stream may have."""

# Context ids (docs/format.md §12.5, table of contexts).
COMP, HOLE, NEW, ISF, ISB, ISS, SDIR = range(7)
VAL = 7  # VAL + i, i = 0..11: the unary valence bits
UNARY = 12
VESC = VAL + UNARY  # exp-Golomb families of 32 contexts each
HVAL = VESC + 32
SOFF = HVAL + 32
ULOOP = SOFF + 32
UOFF = ULOOP + 32
N_CONTEXTS = UOFF + 32
BYPASS = N_CONTEXTS  # not a context: a bit of probability 1/2


class ValenceError(GeometryError):
    """The mesh is not one the valence coder takes (non-manifold, unoriented, valence < 3)."""


# --- encoder ---------------------------------------------------------------------------------


def _twins(faces: np.ndarray) -> np.ndarray:
    """(3F,) the half-edge of the opposite direction of each half-edge ``3 f + k`` (corner k to
    k + 1 of face f), -1 on a boundary; ValenceError when a directed edge repeats."""
    n = np.int64(faces.max()) + 1
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    key = a * n + b
    order = np.argsort(key, kind="stable")
    ks = key[order]
    if ks.size > 1 and (ks[1:] == ks[:-1]).any():
        raise ValenceError("two faces share a directed edge (non-manifold or unoriented)")
    rkey = b * n + a
    pos = np.minimum(np.searchsorted(ks, rkey), ks.size - 1)
    return np.where(ks[pos] == rkey, order[pos], -1).astype(np.int64)


@numba_kernel
def _close_holes(faces, tw, nv):  # pragma: no cover - numba
    """Hole faces ``(y, x, d)`` for every boundary half-edge ``x -> y``, one hole vertex ``d``
    per boundary loop (loops in increasing order of their first half-edge). Returns (hole
    faces (H, 3), number of hole vertices, status); status -1: a vertex with two outgoing
    boundary edges."""
    nf = faces.shape[0]
    out_he = np.full(nv, -1, np.int64)
    nb = 0
    for he in range(3 * nf):
        if tw[he] < 0:
            x = faces[he // 3, he % 3]
            if out_he[x] >= 0:
                return np.zeros((0, 3), np.int64), 0, -1
            out_he[x] = he
            nb += 1
    hole = np.zeros((nb, 3), np.int64)
    used = np.zeros(3 * nf, np.bool_)
    k = 0
    d = nv
    for he in range(3 * nf):
        if tw[he] >= 0 or used[he]:
            continue
        cur = he
        while not used[cur]:
            used[cur] = True
            x = faces[cur // 3, cur % 3]
            y = faces[cur // 3, (cur % 3 + 1) % 3]
            hole[k, 0] = y
            hole[k, 1] = x
            hole[k, 2] = d
            k += 1
            cur = out_he[y]
            if cur < 0:
                return np.zeros((0, 3), np.int64), 0, -1
        d += 1
    return hole, d - nv, 0


@numba_kernel
def _single_fans(faces, tw, val):  # pragma: no cover - numba
    """True when every vertex's faces form one cycle around it (closed mesh)."""
    nf = faces.shape[0]
    seen = np.zeros(3 * nf, np.bool_)
    fans = np.zeros(val.size, np.int64)
    for start in range(3 * nf):
        if seen[start]:
            continue
        v = faces[start // 3, start % 3]
        fans[v] += 1
        if fans[v] > 1:
            return False
        he = start
        count = 0
        while True:
            seen[he] = True
            count += 1
            # the half-edge ending at v in this face, then its twin starts at v
            prev = (he // 3) * 3 + (he % 3 + 2) % 3
            he = tw[prev]
            if he == start:
                break
            if seen[he] or count > val[v]:
                return False
        if count != val[v]:
            return False
    return True


@numba_kernel
def _encode_kernel(faces, tw, val, is_hole, window, cap):  # pragma: no cover - numba
    """The decisions of §12.5 for a closed oriented manifold ``faces``.

    Returns (ctx (n,), bit (n,), order (V,) creation order of the input vertices,
    faces in decoding order (F, 3) of input vertex ids, n, status); status -1: ``cap``
    decisions were not enough, -2: an internal check failed.
    """
    nf = faces.shape[0]
    nv = val.size
    ctx = np.empty(cap, np.int16)
    bit = np.empty(cap, np.int8)
    nd = np.zeros(1, np.int64)
    order = np.empty(nv, np.int64)
    ofaces = np.empty((nf, 3), np.int64)
    fdone = np.zeros(nf, np.bool_)
    vis = np.zeros(nv, np.bool_)
    deg = np.zeros(nv, np.int64)
    occ = np.zeros(nv, np.int64)
    ncap = 4 * nf + 8
    nvert = np.empty(ncap, np.int64)
    nnext = np.empty(ncap, np.int64)
    nprev = np.empty(ncap, np.int64)
    nhe = np.empty(ncap, np.int64)
    he_node = np.full(3 * nf, -1, np.int64)
    stack = np.empty(ncap, np.int64)
    spos = np.full(ncap, -1, np.int64)
    counts = np.zeros(4, np.int64)  # nodes, vertices, faces, stack size

    def put(c, b):
        i = nd[0]
        if i < cap:
            ctx[i] = c
            bit[i] = b
        nd[0] = i + 1

    def golomb(family, v):
        w = v + 1
        n = 0
        while (w >> (n + 1)) > 0:
            n += 1
        for i in range(n):
            put(family + min(i, 31), 1)
        put(family + min(n, 31), 0)
        for i in range(n - 1, -1, -1):
            put(BYPASS, (w >> i) & 1)

    def create(v):
        order[counts[1]] = v
        counts[1] += 1
        vis[v] = True
        put(HOLE, 1 if is_hole[v] else 0)
        if is_hole[v]:
            golomb(HVAL, val[v] - 3)
            return
        u = val[v] - 3
        for i in range(UNARY):
            if u > i:
                put(VAL + i, 1)
            else:
                put(VAL + i, 0)
                return
        golomb(VESC, u - UNARY)

    def node(v, he):
        i = counts[0]
        counts[0] += 1
        nvert[i] = v
        nhe[i] = he
        he_node[he] = i
        occ[v] += 1
        return i

    def sethe(i, he):
        if he_node[nhe[i]] == i:
            he_node[nhe[i]] = -1
        nhe[i] = he
        he_node[he] = i

    def kill(i):
        occ[nvert[i]] -= 1
        if he_node[nhe[i]] == i:
            he_node[nhe[i]] = -1

    def emit(f, x, y, z):
        k = counts[2]
        counts[2] += 1
        ofaces[k, 0] = x
        ofaces[k, 1] = y
        ofaces[k, 2] = z
        fdone[f] = True
        deg[x] += 1
        deg[y] += 1
        deg[z] += 1

    seed = 0
    while True:
        while seed < nf and fdone[seed]:
            seed += 1
        if seed >= nf:
            put(COMP, 0)
            break
        put(COMP, 1)
        v0 = faces[seed, 0]
        v1 = faces[seed, 1]
        v2 = faces[seed, 2]
        create(v0)
        create(v1)
        create(v2)
        emit(seed, v0, v1, v2)
        n0 = node(v0, 3 * seed)
        n1 = node(v1, 3 * seed + 1)
        n2 = node(v2, 3 * seed + 2)
        nnext[n0] = n1
        nnext[n1] = n2
        nnext[n2] = n0
        nprev[n0] = n2
        nprev[n1] = n0
        nprev[n2] = n1
        g = n0
        while True:
            if g < 0:
                if counts[3] == 0:
                    break
                counts[3] -= 1
                g = stack[counts[3]]
                spos[g] = -1
                continue
            h = nnext[g]
            p = nprev[g]
            a = nvert[g]
            b = nvert[h]
            t = tw[nhe[g]]
            fo = t // 3
            k = t % 3
            c = faces[fo, (k + 2) % 3]
            if fdone[fo] or faces[fo, k] != b or faces[fo, (k + 1) % 3] != a:
                return ctx, bit, order, ofaces, nd[0], -2
            he_ac = 3 * fo + (k + 1) % 3
            he_cb = 3 * fo + (k + 2) % 3
            op = 0  # 1 F, 2 B, 3 N, 4 S, 5 U
            if occ[b] == 1 and val[b] - deg[b] == 1:
                op = 1
            elif occ[a] == 1 and val[a] - deg[a] == 1:
                op = 2
            elif not vis[c]:
                put(NEW, 1)
                op = 3
            else:
                put(NEW, 0)
                if occ[b] > 1:
                    if nvert[nnext[h]] == c:
                        put(ISF, 1)
                        op = 1
                    else:
                        put(ISF, 0)
                if op == 0 and occ[a] > 1:
                    if nvert[p] == c:
                        put(ISB, 1)
                        op = 2
                    else:
                        put(ISB, 0)
            if op == 1 and nvert[nnext[h]] != c:
                return ctx, bit, order, ofaces, nd[0], -2
            if op == 2 and nvert[p] != c:
                return ctx, bit, order, ofaces, nd[0], -2
            target = -1
            if op == 0:
                # the node of c whose gap holds face fo: turn around c through undecoded faces
                cur = he_ac
                steps = 0
                while True:
                    t2 = tw[cur]
                    f2 = t2 // 3
                    if fdone[f2]:
                        break
                    cur = 3 * f2 + (t2 % 3 + 2) % 3
                    steps += 1
                    if steps > val[c]:
                        return ctx, bit, order, ofaces, nd[0], -2
                target = he_node[t2]
                if target < 0 or nvert[target] != c:
                    return ctx, bit, order, ofaces, nd[0], -2
                x = nnext[h]
                off = 0
                same = False
                while x != g:
                    off += 1
                    if x == target:
                        same = True
                        break
                    x = nnext[x]
                if same:
                    length = off + 1
                    y = target
                    while y != g:
                        length += 1
                        y = nnext[y]
                    back = length - 1 - off
                    if counts[3] > 0:
                        put(ISS, 1)
                    if off <= back:
                        put(SDIR, 1)
                        golomb(SOFF, off - 2)
                    else:
                        put(SDIR, 0)
                        golomb(SOFF, back - 2)
                    op = 4
                else:
                    if counts[3] == 0:
                        return ctx, bit, order, ofaces, nd[0], -2
                    put(ISS, 0)
                    y = target
                    while spos[y] < 0:
                        y = nnext[y]
                        if y == target:
                            return ctx, bit, order, ofaces, nd[0], -2
                    entry = y
                    j = spos[entry]
                    o = 0
                    while y != target:
                        y = nnext[y]
                        o += 1
                    golomb(ULOOP, counts[3] - 1 - j)
                    golomb(UOFF, o)
                    for s in range(j, counts[3] - 1):
                        stack[s] = stack[s + 1]
                        spos[stack[s]] = s
                    spos[entry] = -1
                    counts[3] -= 1
                    op = 5
            emit(fo, b, a, c)
            if op == 3:
                create(c)
                m = node(c, he_cb)
                nnext[g] = m
                nprev[m] = g
                nnext[m] = h
                nprev[h] = m
                sethe(g, he_ac)
            elif op == 1:
                n2 = nnext[h]
                kill(h)
                nnext[g] = n2
                nprev[n2] = g
                sethe(g, he_ac)
                if nnext[n2] == g:
                    kill(g)
                    kill(n2)
                    g = -1
            elif op == 2:
                kill(g)
                nnext[p] = h
                nprev[h] = p
                sethe(p, he_cb)
                if nnext[h] == p:
                    kill(p)
                    kill(h)
                    g = -1
                else:
                    best = p
                    bv = val[nvert[p]] - deg[nvert[p]]
                    y = nprev[p]
                    i = 1
                    while y != p and i < window:
                        r = val[nvert[y]] - deg[nvert[y]]
                        if r < bv:
                            best = y
                            bv = r
                        y = nprev[y]
                        i += 1
                    g = best
            else:
                t2n = node(c, nhe[target])
                nnext[t2n] = nnext[target]
                nprev[nnext[target]] = t2n
                nnext[g] = t2n
                nprev[t2n] = g
                sethe(g, he_ac)
                nnext[target] = h
                nprev[h] = target
                sethe(target, he_cb)
                if op == 4:
                    stack[counts[3]] = target
                    spos[target] = counts[3]
                    counts[3] += 1
    status = 0 if nd[0] <= cap else -1
    return ctx, bit, order, ofaces, nd[0], status


@numba_kernel
def _rans_bits(ctx, bit, n, n_contexts, limit):  # pragma: no cover - numba
    """rANS (§4.5, P = 16) bytes of ``n`` binary decisions under adaptive count models."""
    M = np.int64(1) << 16
    p1 = np.empty(n, np.int64)
    c0 = np.ones(n_contexts, np.int64)
    c1 = np.ones(n_contexts, np.int64)
    for i in range(n):
        c = ctx[i]
        if c >= n_contexts:
            p1[i] = M >> 1
            continue
        p = (c1[c] * M) // (c0[c] + c1[c])
        p1[i] = min(max(p, 1), M - 1)
        if bit[i]:
            c1[c] += 2
        else:
            c0[c] += 2
        if c0[c] + c1[c] > limit:
            c0[c] = (c0[c] + 1) >> 1
            c1[c] = (c1[c] + 1) >> 1
    out = np.zeros(2 * n + 8, np.uint8)
    pos = out.size
    x = np.int64(1) << 23
    for i in range(n - 1, -1, -1):
        if bit[i]:
            f = p1[i]
            start = M - p1[i]
        else:
            f = M - p1[i]
            start = 0
        x_max = (np.int64(1) << 15) * f
        while x >= x_max:
            pos -= 1
            out[pos] = x & 255
            x >>= 8
        x = (x // f << 16) + x % f + start
    for i in range(4):
        pos -= 1
        out[pos] = (x >> (8 * (3 - i))) & 255
    return out[pos:]


def encode(faces: np.ndarray, n_vertices: int) -> tuple[bytes, np.ndarray, np.ndarray]:
    """The valence stream of ``faces`` (F, 3) over ``n_vertices`` (§12.5).

    Returns ``(data, decoded faces (F, 3) int64, source (V',) int64)``: the faces in the order
    and corner rotation the decoder gives them, over the decoded vertices, and the input vertex
    of each decoded vertex (unreferenced vertices are not coded).

    Raises
    ------
    ValenceError
        When the mesh is not one the coder takes (module docstring).
    """
    f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if f.shape[0] == 0:
        raise ValenceError("no faces")
    if (f[:, 0] == f[:, 1]).any() or (f[:, 1] == f[:, 2]).any() or (f[:, 0] == f[:, 2]).any():
        raise ValenceError("a face repeats a vertex")
    used = np.unique(f)
    relabel = np.full(int(n_vertices), -1, np.int64)
    relabel[used] = np.arange(used.size)
    f = relabel[f]
    nv = int(used.size)
    tw = _twins(f)
    with backend("numba"):
        hole, n_holes, status = _close_holes(f, tw, np.int64(nv))
    if status < 0:
        raise ValenceError("a vertex lies on two boundary loops (non-manifold)")
    if n_holes:
        f = np.concatenate([f, hole])
        tw = _twins(f)
    nvt = nv + int(n_holes)
    if nvt > MAX_VERTICES or f.shape[0] > MAX_FACES:
        raise ValenceError("too many vertices or faces for a valence stream")
    val = np.bincount(f.reshape(-1), minlength=nvt).astype(np.int64)
    with backend("numba"):
        single = bool(_single_fans(f, tw, val))
    if (tw < 0).any() or not single:
        raise ValenceError("a vertex has more than one fan (non-manifold)")
    if (val[:nv] < 3).any():
        raise ValenceError("a vertex has fewer than three faces once the holes are closed")
    is_hole = np.zeros(nvt, np.bool_)
    is_hole[nv:] = True
    cap = 8 * (nvt + f.shape[0]) + 64
    with backend("numba"):  # encoder kernels have no numpy twins
        while True:
            ctx, bit, order, ofaces, n, status = _encode_kernel(f, tw, val, is_hole,
                                                                np.int64(FOCUS_WINDOW),
                                                                np.int64(cap))
            if status != -1:
                break
            cap = int(n) + 64
        if status < 0:
            raise ValenceError("the valence encoder's checks failed on this mesh")
        body = _rans_bits(ctx, bit, np.int64(n), np.int64(N_CONTEXTS), np.int64(COUNT_LIMIT))
    data = (MAGIC + int(nvt).to_bytes(4, "little") + int(f.shape[0]).to_bytes(4, "little")
            + body.tobytes())
    new_id = np.empty(nvt, np.int64)
    new_id[order] = np.arange(nvt)
    keep_v = ~is_hole[order]
    compact = np.cumsum(keep_v) - 1
    dec_faces = new_id[ofaces]
    keep_f = keep_v[dec_faces].all(axis=1)
    dec_faces = compact[dec_faces[keep_f]]
    source = used[order[keep_v]]
    return data, dec_faces, source


# --- decoder ---------------------------------------------------------------------------------


@numba_kernel
def _valence_decode(data, nv, nf, window, limit, faces, hole, val):  # pragma: no cover - numba
    """Decode §12.5 into ``faces`` (nf, 3) and ``hole`` (nv,); returns a status: 0 done,
    -1 the data ends early, -2 the stream is inconsistent, -3 the coder's end check fails."""
    M = 1 << 16
    st = np.zeros(6, np.int64)  # x, pos, vertices, faces, nodes, stack size
    c0 = np.ones(N_CONTEXTS, np.int64)
    c1 = np.ones(N_CONTEXTS, np.int64)
    n_data = len(data)
    if n_data < 4:
        return -1
    st[0] = (np.int64(data[0]) | (np.int64(data[1]) << 8) | (np.int64(data[2]) << 16)
             | (np.int64(data[3]) << 24))
    st[1] = 4
    if st[0] < (1 << 23) or st[0] >= (1 << 31):
        return -2
    deg = np.zeros(nv, np.int64)
    occ = np.zeros(nv, np.int64)
    ncap = 4 * nf + 8
    nvert = np.empty(ncap, np.int64)
    nnext = np.empty(ncap, np.int64)
    nprev = np.empty(ncap, np.int64)
    stack = np.empty(ncap, np.int64)
    err = np.zeros(1, np.int64)

    def rbit(c):
        if c >= N_CONTEXTS:
            p = M >> 1
        else:
            p = (c1[c] * M) // (c0[c] + c1[c])
            p = min(max(p, 1), M - 1)
        x = st[0]
        slot = x & (M - 1)
        if slot >= M - p:
            b = 1
            x = p * (x >> 16) + slot - (M - p)
        else:
            b = 0
            x = (M - p) * (x >> 16) + slot
        while x < (1 << 23):
            if st[1] >= n_data:
                err[0] = -1
                return 0
            x = (x << 8) | np.int64(data[st[1]])
            st[1] += 1
        st[0] = x
        if c < N_CONTEXTS:
            if b:
                c1[c] += 2
            else:
                c0[c] += 2
            if c0[c] + c1[c] > limit:
                c0[c] = (c0[c] + 1) >> 1
                c1[c] = (c1[c] + 1) >> 1
        return b

    def golomb(family):
        n = 0
        while rbit(family + min(n, 31)):
            n += 1
            if n > 40:
                if err[0] == 0:
                    err[0] = -2
                return 0
        if err[0] < 0:
            return 0
        w = 1
        for _ in range(n):
            w = (w << 1) | rbit(BYPASS)
        return w - 1

    def create():
        v = st[2]
        if v >= nv:
            err[0] = -2
            return 0
        st[2] += 1
        hv = rbit(HOLE)
        hole[v] = hv
        u = 0
        family = HVAL
        if not hv:
            family = VESC
            while u < UNARY and rbit(VAL + u):
                u += 1
        if hv or u == UNARY:
            u += golomb(family)
        val[v] = u + 3
        if val[v] > 3 * nf:
            err[0] = -2
        return v

    def node(v):
        i = st[4]
        st[4] += 1
        nvert[i] = v
        occ[v] += 1
        return i

    def emit(x, y, z):
        k = st[3]
        if k >= nf:
            err[0] = -2
            return
        st[3] += 1
        faces[k, 0] = x
        faces[k, 1] = y
        faces[k, 2] = z
        deg[x] += 1
        deg[y] += 1
        deg[z] += 1
        if deg[x] > val[x] or deg[y] > val[y] or deg[z] > val[z]:
            err[0] = -2

    while True:
        if not rbit(COMP):
            break
        if err[0] < 0:
            return err[0]
        for _ in range(3):
            create()
        if err[0] < 0:
            return err[0]
        v0 = st[2] - 3
        emit(v0, v0 + 1, v0 + 2)
        n0 = node(v0)
        n1 = node(v0 + 1)
        n2 = node(v0 + 2)
        nnext[n0] = n1
        nnext[n1] = n2
        nnext[n2] = n0
        nprev[n0] = n2
        nprev[n1] = n0
        nprev[n2] = n1
        g = n0
        while True:
            if err[0] < 0:
                return err[0]
            if g < 0:
                if st[5] == 0:
                    break
                st[5] -= 1
                g = stack[st[5]]
                continue
            if st[3] >= nf:
                return -2
            h = nnext[g]
            p = nprev[g]
            a = nvert[g]
            b = nvert[h]
            op = 0
            c = -1
            target = -1
            if occ[b] == 1 and val[b] - deg[b] == 1:
                op = 1
            elif occ[a] == 1 and val[a] - deg[a] == 1:
                op = 2
            elif rbit(NEW):
                op = 3
            else:
                if occ[b] > 1 and rbit(ISF):
                    op = 1
                if op == 0 and occ[a] > 1 and rbit(ISB):
                    op = 2
                if op == 0:
                    split = 1
                    if st[5] > 0:
                        split = rbit(ISS)
                    if split:
                        forward = rbit(SDIR)
                        d = golomb(SOFF) + 2
                        if err[0] < 0:
                            return err[0]
                        if forward:
                            x = h
                            for _ in range(d):
                                x = nnext[x]
                                if x == g:
                                    return -2
                        else:
                            x = g
                            for _ in range(d):
                                x = nprev[x]
                                if x == h:
                                    return -2
                        target = x
                        op = 4
                    else:
                        j = golomb(ULOOP)
                        o = golomb(UOFF)
                        if err[0] < 0:
                            return err[0]
                        if j >= st[5]:
                            return -2
                        s = st[5] - 1 - j
                        x = stack[s]
                        for _ in range(o):
                            x = nnext[x]
                            if x == stack[s]:
                                return -2
                        target = x
                        for q in range(s, st[5] - 1):
                            stack[q] = stack[q + 1]
                        st[5] -= 1
                        op = 5
            if err[0] < 0:
                return err[0]
            if op == 1:
                c = nvert[nnext[h]]
            elif op == 2:
                c = nvert[p]
            elif op == 3:
                c = create()
                if err[0] < 0:
                    return err[0]
            else:
                c = nvert[target]
            if c == a or c == b:
                return -2
            emit(b, a, c)
            if op == 3:
                m = node(c)
                nnext[g] = m
                nprev[m] = g
                nnext[m] = h
                nprev[h] = m
            elif op == 1:
                n2 = nnext[h]
                occ[b] -= 1
                nnext[g] = n2
                nprev[n2] = g
                if nnext[n2] == g:
                    occ[a] -= 1
                    occ[nvert[n2]] -= 1
                    g = -1
            elif op == 2:
                occ[a] -= 1
                nnext[p] = h
                nprev[h] = p
                if nnext[h] == p:
                    occ[nvert[p]] -= 1
                    occ[b] -= 1
                    g = -1
                else:
                    best = p
                    bv = val[nvert[p]] - deg[nvert[p]]
                    y = nprev[p]
                    i = 1
                    while y != p and i < window:
                        r = val[nvert[y]] - deg[nvert[y]]
                        if r < bv:
                            best = y
                            bv = r
                        y = nprev[y]
                        i += 1
                    g = best
            else:
                t2n = node(c)
                nnext[t2n] = nnext[target]
                nprev[nnext[target]] = t2n
                nnext[g] = t2n
                nprev[t2n] = g
                nnext[target] = h
                nprev[h] = target
                if op == 4:
                    stack[st[5]] = target
                    st[5] += 1
    if err[0] < 0:
        return err[0]
    if st[2] != nv or st[3] != nf:
        return -2
    for v in range(nv):
        if deg[v] != val[v]:
            return -2
    if st[0] != (1 << 23) or st[1] != n_data:
        return -3
    return 0


def decode(data: bytes | memoryview) -> tuple[np.ndarray, int]:
    """The faces ``(F, 3)`` int64 and vertex count of a valence stream (§12.5).

    Raises CorruptFileError on anything that is not a valid stream.
    """
    raw = bytes(data)
    if len(raw) < 12 or raw[:4] != MAGIC:
        raise CorruptFileError("connectivity: not a valence stream")
    nv = int.from_bytes(raw[4:8], "little")
    nf = int.from_bytes(raw[8:12], "little")
    if not 3 <= nv <= MAX_VERTICES or not 1 <= nf <= MAX_FACES or nv > 3 * nf:
        raise CorruptFileError(f"connectivity: {nv} vertices and {nf} faces are impossible")
    body = np.frombuffer(raw, dtype=np.uint8, offset=12)
    faces = np.zeros((nf, 3), np.int64)
    hole = np.zeros(nv, np.int64)
    val = np.zeros(nv, np.int64)
    status = _valence_decode(body, np.int64(nv), np.int64(nf), np.int64(FOCUS_WINDOW),
                             np.int64(COUNT_LIMIT), faces, hole, val)
    if status == -1:
        raise CorruptFileError("connectivity: the valence stream ends early")
    if status == -3:
        raise CorruptFileError("connectivity: the valence stream is truncated, altered or has "
                               "trailing bytes")
    if status < 0:
        raise CorruptFileError("connectivity: the valence stream is inconsistent")
    keep_v = hole == 0
    keep_f = keep_v[faces].all(axis=1)
    compact = np.cumsum(keep_v) - 1
    out = compact[faces[keep_f]]
    if out.shape[0] == 0:
        raise CorruptFileError("connectivity: no faces once the holes are removed")
    return out, int(keep_v.sum())

