"""A second decoder of ``.nmc`` files, written from docs/format.md alone (no import of nmc).

It checks that the specification is complete: ``tests/test_golden.py`` decodes the golden files
with it and compares with the reference decoder's frozen output. Plain Python integers for the
bitstreams (§1–§4), numpy for the geometry (§5–§7) in the order the text prescribes. Format 1.2
codings only (RANGE32 and the progressive rANS coefficient stream, also from a prefix; HUFFMAN;
raw and Draco base meshes); seam closing (§8.2) is not implemented.
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np

L_STATE = 1 << 23


class SpecError(ValueError):
    """The data violates a rule of the specification."""


def need(cond: bool, what: str) -> None:
    if not cond:
        raise SpecError(what)


class Reader:
    def __init__(self, data: bytes, pos: int = 0, end: int | None = None) -> None:
        self.d, self.p, self.end = data, pos, len(data) if end is None else end

    def take(self, n: int) -> bytes:
        need(self.p + n <= self.end, "data ends early")
        b = self.d[self.p:self.p + n]
        self.p += n
        return b

    def u(self, fmt: str):
        return struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))[0]

    def varint(self) -> int:
        v = 0
        for i in range(10):
            b = self.u("B")
            v |= (b & 0x7F) << (7 * i)
            if b < 0x80:
                return v
        raise SpecError("varint longer than 10 bytes")

    def svarint(self) -> int:
        z = self.varint()
        return z >> 1 if z % 2 == 0 else -((z + 1) >> 1)

    def blob(self) -> bytes:
        return self.take(self.varint())


# --- §2 container ------------------------------------------------------------------------------


def parse_file(data: bytes, partial: bool = False):
    """§2 (and the section loop of §8.1's DecodePartial with ``partial``).

    Returns (version, header, complete sections, truncated section (id, bytes) or None); without
    ``partial`` the last is always None.
    """
    need(data[:4] == b"NMC\x00", "magic")
    _, major, minor, flags, hsize, nsec, hcrc = struct.unpack_from("<4sBBHIHI", data)
    need(major == 1 and flags == 0, "version/flags")
    block = data[18:18 + hsize]
    need(len(block) == hsize, "truncated header")
    need(zlib.crc32(block, zlib.crc32(data[:14])) == hcrc, "header CRC")
    r = Reader(block)
    h = {}
    (h["codec"], h["s"], h["Q"], h["l"], h["k"], h["g"], h["act"], h["wbits"], cx, cy, cz,
     h["scale"], h["bmc"], h["bmb"]) = struct.unpack("<BBBHHHBB3ddBB", r.take(45))
    h["center"] = (cx, cy, cz)
    extra = {}
    for _ in range(r.varint()):
        key = r.blob().decode()
        t = r.u("B")
        extra[key] = {0: r.svarint, 1: lambda: r.u("d"), 2: lambda: r.blob().decode(),
                      3: r.blob}[t]()
    need(r.p == len(block), "header trailing bytes")
    h["extra"] = extra
    pos, sections = 18 + hsize, {}
    for _ in range(nsec):
        if partial and pos + 10 > len(data):
            return (major, minor), h, sections, (None, b"")
        sid, size, crc = struct.unpack_from("<HII", data, pos)
        payload = data[pos + 10:pos + 10 + size]
        if partial and len(payload) < size:
            return (major, minor), h, sections, (sid, payload)
        need(len(payload) == size, "truncated")
        need(zlib.crc32(payload, zlib.crc32(data[pos:pos + 6])) == crc, "section CRC")
        sections[sid] = payload
        pos += 10 + size
    need(pos == len(data), "trailing bytes")
    return (major, minor), h, sections, None


# --- §4 entropy streams ------------------------------------------------------------------------


def frequencies(counts: list[int], total: int) -> list[int]:
    """§4.4."""
    k = len(counts)
    s = sum(counts)
    if s == 0:
        counts, s = [1] * k, k
    f = [1 + c * (total - k) // s for c in counts]
    d = total - sum(f)
    need(0 <= d < k, "frequency rule")
    for i in sorted(range(k), key=lambda i: (-(counts[i] * (total - k) % s), i))[:d]:
        f[i] += 1
    return f


class RansDecoder:
    """§4.5."""

    def __init__(self, data: bytes) -> None:
        need(len(data) >= 4, "rANS stream too short")
        self.d, self.x, self.p = data, int.from_bytes(data[:4], "little"), 4
        need(L_STATE <= self.x < 1 << 31, "initial state")

    def decode(self, n: int, freq: list[int], prec: int) -> list[int]:
        starts = [0]
        for f in freq:
            starts.append(starts[-1] + f)
        need(starts[-1] == 1 << prec, "model total")
        out = []
        x = self.x
        for _ in range(n):
            slot = x % (1 << prec)
            lo, hi = 0, len(freq)
            while hi - lo > 1:
                mid = (lo + hi) // 2
                lo, hi = (mid, hi) if starts[mid] <= slot else (lo, mid)
            out.append(lo)
            x = freq[lo] * (x >> prec) + slot - starts[lo]
            while x < L_STATE:
                need(self.p < len(self.d), "data ends")
                x = x * 256 + self.d[self.p]
                self.p += 1
        self.x = x
        return out

    def finish(self) -> None:
        need(self.x == L_STATE and self.p == len(self.d), "rANS end condition")


def encode(chunks: list[tuple[list[int], list[int], int]]) -> bytes:
    """§4.5, the encoder: chunks of (symbols, frequencies, P) in stream order."""
    x, out = L_STATE, []
    for syms, freq, p in reversed(chunks):
        starts = [sum(freq[:i]) for i in range(len(freq))]
        for s in reversed(syms):
            f = freq[s]
            while x >= (1 << (31 - p)) * f:
                out.append(x & 255)
                x >>= 8
            x = ((x // f) << p) + x % f + starts[s]
    out += [(x >> 24) & 255, (x >> 16) & 255, (x >> 8) & 255, x & 255]
    return bytes(reversed(out))


class BitReader:
    def __init__(self, data: bytes) -> None:
        self.d, self.bit = data, 0

    def read(self) -> int:
        need(self.bit < 8 * len(self.d), "bits end")
        b = (self.d[self.bit >> 3] >> (7 - (self.bit & 7))) & 1
        self.bit += 1
        return b


def _table(r: Reader, e: int, coder: int) -> list[int]:
    if coder == 1:  # nibbles
        b = r.take((e + 1) // 2)
        return [(b[i // 2] >> (4 * (i % 2))) & 15 for i in range(e)]
    k = r.u("B")
    bits = BitReader(r.take(r.varint()))
    out = []
    for _ in range(e):
        z = 0
        while bits.read() == 0:
            z += 1
        u = 1
        for _ in range(z + k):
            u = 2 * u + bits.read()
        out.append(u - (1 << k))
    return out


def decode_entropy_stream(data: bytes) -> list[int]:
    """§4: HUFFMAN and RANGE32 streams."""
    r = Reader(data)
    coder, n = r.u("B"), r.varint()
    need(coder in (1, 3), "coder")
    if n == 0:
        return []
    mode = r.u("B")
    if mode == 0:
        lo, e = r.svarint(), r.varint()
        ent = _table(r, e, coder)
        values = [lo + i for i in range(e) if ent[i]]
        ent = [x for x in ent if x]
    else:
        k = r.varint()
        values = [r.svarint()]
        for _ in range(k - 1):
            values.append(values[-1] + r.varint() + 1)
        ent = _table(r, k, coder)
    rest = data[r.p:]
    if len(values) == 1:
        need(ent == [1] and not rest, "single symbol")
        return values * n
    if coder == 3:
        prec = 16 if len(values) <= 1 << 15 else 18
        dec = RansDecoder(rest)
        idx = dec.decode(n, frequencies(ent, 1 << prec), prec)
        dec.finish()
        return [values[i] for i in idx]
    # canonical Huffman, §4.2
    order = sorted(range(len(values)), key=lambda i: (ent[i], values[i]))
    codes, code, prev = {}, 0, ent[order[0]]
    for j, i in enumerate(order):
        if j:
            code = (code + 1) << (ent[i] - prev)
        codes[(ent[i], code)] = values[i]
        prev = ent[i]
    bits, out = BitReader(rest), []
    for _ in range(n):
        c = ln = 0
        while (ln, c) not in codes:
            c, ln = 2 * c + bits.read(), ln + 1
            need(ln <= 15, "no such code")
        out.append(codes[(ln, c)])
    need((bits.bit + 7) // 8 == len(rest), "Huffman trailing bytes")
    return out


# --- §3.1/3.2 base mesh, §5 subdivision --------------------------------------------------------


def base_mesh(payload: bytes, coding: int) -> tuple[np.ndarray, np.ndarray]:
    if coding == 1:
        import DracoPy

        m = DracoPy.decode(payload)
        return np.asarray(m.points, np.float64), np.asarray(m.faces, np.int64).reshape(-1, 3)
    nv, nf = struct.unpack_from("<II", payload)
    need(coding == 2 and len(payload) == 8 + 12 * nv + 12 * nf, "raw layout")
    v = np.frombuffer(payload, "<f4", 3 * nv, 8).astype(np.float64).reshape(-1, 3)
    f = np.frombuffer(payload, "<u4", 3 * nf, 8 + 12 * nv).astype(np.int64).reshape(-1, 3)
    return v, f


def subdivide(v: np.ndarray, f: np.ndarray, s: int, loop: bool):
    """§5: positions, faces, level sizes and parents of every new vertex."""
    sizes, parents = [len(v)], []
    for _ in range(s):
        n = len(v)
        slot_keys = []  # slot 3 face + corner -> key of the edge opposite that corner
        for a, b, c in f.tolist():
            for x, y in ((b, c), (c, a), (a, b)):
                slot_keys.append((min(x, y), max(x, y)))
        keys = sorted(set(slot_keys))
        index = {k: i for i, k in enumerate(keys)}
        slots: dict[tuple[int, int], list[int]] = {k: [] for k in keys}
        for sl, k in enumerate(slot_keys):
            slots[k].append(sl)
        corners = f.ravel().tolist()
        rows: list[list[tuple[int, float]]] = []
        if loop:
            interior = {k: len(slots[k]) == 2 for k in keys}
            fixed = [False] * n
            nbrs: list[list[int]] = [[] for _ in range(n)]
            for (a, b) in keys:
                nbrs[a].append(b)
                nbrs[b].append(a)
                if not interior[(a, b)]:
                    fixed[a] = fixed[b] = True
            for i in range(n):
                kk = len(nbrs[i])
                beta = 0.0 if fixed[i] or kk == 0 else (0.1875 if kk == 3 else 3.0 / (8.0 * kk))
                rows.append(sorted([(i, 1.0 - kk * beta)] + [(j, beta) for j in nbrs[i]]))
            for (a, b) in keys:
                if interior[(a, b)]:
                    c, d = (corners[sl] for sl in sorted(slots[(a, b)])[:2])
                    ent: dict[int, float] = {}
                    for j, w in ((a, 0.375), (b, 0.375), (c, 0.125), (d, 0.125)):
                        ent[j] = ent.get(j, 0.0) + w
                    rows.append(sorted(ent.items()))
                else:
                    rows.append([(a, 0.5), (b, 0.5)])
            nv = np.zeros((n + len(keys), 3))
            for r_i, row in enumerate(rows):
                acc = np.zeros(3)
                for j, w in row:
                    acc = acc + w * v[j]
                nv[r_i] = acc
        else:
            ab = np.array(keys)
            nv = np.vstack([v, 0.5 * (v[ab[:, 0]] + v[ab[:, 1]])])
        parents += keys
        m = np.array([[n + index[slot_keys[3 * fi + c]] for c in range(3)]
                      for fi in range(len(f))])
        a, b, c = f.T
        mbc, mca, mab = m.T
        f = np.stack([np.stack([a, mab, mca], 1), np.stack([mab, b, mbc], 1),
                      np.stack([mca, mbc, c], 1), np.stack([mab, mbc, mca], 1)], 1).reshape(-1, 3)
        v = nv
        sizes.append(len(v))
    return v, f, sizes, np.array(parents, dtype=np.int64).reshape(-1, 2)


# --- §6 wavelet --------------------------------------------------------------------------------


def _norm(x: np.ndarray) -> np.ndarray:
    return np.sqrt((x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1]) + x[:, 2] * x[:, 2])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], 1)


def basis(p: np.ndarray, faces: np.ndarray, frame: int) -> np.ndarray:
    if frame == 2:
        return np.broadcast_to(np.eye(3), (len(p), 3, 3))
    fn = _cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    n = np.zeros_like(p)
    for k in range(3):
        for fi in range(len(faces)):
            n[faces[fi, k]] += fn[fi]
    ln = _norm(n)
    nrm = np.where(ln[:, None] > 0, n / np.where(ln > 0, ln, 1.0)[:, None], [0.0, 0.0, 1.0])
    if frame == 0:
        return nrm[:, None, :]
    axis = np.argmin(np.abs(nrm), axis=1)
    e = np.eye(3)[axis]
    t = e - nrm[np.arange(len(p)), axis][:, None] * nrm
    t = t / _norm(t)[:, None]
    return np.stack([nrm, t, _cross(nrm, t)], 1)


def magnitude_model(p0: int, ratio: int, max_mag: int) -> list[int]:
    """§3.5, format 1.2: frequencies of the magnitudes 0 … max_mag (total 2^16)."""
    k, t = max_mag + 1, 65536
    f0 = 1 + p0 * (t - k) // 65536
    g = [65536]
    for _ in range(max_mag - 1):
        g.append(g[-1] * ratio // 65536)
    return [f0, *frequencies(g, t - f0)]


def wavelet_coefficients(h: dict, payload: bytes, sizes) -> tuple[np.ndarray, int]:
    """§3.5, format 1.2: q (N, C) with the missing levels 0, and the last complete level T."""
    comps = 1 if h["extra"]["w.frame"] == 0 else 3
    s = len(sizes) - 1
    q = np.zeros((sizes[-1], comps), dtype=np.int64)
    need(len(payload) >= 8 * (s + 1), "level table")
    table = [struct.unpack_from("<II", payload, 8 * lev) for lev in range(s + 1)]
    bounds, o, top = [0, *sizes], 8 * (s + 1), -1
    for lev, (size, crc) in enumerate(table):
        seg = payload[o:o + size]
        if len(seg) < size:
            return q, top
        need(zlib.crc32(seg) == crc, f"CRC of level {lev}")
        need(len(seg) >= 7 * comps, "context headers")
        dec = RansDecoder(seg[7 * comps:])
        n = bounds[lev + 1] - bounds[lev]
        for c in range(comps):
            flags, p0, ratio, mx = struct.unpack_from("<BHHH", seg, 7 * c)
            if flags & 1:
                continue
            need(1 <= mx, "max magnitude")
            mag = dec.decode(n, magnitude_model(p0, ratio, mx), 16)
            signs = iter(dec.decode(sum(1 for m in mag if m), [32768, 32768], 16))
            q[bounds[lev]:bounds[lev + 1], c] = [-m if m and next(signs) else m for m in mag]
        dec.finish()
        o, top = o + size, lev
    need(o == len(payload), "DISPLACEMENTS trailing bytes")
    return q, top


def wavelet(h: dict, q: np.ndarray, p: np.ndarray, faces, sizes, parents) -> np.ndarray:
    """§6: displacements of every vertex from the coefficients ``q`` (N, C)."""
    x = h["extra"]
    comps = q.shape[1]
    s = len(sizes) - 1
    step = np.array([[(x["w.step"] * math.pow(x["w.lf"], lev))
                      * (x["w.tf"] if (x["w.frame"] == 1 and c >= 1) else 1.0)
                      for c in range(comps)] for lev in range(s + 1)])
    level_of = np.repeat(np.arange(s + 1), np.diff([0, *sizes]))
    d = q.astype(np.float64) * step[level_of]
    n0, u, pw = sizes[0], x["w.u"], x["w.p"]
    for lev in range(s):
        lo, hi = sizes[lev], sizes[lev + 1]
        if u != 0:
            for col in (0, 1):
                for vtx in range(lo, hi):
                    d[parents[vtx - n0, col]] += (-u) * d[vtx]
        for vtx in range(lo, hi):
            a, b = parents[vtx - n0]
            d[vtx] += pw * (d[a] + d[b])
    bs = basis(p, faces, x["w.frame"])
    out = d[:, 0:1] * bs[:, 0]
    for c in range(1, comps):
        out = out + d[:, c:c + 1] * bs[:, c]
    return out


# --- §7 neural field ---------------------------------------------------------------------------


def neural(h: dict, sections: dict[int, bytes], p: np.ndarray, faces: np.ndarray) -> np.ndarray:
    r = Reader(sections[3])
    params = []
    for _ in range(r.varint()):
        bits, ndim = r.u("B"), r.u("B")
        dims = tuple(r.varint() for _ in range(ndim))
        zp, scale = r.varint(), r.u("f")
        params.append((bits, dims, zp, scale))
    need(r.p == r.end, "QUANT_PARAMS trailing bytes")
    sym = decode_entropy_stream(sections[2])
    tensors, at = [], 0
    for bits, dims, zp, scale in params:
        size = int(np.prod(dims))
        d = np.array(sym[at:at + size], dtype=np.float64)
        need(((d + zp >= 0) & (d + zp < 2 ** bits)).all(), "symbol range")
        tensors.append((d * np.float64(np.float32(scale))).astype(np.float32).reshape(dims))
        at += size
    need(at == len(sym), "symbol count")
    l, g, q = h["l"], h["g"], h["Q"]
    it = iter(tensors)
    main = [(next(it), next(it)) for _ in range(l)]
    norms = [(next(it), next(it)) for _ in range(l)]
    aux = [(next(it), next(it)) for _ in range(g)]
    aux_norms = [(next(it), next(it)) for _ in range(max(0, g - 1))]
    head = (next(it), next(it))
    x = h["extra"]
    act = {1: lambda z: np.maximum(z, np.float32(0)),
           2: lambda z: z / (np.float32(1) + np.exp(-z))}[h["act"]]

    def ln(z, gb):
        mu = z.mean(axis=1, keepdims=True)
        var = ((z - mu) ** 2).mean(axis=1, keepdims=True)
        return (z - mu) / np.sqrt(var + np.float32(1e-5)) * gb[0] + gb[1]

    u = (p - np.array([x["f.cx"], x["f.cy"], x["f.cz"]])) * x["f.s"]
    gam = np.zeros((len(p), 6 * q))
    for k in range(q):
        w = math.pi * 2.0 ** k
        gam[:, 6 * k:6 * k + 3] = np.sin(w * u)
        gam[:, 6 * k + 3:6 * k + 6] = np.cos(w * u)
    gam = gam.astype(np.float32)
    edges = set()
    for a, b, c in faces.tolist():
        for i, j in ((a, b), (b, c), (c, a)):
            edges.add((min(i, j), max(i, j)))
    e = np.array(sorted(edges))
    src, dst = np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])
    wts = (_norm(p[src] - p[dst]) * x["f.e"]).astype(np.float32)
    hh, xa = gam, gam
    for t in range(l):
        z = hh @ main[t][0].T + main[t][1]
        if t < g:
            al = xa @ aux[t][0].T + aux[t][1]
            acc = np.zeros_like(z)
            np.add.at(acc, src, wts[:, None] * al[dst])
            z = (z + acc) * np.float32(0.5)
            if t + 1 < g:
                xa = act(ln(al, aux_norms[t]))
        hh = act(ln(z, norms[t]))
    out = hh @ head[0].T + head[1]
    return out.astype(np.float64) * x["f.o"]


def decode(data: bytes, partial: bool = False):
    """Vertices (input units) and faces of a format-1.2 file without seams.

    ``partial`` (§8.1 DecodePartial): ``data`` may be a prefix of a wavelet file; returns
    (vertices, faces, level) of the finest complete level.
    """
    version, h, sec, cut = parse_file(data, partial)
    need(version == (1, 2) and h["extra"].get("seams", 0) != 1, "scope of this decoder")
    need(cut is None or (h["codec"] == 2 and 1 in sec and cut[0] in (5, None)), "no partial")
    if h["codec"] == 3:
        return base_mesh(sec[1], 1)
    v, f = base_mesh(sec[1], h["bmc"])
    loop = h["codec"] == 2 and h["extra"].get("w.sub", 0) == 1
    p, faces, sizes, parents = subdivide(v, f, h["s"], loop)
    level = h["s"]
    if h["codec"] == 1:
        d = neural(h, sec, p, faces)
    else:
        q, top = wavelet_coefficients(h, sec[5] if 5 in sec else cut[1], sizes)
        need(top == h["s"] or (cut is not None and top >= 0), "levels missing")
        d = wavelet(h, q, p, faces, sizes, parents)
        if top < h["s"]:
            level = top
            n = sizes[level]
            p, d, faces = p[:n], d[:n], subdivide(v, f, level, loop)[1]
    out = (p + d) / h["scale"] + np.array(h["center"]), faces
    return (*out, level) if partial else out
