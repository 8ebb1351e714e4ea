"""Full-resolution geometry coder: closed-loop prediction over a face traversal, a local-frame
quantizer and rANS-coded residual classes (docs/format.md §12; the high-rate regime of paper §4).

The input's own connectivity is sent elsewhere (Draco, :mod:`nmc.codecs.fullres`); this module
codes the vertex positions given the decoded faces, in the unit frame of the file header.

* **Traversal** (:func:`traverse`, format §12.2). Breadth-first over faces, seeds in increasing
  face index, neighbours across edge ``k = 0, 1, 2`` of the popped face in increasing face index.
  When a face is popped its not yet decoded corners are decoded in corner order. A vertex whose
  two other corners are decoded and whose face was reached from a parent face holding both is a
  *gate* vertex (kind 1): it is predicted from the gate edge ``(a, b)`` and the parent's third
  vertex ``o``. Every other vertex (a component's first ones, unreferenced vertices, degenerate
  faces) is a *free* vertex (kind 0) predicted by a reference vertex (or the origin).
* **Quantizer** (:func:`code_positions`, §12.3). Gate vertices: prediction ``a + b - o``
  (parallelogram), ``(a + b) / 2`` (midpoint) or the mean of the parallelograms of every decoded
  face of the vertex (multi), residual in the parent triangle's frame
  (normal ``n``, tangent ``t`` along the gate edge, bitangent ``n x t``) with steps ``h`` along
  ``n`` and ``t * h`` along ``t`` and the bitangent. Free vertices: xyz axes, step ``h``. The loop
  is closed: predictions use decoded positions, so the error of a vertex is its own rounding only.
  Every float operation is binary64 in the written order, shared by encoder and decoder.
* **Snapping** (encoder only, ``normal`` of :func:`code_positions`). The decoder takes any
  residual; the encoder rounds a gate vertex's two tangent components, then picks the normal
  step that puts the vertex nearest the input's tangent plane at that vertex (its area-weighted
  normal, :func:`nmc.mesh.core.unit_normals`) instead of rounding the normal component. A
  tangent rounding error then slides the vertex along the surface instead of off it: d_pm and
  d_norm measure the surface, not the vertex (``benchmarks/bm_fullres.py --parts ablation``,
  variant ``no-snap``). A *dead zone* (``deadzone``, encoder only) may round the two tangent
  components toward zero, trading a little error along the surface for smaller residuals.
* **Residual coding** (:func:`pack_residuals`, §12.4). Four groups (gate normal, gate tangent,
  gate bitangent, free xyz), each a static per-file model of *magnitude classes* (16 exact small
  magnitudes, then two classes per bit length) sent as rANS frequencies; the bits below a class
  and the signs follow as equiprobable binary symbols, all in one rANS stream
  (:mod:`nmc.coding.rangecoder`).

The traversal and the quantizer are sequential (each vertex depends on the decoded ones before
it): they run on numba, and on plain-Python twins (:mod:`nmc.kernels_numpy`, bit-identical, about
10 µs per vertex) only where the numpy back end is selected, as for a small file's base mesh
(:mod:`nmc.kernels`), and the mesh has at most :data:`NUMPY_MAX_VERTICES` vertices.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from nmc.bitstream.primitives import ByteReader, ByteWriter
from nmc.coding.rangecoder import RansDecoder, RansEncoder, quantize_counts
from nmc.errors import ConfigError, CorruptFileError
from nmc.kernels import backend, current, numba_kernel

__all__ = [
    "FRAMES",
    "GROUPS",
    "KIND_FREE",
    "KIND_GATE",
    "MAX_MAGNITUDE",
    "MODEL_PRECISION",
    "PREDICTORS",
    "SNAP_MIN_COS",
    "Traversal",
    "check_deadzone",
    "code_positions",
    "decode_positions",
    "pack_residuals",
    "traverse",
    "unpack_residuals",
]

KIND_FREE = 0
"""A vertex predicted by a reference vertex (or the origin), residual on the xyz axes."""
KIND_GATE = 1
"""A vertex predicted across a gate edge, residual in the parent triangle's frame."""
GROUPS = ("gate_normal", "gate_tangent", "gate_bitangent", "free_xyz")
"""The residual groups, in stream order (each has its own class model)."""
MODEL_PRECISION = 15
"""Precision P of the class models (frequencies sum to 2^15)."""
SMALL = 16
"""Magnitudes below this are their own class."""
MAX_MAGNITUDE = (1 << 30) - 1
"""Largest residual magnitude the format allows."""
MAX_CLASS = SMALL + 2 * (30 - 5) + 1
"""Largest class symbol (bit length 30, upper class)."""
BIT_FREQ = np.array([32768, 32768], np.int64)
"""The equiprobable model of extra bits and signs (precision 16)."""
SNAP_MIN_COS = 0.5
"""Snapping (encoder only) needs the gate normal within 60° of the input's vertex normal."""


@dataclass(frozen=True)
class Traversal:
    """The decoding order of a mesh's vertices and each vertex's predictor references.

    Attributes
    ----------
    order : (V,) int64
        Vertex decoded at each step.
    kind : (V,) int8
        :data:`KIND_GATE` or :data:`KIND_FREE`, per step.
    ra, rb, ro : (V,) int64
        Gate steps: the gate edge ``(a, b)`` and the parent's third vertex ``o``. Free steps:
        ``ra`` is the reference vertex (-1: the origin), ``rb = ro = -1``.
    faces : (F, 3) int64
        The faces traversed.
    vf_ptr, vf_idx : (V + 1,), (3F,) int64
        Faces of each vertex ``w``: ``vf_idx[vf_ptr[w]:vf_ptr[w + 1]]``, increasing (a face
        with a repeated corner is listed once per corner).
    step_of : (V,) int64
        Traversal step of each vertex (inverse of ``order``).
    """

    order: np.ndarray
    kind: np.ndarray
    ra: np.ndarray
    rb: np.ndarray
    ro: np.ndarray
    faces: np.ndarray
    vf_ptr: np.ndarray
    vf_idx: np.ndarray
    step_of: np.ndarray

    @property
    def n_gate(self) -> int:
        return int(np.count_nonzero(self.kind == KIND_GATE))

    @property
    def n_free(self) -> int:
        return int(self.kind.size - self.n_gate)


@numba_kernel
def _traverse(faces, nv, key, srt):  # pragma: no cover - numba
    nf = faces.shape[0]
    ne = 3 * nf
    pos = np.empty(ne, np.int64)
    for i in range(ne):
        pos[srt[i]] = i
    gs = np.empty(ne, np.int64)
    ge = np.empty(ne, np.int64)
    for i in range(ne):
        gs[i] = i if i == 0 or key[srt[i]] != key[srt[i - 1]] else gs[i - 1]
    for i in range(ne - 1, -1, -1):
        ge[i] = i + 1 if i == ne - 1 or key[srt[i]] != key[srt[i + 1]] else ge[i + 1]
    seen = np.zeros(nf, np.bool_)
    done = np.zeros(nv, np.bool_)
    parent = np.full(nf, -1, np.int64)
    queue = np.empty(nf, np.int64)
    order = np.empty(nv, np.int64)
    kind = np.zeros(nv, np.int8)
    ra = np.full(nv, -1, np.int64)
    rb = np.full(nv, -1, np.int64)
    ro = np.full(nv, -1, np.int64)
    n = 0
    last = -1
    for seed in range(nf):
        if seen[seed]:
            continue
        seen[seed] = True
        head = 0
        tail = 1
        queue[0] = seed
        while head < tail:
            f = queue[head]
            head += 1
            for k in range(3):
                v = faces[f, k]
                if done[v]:
                    continue
                a = faces[f, (k + 1) % 3]
                b = faces[f, (k + 2) % 3]
                g = parent[f]
                o = -1
                if done[a] and done[b] and a != b and g >= 0:
                    has_a = False
                    has_b = False
                    for j in range(3):
                        w = faces[g, j]
                        if w == a:
                            has_a = True
                        elif w == b:
                            has_b = True
                        elif o < 0:
                            o = w
                    if not (has_a and has_b):
                        o = -1
                order[n] = v
                if o >= 0:
                    kind[n] = 1
                    ra[n] = a
                    rb[n] = b
                    ro[n] = o
                else:
                    ra[n] = a if done[a] else (b if done[b] else last)
                n += 1
                done[v] = True
                last = v
            for k in range(3):
                p = pos[3 * f + k]
                for i in range(gs[p], ge[p]):
                    g2 = srt[i] // 3
                    if not seen[g2]:
                        seen[g2] = True
                        parent[g2] = f
                        queue[tail] = g2
                        tail += 1
    for v in range(nv):
        if not done[v]:
            order[n] = v
            ra[n] = last
            n += 1
            done[v] = True
            last = v
    return order, kind, ra, rb, ro


#: Most vertices the plain-Python twins (:mod:`nmc.kernels_numpy`, about 10 µs per vertex) code;
#: a larger mesh runs on numba whatever the back end.
NUMPY_MAX_VERTICES = 1 << 14


def _backend(n_vertices: int) -> str:
    """numba, unless the numpy back end is selected here (a small base mesh's decode) and the
    mesh has at most :data:`NUMPY_MAX_VERTICES` vertices."""
    return "numpy" if current() == "numpy" and n_vertices <= NUMPY_MAX_VERTICES else "numba"


def traverse(faces: np.ndarray, n_vertices: int) -> Traversal:
    """The decoding order of ``n_vertices`` vertices over ``faces`` ((F, 3) int, indices valid).

    Every vertex appears once; vertices no face uses come last, in increasing index.
    """
    f = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    if f.size and (f.min() < 0 or f.max() >= n_vertices):
        raise ConfigError(f"face indices must lie in 0..{n_vertices - 1}")
    # slot 3 f + k: the edge (corner k, corner k + 1) as one sortable key, stably sorted
    nxt = np.roll(f, -1, axis=1)
    key = (np.minimum(f, nxt) * np.int64(n_vertices) + np.maximum(f, nxt)).reshape(-1)
    edge_order = np.argsort(key, kind="stable")
    with backend(_backend(n_vertices)):
        order, kind, ra, rb, ro = _traverse(f, np.int64(n_vertices), key, edge_order)
    owner = np.repeat(np.arange(f.shape[0], dtype=np.int64), 3)
    srt = np.argsort(f.reshape(-1), kind="stable")
    vf_ptr = np.concatenate([[0], np.cumsum(np.bincount(f.reshape(-1), minlength=n_vertices))])
    step_of = np.empty(n_vertices, np.int64)
    step_of[order] = np.arange(n_vertices)
    return Traversal(order, kind, ra, rb, ro, f, vf_ptr.astype(np.int64), owner[srt], step_of)


@numba_kernel
def _code(order, kind, ra, rb, ro, target, q, encode, h, ht, predictor, frame, faces, vf_ptr,
          vf_idx, step_of, normal, min_cos, deadzone):  # pragma: no cover - numba
    nv = order.size
    P = np.zeros((nv, 3))
    ax = np.empty((3, 3))
    st = np.empty(3)
    pred = np.empty(3)
    nrm = np.empty(3)
    fan = np.empty(3)
    acc = np.empty(3)
    for i in range(nv):
        v = order[i]
        for r in range(3):
            for c in range(3):
                ax[r, c] = 1.0 if r == c else 0.0
        st[0] = h
        st[1] = h
        st[2] = h
        if kind[i] == 1:
            a = ra[i]
            b = rb[i]
            o = ro[i]
            for c in range(3):
                if predictor == 1:
                    pred[c] = (P[a, c] + P[b, c]) * 0.5
                else:
                    pred[c] = (P[a, c] + P[b, c]) - P[o, c]
            if predictor == 2:
                # the mean of the parallelograms of v's decoded faces f: (x + y) - w, x, y the
                # corners after v, w the decoded third corner of the first other face of x
                # holding y (format §12.3); the gate's parallelogram when none
                acc[0] = 0.0
                acc[1] = 0.0
                acc[2] = 0.0
                n_par = 0
                for j in range(vf_ptr[v], vf_ptr[v + 1]):
                    f = vf_idx[j]
                    if faces[f, 0] == v:
                        x = faces[f, 1]
                        y = faces[f, 2]
                    elif faces[f, 1] == v:
                        x = faces[f, 2]
                        y = faces[f, 0]
                    else:
                        x = faces[f, 0]
                        y = faces[f, 1]
                    if x == v or y == v or x == y or step_of[x] >= i or step_of[y] >= i:
                        continue
                    w = -1
                    for jj in range(vf_ptr[x], vf_ptr[x + 1]):
                        g = vf_idx[jj]
                        if g == f or (faces[g, 0] != y and faces[g, 1] != y
                                      and faces[g, 2] != y):
                            continue
                        for c in range(3):
                            z = faces[g, c]
                            if z != x and z != y and z != v and step_of[z] < i:
                                w = z
                                break
                        if w >= 0:
                            break
                    if w < 0:
                        continue
                    for c in range(3):
                        acc[c] += (P[x, c] + P[y, c]) - P[w, c]
                    n_par += 1
                if n_par > 0:
                    for c in range(3):
                        pred[c] = acc[c] / np.float64(n_par)
            if frame != 1:
                st[1] = ht
                st[2] = ht
                e0 = P[b, 0] - P[a, 0]
                e1 = P[b, 1] - P[a, 1]
                e2 = P[b, 2] - P[a, 2]
                for c in range(3):  # nrm = (b - a) x (o - a)
                    c1 = (c + 1) % 3
                    c2 = (c + 2) % 3
                    nrm[c] = ((P[b, c1] - P[a, c1]) * (P[o, c2] - P[a, c2])
                              - (P[b, c2] - P[a, c2]) * (P[o, c1] - P[a, c1]))
                if frame == 2:
                    # the decoded fan of a, then of b (faces without a): sum of face normals
                    fan[0] = 0.0
                    fan[1] = 0.0
                    fan[2] = 0.0
                    for side in range(2):
                        w = a if side == 0 else b
                        for j in range(vf_ptr[w], vf_ptr[w + 1]):
                            f = vf_idx[j]
                            x = faces[f, 0]
                            y = faces[f, 1]
                            z = faces[f, 2]
                            if side == 1 and (x == a or y == a or z == a):
                                continue
                            if step_of[x] >= i or step_of[y] >= i or step_of[z] >= i:
                                continue
                            for c in range(3):  # fan += (y - x) x (z - x)
                                c1 = (c + 1) % 3
                                c2 = (c + 2) % 3
                                fan[c] += ((P[y, c1] - P[x, c1]) * (P[z, c2] - P[x, c2])
                                           - (P[y, c2] - P[x, c2]) * (P[z, c1] - P[x, c1]))
                    if (fan[0] * fan[0] + fan[1] * fan[1]) + fan[2] * fan[2] > 0.0:
                        nrm[0] = fan[0]
                        nrm[1] = fan[1]
                        nrm[2] = fan[2]
                nn = (nrm[0] * nrm[0] + nrm[1] * nrm[1]) + nrm[2] * nrm[2]
                if nn > 0.0:
                    ln = np.sqrt(nn)
                    m0 = nrm[0] / ln
                    m1 = nrm[1] / ln
                    m2 = nrm[2] / ln
                    ed = (e0 * m0 + e1 * m1) + e2 * m2
                    g0 = e0 - ed * m0
                    g1 = e1 - ed * m1
                    g2 = e2 - ed * m2
                    gg = (g0 * g0 + g1 * g1) + g2 * g2
                    if gg > 0.0:
                        lg = np.sqrt(gg)
                        t0 = g0 / lg
                        t1 = g1 / lg
                        t2 = g2 / lg
                        ax[0, 0] = m0
                        ax[0, 1] = m1
                        ax[0, 2] = m2
                        ax[1, 0] = t0
                        ax[1, 1] = t1
                        ax[1, 2] = t2
                        ax[2, 0] = m1 * t2 - m2 * t1
                        ax[2, 1] = m2 * t0 - m0 * t2
                        ax[2, 2] = m0 * t1 - m1 * t0
        else:
            a = ra[i]
            for c in range(3):
                pred[c] = P[a, c] if a >= 0 else 0.0
        if encode:
            r0 = target[v, 0] - pred[0]
            r1 = target[v, 1] - pred[1]
            r2 = target[v, 2] - pred[2]
            for k in range(3):
                comp = (r0 * ax[k, 0] + r1 * ax[k, 1]) + r2 * ax[k, 2]
                if deadzone > 0.0 and k > 0 and kind[i] == 1 and frame != 1:
                    # tangent components rounded toward zero within the dead zone
                    u = np.floor(abs(comp) / st[k] + (0.5 - deadzone))
                    u = u if u > 0.0 else 0.0
                    q[i, k] = np.int64(u) if comp >= 0.0 else -np.int64(u)
                else:
                    q[i, k] = np.int64(np.floor(comp / st[k] + 0.5))
            if min_cos > 0.0 and kind[i] == 1 and frame != 1:
                # the normal step that puts the vertex nearest the input's tangent plane at v,
                # given its rounded tangent steps
                n0 = normal[v, 0]
                n1 = normal[v, 1]
                n2 = normal[v, 2]
                den = (ax[0, 0] * n0 + ax[0, 1] * n1) + ax[0, 2] * n2
                if abs(den) >= min_cos:
                    u1 = np.float64(q[i, 1]) * st[1]
                    u2 = np.float64(q[i, 2]) * st[2]
                    d0 = r0 - (u1 * ax[1, 0] + u2 * ax[2, 0])
                    d1 = r1 - (u1 * ax[1, 1] + u2 * ax[2, 1])
                    d2 = r2 - (u1 * ax[1, 2] + u2 * ax[2, 2])
                    num = (d0 * n0 + d1 * n1) + d2 * n2
                    q[i, 0] = np.int64(np.floor(num / (den * st[0]) + 0.5))
        s0 = np.float64(q[i, 0]) * st[0]
        s1 = np.float64(q[i, 1]) * st[1]
        s2 = np.float64(q[i, 2]) * st[2]
        for c in range(3):
            P[v, c] = ((pred[c] + s0 * ax[0, c]) + s1 * ax[1, c]) + s2 * ax[2, c]
    return P


def check_deadzone(value, *, zero: bool = True) -> float:
    """``value`` as a float when it is a tangent dead zone, a real number (not a bool) in
    ``[0, 0.5)`` (``zero=False``: ``(0, 0.5)``); ConfigError otherwise."""
    if not (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and (0.0 <= value if zero else 0.0 < value) and value < 0.5):
        raise ConfigError(f"deadzone must be a number in {'[' if zero else '('}0, 0.5), "
                          f"got {value!r}")
    return float(value)


#: Residual frames of gate vertices (``frame`` of :func:`code_positions`).
FRAMES = ("gate", "xyz", "fan")
#: Gate predictors (``predictor`` of :func:`code_positions`), in FullresPredictorId order.
PREDICTORS = ("parallelogram", "midpoint", "multi")


def code_positions(trav: Traversal, h: float, t: float, *, target: np.ndarray | None = None,
                   q: np.ndarray | None = None, predictor: str = "parallelogram",
                   frame: str = "fan", normal: np.ndarray | None = None,
                   deadzone: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Quantize ``target`` (encoder) or dequantize ``q`` (decoder) along ``trav``.

    Parameters
    ----------
    trav : Traversal
    h, t : float
        Normal step and tangent factor (steps ``h``, ``t * h``, ``t * h`` in a gate frame).
    target : (V, 3) float64, optional
        Positions to code (unit frame), indexed by vertex.
    q : (V, 3) int64, optional
        Residuals per traversal step (decoder); exactly one of ``target`` and ``q`` is given.
    predictor : str
        Gate prediction (:data:`PREDICTORS`): ``"parallelogram"`` ``a + b - o``,
        ``"midpoint"`` ``(a + b) / 2``, ``"multi"`` the mean of the parallelograms of every
        decoded face of the vertex.
    frame : str
        Gate frame (:data:`FRAMES`): ``"fan"`` normal from the decoded faces around the gate
        edge's ends, ``"gate"`` the parent triangle's normal, ``"xyz"`` the axes with step ``h``.
    normal : (V, 3) float64, optional
        Encoder only: unit surface normals of ``target`` (:func:`nmc.mesh.core.unit_normals`).
        Given, a gate vertex whose gate normal is within 60° of its normal
        (:data:`SNAP_MIN_COS`) gets the normal step that puts it nearest the plane through its
        target along that normal (after its tangent steps are rounded), instead of the rounded
        normal component. Not with the ``"xyz"`` frame (no effect there).
    deadzone : float
        Encoder only, ``0 <= deadzone < 0.5``: a gate vertex's two tangent components are
        rounded toward zero by this share of a step, ``sign(c) * max(0, floor(|c| / s + 0.5 -
        deadzone))`` (0: plain rounding). Smaller residuals, each vertex within
        ``(0.5 + deadzone) * t * h`` along the surface. No effect with the ``"xyz"`` frame.

    Returns
    -------
    positions : (V, 3) float64
        Decoded positions, indexed by vertex.
    q : (V, 3) int64
        Residuals per traversal step (components normal, tangent, bitangent or x, y, z).
    """
    nv = trav.order.size
    encode = target is not None
    if encode == (q is not None):
        raise ConfigError("give exactly one of target and q")
    if frame not in FRAMES:
        raise ConfigError(f"frame must be one of {FRAMES}, got {frame!r}")
    if predictor not in PREDICTORS:
        raise ConfigError(f"predictor must be one of {PREDICTORS}, got {predictor!r}")
    if normal is not None and not encode:
        raise ConfigError("normal (snapping) is for encoding: give it with target")
    check_deadzone(deadzone)
    if deadzone and not encode:
        raise ConfigError("deadzone is for encoding: give it with target")
    if normal is None:
        nrm, min_cos = np.zeros((1, 3)), 0.0  # min_cos 0: no snapping
    else:
        nrm, min_cos = np.ascontiguousarray(normal, dtype=np.float64), SNAP_MIN_COS
        ln = np.sqrt((nrm * nrm).sum(axis=1)) if nrm.ndim == 2 else None
        if (nrm.shape != (nv, 3) or not np.isfinite(nrm).all()
                or not np.all((ln == 0) | (np.abs(ln - 1) <= 1e-9))):
            raise ConfigError(f"normal must be ({nv}, 3) finite unit (or zero) vectors, one per "
                              f"vertex, got shape {nrm.shape}")
    if encode:
        tgt = np.ascontiguousarray(target, dtype=np.float64).reshape(nv, 3)
        qq = np.zeros((nv, 3), np.int64)
    else:
        tgt = np.zeros((1, 3))
        qq = np.ascontiguousarray(q, dtype=np.int64).reshape(nv, 3)
    h = float(h)
    ht = h if frame == "xyz" else h * float(t)
    with backend(_backend(nv)):
        P = _code(trav.order, trav.kind, trav.ra, trav.rb, trav.ro, tgt, qq, bool(encode), h, ht,
                  np.int64(PREDICTORS.index(predictor)), np.int64(FRAMES.index(frame)),
                  trav.faces, trav.vf_ptr, trav.vf_idx, trav.step_of, nrm, float(min_cos),
                  float(deadzone))
    return P, qq


def decode_positions(faces: np.ndarray, n_vertices: int, payload: bytes | memoryview, h: float,
                     t: float, *, predictor: str, frame: str) -> np.ndarray:
    """The positions ((V, 3) float64, unit frame) of a GEOMETRY payload over ``faces`` ((F, 3),
    indices checked ``< n_vertices``): traversal, residuals, then :func:`code_positions`."""
    trav = traverse(faces, n_vertices)
    P, _ = code_positions(trav, h, t, q=unpack_residuals(trav, payload), predictor=predictor,
                          frame=frame)
    return P


# --- residual coding --------------------------------------------------------------------------


def _groups(trav: Traversal, q: np.ndarray) -> list[np.ndarray]:
    """The residuals of each group of :data:`GROUPS` in stream order ((n_g,) int64 each)."""
    gate = trav.kind == KIND_GATE
    return [q[gate, 0], q[gate, 1], q[gate, 2], q[~gate].reshape(-1)]


def _classes(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(class symbol, extra bit count) of magnitudes ``m`` (int64, ``<= MAX_MAGNITUDE``)."""
    e = np.frexp(m.astype(np.float64))[1].astype(np.int64)  # bit length (0 for m = 0)
    big = m >= SMALL
    nb = np.where(big, e - 2, 0)
    up = (m >> np.maximum(e - 2, 0)) & 1
    sym = np.where(big, SMALL + 2 * (e - 5) + up, m)
    return sym, nb


def _bits(values: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """The low ``nb[i]`` bits of each ``values[i]``, most significant first, concatenated."""
    total = int(nb.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    owner = np.repeat(np.arange(values.size), nb)
    start = np.concatenate([[0], np.cumsum(nb)[:-1]])
    j = np.arange(total) - start[owner]  # 0 = most significant
    shift = nb[owner] - 1 - j
    return (values[owner] >> shift) & 1


def pack_residuals(trav: Traversal, q: np.ndarray) -> bytes:
    """The GEOMETRY payload (format §12.4) of residuals ``q`` ((V, 3) int64) along ``trav``."""
    groups = _groups(trav, q)
    w = ByteWriter()
    w.varint(trav.order.size)
    enc = RansEncoder()
    extra, signs = [], []
    for g in groups:
        m = np.abs(g)
        if m.size and m.max() > MAX_MAGNITUDE:
            raise ConfigError(f"a residual of {int(m.max())} steps exceeds {MAX_MAGNITUDE}; "
                              "use a larger step")
        if not g.size:
            continue
        sym, nb = _classes(m)
        k = int(sym.max()) + 1
        freq = quantize_counts(np.bincount(sym, minlength=k), 1 << MODEL_PRECISION)
        w.u8(k)
        w.varints(freq[:-1])
        enc.encode(sym, freq, MODEL_PRECISION)
        extra.append(_bits(m, nb))
        signs.append((g[g != 0] < 0).astype(np.int64))
    enc.encode(np.concatenate(extra + signs) if extra else np.zeros(0, np.int64), BIT_FREQ, 16)
    w.raw(enc.finish())
    return w.getvalue()


def unpack_residuals(trav: Traversal, payload: bytes | memoryview) -> np.ndarray:
    """The residuals ((V, 3) int64) of a GEOMETRY payload; CorruptFileError when malformed."""
    r = ByteReader(payload, "GEOMETRY")
    nv = trav.order.size
    if r.varint(1 << 40, "vertex count") != nv:
        raise CorruptFileError("GEOMETRY: its vertex count differs from the connectivity's")
    sizes = [trav.n_gate] * 3 + [3 * trav.n_free]
    models = []
    for n in sizes:
        if n == 0:
            models.append(None)
            continue
        k = r.u8()
        if not 1 <= k <= MAX_CLASS + 1:
            raise CorruptFileError(f"GEOMETRY: {k} classes in a model (1..{MAX_CLASS + 1})")
        head = r.varints(k - 1, (1 << MODEL_PRECISION) - 1, "class frequencies")
        last = (1 << MODEL_PRECISION) - int(head.sum())
        if (head < 1).any() or last < 1:
            raise CorruptFileError("GEOMETRY: class frequencies must be >= 1 and sum to 2^15")
        models.append(np.concatenate([head.astype(np.int64), [last]]))
    dec = RansDecoder(r.rest(), "GEOMETRY residuals")
    syms, nbs = [], []
    for n, freq in zip(sizes, models):
        if freq is None:
            syms.append(np.zeros(0, np.int64))
            nbs.append(np.zeros(0, np.int64))
            continue
        s = dec.decode(n, freq, MODEL_PRECISION).astype(np.int64)
        syms.append(s)
        nbs.append(np.where(s >= SMALL, (s - SMALL) // 2 + 3, 0))
    n_bits = sum(int(nb.sum()) for nb in nbs)
    mags = []
    for s, nb in zip(syms, nbs):
        base = np.where(s >= SMALL, (2 + ((s - SMALL) & 1)) << np.maximum(nb, 0), s)
        mags.append(base)
    nnz = sum(int(np.count_nonzero(mg)) for mg in mags)
    bits = dec.decode(n_bits + nnz, BIT_FREQ, 16).astype(np.int64)
    dec.finish()
    off = 0
    for i, (mg, nb) in enumerate(zip(mags, nbs)):
        tot = int(nb.sum())
        if tot:
            chunk = bits[off:off + tot]
            owner = np.repeat(np.arange(mg.size), nb)
            start = np.concatenate([[0], np.cumsum(nb)[:-1]])
            shift = nb[owner] - 1 - (np.arange(tot) - start[owner])
            np.add.at(mg, owner, chunk << shift)
        off += tot
        mags[i] = mg
    vals = []
    for mg in mags:
        nz = mg != 0
        sg = bits[off:off + int(nz.sum())]
        off += int(nz.sum())
        v = mg.copy()
        v[np.flatnonzero(nz)[sg == 1]] *= -1
        vals.append(v)
    q = np.zeros((nv, 3), np.int64)
    gate = trav.kind == KIND_GATE
    q[gate, 0], q[gate, 1], q[gate, 2] = vals[0], vals[1], vals[2]
    q[~gate] = vals[3].reshape(-1, 3)
    return q
