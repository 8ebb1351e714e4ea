"""numpy twins of the decoder's numba kernels (see :mod:`nmc.kernels`), bit-identical to them.

Each function has the name, arguments and results of the kernel it replaces (in
:mod:`nmc.subdivide`, :mod:`nmc.wavelet`, :mod:`nmc.refine` and :mod:`nmc.coding.rangecoder`);
the rules are docs/format.md §4.4–§4.5 (frequencies, rANS), §5 (subdivision) and §6 (normals,
frames, lifting, the adaptive finest level). Float results are bit-identical because every
sum is taken in the kernel's order:

* sequential accumulations ``acc[j] += w_i`` over ``i`` are :func:`numpy.bincount` with
  weights, which adds in input order starting from 0.0 — with the initial values of ``acc``
  placed first when it does not start at zero (``0.0 + x == x`` except for the sign of a zero,
  which never reaches a decoded position: the displacement sums are taken from 0.0);
* ragged row sums (Loop's even rows) run column rank by column rank, each row from 0.0;
* element-wise expressions are written in the kernel's operation order.

The rANS decoder is a plain Python loop (one table lookup per symbol): about a million symbols
per second, enough for the files this back end is chosen for.
"""

from __future__ import annotations

import bisect

import numpy as np

_RANS_L = 1 << 23


# --- subdivision (nmc.subdivide) ------------------------------------------------------------------


def _edges_kernel(f, n, edges):
    """Sorted unique edges of ``f`` (F, 3) written to ``edges[:E]``; (E or -1, face_edge)."""
    nf = len(f)
    if nf == 0:
        return 0, np.empty((0, 3), dtype=np.int64)
    a = f[:, [1, 2, 0]].ravel()  # slot 3 i + k holds the edge opposite corner k
    b = f[:, [2, 0, 1]].ravel()
    key = np.minimum(a, b) * np.int64(n) + np.maximum(a, b)
    order = np.argsort(key)
    sk = key[order]
    new = np.empty(len(sk), dtype=bool)
    new[0] = True
    np.not_equal(sk[1:], sk[:-1], out=new[1:])
    ids = np.cumsum(new) - 1
    face_edge = np.empty(3 * nf, dtype=np.int64)
    face_edge[order] = ids
    uniq = sk[new]
    ne = len(uniq)
    if ne > len(edges):
        return -1, face_edge.reshape(nf, 3)
    edges[:ne, 0] = uniq // n
    edges[:ne, 1] = uniq % n
    return ne, face_edge.reshape(nf, 3)


def _group_starts(keys, n_groups):
    """Stable order of ``keys`` (K,) in 0..n_groups-1, per-group counts and start offsets."""
    order = np.argsort(keys, kind="stable")
    count = np.bincount(keys, minlength=n_groups)
    start = np.zeros(n_groups + 1, dtype=np.int64)
    np.cumsum(count, out=start[1:])
    return order, count, start


def _slots_kernel(fe, ne, first):
    """First slot (written to ``first``), second slot (-1 unless interior) and interiority."""
    order, count, start = _group_starts(fe, ne)
    first[:] = -1
    used = count > 0
    first[used] = order[start[:-1][used]]
    interior = count == 2
    second = np.full(ne, -1, dtype=np.int64)
    second[interior] = order[start[:-1][interior] + 1]
    return first, second, interior


def _first_slot_kernel(flat, slot):
    """Write the lowest slot holding each vertex (-1 where none) to ``slot``."""
    slot[:] = -1
    if len(flat) == 0:
        return
    order = np.argsort(flat, kind="stable")
    sv = flat[order]
    lead = np.empty(len(sv), dtype=bool)
    lead[0] = True
    np.not_equal(sv[1:], sv[:-1], out=lead[1:])
    slot[sv[lead]] = order[lead]


def _split_kernel(f, n, face_edge):
    """Child faces (4F, 3) of the 1-to-4 split."""
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    mbc, mca, mab = n + face_edge[:, 0], n + face_edge[:, 1], n + face_edge[:, 2]
    out = np.empty((len(f), 4, 3), dtype=np.int64)
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = a, mab, mca
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = mab, b, mbc
    out[:, 2, 0], out[:, 2, 1], out[:, 2, 2] = mca, mbc, c
    out[:, 3, 0], out[:, 3, 1], out[:, 3, 2] = mab, mbc, mca
    return out.reshape(-1, 3)


def _midpoint_kernel(pos, n, edges):
    """Write ``pos[n + e] = 0.5 * (pos[a] + pos[b])`` for every edge ``e = (a, b)``."""
    pos[n:n + len(edges)] = 0.5 * (pos[edges[:, 0]] + pos[edges[:, 1]])


def _ring_kernel(edges, n):
    """CSR one-ring (indptr (n + 1,), indices (2E,)): lower neighbours, then upper ones."""
    rows = np.concatenate([edges[:, 1], edges[:, 0]])
    order, _, indptr = _group_starts(rows, n)
    return indptr, np.concatenate([edges[:, 0], edges[:, 1]])[order]


def _edge_lengths_kernel(v, indptr, indices):
    """``sqrt((dx^2 + dy^2) + dz^2)`` of every CSR edge (K,)."""
    d = v[np.repeat(np.arange(len(indptr) - 1), np.diff(indptr))] - v[indices]
    return np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2])


def _row_sums(cols, ws, v):
    """Row ``i``: ``sum_q ws[i, q] * v[cols[i, q]]`` from 0.0, merging equal adjacent
    columns first (their weights summed in order); ``cols`` (R, m) ascending per row."""
    s = np.zeros((len(cols), 3))
    cur_c, cur_w = cols[:, 0].copy(), ws[:, 0].copy()
    for q in range(1, cols.shape[1]):
        same = cols[:, q] == cur_c
        cur_w[same] = cur_w[same] + ws[same, q]
        emit = ~same
        s[emit] = s[emit] + cur_w[emit, None] * v[cur_c[emit]]
        cur_c[emit], cur_w[emit] = cols[emit, q], ws[emit, q]
    s += cur_w[:, None] * v[cur_c]
    return s


def _loop_kernel(corners, n, edges, first, second, interior, v, build):
    """One level of Loop's rules on ``v`` (n, 3): positions (n + E, 3) (``build`` unsupported)."""
    if build:
        raise NotImplementedError("the numpy back end builds no Loop matrices")
    ne = len(edges)
    lo, hi = edges[:, 0], edges[:, 1]
    valence = np.bincount(lo, minlength=n) + np.bincount(hi, minlength=n)
    fixed = np.zeros(n, dtype=bool)
    fixed[lo[~interior]] = True
    fixed[hi[~interior]] = True
    k = valence.astype(np.float64)
    beta = np.where(valence == 3, 3.0 / 16.0, 3.0 / (8.0 * np.maximum(k, 1.0)))
    beta[fixed | (valence == 0)] = 0.0
    out = np.empty((n + ne, 3))
    # even rows: the neighbours other than the vertex itself, ascending, weight beta; the
    # vertex with 1 - k beta, plus beta for each of the two listings of a self edge (i, i)
    loop_edge = lo == hi
    self_w = 1.0 - k * beta
    looped = np.zeros(n, dtype=bool)
    looped[lo[loop_edge]] = True
    self_w[looped] = (self_w[looped] + beta[looped]) + beta[looped]
    plain = ~loop_edge
    rows = np.concatenate([lo[plain], hi[plain], np.arange(n)])
    cols = np.concatenate([hi[plain], lo[plain], np.arange(n)])
    w = np.concatenate([beta[lo[plain]], beta[hi[plain]], self_w])
    order = np.lexsort((cols, rows))
    rows, cols, w = rows[order], cols[order], w[order]
    start = np.searchsorted(rows, np.arange(n + 1))
    length = np.diff(start)
    acc = np.zeros((n, 3))
    for rank in range(int(length.max()) if n else 0):
        act = np.flatnonzero(length > rank)
        p = start[act] + rank
        acc[act] = acc[act] + w[p, None] * v[cols[p]]
    out[:n] = acc
    # odd rows: midpoint of a boundary edge, 3/8 (a + b) + 1/8 (c + d) of an interior one
    bnd = np.flatnonzero(~interior)
    out[n + bnd] = _row_sums(edges[bnd], np.full((len(bnd), 2), 0.5), v)
    inn = np.flatnonzero(interior)
    c4 = np.stack([lo[inn], hi[inn], corners[first[inn]], corners[second[inn]]], axis=1)
    w4 = np.tile(np.array([0.375, 0.375, 0.125, 0.125]), (len(inn), 1))
    srt = np.argsort(c4, axis=1, kind="stable")
    c4 = np.take_along_axis(c4, srt, axis=1)
    w4 = np.take_along_axis(w4, srt, axis=1)
    out[n + inn] = _row_sums(c4, w4, v)
    empty = np.empty(0)
    return out, empty, np.empty(0, dtype=np.int64), np.zeros(0, dtype=np.int64)


# --- wavelet displacements (nmc.wavelet) ----------------------------------------------------------


def _normals_kernel(v, f):
    """Unit vertex normals (N, 3): cross products added corner 0, 1, 2 in turn, faces in order."""
    x = v[f[:, 1]] - v[f[:, 0]]
    y = v[f[:, 2]] - v[f[:, 0]]
    cross = (x[:, 1] * y[:, 2] - x[:, 2] * y[:, 1], x[:, 2] * y[:, 0] - x[:, 0] * y[:, 2],
             x[:, 0] * y[:, 1] - x[:, 1] * y[:, 0])
    idx = f.T.ravel()  # corner-major, as the kernel's passes
    acc = np.empty((len(v), 3))
    for j in range(3):
        acc[:, j] = np.bincount(idx, weights=np.tile(cross[j], 3), minlength=len(v))
    length = np.sqrt((acc[:, 0] * acc[:, 0] + acc[:, 1] * acc[:, 1]) + acc[:, 2] * acc[:, 2])
    pos = length > 0
    acc[pos] = acc[pos] / length[pos, None]
    rest = ~pos
    acc[rest] = 0.0
    acc[rest & (length == 0), 2] = 1.0  # zero length gives +z; NaN gives 0
    return acc


def _frames_kernel(n):
    """Frames (N, 3, 3): normal, tangent from the least-aligned axis, bitangent."""
    m = len(n)
    mag = np.abs(n)
    axis = np.zeros(m, dtype=np.int64)
    best = mag[:, 0].copy()
    done = np.isnan(best)
    for k in (1, 2):
        x = mag[:, k]
        take = ~done & (np.isnan(x) | (x < best))
        axis[take], best[take] = k, x[take]
        done |= take & np.isnan(x)
    dot = n[np.arange(m), axis]
    t = np.empty((m, 3))
    for j in range(3):
        t[:, j] = np.where(axis == j, 1.0, 0.0) - dot * n[:, j]
    length = np.sqrt((t[:, 0] * t[:, 0] + t[:, 1] * t[:, 1]) + t[:, 2] * t[:, 2])
    t /= length[:, None]
    out = np.empty((m, 3, 3))
    out[:, 0] = n
    out[:, 1] = t
    out[:, 2, 0] = n[:, 1] * t[:, 2] - n[:, 2] * t[:, 1]
    out[:, 2, 1] = n[:, 2] * t[:, 0] - n[:, 0] * t[:, 2]
    out[:, 2, 2] = n[:, 0] * t[:, 1] - n[:, 1] * t[:, 0]
    return out


def _accumulate(d, c, idx, values):
    """``d[idx[i], c] += values[i]`` in order of ``i`` (bincount, initial values first)."""
    n = len(d)
    both = np.concatenate([np.arange(n), idx])
    d[:, c] = np.bincount(both, weights=np.concatenate([d[:, c], values]), minlength=n)


def _lift_kernel(d, parents, sizes, predict, update, inverse):
    """In-place lifting of ``d`` (N, C) over the levels ``sizes`` with ``parents``."""
    n0, nlev = sizes[0], len(sizes) - 1
    for step in range(nlev):
        lev = step if inverse else nlev - 1 - step
        lo, hi = sizes[lev], sizes[lev + 1]
        par = parents[lo - n0:hi - n0]
        for c in range(d.shape[1]):
            if inverse and update != 0.0:
                both = np.concatenate([par[:, 0], par[:, 1]])
                _accumulate(d, c, both, np.tile(-update * d[lo:hi, c], 2))
            pred = predict * (d[par[:, 0], c] + d[par[:, 1], c])
            d[lo:hi, c] = d[lo:hi, c] + pred if inverse else d[lo:hi, c] - pred
            if not inverse and update != 0.0:
                both = np.concatenate([par[:, 0], par[:, 1]])
                _accumulate(d, c, both, np.tile(update * d[lo:hi, c], 2))


def _geometric_weights(ratio, n):
    """Integer weights ``g_1 = 65536``, ``g_{m+1} = (g_m * ratio) >> 16`` (n,)."""
    g = np.zeros(n, np.int64)
    acc, r = 65536, int(ratio)
    for m in range(n):
        if acc == 0:
            break
        g[m] = acc
        acc = (acc * r) >> 16
    return g


# --- range coder (nmc.coding.rangecoder) ----------------------------------------------------------


def _quantize(counts, total):
    """The frequency rule of docs/format.md §4.4 (counts (K,) int64, total)."""
    c = counts.astype(np.int64)
    k = c.size
    s = int(c.sum())
    if s == 0:
        c[:] = 1
        s = k
    prod = c * np.int64(total - k)
    f = 1 + prod // s
    d = int(total) - int(f.sum())
    if d > 0:
        order = np.argsort(-(prod % s), kind="stable")
        f[order[:d]] += 1
    return f


def _dec_chunk(x, data, pos, n, freq, cum, prec):
    """Decode ``n`` symbols; (symbols int32, x, pos, status) with status -1 when data ends."""
    prec, n = int(prec), int(n)
    mask = (1 << prec) - 1
    f, c = freq.tolist(), cum.tolist()
    if 8 * n >= mask:  # a slot -> symbol table pays for itself
        symbol = np.repeat(np.arange(len(freq), dtype=np.int32), freq).tolist().__getitem__
    else:
        def symbol(slot, _c=c, _bisect=bisect.bisect_right):
            return _bisect(_c, slot) - 1
    buf = data.tobytes() if isinstance(data, np.ndarray) else bytes(data)
    x, pos = int(x), int(pos)
    out = [0] * n
    i = 0
    try:
        for i in range(n):
            slot = x & mask
            s = symbol(slot)
            out[i] = s
            x = f[s] * (x >> prec) + slot - c[s]
            while x < _RANS_L:
                x = (x << 8) | buf[pos]  # IndexError: the data ends
                pos += 1
    except IndexError:
        return np.array(out, dtype=np.int32), np.int64(x), pos, -1
    return np.array(out, dtype=np.int32), np.int64(x), pos, 0


# --- the predictive mesh coder (nmc.meshcoder; a PREDICTIVE base mesh, format §3.7) -----------
#
# Sequential by nature (each vertex is predicted from decoded ones), so these are plain Python
# loops over lists: about 10 µs per vertex, for base meshes of a few thousand vertices. The
# float operations are those of the kernel, in its order (Python floats are binary64 and
# math.sqrt is correctly rounded, as numpy's).


def _traverse(faces, nv, key, srt):
    """Twin of :func:`nmc.meshcoder._traverse`: the same steps (§12.2)."""
    nf = int(faces.shape[0])
    nv = int(nv)
    sk = key[srt]
    new = np.ones(len(sk), dtype=bool)
    new[1:] = sk[1:] != sk[:-1]
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], len(sk))
    group = np.cumsum(new) - 1
    pos = np.empty(len(sk), np.int64)
    pos[srt] = np.arange(len(sk))
    gs = starts[group][pos].tolist()  # per slot: its group's range in srt
    ge = ends[group][pos].tolist()
    nb = (srt // 3).tolist()
    fl = faces.tolist()
    seen = [False] * nf
    done = [False] * nv
    parent = [-1] * nf
    order, kind, ra, rb, ro = [], [], [], [], []
    last = -1
    for seed in range(nf):
        if seen[seed]:
            continue
        seen[seed] = True
        queue = [seed]
        head = 0
        while head < len(queue):
            f = queue[head]
            head += 1
            face = fl[f]
            for k in range(3):
                v = face[k]
                if done[v]:
                    continue
                a = face[(k + 1) % 3]
                b = face[(k + 2) % 3]
                g = parent[f]
                o = -1
                if done[a] and done[b] and a != b and g >= 0:
                    has_a = has_b = False
                    for w in fl[g]:
                        if w == a:
                            has_a = True
                        elif w == b:
                            has_b = True
                        elif o < 0:
                            o = w
                    if not (has_a and has_b):
                        o = -1
                order.append(v)
                if o >= 0:
                    kind.append(1)
                    ra.append(a)
                    rb.append(b)
                    ro.append(o)
                else:
                    kind.append(0)
                    ra.append(a if done[a] else (b if done[b] else last))
                    rb.append(-1)
                    ro.append(-1)
                done[v] = True
                last = v
            for k in range(3):
                p = 3 * f + k
                for i in range(gs[p], ge[p]):
                    g2 = nb[i]
                    if not seen[g2]:
                        seen[g2] = True
                        parent[g2] = f
                        queue.append(g2)
    for v in range(nv):
        if not done[v]:
            order.append(v)
            kind.append(0)
            ra.append(last)
            rb.append(-1)
            ro.append(-1)
            done[v] = True
            last = v
    return (np.array(order, np.int64), np.array(kind, np.int8), np.array(ra, np.int64),
            np.array(rb, np.int64), np.array(ro, np.int64))


def _code(order, kind, ra, rb, ro, target, q, encode, h, ht, predictor, frame, faces, vf_ptr,
          vf_idx, step_of, normal, min_cos, deadzone):
    """Twin of :func:`nmc.meshcoder._code` (§12.3), writing ``q`` when ``encode``."""
    from math import floor, sqrt

    nv = len(order)
    P = [[0.0, 0.0, 0.0] for _ in range(nv)]
    fl = faces.tolist()
    vp = vf_ptr.tolist()
    vi = vf_idx.tolist()
    so = step_of.tolist()
    tg = target.tolist() if encode else None
    nl = normal.tolist() if encode and min_cos > 0.0 else None
    min_cos, deadzone = float(min_cos), float(deadzone)
    ql = q.tolist()
    order_l, kind_l = order.tolist(), kind.tolist()
    ra_l, rb_l, ro_l = ra.tolist(), rb.tolist(), ro.tolist()
    h, ht = float(h), float(ht)
    predictor, frame = int(predictor), int(frame)
    for i in range(nv):
        v = order_l[i]
        ax = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        st = [h, h, h]
        if kind_l[i] == 1:
            a, b, o = ra_l[i], rb_l[i], ro_l[i]
            A, B, O = P[a], P[b], P[o]
            if predictor == 1:
                pred = [(A[c] + B[c]) * 0.5 for c in range(3)]
            else:
                pred = [(A[c] + B[c]) - O[c] for c in range(3)]
            if predictor == 2:
                acc = [0.0, 0.0, 0.0]
                n_par = 0
                for j in range(vp[v], vp[v + 1]):
                    f = vi[j]
                    face = fl[f]
                    if face[0] == v:
                        x, y = face[1], face[2]
                    elif face[1] == v:
                        x, y = face[2], face[0]
                    else:
                        x, y = face[0], face[1]
                    if x == v or y == v or x == y or so[x] >= i or so[y] >= i:
                        continue
                    w = -1
                    for jj in range(vp[x], vp[x + 1]):
                        g = vi[jj]
                        gf = fl[g]
                        if g == f or (gf[0] != y and gf[1] != y and gf[2] != y):
                            continue
                        for z in gf:
                            if z != x and z != y and z != v and so[z] < i:
                                w = z
                                break
                        if w >= 0:
                            break
                    if w < 0:
                        continue
                    X, Y, W = P[x], P[y], P[w]
                    for c in range(3):
                        acc[c] += (X[c] + Y[c]) - W[c]
                    n_par += 1
                if n_par > 0:
                    pred = [acc[c] / float(n_par) for c in range(3)]
            if frame != 1:
                st[1] = ht
                st[2] = ht
                e0, e1, e2 = B[0] - A[0], B[1] - A[1], B[2] - A[2]
                nrm = [(B[(c + 1) % 3] - A[(c + 1) % 3]) * (O[(c + 2) % 3] - A[(c + 2) % 3])
                       - (B[(c + 2) % 3] - A[(c + 2) % 3]) * (O[(c + 1) % 3] - A[(c + 1) % 3])
                       for c in range(3)]
                if frame == 2:
                    fan = [0.0, 0.0, 0.0]
                    for side in range(2):
                        w = a if side == 0 else b
                        for j in range(vp[w], vp[w + 1]):
                            x, y, z = fl[vi[j]]
                            if side == 1 and (x == a or y == a or z == a):
                                continue
                            if so[x] >= i or so[y] >= i or so[z] >= i:
                                continue
                            X, Y, Z = P[x], P[y], P[z]
                            for c in range(3):
                                c1 = (c + 1) % 3
                                c2 = (c + 2) % 3
                                fan[c] += ((Y[c1] - X[c1]) * (Z[c2] - X[c2])
                                           - (Y[c2] - X[c2]) * (Z[c1] - X[c1]))
                    if (fan[0] * fan[0] + fan[1] * fan[1]) + fan[2] * fan[2] > 0.0:
                        nrm = fan
                nn = (nrm[0] * nrm[0] + nrm[1] * nrm[1]) + nrm[2] * nrm[2]
                if nn > 0.0:
                    ln = sqrt(nn)
                    m0, m1, m2 = nrm[0] / ln, nrm[1] / ln, nrm[2] / ln
                    ed = (e0 * m0 + e1 * m1) + e2 * m2
                    g0, g1, g2 = e0 - ed * m0, e1 - ed * m1, e2 - ed * m2
                    gg = (g0 * g0 + g1 * g1) + g2 * g2
                    if gg > 0.0:
                        lg = sqrt(gg)
                        t0, t1, t2 = g0 / lg, g1 / lg, g2 / lg
                        ax = [[m0, m1, m2], [t0, t1, t2],
                              [m1 * t2 - m2 * t1, m2 * t0 - m0 * t2, m0 * t1 - m1 * t0]]
        else:
            a = ra_l[i]
            pred = list(P[a]) if a >= 0 else [0.0, 0.0, 0.0]
        qi = ql[i]
        if encode:
            T = tg[v]
            r0, r1, r2 = T[0] - pred[0], T[1] - pred[1], T[2] - pred[2]
            for k in range(3):
                comp = (r0 * ax[k][0] + r1 * ax[k][1]) + r2 * ax[k][2]
                if deadzone > 0.0 and k > 0 and kind_l[i] == 1 and frame != 1:
                    u = max(floor(abs(comp) / st[k] + (0.5 - deadzone)), 0)
                    qi[k] = u if comp >= 0.0 else -u
                else:
                    qi[k] = int(floor(comp / st[k] + 0.5))
            if min_cos > 0.0 and kind_l[i] == 1 and frame != 1:
                n0, n1, n2 = nl[v]
                den = (ax[0][0] * n0 + ax[0][1] * n1) + ax[0][2] * n2
                if abs(den) >= min_cos:
                    u1, u2 = float(qi[1]) * st[1], float(qi[2]) * st[2]
                    d0 = r0 - (u1 * ax[1][0] + u2 * ax[2][0])
                    d1 = r1 - (u1 * ax[1][1] + u2 * ax[2][1])
                    d2 = r2 - (u1 * ax[1][2] + u2 * ax[2][2])
                    num = (d0 * n0 + d1 * n1) + d2 * n2
                    qi[0] = int(floor(num / (den * st[0]) + 0.5))
        s0, s1, s2 = float(qi[0]) * st[0], float(qi[1]) * st[1], float(qi[2]) * st[2]
        P[v] = [((pred[c] + s0 * ax[0][c]) + s1 * ax[1][c]) + s2 * ax[2][c] for c in range(3)]
    if encode:
        q[:] = np.array(ql, dtype=np.int64).reshape(q.shape)
    return np.array(P, dtype=np.float64).reshape(nv, 3)


# --- adaptive finest level (nmc.refine) -----------------------------------------------------------


def _refine_kernel(p, faces, parents, lo, hi, v0, threshold, table, count):
    """:func:`nmc.refine._refine_kernel`: the keep test and the face table, vectorized."""
    from nmc.refine import chord_deviation, refined_faces

    keep = np.ones(hi, dtype=bool)
    keep[lo:] = chord_deviation(p, parents, lo, hi, v0) > threshold
    index = np.cumsum(keep, dtype=np.int64) - 1
    return keep, index[refined_faces(faces, keep)]


# --- valence connectivity (nmc.coding.valence) ------------------------------------------------


def _conquer(encode, faces, tw, hole_in, val_in, data, nv, nf, window, limit, cap, prob, bit,
             order, out_faces, hole, val):
    """Twin of :func:`nmc.coding.valence._conquer` (§12.5), for decoding: the kernel's own
    source run as plain Python, the stream as a list of ints."""
    from nmc.coding.valence import _conquer as kernel

    return kernel.py_func(bool(encode), faces, tw, hole_in, val_in, np.asarray(data).tolist(),
                          int(nv), int(nf), int(window), int(limit), int(cap), prob, bit, order,
                          out_faces, hole, val)
