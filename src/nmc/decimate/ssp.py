"""Successive self-parameterization (SSP): QSlim decimation that keeps a bijective surface map.

Implements §3.1 ("Prerequisite: Successive Self-Parameterization") of *Mesh Compression with
Quantized Neural Displacement Fields*, after Liu et al., "Neural Subdivision" (SIGGRAPH 2020) and
"Surface Multigrid via Intrinsic Prolongation" (SIGGRAPH 2021). Every edge collapse flattens the
union of the faces around the two endpoints ("pre" patch) and, in the same least-squares conformal
solve, the faces around the merged vertex ("post" patch), with a shared boundary. Both flattenings
tile the same planar polygon, so composing the per-collapse piecewise-linear maps gives a
bijection between the coarse and the original surface (queries: :mod:`nmc.decimate.query`).

Pipeline::

    input (V, F) --clean (degenerate/duplicate faces, unreferenced vertices)-->
    --split non-manifold vertices--> --weld coincident vertices (topology-checked collapses)-->
    manifold mesh --close holes with the infinity vertex-->
    quadrics + edge costs --greedy loop: pop cheapest edge
        link test -> pre patch -> joint LSCM (cases 0/1/2) -> checks -> record -> collapse
    --> coarse mesh + collapse records (CSR) + face -> record index

Collapse records (CSR, record ``r``)::

    labels[label_off[r]:label_off[r+1]]   (k,)  int32   global vertex labels, ascending
    uv[label_off[r]:label_off[r+1]]       (k,2) float64 pre-collapse UV of those vertices
    new_uv[r]                             (2,)  float64 UV of the merged vertex
    b[r]                                  (2,)  int16   local indices of survivor s and removed d
    face_ids[face_off[r]:face_off[r+1]]   (f,)  int32   pre-patch face ids, ascending
    face_local[face_off[r]:face_off[r+1]] (f,3) int8    the same faces in local indices

Post faces are the pre faces that do not contain both b0 and b1, with b1 relabelled to b0; the
post UV is ``uv`` with row b0 replaced by ``new_uv``. ``face_rec_off``/``face_rec`` list, for every
face id, the records whose pre patch holds it, ascending.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from nmc.decimate.qslim import (
    COST_MIDPOINT,
    COST_QSLIM,
    COST_ZERO_LENGTH,
    check_manifold,
    check_vertex_fans,
    close_boundaries,
    edge_cost,
    edge_flaps,
    fan,
    heap_build,
    heap_pop,
    heap_remove,
    heap_set,
    vertex_quadrics,
)
from nmc.errors import ConfigError, EmptyMeshError, MeshError, NonManifoldError

log = logging.getLogger(__name__)

# Reasons a collapse is rejected (indices into the rejection counters).
REJECT_NAMES = (
    "ok",
    "link",            # link condition (also stops boundary pinching and hole closing)
    "small_patch",     # pre patch has <= 2 faces
    "large_patch",     # patch above the size cap
    "boundary_3d_quality",
    "uv_nan",
    "uv_area",
    "uv_angle_sum",
    "uv_quality",
    "solve",           # reduced LSCM system not positive definite
    "topology",        # endpoint is the infinity vertex, or a broken fan
    "uv_boundary",     # the pre patch's UV boundary polygon is not simple (it overlaps itself)
)
(_R_LINK, _R_SMALL, _R_LARGE, _R_BQ, _R_NAN, _R_AREA, _R_ANGLE, _R_UVQ, _R_SOLVE, _R_TOPO,
 _R_BPOLY) = range(1, 12)

# State counters.
_S_NREC, _S_NV, _S_NF, _S_HEAP, _S_FACES, _S_VERTS, _S_STATUS, _S_ATTEMPTS = range(8)
_N_STATE = 8
#: A 3D face is degenerate when ``|cross(e1, e2)| <= DEGENERATE_3D * longest_edge**2``. Such faces
#: (e.g. from position quantization) are left out of the conformal energy and of the UV quality
#: test; their UV triangles must still have positive area.
DEGENERATE_3D = 1e-12
STATUS_RUNNING, STATUS_REACHED, STATUS_STALLED = 0, 1, 2


@dataclass(frozen=True)
class SSPConfig:
    """Thresholds of the SSP collapse (defaults follow the reference method, §4.5 of the spec).

    Attributes
    ----------
    boundary_quality : float
        Minimum 3D quality ``4 sqrt(3) A / sum(l^2)`` of post faces for collapses touching a
        boundary. 0.3 stalls long thin bordered parts; 0.1-0.2 goes further.
    uv_min_area : float
        Minimum UV cross product (twice the area) of every pre and post face; the collapsed edge
        has UV length 1.
    angle_tol : float
        Allowed excess of the UV angle sum at b0, b1 and the new vertex over 2 pi.
    uv_min_quality : float
        Minimum UV triangle quality of every pre and post face.
    regularizer : float
        Weight of the per-vertex quadric pull ``w |x - X_v|^2``.
    regularizer_relative : bool
        If true, ``w = regularizer * diag^2`` (diag = bounding-box diagonal), which makes the
        placement scale-invariant; the reference method uses the absolute 1e-10.
    max_patch : int
        Largest patch (vertices or faces) a collapse may have; larger ones are rejected.
    ssp : bool
        If false, run plain decimation without flattening or records (for tests and timing).
    weld_coincident : bool
        Before decimating, collapse edges whose endpoints coincide exactly (as left by position
        quantization, e.g. Draco), wherever the link condition allows. Such edges make the
        conformal flattening singular, so no SSP collapse could ever remove them. The welded mesh
        has the same point set as the input; ``Decimation.fine_*`` describe it.
    split_nonmanifold_vertices : bool
        Give every fan of a non-manifold vertex (two boundary loops or two closed fans meeting at
        one vertex) its own copy of the vertex instead of refusing the mesh. Non-manifold edges
        are always refused.
    """

    boundary_quality: float = 0.3
    uv_min_area: float = 1e-10
    angle_tol: float = 1e-10
    uv_min_quality: float = 0.01
    regularizer: float = 1e-10
    regularizer_relative: bool = True
    max_patch: int = 120
    ssp: bool = True
    weld_coincident: bool = True
    split_nonmanifold_vertices: bool = True


@dataclass
class Decimation:
    """Result of :func:`decimate`; all fine-side indices refer to the cleaned mesh.

    Attributes
    ----------
    vertices : (Vc, 3) float64
        Coarse positions (QSlim placements, not on the original surface).
    faces : (Fc, 3) int64
        Coarse faces, in increasing birth-face order.
    vertex_labels : (Vc,) int64
        Fine (cleaned) vertex that each coarse vertex descends from.
    face_birth : (Fc,) int64
        Fine (cleaned) face id of each coarse face.
    face_to_coarse : (F,) int64
        Coarse face of each surviving fine face, -1 for collapsed ones.
    fine_vertices : (V, 3) float64
        Cleaned input vertices.
    fine_faces : (F, 3) int64
        Cleaned input faces.
    fine_vertex_ids : (V,) int64
        Input vertex index of each cleaned vertex.
    fine_face_ids : (F,) int64
        Input face index of each cleaned face.
    label_off, labels, uv, new_uv, b, face_off, face_ids, face_local, face_rec_off, face_rec
        Collapse records and the face -> record index (see the module docstring).
    reached : bool
        Whether the target was reached (false: the queue ran out of valid collapses).
    rejections : dict[str, int]
        Rejected collapse attempts by reason.
    timings : dict[str, float]
        Seconds spent in setup, compile (first call only) and the greedy loop.
    input_to_fine : (V_in,) int64 or None
        Cleaned vertex of every input vertex (coincident vertices welded into one share it; -1 for
        unreferenced input vertices).
    welded : int
        Number of coincident-vertex edges collapsed before decimation.
    split : int
        Number of vertex copies added to make non-manifold vertices manifold.
    """

    vertices: np.ndarray
    faces: np.ndarray
    vertex_labels: np.ndarray
    face_birth: np.ndarray
    face_to_coarse: np.ndarray
    fine_vertices: np.ndarray
    fine_faces: np.ndarray
    fine_vertex_ids: np.ndarray
    fine_face_ids: np.ndarray
    label_off: np.ndarray
    labels: np.ndarray
    uv: np.ndarray
    new_uv: np.ndarray
    b: np.ndarray
    face_off: np.ndarray
    face_ids: np.ndarray
    face_local: np.ndarray
    face_rec_off: np.ndarray
    face_rec: np.ndarray
    reached: bool
    cost: str
    rejections: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    input_to_fine: np.ndarray | None = None
    welded: int = 0
    split: int = 0

    @property
    def n_records(self) -> int:
        return int(len(self.label_off) - 1)

    @property
    def record_bytes(self) -> int:
        """Bytes held by the collapse records and the face index."""
        arrs = (self.label_off, self.labels, self.uv, self.new_uv, self.b, self.face_off,
                self.face_ids, self.face_local, self.face_rec_off, self.face_rec)
        return int(sum(a.nbytes for a in arrs))


# --- numba kernels ----------------------------------------------------------------------------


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
def _quality3(ax, ay, az, bx, by, bz, cx, cy, cz):
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    wx, wy, wz = cx - bx, cy - by, cz - bz
    crx = uy * vz - uz * vy
    cry = uz * vx - ux * vz
    crz = ux * vy - uy * vx
    area = 0.5 * np.sqrt(crx * crx + cry * cry + crz * crz)
    s = ux * ux + uy * uy + uz * uz + vx * vx + vy * vy + vz * vz + wx * wx + wy * wy + wz * wz
    return 4.0 * np.sqrt(3.0) * area / s


@njit(cache=True, error_model="numpy")
def _degenerate3(a, b, c):
    """Whether the 3D triangle (a, b, c) has no area to working precision (see DEGENERATE_3D)."""
    ux, uy, uz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    vx, vy, vz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    wx, wy, wz = c[0] - b[0], c[1] - b[1], c[2] - b[2]
    crx = uy * vz - uz * vy
    cry = uz * vx - ux * vz
    crz = ux * vy - uy * vx
    l2 = max(ux * ux + uy * uy + uz * uz, max(vx * vx + vy * vy + vz * vz,
                                              wx * wx + wy * wy + wz * wz))
    return np.sqrt(crx * crx + cry * cry + crz * crz) <= DEGENERATE_3D * l2


@njit(cache=True, error_model="numpy")
def _add_face_energy(m, s0, s1, s2, p):
    """Add one face's conformal energy E_D - A (as phi^T M phi) for slots s0, s1, s2.

    ``p`` (3, 3) holds the face's 3D corners; the cotangents come from it. A face without 3D
    area has no conformal energy (its cotangents are infinite) and adds nothing; its UV triangle
    is then set by its neighbours.
    """
    if _degenerate3(p[0], p[1], p[2]):
        return
    sl = (s0, s1, s2)
    for c in range(3):
        c1 = (c + 1) % 3
        c2 = (c + 2) % 3
        ux = p[c1, 0] - p[c, 0]
        uy = p[c1, 1] - p[c, 1]
        uz = p[c1, 2] - p[c, 2]
        vx = p[c2, 0] - p[c, 0]
        vy = p[c2, 1] - p[c, 1]
        vz = p[c2, 2] - p[c, 2]
        dot = ux * vx + uy * vy + uz * vz
        crx = uy * vz - uz * vy
        cry = uz * vx - ux * vz
        crz = ux * vy - uy * vx
        w = 0.25 * dot / np.sqrt(crx * crx + cry * cry + crz * crz)
        i = sl[c1]
        j = sl[c2]
        for o in range(2):
            m[2 * i + o, 2 * i + o] += w
            m[2 * j + o, 2 * j + o] += w
            m[2 * i + o, 2 * j + o] -= w
            m[2 * j + o, 2 * i + o] -= w
    for c in range(3):
        i = sl[c]
        j = sl[(c + 1) % 3]
        # -1/2 (x_i y_j - x_j y_i)
        m[2 * i, 2 * j + 1] -= 0.25
        m[2 * j + 1, 2 * i] -= 0.25
        m[2 * j, 2 * i + 1] += 0.25
        m[2 * i + 1, 2 * j] += 0.25


@njit(cache=True, error_model="numpy")
def _solve_candidate(k, lf, npre, post, npost, lpos, pnew, b0, b1, new_slot, xfix, nxfix,
                     m, r, rhs, free, phi):
    """Joint LSCM of pre and post patches for one set of constraints; fills ``phi`` (2(k+1)).

    Post faces hold local indices with b0 standing for the merged vertex, which uses unknown
    ``new_slot``. Pins: b0 = (0, 0), b1 = (0, 1); ``xfix[:nxfix]`` slots get first coordinate 0.
    Returns 0, or a rejection code.
    """
    n = 2 * (k + 1)
    for i in range(n):
        for j in range(n):
            m[i, j] = 0.0
    p = np.empty((3, 3))
    for t in range(npre):
        for c in range(3):
            for q in range(3):
                p[c, q] = lpos[lf[t, c], q]
        _add_face_energy(m, lf[t, 0], lf[t, 1], lf[t, 2], p)
    for t in range(npost):
        for c in range(3):
            v = post[t, c]
            for q in range(3):
                p[c, q] = pnew[q] if v == b0 else lpos[v, q]
        s0 = new_slot if post[t, 0] == b0 else post[t, 0]
        s1 = new_slot if post[t, 1] == b0 else post[t, 1]
        s2 = new_slot if post[t, 2] == b0 else post[t, 2]
        _add_face_energy(m, s0, s1, s2, p)
    # Known values.
    fixed = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        phi[i] = 0.0
    fixed[2 * b0] = True
    fixed[2 * b0 + 1] = True
    fixed[2 * b1] = True
    fixed[2 * b1 + 1] = True
    phi[2 * b1 + 1] = 1.0
    if new_slot != k:
        fixed[2 * k] = True
        fixed[2 * k + 1] = True
    for t in range(nxfix):
        fixed[2 * xfix[t]] = True
    nu = 0
    for i in range(n):
        if not fixed[i]:
            free[nu] = i
            nu += 1
    yb = 2 * b1 + 1
    for a in range(nu):
        ia = free[a]
        rhs[a] = -m[ia, yb]
        for c in range(nu):
            r[a, c] = m[ia, free[c]]
    # Cholesky (lower), in place.
    for j in range(nu):
        s = r[j, j]
        for t in range(j):
            s -= r[j, t] * r[j, t]
        if not (s > 0.0):
            return _R_SOLVE
        d = np.sqrt(s)
        r[j, j] = d
        for i in range(j + 1, nu):
            s2 = r[i, j]
            for t in range(j):
                s2 -= r[i, t] * r[j, t]
            r[i, j] = s2 / d
    for i in range(nu):
        s = rhs[i]
        for t in range(i):
            s -= r[i, t] * rhs[t]
        rhs[i] = s / r[i, i]
    for i in range(nu - 1, -1, -1):
        s = rhs[i]
        for t in range(i + 1, nu):
            s -= r[t, i] * rhs[t]
        rhs[i] = s / r[i, i]
    for a in range(nu):
        phi[free[a]] = rhs[a]
    return 0


@njit(cache=True, error_model="numpy")
def _uv_face_ok(ax, ay, bx, by, cx, cy, min_area, min_quality):
    cr = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    if not (cr >= min_area):
        return _R_AREA
    l0 = (bx - cx) ** 2 + (by - cy) ** 2
    l1 = (cx - ax) ** 2 + (cy - ay) ** 2
    l2 = (ax - bx) ** 2 + (ay - by) ** 2
    q = 2.0 * np.sqrt(3.0) * cr / (l0 + l1 + l2)
    if not (q >= min_quality):
        return _R_UVQ
    return 0


@njit(cache=True, error_model="numpy")
def _corner_angle(ax, ay, bx, by, cx, cy):
    """Unsigned angle at a in triangle (a, b, c)."""
    ux, uy = bx - ax, by - ay
    vx, vy = cx - ax, cy - ay
    cs = (ux * vx + uy * vy) / np.sqrt((ux * ux + uy * uy) * (vx * vx + vy * vy))
    if cs > 1.0:
        cs = 1.0
    if cs < -1.0:
        cs = -1.0
    return np.arccos(cs)


@njit(cache=True, error_model="numpy")
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)


@njit(cache=True, error_model="numpy")
def _boundary_simple(lf, npre, phi):
    """Whether the UV boundary loop of the pre patch is a simple polygon.

    Positive face areas and the angle sums do not exclude a patch whose boundary touches or
    overlaps itself: e.g. a mesh-boundary vertex whose faces span a full turn, so that its two
    boundary edges coincide. Point location would then be ambiguous. Non-adjacent boundary edges
    must not meet (touching counts); adjacent ones must not fold onto each other.
    """
    nb = 0
    bi = np.empty(3 * npre, dtype=np.int64)
    bj = np.empty(3 * npre, dtype=np.int64)
    for t in range(npre):
        for c in range(3):
            i = lf[t, c]
            j = lf[t, (c + 1) % 3]
            twin = False
            for t2 in range(npre):
                for c2 in range(3):
                    if lf[t2, c2] == j and lf[t2, (c2 + 1) % 3] == i:
                        twin = True
            if not twin:
                bi[nb] = i
                bj[nb] = j
                nb += 1
    for u in range(nb):
        p0, p1 = bi[u], bj[u]
        ax, ay, bx, by = phi[2 * p0], phi[2 * p0 + 1], phi[2 * p1], phi[2 * p1 + 1]
        for w in range(u + 1, nb):
            q0, q1 = bi[w], bj[w]
            cx, cy, dx, dy = phi[2 * q0], phi[2 * q0 + 1], phi[2 * q1], phi[2 * q1 + 1]
            shared = (p0 == q0) + (p0 == q1) + (p1 == q0) + (p1 == q1)
            if shared >= 2:
                return False  # the same edge twice: not a disc
            if shared == 1:
                # Common vertex o, far ends e and g: reject if they point the same way.
                if p0 == q0 or p0 == q1:
                    ox, oy, ex, ey = ax, ay, bx, by
                else:
                    ox, oy, ex, ey = bx, by, ax, ay
                if p0 == q0 or p1 == q0:
                    gx, gy = dx, dy
                else:
                    gx, gy = cx, cy
                ux, uy, vx, vy = ex - ox, ey - oy, gx - ox, gy - oy
                cr = ux * vy - uy * vx
                dt = ux * vx + uy * vy
                if dt > 0.0 and abs(cr) <= 1e-9 * dt:
                    return False
                continue
            o1 = _orient(ax, ay, bx, by, cx, cy)
            o2 = _orient(ax, ay, bx, by, dx, dy)
            o3 = _orient(cx, cy, dx, dy, ax, ay)
            o4 = _orient(cx, cy, dx, dy, bx, by)
            if o1 * o2 <= 0.0 and o3 * o4 <= 0.0:
                if o1 == 0.0 and o2 == 0.0:
                    # Collinear: they meet only if their extents along the line overlap.
                    if max(ax, bx) < min(cx, dx) or max(cx, dx) < min(ax, bx):
                        continue
                    if max(ay, by) < min(cy, dy) or max(cy, dy) < min(ay, by):
                        continue
                return False
    return True


@njit(cache=True, error_model="numpy")
def _check_uv(k, lf, npre, post, npost, b0, b1, new_slot, phi, params, lpos, pnew):
    for i in range(2 * (k + 1)):
        if np.isnan(phi[i]):
            return _R_NAN
    min_area = params[1]
    max_angle = 2.0 * np.pi + params[2]
    min_q = params[3]
    sa0 = 0.0
    sa1 = 0.0
    for t in range(npre):
        i, j, h = lf[t, 0], lf[t, 1], lf[t, 2]
        mq = 0.0 if _degenerate3(lpos[i], lpos[j], lpos[h]) else min_q
        code = _uv_face_ok(phi[2 * i], phi[2 * i + 1], phi[2 * j], phi[2 * j + 1],
                           phi[2 * h], phi[2 * h + 1], min_area, mq)
        if code != 0:
            return code
        for c in range(3):
            v = lf[t, c]
            if v == b0 or v == b1:
                u = lf[t, (c + 1) % 3]
                w = lf[t, (c + 2) % 3]
                ang = _corner_angle(phi[2 * v], phi[2 * v + 1], phi[2 * u], phi[2 * u + 1],
                                    phi[2 * w], phi[2 * w + 1])
                if v == b0:
                    sa0 += ang
                else:
                    sa1 += ang
    if sa0 > max_angle or sa1 > max_angle:
        return _R_ANGLE
    if not _boundary_simple(lf, npre, phi):
        return _R_BPOLY
    sn = 0.0
    sl = np.empty(3, dtype=np.int64)
    for t in range(npost):
        for c in range(3):
            sl[c] = new_slot if post[t, c] == b0 else post[t, c]
        i, j, h = sl[0], sl[1], sl[2]
        pa = pnew if post[t, 0] == b0 else lpos[post[t, 0]]
        pb = pnew if post[t, 1] == b0 else lpos[post[t, 1]]
        pc = pnew if post[t, 2] == b0 else lpos[post[t, 2]]
        mq = 0.0 if _degenerate3(pa, pb, pc) else min_q
        code = _uv_face_ok(phi[2 * i], phi[2 * i + 1], phi[2 * j], phi[2 * j + 1],
                           phi[2 * h], phi[2 * h + 1], min_area, mq)
        if code != 0:
            return code
        for c in range(3):
            if sl[c] == new_slot:
                u = sl[(c + 1) % 3]
                w = sl[(c + 2) % 3]
                sn += _corner_angle(phi[2 * new_slot], phi[2 * new_slot + 1], phi[2 * u],
                                    phi[2 * u + 1], phi[2 * w], phi[2 * w + 1])
    if sn > max_angle:
        return _R_ANGLE
    return 0


@njit(cache=True, error_model="numpy")
def _distortion(ax, ay, bx, by, cx, cy, q1, q2, q3):
    """sigma_max / sigma_min of the UV -> 3D map of one face."""
    s1, t1, s2, t2, s3, t3 = ax, ay, bx, by, cx, cy
    a2 = (s2 - s1) * (t3 - t1) - (s3 - s1) * (t2 - t1)
    ss = np.empty(3)
    st = np.empty(3)
    for i in range(3):
        ss[i] = (q1[i] * (t2 - t3) + q2[i] * (t3 - t1) + q3[i] * (t1 - t2)) / a2
        st[i] = (q1[i] * (s3 - s2) + q2[i] * (s1 - s3) + q3[i] * (s2 - s1)) / a2
    a = ss[0] * ss[0] + ss[1] * ss[1] + ss[2] * ss[2]
    b = ss[0] * st[0] + ss[1] * st[1] + ss[2] * st[2]
    c = st[0] * st[0] + st[1] * st[1] + st[2] * st[2]
    root = np.sqrt((a - c) * (a - c) + 4.0 * b * b)
    smax = 0.5 * (a + c + root)
    smin = 0.5 * (a + c - root)
    return np.sqrt(smax) / np.sqrt(smin)


@njit(cache=True, error_model="numpy")
def _score(k, lf, npre, post, npost, lpos, pnew, b0, new_slot, phi):
    e_pre = 0.0
    for t in range(npre):
        i, j, h = lf[t, 0], lf[t, 1], lf[t, 2]
        r = _distortion(phi[2 * i], phi[2 * i + 1], phi[2 * j], phi[2 * j + 1], phi[2 * h],
                        phi[2 * h + 1], lpos[i], lpos[j], lpos[h])
        e_pre += r * r
    e_post = 0.0
    sl = np.empty(3, dtype=np.int64)
    q = np.empty((3, 3))
    for t in range(npost):
        for c in range(3):
            v = post[t, c]
            sl[c] = new_slot if v == b0 else v
            for d in range(3):
                q[c, d] = pnew[d] if v == b0 else lpos[v, d]
        i, j, h = sl[0], sl[1], sl[2]
        r = _distortion(phi[2 * i], phi[2 * i + 1], phi[2 * j], phi[2 * j + 1], phi[2 * h],
                        phi[2 * h + 1], q[0], q[1], q[2])
        e_post += r * r
    s = np.sqrt(e_pre) + np.sqrt(e_post)
    if np.isnan(s):
        return 2147483647.0
    return s


@njit(cache=True, error_model="numpy")
def _loop_neighbour(lf, npre, v, other):
    """Patch-boundary neighbour of local vertex ``v`` other than ``other`` (-1 if none)."""
    for t in range(npre):
        for c in range(3):
            i = lf[t, c]
            j = lf[t, (c + 1) % 3]
            if i != v and j != v:
                continue
            # Is the directed edge i -> j without its reverse in the patch?
            rev = False
            for t2 in range(npre):
                for c2 in range(3):
                    if lf[t2, c2] == j and lf[t2, (c2 + 1) % 3] == i:
                        rev = True
            if rev:
                continue
            u = j if i == v else i
            if u != other:
                return u
    return -1


@njit(cache=True, error_model="numpy")
def _flatten(k, lf, npre, post, npost, lpos, pnew, b0, b1, s_bnd, d_bnd, edge_bnd, params,
             m, r, rhs, free, phi, phi_best, xfix):
    """Joint flattening of one collapse with the case analysis of §4.4; returns (code, new_slot).

    ``phi_best`` receives the chosen solution (2(k+1) entries).
    """
    nb = int(s_bnd) + int(d_bnd)
    if nb >= 1:
        # 3D quality of the post faces, with the merged vertex at its placement.
        for t in range(npost):
            pa = pnew if post[t, 0] == b0 else lpos[post[t, 0]]
            pb = pnew if post[t, 1] == b0 else lpos[post[t, 1]]
            pc = pnew if post[t, 2] == b0 else lpos[post[t, 2]]
            qq = _quality3(pa[0], pa[1], pa[2], pb[0], pb[1], pb[2], pc[0], pc[1], pc[2])
            if not (qq >= params[0]):
                return _R_BQ, 0
    if nb == 0:
        code = _solve_candidate(k, lf, npre, post, npost, lpos, pnew, b0, b1, k, xfix, 0,
                                m, r, rhs, free, phi_best)
        if code != 0:
            return code, 0
        return _check_uv(k, lf, npre, post, npost, b0, b1, k, phi_best, params, lpos,
                         pnew), k
    if nb == 1:
        w = b0 if s_bnd else b1
        code = _solve_candidate(k, lf, npre, post, npost, lpos, pnew, b0, b1, w, xfix, 0,
                                m, r, rhs, free, phi_best)
        if code != 0:
            return code, 0
        return _check_uv(k, lf, npre, post, npost, b0, b1, w, phi_best, params, lpos,
                         pnew), w
    if not edge_bnd:
        return _R_LINK, 0
    # Case 2: the collapsed edge is on the boundary; three candidate solves.
    a_ = _loop_neighbour(lf, npre, b0, b1)
    c_ = _loop_neighbour(lf, npre, b1, b0)
    if a_ < 0 or c_ < 0 or a_ == c_:
        return _R_TOPO, 0
    best = np.inf
    best_slot = -1
    best_code = _R_SOLVE
    n = 2 * (k + 1)
    for cand in range(3):
        if cand == 0:
            slot = b0
            xfix[0] = c_
            nx = 1
        elif cand == 1:
            slot = b1
            xfix[0] = a_
            nx = 1
        else:
            slot = k
            xfix[0] = a_
            xfix[1] = c_
            xfix[2] = k
            nx = 3
        code = _solve_candidate(k, lf, npre, post, npost, lpos, pnew, b0, b1, slot, xfix, nx,
                                m, r, rhs, free, phi)
        if code != 0:
            continue
        sc = _score(k, lf, npre, post, npost, lpos, pnew, b0, slot, phi)
        if best_slot < 0 or sc < best:
            best = sc
            best_slot = slot
            best_code = 0
            for i in range(n):
                phi_best[i] = phi[i]
    if best_slot < 0:
        return best_code, 0
    return _check_uv(k, lf, npre, post, npost, b0, b1, best_slot, phi_best, params,
                     lpos, pnew), best_slot


@njit(cache=True, error_model="numpy")
def _run(x, faces, n_real_faces, inf_v, edges, emap, ef, ei, q, ecost, eplace, stamp, visit,
         hc, he, hpos, state, rej, mode, target_faces, target_vertices, max_collapses, params,
         do_ssp, max_patch, lab_off, lab, ruv, rnew, rb, fc_off, fc_id, fc_loc):
    """Greedy collapse loop; runs at most ``max_collapses`` successful collapses and returns.

    All state lives in the arrays, so the caller may call again to continue (progress bars).
    """
    maxfan = 4 * max_patch + 8
    fs = np.empty(maxfan, dtype=np.int64)
    fd = np.empty(maxfan, dtype=np.int64)
    ns = np.empty(2 * maxfan, dtype=np.int64)
    nd = np.empty(2 * maxfan, dtype=np.int64)
    pre = np.empty(2 * maxfan, dtype=np.int64)
    loc = np.empty(6 * maxfan, dtype=np.int64)
    lf = np.empty((max_patch, 3), dtype=np.int64)
    post = np.empty((max_patch, 3), dtype=np.int64)
    lpos = np.empty((max_patch, 3))
    nmax = 2 * (max_patch + 1)
    m = np.empty((nmax, nmax))
    rr = np.empty((nmax, nmax))
    rhs = np.empty(nmax)
    free = np.empty(nmax, dtype=np.int64)
    phi = np.empty(nmax)
    phi_best = np.empty(nmax)
    xfix = np.empty(4, dtype=np.int64)
    pnew = np.empty(3)
    ptmp = np.empty(3)
    fs_sv = np.empty(2, dtype=np.int64)
    killed = np.empty(2, dtype=np.int64)
    done = 0
    while done < max_collapses:
        if target_faces >= 0 and state[_S_FACES] <= target_faces:
            state[_S_STATUS] = STATUS_REACHED
            return
        if target_vertices >= 0 and state[_S_VERTS] <= target_vertices:
            state[_S_STATUS] = STATUS_REACHED
            return
        # Pop the cheapest valid edge.
        e = -1
        while state[_S_HEAP] > 0:
            if hc[0] == np.inf:
                break
            ce = he[0]
            state[_S_HEAP] = heap_pop(hc, he, hpos, state[_S_HEAP])
            if stamp[ce] >= 0:
                e = ce
                break
        if e < 0:
            state[_S_STATUS] = STATUS_STALLED
            return
        state[_S_ATTEMPTS] += 1
        fs_sv[0] = edges[e, 0]
        fs_sv[1] = edges[e, 1]
        code = _attempt(e, x, q, faces, n_real_faces, inf_v, edges, emap, ef, ei, eplace, stamp,
                        state, params, do_ssp, max_patch, lab_off, lab, ruv, rnew, rb, fc_off,
                        fc_id, fc_loc, fs, fd, ns, nd, pre, loc, lf, post, lpos, m, rr, rhs, free,
                        phi, phi_best, xfix, pnew, killed)
        if code > 0:
            rej[code] += 1
            ecost[e] = np.inf  # back into the queue at +inf until a neighbour refreshes it
            state[_S_HEAP] = heap_set(hc, he, hpos, state[_S_HEAP], e, np.inf)
            continue
        for t in range(2):
            state[_S_HEAP] = heap_remove(hc, he, hpos, state[_S_HEAP], killed[t])
        nfs = -code // 100000
        nfd = -code % 100000
        sv = min(fs_sv[0], fs_sv[1])
        done += 1
        # Refresh every edge of the faces around the two endpoints that are still alive.
        tag = state[_S_ATTEMPTS]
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
                if ea != sv and eb != sv and (ecost[ed] < np.inf or ea == inf_v or eb == inf_v):
                    # Neither endpoint changed and the queued entry is current: re-pushing the
                    # same (cost, edge) would not change the pop order.
                    continue
                cost = edge_cost(mode, edges[ed, 0], edges[ed, 1], inf_v, x, q, ptmp)
                ecost[ed] = cost
                eplace[ed, 0] = ptmp[0]
                eplace[ed, 1] = ptmp[1]
                eplace[ed, 2] = ptmp[2]
                state[_S_HEAP] = heap_set(hc, he, hpos, state[_S_HEAP], ed, cost)


@njit(cache=True, error_model="numpy")
def _attempt(e, x, q, faces, n_real_faces, inf_v, edges, emap, ef, ei, eplace, stamp, state,
             params, do_ssp, max_patch, lab_off, lab, ruv, rnew, rb, fc_off, fc_id, fc_loc, fs,
             fd, ns, nd, pre, loc, lf, post, lpos, m, rr, rhs, free, phi, phi_best, xfix, pnew,
             killed):
    """Try to collapse edge ``e``; returns a rejection code > 0, or -(100000 nfs + nfd).

    On success ``killed`` receives the two side edges that the collapse merged away.
    """
    s = min(edges[e, 0], edges[e, 1])
    d = max(edges[e, 0], edges[e, 1])
    if d == inf_v or s == d or s < 0:
        return _R_TOPO
    f1 = ef[e, 0]
    f2 = ef[e, 1]
    nfs = fan(s, f1, faces, emap, ef, fs)
    nfd = fan(d, f1, faces, emap, ef, fd)
    if nfs < 0 or nfd < 0:
        return _R_LARGE
    # Neighbour sets and the link condition.
    nns = 0
    for t in range(nfs):
        f = fs[t]
        for c in range(3):
            v = faces[f, c]
            if v != s:
                ns[nns] = v
                nns += 1
    _sort_small(ns, nns)
    nns = _unique_sorted(ns, nns)
    nnd = 0
    for t in range(nfd):
        f = fd[t]
        for c in range(3):
            v = faces[f, c]
            if v != d:
                nd[nnd] = v
                nnd += 1
    _sort_small(nd, nnd)
    nnd = _unique_sorted(nd, nnd)
    if nns < 2 or nnd < 2 or (nns == 3 and nnd == 3):
        return _R_LINK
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
    if common != 2:
        return _R_LINK
    s_bnd = ns[nns - 1] == inf_v
    d_bnd = nd[nnd - 1] == inf_v
    edge_bnd = f1 >= n_real_faces or f2 >= n_real_faces
    # Pre patch: real faces around s or d, unique, ascending.
    npre = 0
    for t in range(nfs):
        if fs[t] < n_real_faces:
            pre[npre] = fs[t]
            npre += 1
    for t in range(nfd):
        if fd[t] < n_real_faces:
            pre[npre] = fd[t]
            npre += 1
    _sort_small(pre, npre)
    npre = _unique_sorted(pre, npre)
    if npre <= 2:
        return _R_SMALL
    if npre > max_patch:
        return _R_LARGE
    p0 = eplace[e, 0]
    p1 = eplace[e, 1]
    p2 = eplace[e, 2]
    pnew[0] = p0
    pnew[1] = p1
    pnew[2] = p2
    if do_ssp:
        nl = 0
        for t in range(npre):
            for c in range(3):
                loc[nl] = faces[pre[t], c]
                nl += 1
        _sort_small(loc, nl)
        k = _unique_sorted(loc, nl)
        if k > max_patch:
            return _R_LARGE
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
        code, new_slot = _flatten(k, lf, npre, post, npost, lpos, pnew, b0, b1, s_bnd, d_bnd,
                                  edge_bnd, params, m, rr, rhs, free, phi, phi_best, xfix)
        if code != 0:
            return code
        # Record.
        r = state[_S_NREC]
        o = state[_S_NV]
        for t in range(k):
            lab[o + t] = loc[t]
            ruv[o + t, 0] = phi_best[2 * t]
            ruv[o + t, 1] = phi_best[2 * t + 1]
        rnew[r, 0] = phi_best[2 * new_slot]
        rnew[r, 1] = phi_best[2 * new_slot + 1]
        rb[r, 0] = b0
        rb[r, 1] = b1
        of = state[_S_NF]
        for t in range(npre):
            fc_id[of + t] = pre[t]
            for c in range(3):
                fc_loc[of + t, c] = lf[t, c]
        state[_S_NREC] = r + 1
        state[_S_NV] = o + k
        state[_S_NF] = of + npre
        lab_off[r + 1] = o + k
        fc_off[r + 1] = of + npre
    _collapse(e, s, d, faces, edges, emap, ef, ei, fd, nfd, stamp, killed)
    x[s, 0] = p0
    x[s, 1] = p1
    x[s, 2] = p2
    x[d, 0] = p0
    x[d, 1] = p1
    x[d, 2] = p2
    for j in range(10):
        q[s, j] += q[d, j]
    killed = 0
    if f1 < n_real_faces:
        killed += 1
    if f2 < n_real_faces:
        killed += 1
    state[_S_FACES] -= killed
    state[_S_VERTS] -= 1
    return -(100000 * nfs + nfd)


@njit(cache=True, error_model="numpy")
def _collapse(e, s, d, faces, edges, emap, ef, ei, fd, nfd, stamp, killed):
    """Collapse edge e = (s, d) into s: kill its two faces and the two d-side edges.

    Dead edges get ``stamp`` -1; the two killed side edges are written to ``killed``.
    """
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
def _initial_costs(mode, edges, inf_v, x, q, ecost, eplace, hc, he, hpos):
    ptmp = np.empty(3)
    ne = edges.shape[0]
    for ed in range(ne):
        c = edge_cost(mode, edges[ed, 0], edges[ed, 1], inf_v, x, q, ptmp)
        ecost[ed] = c
        eplace[ed, 0] = ptmp[0]
        eplace[ed, 1] = ptmp[1]
        eplace[ed, 2] = ptmp[2]
        hc[ed] = c
        he[ed] = ed
    heap_build(hc, he, hpos, ne)


# --- cleaning ---------------------------------------------------------------------------------


def clean_for_decimation(vertices: np.ndarray, faces: np.ndarray):
    """Drop degenerate (repeated index) and duplicate faces and unreferenced vertices.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int

    Returns
    -------
    vertices : (V', 3) float64
    faces : (F', 3) int64
        Renumbered; vertex and face order of the input are kept.
    vertex_ids : (V',) int64
        Input index of each kept vertex.
    face_ids : (F',) int64
        Input index of each kept face (the first of a duplicate group).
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
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    keep = np.flatnonzero(ok)
    srt = np.sort(f[keep], axis=1)
    n = np.int64(len(v))
    if len(v) < 2**21:  # one int64 key per face: (a n + b) n + c < 2^63
        _, first = np.unique((srt[:, 0] * n + srt[:, 1]) * n + srt[:, 2], return_index=True)
    else:
        _, first = np.unique(srt, axis=0, return_index=True)
    keep = keep[np.sort(first)]
    fk = f[keep]
    used = np.zeros(len(v), dtype=bool)
    used[fk.ravel()] = True
    vids = np.flatnonzero(used)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[vids] = np.arange(len(vids))
    return v[vids].copy(), remap[fk], vids.astype(np.int64), keep.astype(np.int64)


# --- record validation ------------------------------------------------------------------------


def record_uv_areas(dec: Decimation) -> tuple[np.ndarray, np.ndarray]:
    """Signed UV cross products (twice the area) of every pre and post face of every record.

    Parameters
    ----------
    dec : Decimation

    Returns
    -------
    pre : (sum f,) float64
        One value per pre face, in record order. Positive means correctly oriented.
    post : (sum f - dropped,) float64
        One value per post face (pre faces without both b0 and b1, b1 relabelled to b0, the
        merged vertex at ``new_uv``). Every value is at least ``SSPConfig.uv_min_area`` for a
        valid decimation.
    """
    nrec = dec.n_records
    rec = np.repeat(np.arange(nrec), np.diff(dec.face_off))
    fl = dec.face_local.astype(np.int64)
    base = dec.label_off[:-1][rec][:, None]
    t = dec.uv[base + fl]
    pre = _cross2(t)
    b0 = dec.b[rec, 0].astype(np.int64)[:, None]
    b1 = dec.b[rec, 1].astype(np.int64)[:, None]
    keep = ~((fl == b0).any(axis=1) & (fl == b1).any(axis=1))
    post_l = np.where(fl == b1, b0, fl)[keep]
    tp = dec.uv[base[keep] + post_l]
    is_new = post_l == b0[keep]
    tp[is_new] = dec.new_uv[np.broadcast_to(rec[keep][:, None], is_new.shape)[is_new]]
    return pre, _cross2(tp)


def _cross2(t: np.ndarray) -> np.ndarray:
    return ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
            - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))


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


def _connectivity(v: np.ndarray, f: np.ndarray, vids: np.ndarray):
    """Manifold checks, the infinity-vertex closure and edge flaps of a cleaned mesh."""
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
    return closed, edges, emap, ef, ei


def _weld_coincident(v, f, closed, edges, emap, ef, ei, cfg):
    """Collapse every edge with coincident endpoints that the link condition allows.

    Returns None if there is no such edge, else ``(keep_v, keep_f, faces, fine_of, n)``: the kept
    vertex and face indices, the welded faces in kept-vertex numbering, the kept-vertex index of
    every vertex of ``v`` (its survivor, at the same position), and the number of welds.
    """
    nv, nf = len(v), len(f)
    a = edges[:, 0]
    b = np.minimum(edges[:, 1], nv - 1)
    zero = (edges[:, 1] < nv) & np.all(v[a] == v[b], axis=1)
    if not np.any(zero):
        return None
    x = np.vstack([v, np.full((1, 3), np.inf)])
    q = np.zeros((nv + 1, 10))
    out = _decimate_arrays(x, closed, nf, nv, edges, emap, ef, ei, q, COST_ZERO_LENGTH, -1, -1,
                           replace(cfg, ssp=False), False, None, time.perf_counter(), quiet=True)
    faces_end = out[10]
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
    return keep_v, keep_f, remap[fw], fine_of, n


# --- driver -----------------------------------------------------------------------------------

_COSTS = {"qslim": COST_QSLIM, "midpoint": COST_MIDPOINT}
_COMPILED = False


def decimate(vertices: np.ndarray, faces: np.ndarray, *, target_vertices: int | None = None,
             target_faces: int | None = None, cost: str = "qslim",
             config: SSPConfig | None = None, progress: bool = False,
             callback=None) -> Decimation:
    """QSlim edge-collapse decimation with successive self-parameterization.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
        An edge- and vertex-manifold, consistently oriented triangle mesh. Boundaries and several
        components are fine. Degenerate and duplicate faces and unreferenced vertices are removed
        first (``Decimation.fine_vertex_ids`` / ``fine_face_ids`` relate the result to the input).
    target_vertices : int, optional
        Stop when at most this many vertices are left.
    target_faces : int, optional
        Stop when at most this many faces are left (the reference method's criterion).
    cost : {"qslim", "midpoint"}
        Quadric error with optimal placement, or shortest edge with midpoint placement.
    config : SSPConfig, optional
    progress : bool
        Show a tqdm progress bar.
    callback : callable, optional
        Called as ``callback(n_collapses_done, n_collapses_expected)`` between chunks.

    Returns
    -------
    Decimation

    Raises
    ------
    NonManifoldError
        For non-manifold edges or vertices, or inconsistent orientation.
    ConfigError
        For an unknown cost or a missing/invalid target.
    """
    cfg = config or SSPConfig()
    if cost not in _COSTS:
        raise ConfigError(f"cost must be one of {sorted(_COSTS)}, got {cost!r}")
    if target_vertices is None and target_faces is None:
        raise ConfigError("give target_vertices or target_faces")
    t0 = time.perf_counter()
    v, f, vids, fids = clean_for_decimation(vertices, faces)
    nv, nf = len(v), len(f)
    tv = -1 if target_vertices is None else int(target_vertices)
    tf = -1 if target_faces is None else int(target_faces)
    if target_vertices is not None and tv < 4:
        raise ConfigError(f"target_vertices must be at least 4, got {target_vertices}")
    if target_faces is not None and tf < 4:
        raise ConfigError(f"target_faces must be at least 4, got {target_faces}")
    check_manifold(f, nv, vertex_ids=vids)
    input_to_fine = np.full(len(np.asarray(vertices).reshape(-1, 3)), -1, dtype=np.int64)
    input_to_fine[vids] = np.arange(nv)
    n_split = 0
    try:
        closed, edges, emap, ef, ei = _connectivity(v, f, vids)
    except NonManifoldError:
        if not cfg.split_nonmanifold_vertices:
            raise
        f, src = split_nonmanifold_vertices(f, nv)
        n_split = len(src) - nv
        log.info("split %d non-manifold vertex fans into separate vertices", n_split)
        v, vids = v[src], vids[src]
        nv = len(v)
        closed, edges, emap, ef, ei = _connectivity(v, f, vids)
    welded = 0
    if cfg.weld_coincident:
        w_out = _weld_coincident(v, f, closed, edges, emap, ef, ei, cfg)
        if w_out is not None:
            keep_v, keep_f, f, fine_of, welded = w_out
            input_to_fine = np.where(input_to_fine >= 0, fine_of[np.maximum(input_to_fine, 0)],
                                     -1)
            v, vids, fids = v[keep_v], vids[keep_v], fids[keep_f]
            nv, nf = len(v), len(f)
            closed, edges, emap, ef, ei = _connectivity(v, f, vids)
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    w = cfg.regularizer * (diag * diag if cfg.regularizer_relative and diag > 0 else 1.0)
    q = vertex_quadrics(v, closed, nf, w)
    x = np.vstack([v, np.full((1, 3), np.inf)])
    mode = _COSTS[cost]
    dec = _decimate_arrays(x, closed, nf, nv, edges, emap, ef, ei, q, mode, tf, tv, cfg,
                           progress, callback, t0)
    (lab_off, lab, ruv, rnew, rb, fc_off, fc_id, fc_loc, state, rej, faces_end, x_end,
     timings) = dec
    # Coarse mesh.
    alive = np.flatnonzero(faces_end[:nf, 0] >= 0)
    cf_lab = faces_end[alive]
    used = np.unique(cf_lab.ravel())
    inv = np.full(nv + 1, -1, dtype=np.int64)
    inv[used] = np.arange(len(used))
    face_to_coarse = np.full(nf, -1, dtype=np.int64)
    face_to_coarse[alive] = np.arange(len(alive))
    # Face -> records index.
    nrec = int(state[_S_NREC])
    n_fc = int(fc_off[nrec])
    fc_id = fc_id[:n_fc]
    rec_of = np.repeat(np.arange(nrec, dtype=np.int64), np.diff(fc_off[: nrec + 1]))
    order = np.argsort(fc_id, kind="stable")
    face_rec = rec_of[order].astype(np.int32)
    face_rec_off = np.zeros(nf + 1, dtype=np.int64)
    np.cumsum(np.bincount(fc_id, minlength=nf), out=face_rec_off[1:])
    n_lab = int(lab_off[nrec])
    rejections = {REJECT_NAMES[i]: int(rej[i]) for i in range(1, len(REJECT_NAMES))}
    return Decimation(
        vertices=x_end[used].copy(),
        faces=inv[cf_lab],
        vertex_labels=used.astype(np.int64),
        face_birth=alive.astype(np.int64),
        face_to_coarse=face_to_coarse,
        fine_vertices=v,
        fine_faces=f,
        fine_vertex_ids=vids,
        fine_face_ids=fids,
        label_off=lab_off[: nrec + 1].copy(),
        labels=lab[:n_lab].copy(),
        uv=ruv[:n_lab].copy(),
        new_uv=rnew[:nrec].copy(),
        b=rb[:nrec].copy(),
        face_off=fc_off[: nrec + 1].copy(),
        face_ids=fc_id.copy(),
        face_local=fc_loc[:n_fc].copy(),
        face_rec_off=face_rec_off,
        face_rec=face_rec,
        reached=bool(state[_S_STATUS] == STATUS_REACHED),
        cost=cost,
        rejections=rejections,
        timings=timings,
        input_to_fine=input_to_fine,
        welded=welded,
        split=n_split,
    )


def _decimate_arrays(x, closed, nf, nv, edges, emap, ef, ei, q, mode, tf, tv, cfg, progress,
                     callback, t0, quiet=False):
    global _COMPILED
    ne = len(edges)
    hc = np.empty(ne)
    he = np.empty(ne, dtype=np.int64)
    hpos = np.full(ne, -1, dtype=np.int64)
    ecost = np.empty(ne)
    eplace = np.empty((ne, 3))
    stamp = np.zeros(ne, dtype=np.int64)
    visit = np.full(ne, -1, dtype=np.int64)
    faces = closed.copy()
    x = x.copy()
    tc = time.perf_counter()
    _initial_costs(mode, edges, nv, x, q, ecost, eplace, hc, he, hpos)
    t_init = time.perf_counter() - tc
    state = np.zeros(_N_STATE, dtype=np.int64)
    state[_S_HEAP] = ne
    state[_S_FACES] = nf
    state[_S_VERTS] = nv
    rej = np.zeros(len(REJECT_NAMES), dtype=np.int64)
    params = np.array([cfg.boundary_quality, cfg.uv_min_area, cfg.angle_tol,
                       cfg.uv_min_quality])
    if tv >= 0:
        expected = max(nv - tv, 0)
    else:
        expected = max((nf - tf) // 2, 0)
    nrec_cap = expected + 16
    do_ssp = bool(cfg.ssp)
    mp = int(cfg.max_patch)
    lab_cap = max(16 * nrec_cap, 1024) if do_ssp else 1
    fc_cap = lab_cap
    lab_off = np.zeros(nrec_cap + 1 if do_ssp else 1, dtype=np.int64)
    fc_off = np.zeros_like(lab_off)
    lab = np.empty(lab_cap, dtype=np.int32)
    ruv = np.empty((lab_cap, 2))
    rnew = np.empty((nrec_cap if do_ssp else 1, 2))
    rb = np.empty((nrec_cap if do_ssp else 1, 2), dtype=np.int16)
    fc_id = np.empty(fc_cap, dtype=np.int32)
    fc_loc = np.empty((fc_cap, 3), dtype=np.int8)
    chunk = 4096
    bar = None
    if progress:
        from nmc.progress import progress_bar as tqdm

        bar = tqdm(total=expected, desc="SSP decimation", unit="collapse", leave=False)
    t_setup = time.perf_counter() - t0
    t_loop = 0.0
    t_compile = 0.0
    first = True
    while state[_S_STATUS] == STATUS_RUNNING:
        if do_ssp:
            # Make room for one more chunk of records.
            nrec = int(state[_S_NREC])
            if nrec + chunk + 1 > len(lab_off) - 1:
                grow = nrec + 2 * chunk + 2
                lab_off = np.concatenate([lab_off, np.zeros(grow - len(lab_off) + 1, np.int64)])
                fc_off = np.concatenate([fc_off, np.zeros(grow - len(fc_off) + 1, np.int64)])
                rnew = np.concatenate([rnew, np.empty((grow - len(rnew), 2))])
                rb = np.concatenate([rb, np.empty((grow - len(rb), 2), np.int16)])
            need = int(max(state[_S_NV], state[_S_NF])) + chunk * mp
            if need > len(lab):
                newcap = max(need, 2 * len(lab))
                lab = np.concatenate([lab, np.empty(newcap - len(lab), np.int32)])
                ruv = np.concatenate([ruv, np.empty((newcap - len(ruv), 2))])
                fc_id = np.concatenate([fc_id, np.empty(newcap - len(fc_id), np.int32)])
                fc_loc = np.concatenate([fc_loc, np.empty((newcap - len(fc_loc), 3), np.int8)])
        before = int(state[_S_VERTS])
        ts = time.perf_counter()
        n_run = 1 if (first and not _COMPILED) else chunk
        _run(x, faces, nf, nv, edges, emap, ef, ei, q, ecost, eplace, stamp, visit, hc, he, hpos,
             state, rej, mode, tf, tv, n_run, params, do_ssp, mp, lab_off, lab, ruv, rnew, rb,
             fc_off, fc_id, fc_loc)
        dt = time.perf_counter() - ts
        if first and not _COMPILED:
            t_compile = dt
        else:
            t_loop += dt
        first = False
        _COMPILED = True
        n_done = before - int(state[_S_VERTS])
        if bar is not None:
            bar.update(n_done)
        if callback is not None:
            callback(nv - int(state[_S_VERTS]), expected)
    if bar is not None:
        bar.close()
    if state[_S_STATUS] == STATUS_STALLED and not quiet:
        log.warning(
            "SSP decimation stopped early at %d vertices / %d faces (target not reached): no "
            "valid collapse left; rejections %s", int(state[_S_VERTS]), int(state[_S_FACES]),
            {REJECT_NAMES[i]: int(rej[i]) for i in range(1, len(REJECT_NAMES)) if rej[i]},
        )
    timings = {"setup_s": t_setup + t_init, "compile_s": t_compile, "loop_s": t_loop,
               "attempts": int(state[_S_ATTEMPTS])}
    return (lab_off, lab, ruv, rnew, rb, fc_off, fc_id, fc_loc, state, rej, faces, x, timings)


def warmup() -> float:
    """Compile (or load from the numba cache) every decimation and query kernel; returns seconds.

    Benchmarks call this first so that compile time is reported apart from run time.
    """
    from nmc.decimate import query

    t0 = time.perf_counter()
    # An open, bordered strip of a torus-like grid exercises all three flattening cases.
    n = 8
    u, w = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    verts = np.c_[u.ravel(), w.ravel(), 0.1 * np.sin(u.ravel() + 2 * w.ravel())].astype(float)
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])
    for cost in ("qslim", "midpoint"):
        dec = decimate(verts, faces, target_vertices=20, cost=cost)
        fq, bq = query.vertex_queries(dec.fine_faces, len(dec.fine_vertices))
        m = query.fine_to_coarse(dec, fq, bq)
        query.coarse_to_fine(dec, m.face, m.barycentric)
    return time.perf_counter() - t0
