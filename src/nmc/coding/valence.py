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
plain-Python twin (:func:`nmc.kernels_numpy._conquer`) for one-off decodes. One kernel
(:func:`_conquer`) walks the procedure for both: the encoder drives it with the mesh and
writes the decisions, the decoder drives it with the decisions it reads.
"""

from __future__ import annotations

import contextlib

import numpy as np

from nmc.errors import ConfigError, CorruptFileError, GeometryError
from nmc.kernels import backend, current, numba_kernel

__all__ = ["MAGIC", "ValenceError", "decode", "encode"]

MAGIC = b"NMCV"
"""First four bytes of a valence stream (a Draco stream begins with ``DRACO``)."""
PRECISION = 16
"""rANS model precision P of every decision (total 2^16)."""
COUNT_LIMIT = 1024
"""An adaptive model halves its counts when their sum exceeds this."""
FOCUS_WINDOW = 64
"""Border nodes the focus choice looks at after a fan closes (the previous node and the ones
before it). This and :data:`COUNT_LIMIT` are fixed by §12.5; the kernel takes them as
arguments only so that its twin and its tests name them once."""
TWIN_MAX_FACES = 1 << 15
"""Most faces the plain-Python twin decodes under the numpy back end (about 0.6 s); a larger
stream decodes on numba whatever the back end."""
MAX_VERTICES = 1 << 26
"""Most vertices (hole vertices included) a valence stream may have."""
MAX_FACES = 1 << 27
"""Most faces (hole faces included) a valence stream may have."""
FACES_FREE, FACES_PER_BYTE = 1 << 16, 1 << 8
"""A stream of ``n`` bytes after its header holds at most ``FACES_FREE + FACES_PER_BYTE * n``
faces, checked before any allocation (as docs/format.md §8.3 bounds the vertices per byte of
subdivided meshes). Real meshes are far inside it (the scans take 7–10 faces per byte; the most
regular mesh, a subdivided icosahedron, 5,120 faces in 24 bytes); the encoder keeps Draco's
stream for a mesh beyond it."""
WALK_FREE, WALK_PER_FACE = 1 << 16, 64
"""The splits' and merges' walks along the border take at most ``WALK_FREE`` steps plus
``WALK_PER_FACE`` per face emitted so far, so that decoding is linear in the faces (measured:
0.009–0.11 steps per face; the encoder keeps Draco's stream for a mesh beyond it)."""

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


# --- the closed mesh -------------------------------------------------------------------------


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


# --- the conquest, for both directions ------------------------------------------------------


@numba_kernel
def _conquer(encode, faces, tw, hole_in, val_in, data, nv, nf, window, limit, cap, prob, bit,
             order, out_faces, hole, val):  # pragma: no cover - numba
    """The procedure of §12.5, driven by the mesh (``encode``) or by the stream.

    Encoding: ``faces`` (nf, 3) is a closed oriented manifold mesh with twins ``tw`` (3 nf,),
    valences ``val_in`` and hole flags ``hole_in`` (nv,); the decisions go to ``bit``, with
    their probabilities of a 1 (of 2^16) to ``prob`` (``cap`` of them at most), the input
    vertex of each new vertex to ``order`` (nv,) and the emitted faces, in input ids, to
    ``out_faces`` (nf, 3). Decoding: the decisions come from the
    rANS bytes ``data``; ``out_faces`` gets the emitted faces in vertex numbers, ``hole`` and
    ``val`` (nv,) the vertices' flags and valences.

    Returns (decisions, status): status 0 done; -1 the data ends early (decoding) or ``cap``
    decisions were not enough (encoding); -2 an inconsistent stream, or an encoder check that
    failed; -3 the coder's end check fails; -4 the walks of splits and merges go past
    :data:`WALK_PER_FACE` and :data:`WALK_FREE`.
    """
    M = 1 << PRECISION
    # coder state x and byte position; vertices, faces, nodes, stack entries and decisions so
    # far; steps walked by splits and merges
    st = np.zeros(8, np.int64)
    err = np.zeros(1, np.int64)
    c0 = np.ones(N_CONTEXTS, np.int64)
    c1 = np.ones(N_CONTEXTS, np.int64)
    n_data = len(data)
    if not encode:
        if n_data < 4:
            return 0, -1
        st[0] = (np.int64(data[0]) | (np.int64(data[1]) << 8) | (np.int64(data[2]) << 16)
                 | (np.int64(data[3]) << 24))
        st[1] = 4
        if st[0] < (1 << 23) or st[0] >= (1 << 31):
            return 0, -2
    deg = np.zeros(nv, np.int64)
    occ = np.zeros(nv, np.int64)
    seen = np.zeros(nv, np.bool_)
    fdone = np.zeros(nf if encode else 0, np.bool_)
    ncap = 4 * nf + 8
    nvert = np.empty(ncap, np.int64)
    nnext = np.empty(ncap, np.int64)
    nprev = np.empty(ncap, np.int64)
    nhe = np.full(ncap if encode else 0, -1, np.int64)  # border half-edge of each node
    he_node = np.full(3 * nf if encode else 0, -1, np.int64)
    stack = np.empty(ncap, np.int64)
    spos = np.full(ncap if encode else 0, -1, np.int64)

    def model(c):
        """The probability of a 1 under context ``c`` (of 2^16), 1/2 for a bypass bit."""
        if c >= N_CONTEXTS:
            return M >> 1
        return min(max((c1[c] * M) // (c0[c] + c1[c]), 1), M - 1)

    def update(c, b):
        if c < N_CONTEXTS:
            if b:
                c1[c] += 2
            else:
                c0[c] += 2
            if c0[c] + c1[c] > limit:
                c0[c] = (c0[c] + 1) >> 1
                c1[c] = (c1[c] + 1) >> 1

    def decide(c, b):
        """The decision under context ``c``: ``b`` written with its probability (encoding) or
        read (decoding)."""
        p = model(c)
        if encode:
            i = st[6]
            if i < cap:
                prob[i] = p
                bit[i] = b
            st[6] = i + 1
        else:
            x = st[0]
            slot = x & (M - 1)
            if slot >= M - p:
                b = 1
                x = p * (x >> PRECISION) + slot - (M - p)
            else:
                b = 0
                x = (M - p) * (x >> PRECISION) + slot
            while x < (1 << 23):
                if st[1] >= n_data:
                    err[0] = -1
                    return 0
                x = (x << 8) | np.int64(data[st[1]])
                st[1] += 1
            st[0] = x
        update(c, b)
        return b

    def golomb(family, v):
        """An exp-Golomb value: ``v`` written (encoding) or read (decoding)."""
        w = v + 1
        n = 0
        if encode:
            while (w >> (n + 1)) > 0:
                n += 1
        more = True
        k = 0
        while more:
            more = decide(family + min(k, 31), 1 if k < n else 0) == 1
            if more:
                k += 1
                if k > 40:
                    err[0] = -2
                    return 0
        if not encode:
            n = k
            w = 1
        for i in range(n - 1, -1, -1):
            b = decide(BYPASS, (w >> i) & 1)
            if not encode:
                w = (w << 1) | b
        return w - 1

    def create(v):
        """A new vertex: input vertex ``v`` (encoding) or the next number (decoding)."""
        k = st[2]
        if k >= nv:
            err[0] = -2
            return 0
        st[2] += 1
        if encode:
            order[k] = v
        else:
            v = k
        seen[v] = True
        hv = decide(HOLE, 1 if encode and hole_in[v] else 0)
        u = val_in[v] - 3 if encode else 0
        if hv:
            u = golomb(HVAL, u)
        else:
            i = 0
            while i < UNARY and decide(VAL + i, 1 if u > i else 0) == 1:
                i += 1
            if i == UNARY:
                u = UNARY + golomb(VESC, u - UNARY)
            elif not encode:
                u = i
        if not encode:
            hole[v] = hv
            val[v] = u + 3
            if val[v] > 3 * nf:
                err[0] = -2
        return v

    def node(v, he):
        i = st[4]
        st[4] += 1
        nvert[i] = v
        occ[v] += 1
        if encode:
            nhe[i] = he
            he_node[he] = i
        return i

    def sethe(i, he):
        if encode:
            if he_node[nhe[i]] == i:
                he_node[nhe[i]] = -1
            nhe[i] = he
            he_node[he] = i

    def kill(i):
        occ[nvert[i]] -= 1

    def bridge(x, dead, y, he):
        """Remove node ``dead`` from between ``x`` and ``y``, whose border edge becomes ``he``;
        True when ``x`` and ``y`` are left as a loop of two (their edge decoded on both sides),
        which is removed too."""
        kill(dead)
        nnext[x] = y
        nprev[y] = x
        sethe(x, he)
        if nnext[y] == x:
            kill(x)
            kill(y)
            return True
        return False

    def emit(x, y, z):
        k = st[3]
        if k >= nf:
            err[0] = -2
            return
        st[3] += 1
        out_faces[k, 0] = x
        out_faces[k, 1] = y
        out_faces[k, 2] = z
        deg[x] += 1
        deg[y] += 1
        deg[z] += 1
        vx = val_in if encode else val
        if deg[x] > vx[x] or deg[y] > vx[y] or deg[z] > vx[z]:
            err[0] = -2

    def rem(v):
        return (val_in[v] if encode else val[v]) - deg[v]

    seed = 0
    while True:
        if encode:
            while seed < nf and fdone[seed]:
                seed += 1
        if not decide(COMP, 1 if encode and seed < nf else 0):
            break
        if err[0] < 0:
            return st[6], err[0]
        for k in range(3):
            create(faces[seed, k] if encode else 0)
        if err[0] < 0:
            return st[6], err[0]
        if encode:
            v0, v1, v2 = faces[seed, 0], faces[seed, 1], faces[seed, 2]
            fdone[seed] = True
        else:
            v0, v1, v2 = st[2] - 3, st[2] - 2, st[2] - 1
        emit(v0, v1, v2)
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
            if err[0] < 0:
                return st[6], err[0]
            if g < 0:
                if st[5] == 0:
                    break
                st[5] -= 1
                g = stack[st[5]]
                if encode:
                    spos[g] = -1
                continue
            h = nnext[g]
            p = nprev[g]
            a = nvert[g]
            b = nvert[h]
            cm = -1  # the third vertex, known to the encoder
            fo = -1
            he_ac = -1
            he_cb = -1
            if encode:
                t = tw[nhe[g]]
                fo = t // 3
                k = t % 3
                cm = faces[fo, (k + 2) % 3]
                if fdone[fo] or faces[fo, k] != b or faces[fo, (k + 1) % 3] != a:
                    return st[6], -2
                he_ac = 3 * fo + (k + 1) % 3
                he_cb = 3 * fo + (k + 2) % 3
            op = 0  # 1 F, 2 B, 3 N, 4 S, 5 U
            target = -1
            if occ[b] == 1 and rem(b) == 1:
                op = 1
            elif occ[a] == 1 and rem(a) == 1:
                op = 2
            elif decide(NEW, 1 if encode and not seen[cm] else 0):
                op = 3
            else:
                if occ[b] > 1 and decide(ISF, 1 if encode and nvert[nnext[h]] == cm else 0):
                    op = 1
                elif occ[a] > 1 and decide(ISB, 1 if encode and nvert[p] == cm else 0):
                    op = 2
            if encode and op == 0:
                # the node of c whose gap holds face fo: turn around c through undecoded faces
                cur = he_ac
                steps = 0
                while True:
                    t2 = tw[cur]
                    if fdone[t2 // 3]:
                        break
                    cur = 3 * (t2 // 3) + (t2 % 3 + 2) % 3
                    steps += 1
                    if steps > val_in[cm]:
                        return st[6], -2
                target = he_node[t2]
                if target < 0 or nvert[target] != cm:
                    return st[6], -2
            if op == 0:
                split = 1
                off = 0
                back = 0
                if encode:  # in the current loop (split), and where
                    x = nnext[h]
                    split = 0
                    while x != g:
                        off += 1
                        if x == target:
                            split = 1
                            break
                        x = nnext[x]
                    if split:
                        length = off + 1
                        y = target
                        while y != g:
                            length += 1
                            y = nnext[y]
                        back = length - 1 - off
                if st[5] > 0:
                    split = decide(ISS, split)
                elif encode and not split:
                    return st[6], -2
                if split:
                    forward = decide(SDIR, 1 if off <= back else 0)
                    d = golomb(SOFF, (off if forward else back) - 2) + 2
                    if err[0] < 0:
                        return st[6], err[0]
                    st[7] += d
                    if st[7] > WALK_PER_FACE * st[3] + WALK_FREE:
                        return st[6], -4
                    if not encode:
                        x = h if forward else g
                        for _ in range(d):
                            x = nnext[x] if forward else nprev[x]
                            if x == (g if forward else h):
                                return st[6], -2
                        target = x
                    op = 4
                else:
                    j = 0
                    o = 0
                    if encode:
                        y = target
                        while spos[y] < 0:
                            y = nnext[y]
                            if y == target:
                                return st[6], -2
                        j = st[5] - 1 - spos[y]
                        while y != target:
                            y = nnext[y]
                            o += 1
                    j = golomb(ULOOP, j)
                    o = golomb(UOFF, o)
                    if err[0] < 0:
                        return st[6], err[0]
                    st[7] += o
                    if st[7] > WALK_PER_FACE * st[3] + WALK_FREE:
                        return st[6], -4
                    if j >= st[5]:
                        return st[6], -2
                    s = st[5] - 1 - j
                    entry = stack[s]
                    if not encode:
                        x = entry
                        for _ in range(o):
                            x = nnext[x]
                            if x == entry:
                                return st[6], -2
                        target = x
                    for q in range(s, st[5] - 1):
                        stack[q] = stack[q + 1]
                        if encode:
                            spos[stack[q]] = q
                    if encode:
                        spos[entry] = -1
                    st[5] -= 1
                    op = 5
            if err[0] < 0:
                return st[6], err[0]
            c = -1
            if op == 1:
                c = nvert[nnext[h]]
            elif op == 2:
                c = nvert[p]
            elif op == 3:
                c = create(cm)
            else:
                c = nvert[target]
            if c == a or c == b or (encode and c != cm):
                return st[6], -2
            if encode:
                fdone[fo] = True
            emit(b, a, c)
            if op == 3:
                m = node(c, he_cb)
                nnext[g] = m
                nprev[m] = g
                nnext[m] = h
                nprev[h] = m
                sethe(g, he_ac)
            elif op == 1:
                if bridge(g, h, nnext[h], he_ac):
                    g = -1
            elif op == 2:
                if bridge(p, g, h, he_cb):
                    g = -1
                else:  # the focus: fewest faces left among p and the nodes before it
                    best = p
                    bv = rem(nvert[p])
                    y = nprev[p]
                    i = 1
                    while y != p and i < window and bv > 1:
                        r = rem(nvert[y])
                        if r < bv:
                            best = y
                            bv = r
                        y = nprev[y]
                        i += 1
                    g = best
            else:
                t2n = node(c, nhe[target] if encode else -1)
                nnext[t2n] = nnext[target]
                nprev[nnext[target]] = t2n
                nnext[g] = t2n
                nprev[t2n] = g
                sethe(g, he_ac)
                nnext[target] = h
                nprev[h] = target
                sethe(target, he_cb)
                if op == 4:
                    stack[st[5]] = target
                    if encode:
                        spos[target] = st[5]
                    st[5] += 1
    if err[0] < 0:
        return st[6], err[0]
    if st[2] != nv or st[3] != nf:
        return st[6], -2
    for v in range(nv):
        if deg[v] != (val_in[v] if encode else val[v]):
            return st[6], -2
    if encode:
        return st[6], (0 if st[6] <= cap else -1)
    if st[0] != (1 << 23) or st[1] != n_data:
        return st[6], -3
    return st[6], 0


# --- encoder ---------------------------------------------------------------------------------


@numba_kernel
def _rans_bits(bit, prob, n):  # pragma: no cover - numba
    """rANS (§4.5, P = 16) bytes of ``n`` binary decisions, each a 1 with probability
    ``prob / 2^16``."""
    M = np.int64(1) << PRECISION
    out = np.zeros(2 * n + 8, np.uint8)
    pos = out.size
    x = np.int64(1) << 23
    for i in range(n - 1, -1, -1):
        if bit[i]:
            f = np.int64(prob[i])
            start = M - f
        else:
            f = M - prob[i]
            start = 0
        x_max = (np.int64(1) << (31 - PRECISION)) * f
        while x >= x_max:
            pos -= 1
            out[pos] = x & 255
            x >>= 8
        x = (x // f << PRECISION) + x % f + start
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
    if f.min() < 0 or f.max() >= n_vertices:
        raise ConfigError(f"face indices must lie in 0..{n_vertices - 1}")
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
    if (tw < 0).any():
        raise ValenceError("a boundary is left once the holes are closed (non-manifold)")
    with backend("numba"):
        single = bool(_single_fans(f, tw, val))
    if not single:
        raise ValenceError("a vertex has more than one fan (non-manifold)")
    if (val[:nv] < 3).any():
        raise ValenceError("a vertex has fewer than three faces once the holes are closed")
    is_hole = np.zeros(nvt, np.bool_)
    is_hole[nv:] = True
    cap = 8 * (nvt + f.shape[0]) + 64
    nf = f.shape[0]
    with backend("numba"):  # encoder kernels have no numpy twins
        while True:
            prob = np.empty(cap, np.int64)
            bit = np.empty(cap, np.int8)
            order = np.empty(nvt, np.int64)
            ofaces = np.empty((nf, 3), np.int64)
            n, status = _conquer(True, f, tw, is_hole, val, np.zeros(0, np.uint8),
                                 np.int64(nvt), np.int64(nf), np.int64(FOCUS_WINDOW),
                                 np.int64(COUNT_LIMIT), np.int64(cap), prob, bit, order, ofaces,
                                 np.zeros(0, np.int64), np.zeros(0, np.int64))
            if status != -1:
                break
            cap = int(n) + 64
        if status == -4:
            raise ValenceError("the splits and merges of this mesh walk too far along the "
                               "border for a valence stream")
        if status < 0:
            raise ValenceError("the valence encoder's checks failed on this mesh")
        body = _rans_bits(bit, prob, np.int64(n))
    if f.shape[0] > FACES_FREE + FACES_PER_BYTE * len(body):
        raise ValenceError("too many faces for the stream's size (a decoder would refuse it)")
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
    if nf > FACES_FREE + FACES_PER_BYTE * body.size:
        raise CorruptFileError(f"connectivity: {nf} faces in a valence stream of {body.size} "
                               "bytes")
    faces = np.zeros((nf, 3), np.int64)
    hole = np.zeros(nv, np.int64)
    val = np.zeros(nv, np.int64)
    none = np.zeros((0, 3), np.int64)
    large = current() == "numpy" and nf > TWIN_MAX_FACES  # the plain-Python twin: ~20 us a face
    with backend("numba") if large else contextlib.nullcontext():
        _, status = _conquer(False, none, np.zeros(0, np.int64), np.zeros(0, np.bool_),
                             np.zeros(0, np.int64), body, np.int64(nv), np.int64(nf),
                             np.int64(FOCUS_WINDOW), np.int64(COUNT_LIMIT), np.int64(0),
                             np.zeros(0, np.int64), np.zeros(0, np.int8),
                             np.zeros(0, np.int64), faces, hole, val)
    if status == -1:
        raise CorruptFileError("connectivity: the valence stream ends early")
    if status == -3:
        raise CorruptFileError("connectivity: the valence stream is truncated, altered or has "
                               "trailing bytes")
    if status == -4:
        raise CorruptFileError("connectivity: the valence stream's splits and merges walk too "
                               "far along the border")
    if status < 0:
        raise CorruptFileError("connectivity: the valence stream is inconsistent")
    keep_v = hole == 0
    keep_f = keep_v[faces].all(axis=1)
    compact = np.cumsum(keep_v) - 1
    out = compact[faces[keep_f]]
    if out.shape[0] == 0:
        raise CorruptFileError("connectivity: no faces once the holes are removed")
    return out, int(keep_v.sum())

