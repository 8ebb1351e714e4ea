"""Joint conformal flattening of one edge collapse (paper §3.1, "Successive Self-Parameterization").

For a candidate collapse of edge (s, d) into a merged vertex, the faces around s and d (the "pre"
patch) and the faces around the merged vertex (the "post" patch) are flattened in one least-squares
conformal (LSCM) solve with a shared boundary, so that both tile the same planar polygon (spec
docs/ssp.md §4.4). The solution is then checked (positive UV areas, UV quality, angle sums, a simple
boundary polygon); a collapse that fails is rejected with one of :data:`REJECT_NAMES`.

Local patch (:class:`Patch`)::

    faces[:n_pre]   (n_pre, 3)  int64    pre faces in local vertex indices 0..k-1
    post[:n_post]   (n_post, 3) int64    post faces; local index b0 stands for the merged vertex
    pos[:k]         (k, 3)      float64  3D positions of the local vertices
    p_new           (3,)        float64  3D placement of the merged vertex

Unknowns ``phi`` (2(k+1),): the UV of local vertex i at ``phi[2i], phi[2i+1]``; slot k is the
merged vertex when it gets its own unknown (cases 0 and 2), else it reuses b0's or b1's slot.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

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
(R_LINK, R_SMALL, R_LARGE, R_BQ, R_NAN, R_AREA, R_ANGLE, R_UVQ, R_SOLVE, R_TOPO,
 R_BPOLY) = range(1, 12)

#: A 3D face is degenerate when ``|cross(e1, e2)| <= DEGENERATE_3D * longest_edge**2``. Such faces
#: (e.g. from position quantization) are left out of the conformal energy and of the UV quality
#: test; their UV triangles must still have positive area.
DEGENERATE_3D = 1e-12

#: One collapse's local patch (module docstring). ``s_bnd``/``d_bnd``: whether s/d lie on the
#: mesh boundary; ``edge_bnd``: whether the edge (s, d) does.
Patch = namedtuple("Patch", "k faces n_pre post n_post pos p_new b0 b1 s_bnd d_bnd edge_bnd")

#: Acceptance thresholds of a flattening; the like-named fields of
#: :class:`~nmc.decimate.ssp.SSPConfig`.
Limits = namedtuple("Limits", "boundary_quality uv_min_area angle_tol uv_min_quality")

#: Work arrays of the solves for patches of up to n = 2(max_patch + 1) unknowns: ``m``, ``r``
#: (n, n) system and its Cholesky factor, ``rhs`` (n,), ``free`` (n,) int64 free unknowns, ``phi``
#: (n,) a candidate, ``phi_best`` (n,) the accepted solution, ``xfix`` (4,) int64 slots whose
#: first coordinate is pinned.
Workspace = namedtuple("Workspace", "m r rhs free phi phi_best xfix")

#: Outcome of :func:`flatten`: ``code`` (0 or a rejection code) and ``new_slot``, the unknown that
#: holds the merged vertex's UV in ``Workspace.phi_best``.
Flattening = namedtuple("Flattening", "code new_slot")


@njit(cache=True, error_model="numpy")
def new_workspace(max_patch):
    """Workspace for patches of up to ``max_patch`` vertices."""
    n = 2 * (max_patch + 1)
    return Workspace(np.empty((n, n)), np.empty((n, n)), np.empty(n), np.empty(n, dtype=np.int64),
                     np.empty(n), np.empty(n), np.empty(4, dtype=np.int64))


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
def _assemble(dims, lf, post, lpos, pnew, new_slot, m):
    """Conformal energy of the pre and the post faces as one (2(k+1), 2(k+1)) matrix ``m``.

    ``dims`` is (k, n_pre, n_post, b0, b1) and ``lf``, ``post``, ``lpos``, ``pnew`` are the
    :class:`Patch` arrays. The merged vertex (local b0 in the post faces) uses unknown
    ``new_slot``.
    """
    k, npre, npost, b0, _b1 = dims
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


@njit(cache=True, error_model="numpy")
def _cholesky_solve(r, rhs, nu):
    """Solve ``r[:nu, :nu] x = rhs[:nu]`` in place (x in ``rhs``) by a lower Cholesky factor.

    Returns False if the matrix is not positive definite.
    """
    for j in range(nu):
        s = r[j, j]
        for t in range(j):
            s -= r[j, t] * r[j, t]
        if not (s > 0.0):
            return False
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
    return True


@njit(cache=True, error_model="numpy")
def _solve_pinned(dims, new_slot, n_fixed, m, r, rhs, free, xfix, phi):
    """Minimize the assembled energy ``m`` under the pins; fills ``phi`` (2(k+1)).

    Pins: b0 = (0, 0), b1 = (0, 1), the merged vertex's own unknown k when it uses another
    slot (``new_slot != k``), and first coordinate 0 for the slots ``xfix[:n_fixed]``. ``r``,
    ``rhs``, ``free`` are work arrays (:class:`Workspace`). Returns 0, or a rejection code.
    """
    k, _npre, _npost, b0, b1 = dims
    n = 2 * (k + 1)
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
    for t in range(n_fixed):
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
    if not _cholesky_solve(r, rhs, nu):
        return R_SOLVE
    for a in range(nu):
        phi[free[a]] = rhs[a]
    return 0

@njit(cache=True, error_model="numpy")
def _uv_face_ok(ax, ay, bx, by, cx, cy, min_area, min_quality):
    cr = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    if not (cr >= min_area):
        return R_AREA
    l0 = (bx - cx) ** 2 + (by - cy) ** 2
    l1 = (cx - ax) ** 2 + (cy - ay) ** 2
    l2 = (ax - bx) ** 2 + (ay - by) ** 2
    q = 2.0 * np.sqrt(3.0) * cr / (l0 + l1 + l2)
    if not (q >= min_quality):
        return R_UVQ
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
def _check_uv(dims, lf, post, lpos, pnew, new_slot, phi, limits):
    """Acceptance tests of a solution ``phi`` (arguments as :func:`_assemble`); 0 or a code."""
    k, npre, npost, b0, b1 = dims
    for i in range(2 * (k + 1)):
        if np.isnan(phi[i]):
            return R_NAN
    min_area = limits.uv_min_area
    max_angle = 2.0 * np.pi + limits.angle_tol
    min_q = limits.uv_min_quality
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
        return R_ANGLE
    if not _boundary_simple(lf, npre, phi):
        return R_BPOLY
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
        return R_ANGLE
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
def _score(dims, lf, post, lpos, pnew, new_slot, phi):
    """Root summed squared distortion of pre plus that of post (case 2 selection)."""
    _k, npre, npost, b0, _b1 = dims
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
def flatten(patch, limits, ws):
    """Joint flattening of one collapse with the case analysis of spec §4.4.

    Parameters
    ----------
    patch : Patch
    limits : Limits
    ws : Workspace
        Sized for at least ``patch.k`` vertices; ``ws.phi_best`` receives the chosen solution
        (2(k+1) entries).

    Returns
    -------
    Flattening
        ``code`` 0 or a rejection code, and the merged vertex's unknown ``new_slot``.
    """
    # The arrays are read out of the tuples once here: the helpers take them as arguments.
    k = patch.k
    b0 = patch.b0
    b1 = patch.b1
    dims = (k, patch.n_pre, patch.n_post, b0, b1)
    lf = patch.faces
    post = patch.post
    lpos = patch.pos
    pnew = patch.p_new
    m = ws.m
    r = ws.r
    rhs = ws.rhs
    free = ws.free
    phi = ws.phi
    phi_best = ws.phi_best
    xfix = ws.xfix
    nb = int(patch.s_bnd) + int(patch.d_bnd)
    if nb >= 1:
        # 3D quality of the post faces, with the merged vertex at its placement.
        for t in range(patch.n_post):
            pa = pnew if post[t, 0] == b0 else lpos[post[t, 0]]
            pb = pnew if post[t, 1] == b0 else lpos[post[t, 1]]
            pc = pnew if post[t, 2] == b0 else lpos[post[t, 2]]
            qq = _quality3(pa[0], pa[1], pa[2], pb[0], pb[1], pb[2], pc[0], pc[1], pc[2])
            if not (qq >= limits.boundary_quality):
                return Flattening(R_BQ, 0)
    if nb <= 1:
        # Case 0: the merged vertex gets its own unknown; case 1: it takes the boundary
        # endpoint's.
        w = k if nb == 0 else (b0 if patch.s_bnd else b1)
        _assemble(dims, lf, post, lpos, pnew, w, m)
        code = _solve_pinned(dims, w, 0, m, r, rhs, free, xfix, phi_best)
        if code != 0:
            return Flattening(code, 0)
        return Flattening(_check_uv(dims, lf, post, lpos, pnew, w, phi_best, limits), w)
    if not patch.edge_bnd:
        return Flattening(R_LINK, 0)
    # Case 2: the collapsed edge is on the boundary; three candidate solves.
    a_ = _loop_neighbour(lf, patch.n_pre, b0, b1)
    c_ = _loop_neighbour(lf, patch.n_pre, b1, b0)
    if a_ < 0 or c_ < 0 or a_ == c_:
        return Flattening(R_TOPO, 0)
    best = np.inf
    best_slot = -1
    best_code = R_SOLVE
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
        _assemble(dims, lf, post, lpos, pnew, slot, m)
        code = _solve_pinned(dims, slot, nx, m, r, rhs, free, xfix, phi)
        if code != 0:
            continue
        sc = _score(dims, lf, post, lpos, pnew, slot, phi)
        if best_slot < 0 or sc < best:
            best = sc
            best_slot = slot
            best_code = 0
            for i in range(n):
                phi_best[i] = phi[i]
    if best_slot < 0:
        return Flattening(best_code, 0)
    return Flattening(_check_uv(dims, lf, post, lpos, pnew, best_slot, phi_best, limits),
                      best_slot)
