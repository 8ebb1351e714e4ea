"""A valence-stream decoder written from docs/format.md §12.5 alone (plain Python, no nmc).

Loops are Python lists of node records; nothing here is shared with ``nmc.coding.valence``, so
agreement between the two is a check of the reference against its specification.
"""

from __future__ import annotations

COMP, HOLE, NEW, ISF, ISB, ISS, SDIR = range(7)
VAL, VESC, HVAL, SOFF, ULOOP, UOFF = 7, 19, 51, 83, 115, 147


class Corrupt(Exception):
    pass


class Counts:
    """The 179 adaptive contexts of §12.5: the probability of a 1 (of 65536) and the update."""

    def __init__(self) -> None:
        self.counts = [[1, 1] for _ in range(179)]

    def p(self, ctx: int) -> int:
        n0, n1 = self.counts[ctx]
        return min(max(n1 * 65536 // (n0 + n1), 1), 65535)

    def update(self, ctx: int, b: int) -> None:
        self.counts[ctx][b] += 2
        if sum(self.counts[ctx]) > 1024:
            self.counts[ctx] = [(n + 1) // 2 for n in self.counts[ctx]]


class _Bits:
    """§4.5 rANS at precision 16 with the adaptive binary contexts of §12.5."""

    def __init__(self, data: bytes) -> None:
        if len(data) < 4:
            raise Corrupt("short")
        self.data, self.pos = data, 4
        self.x = int.from_bytes(data[:4], "little")
        if not (1 << 23) <= self.x < (1 << 31):
            raise Corrupt("state")
        self.model = Counts()

    def _symbol(self, f0: int) -> int:
        slot = self.x % 65536
        if slot < f0:
            s, f, c = 0, f0, 0
        else:
            s, f, c = 1, 65536 - f0, f0
        self.x = f * (self.x // 65536) + slot - c
        while self.x < (1 << 23):
            if self.pos >= len(self.data):
                raise Corrupt("ends early")
            self.x = self.x * 256 + self.data[self.pos]
            self.pos += 1
        return s

    def bit(self, ctx: int) -> int:
        b = self._symbol(65536 - self.model.p(ctx))
        self.model.update(ctx, b)
        return b

    def bypass(self) -> int:
        return self._symbol(32768)

    def golomb(self, family: int) -> int:
        n = 0
        while self.bit(family + min(n, 31)):
            n += 1
            if n > 40:
                raise Corrupt("golomb")
        w = 1
        for _ in range(n):
            w = 2 * w + self.bypass()
        return w - 1

    def finish(self) -> None:
        if self.x != 1 << 23 or self.pos != len(self.data):
            raise Corrupt("end")


def decode(data: bytes) -> tuple[list[list[int]], int]:
    """(faces, vertex count) of a valence stream; raises Corrupt."""
    if data[:4] != b"NMCV" or len(data) < 12:
        raise Corrupt("magic")
    V = int.from_bytes(data[4:8], "little")
    F = int.from_bytes(data[8:12], "little")
    if not (3 <= V <= 1 << 26 and 1 <= F <= 1 << 27) or V > 3 * F:
        raise Corrupt("counts")
    if F > 2 ** 16 + 2 ** 8 * (len(data) - 12):
        raise Corrupt("faces for the stream's size")
    r = _Bits(data[12:])
    hole, val, deg, occ, faces = [], [], [0] * V, [0] * V, []
    vert, nxt, prv = [], [], []

    def new_vertex() -> int:
        k = len(val)
        if k == V:
            raise Corrupt("too many vertices")
        hv = r.bit(HOLE)
        if hv:
            u = r.golomb(HVAL)
        else:
            u = 0
            while u < 12 and r.bit(VAL + u):
                u += 1
            if u == 12:
                u += r.golomb(VESC)
        if u + 3 > 3 * F:
            raise Corrupt("valence")
        hole.append(hv)
        val.append(u + 3)
        return k

    def new_node(v: int) -> int:
        vert.append(v)
        nxt.append(-1)
        prv.append(-1)
        occ[v] += 1
        return len(vert) - 1

    def link(x: int, y: int) -> None:
        nxt[x], prv[y] = y, x

    def emit(x: int, y: int, z: int) -> None:
        if len(faces) == F:
            raise Corrupt("too many faces")
        faces.append([x, y, z])
        for w in (x, y, z):
            deg[w] += 1
            if deg[w] > val[w]:
                raise Corrupt("degree")

    def rem(v: int) -> int:
        return val[v] - deg[v]

    stack: list[int] = []
    walked = [0]

    def walk(n: int) -> None:
        walked[0] += n
        if walked[0] > 64 * len(faces) + 2 ** 16:
            raise Corrupt("walks")

    while r.bit(COMP):
        a0, a1, a2 = new_vertex(), new_vertex(), new_vertex()
        emit(a0, a1, a2)
        n0, n1, n2 = new_node(a0), new_node(a1), new_node(a2)
        link(n0, n1)
        link(n1, n2)
        link(n2, n0)
        g = n0
        while True:
            if g is None:
                if not stack:
                    break
                g = stack.pop()
            h, p = nxt[g], prv[g]
            a, b = vert[g], vert[h]
            t = None
            if occ[b] == 1 and rem(b) == 1:
                op = "F"
            elif occ[a] == 1 and rem(a) == 1:
                op = "B"
            elif r.bit(NEW):
                op = "N"
            elif occ[b] > 1 and r.bit(ISF):
                op = "F"
            elif occ[a] > 1 and r.bit(ISB):
                op = "B"
            elif not stack or r.bit(ISS):
                op = "S"
            else:
                op = "U"
            if op == "F":
                c = vert[nxt[h]]
            elif op == "B":
                c = vert[p]
            elif op == "N":
                c = new_vertex()
            elif op == "S":
                forward = r.bit(SDIR)
                d = r.golomb(SOFF) + 2
                walk(d)
                t = h if forward else g
                for _ in range(d):
                    t = nxt[t] if forward else prv[t]
                    if t == (g if forward else h):
                        raise Corrupt("split offset")
                c = vert[t]
            else:
                j, o = r.golomb(ULOOP), r.golomb(UOFF)
                walk(o)
                if j >= len(stack):
                    raise Corrupt("merge loop")
                e = stack.pop(len(stack) - 1 - j)
                t = e
                for _ in range(o):
                    t = nxt[t]
                    if t == e:
                        raise Corrupt("merge offset")
                c = vert[t]
            if c in (a, b):
                raise Corrupt("degenerate")
            emit(b, a, c)
            if op == "N":
                m = new_node(c)
                link(g, m)
                link(m, h)
            elif op == "F":
                occ[b] -= 1
                link(g, nxt[h])
                if nxt[nxt[g]] == g:
                    occ[a] -= 1
                    occ[vert[nxt[g]]] -= 1
                    g = None
            elif op == "B":
                occ[a] -= 1
                link(p, h)
                if nxt[h] == p:
                    occ[vert[p]] -= 1
                    occ[b] -= 1
                    g = None
                else:
                    best, y = p, prv[p]
                    for _ in range(63):
                        if y == p or rem(vert[best]) <= 1:
                            break
                        if rem(vert[y]) < rem(vert[best]):
                            best = y
                        y = prv[y]
                    g = best
            else:
                t2 = new_node(c)
                link(t2, nxt[t])
                link(g, t2)
                link(t, h)
                if op == "S":
                    stack.append(t)
    r.finish()
    if len(val) != V or len(faces) != F or any(deg[v] != val[v] for v in range(V)):
        raise Corrupt("counts at the end")
    keep = [not x for x in hole]
    new_id, n = [], 0
    for k in keep:
        new_id.append(n)
        n += k
    out = [[new_id[x] for x in f] for f in faces if all(keep[x] for x in f)]
    if not out:
        raise Corrupt("no faces")
    return out, n
