"""Point maps between the original and the decimated surface through the SSP collapse records.

Implements the query side of successive self-parameterization (§3.1 of *Mesh Compression with
Quantized Neural Displacement Fields*; the map f_SSP of §3.3). A point is a (face id, barycentric)
pair; the face's current vertex labels define the corner order. A query walks the records that
touched its face, forward (fine -> coarse) or backward (coarse -> fine). At each step the point is
converted to the record's UV, located among the faces of the other side by the largest minimum
barycentric, clamped and renormalised. The worst clamped negative barycentric is tracked; anything
beyond :data:`CLAMP_TOLERANCE` raises :class:`nmc.errors.GeometryError`, since it would mean a
location failure rather than round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from nmc.decimate.ssp import Decimation
from nmc.errors import GeometryError

#: Largest negative barycentric the clamp may absorb (round-off only; measured ~1e-14).
CLAMP_TOLERANCE = 1e-8


@dataclass(frozen=True)
class MappedPoints:
    """Result of a query.

    Attributes
    ----------
    face : (N,) int64
        Face of each point on the target side (a fine face id of the cleaned mesh for
        coarse -> fine, a coarse face index for fine -> coarse).
    barycentric : (N, 3) float64
        Coordinates in that face's corner order; non-negative, summing to 1.
    worst_clamp : float
        Largest negative barycentric value clamped on the way (0 if none).
    steps : (N,) int64
        Records each point passed through.
    """

    face: np.ndarray
    barycentric: np.ndarray
    worst_clamp: float
    steps: np.ndarray


@njit(cache=True, error_model="numpy", inline="always")
def _lookup(labels, o, k, v):
    """Position of label ``v`` in the record's ascending label list (linear scan, k ~ 9)."""
    for i in range(k):
        if labels[o + i] == v:
            return i
    return -1


@njit(cache=True, error_model="numpy", inline="always")
def _min3(a, b, c):
    m = a if a < b else b
    return m if m < c else c


@njit(cache=True, error_model="numpy", parallel=True)
def _coarse_to_fine(start_face, start_labels, bary, label_off, labels, uv, new_uv, b, face_off,
                    face_ids, face_local, face_rec_off, face_rec, out_face, out_bary, out_steps,
                    status, worst):
    """Backward walk of every query (parallel over queries); per-query status and clamp."""
    n = start_face.shape[0]
    nrec = label_off.shape[0] - 1
    for qi in prange(n):
        f = start_face[qi]
        l0 = start_labels[qi, 0]
        l1 = start_labels[qi, 1]
        l2 = start_labels[qi, 2]
        w0 = bary[qi, 0]
        w1 = bary[qi, 1]
        w2 = bary[qi, 2]
        last = nrec
        steps = 0
        bad = 0
        wq = 0.0
        while True:
            # Largest record of face f below `last`.
            lo = face_rec_off[f]
            a = lo
            z = face_rec_off[f + 1]
            while a < z:
                mid = (a + z) >> 1
                if face_rec[mid] < last:
                    a = mid + 1
                else:
                    z = mid
            if a == lo:
                break
            r = face_rec[a - 1]
            last = r
            steps += 1
            o = label_off[r]
            k = label_off[r + 1] - o
            b0 = b[r, 0]
            i0 = _lookup(labels, o, k, l0)
            i1 = _lookup(labels, o, k, l1)
            i2 = _lookup(labels, o, k, l2)
            if i0 < 0 or i1 < 0 or i2 < 0:
                bad = 2
                break
            # Point in the record's post UV (row b0 is the merged vertex).
            px = 0.0
            py = 0.0
            if i0 == b0:
                px += w0 * new_uv[r, 0]
                py += w0 * new_uv[r, 1]
            else:
                px += w0 * uv[o + i0, 0]
                py += w0 * uv[o + i0, 1]
            if i1 == b0:
                px += w1 * new_uv[r, 0]
                py += w1 * new_uv[r, 1]
            else:
                px += w1 * uv[o + i1, 0]
                py += w1 * uv[o + i1, 1]
            if i2 == b0:
                px += w2 * new_uv[r, 0]
                py += w2 * new_uv[r, 1]
            else:
                px += w2 * uv[o + i2, 0]
                py += w2 * uv[o + i2, 1]
            # Locate it among the pre faces: largest minimum barycentric.
            fo = face_off[r]
            nf = face_off[r + 1] - fo
            bestmin = -np.inf
            bestt = -1
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            for t in range(nf):
                j0 = o + face_local[fo + t, 0]
                j1 = o + face_local[fo + t, 1]
                j2 = o + face_local[fo + t, 2]
                ax = uv[j0, 0]
                ay = uv[j0, 1]
                bx = uv[j1, 0]
                by = uv[j1, 1]
                cx = uv[j2, 0]
                cy = uv[j2, 1]
                den = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
                e0 = ((bx - px) * (cy - py) - (cx - px) * (by - py)) / den
                e1 = ((cx - px) * (ay - py) - (ax - px) * (cy - py)) / den
                e2 = ((ax - px) * (by - py) - (bx - px) * (ay - py)) / den
                mn = _min3(e0, e1, e2)
                if mn > bestmin:
                    bestmin = mn
                    bestt = t
                    c0 = e0
                    c1 = e1
                    c2 = e2
            if bestt < 0 or not (bestmin > -1.0):
                bad = 1
                break
            if bestmin < 0.0:
                if -bestmin > wq:
                    wq = -bestmin
                c0 = max(c0, 0.0)
                c1 = max(c1, 0.0)
                c2 = max(c2, 0.0)
            ssum = c0 + c1 + c2
            w0 = c0 / ssum
            w1 = c1 / ssum
            w2 = c2 / ssum
            l0 = labels[o + face_local[fo + bestt, 0]]
            l1 = labels[o + face_local[fo + bestt, 1]]
            l2 = labels[o + face_local[fo + bestt, 2]]
            f = face_ids[fo + bestt]
        status[qi] = bad
        worst[qi] = wq
        out_face[qi] = f
        out_bary[qi, 0] = w0
        out_bary[qi, 1] = w1
        out_bary[qi, 2] = w2
        out_steps[qi] = steps


@njit(cache=True, error_model="numpy", parallel=True)
def _fine_to_coarse(start_face, start_labels, bary, label_off, labels, uv, new_uv, b, face_off,
                    face_ids, face_local, face_rec_off, face_rec, out_face, out_labels, out_bary,
                    out_steps, status, worst):
    """Forward walk of every query (parallel over queries); per-query status and clamp."""
    n = start_face.shape[0]
    for qi in prange(n):
        f = start_face[qi]
        l0 = start_labels[qi, 0]
        l1 = start_labels[qi, 1]
        l2 = start_labels[qi, 2]
        w0 = bary[qi, 0]
        w1 = bary[qi, 1]
        w2 = bary[qi, 2]
        last = -1
        steps = 0
        bad = 0
        wq = 0.0
        while True:
            a = face_rec_off[f]
            hi = face_rec_off[f + 1]
            z = hi
            while a < z:
                mid = (a + z) >> 1
                if face_rec[mid] <= last:
                    a = mid + 1
                else:
                    z = mid
            if a == hi:
                break
            r = face_rec[a]
            last = r
            steps += 1
            o = label_off[r]
            k = label_off[r + 1] - o
            b0 = b[r, 0]
            b1 = b[r, 1]
            i0 = _lookup(labels, o, k, l0)
            i1 = _lookup(labels, o, k, l1)
            i2 = _lookup(labels, o, k, l2)
            if i0 < 0 or i1 < 0 or i2 < 0:
                bad = 2
                break
            px = w0 * uv[o + i0, 0] + w1 * uv[o + i1, 0] + w2 * uv[o + i2, 0]
            py = w0 * uv[o + i0, 1] + w1 * uv[o + i1, 1] + w2 * uv[o + i2, 1]
            nx = new_uv[r, 0]
            ny = new_uv[r, 1]
            fo = face_off[r]
            nf = face_off[r + 1] - fo
            bestmin = -np.inf
            bestt = -1
            c0 = 0.0
            c1 = 0.0
            c2 = 0.0
            for t in range(nf):
                v0 = face_local[fo + t, 0]
                v1 = face_local[fo + t, 1]
                v2 = face_local[fo + t, 2]
                h0 = v0 == b0 or v1 == b0 or v2 == b0
                h1 = v0 == b1 or v1 == b1 or v2 == b1
                if h0 and h1:
                    continue  # collapsed with the edge: not a post face
                # Post corners: b1 becomes b0, which sits at the merged vertex's UV.
                if v0 == b0 or v0 == b1:
                    ax = nx
                    ay = ny
                else:
                    ax = uv[o + v0, 0]
                    ay = uv[o + v0, 1]
                if v1 == b0 or v1 == b1:
                    bx = nx
                    by = ny
                else:
                    bx = uv[o + v1, 0]
                    by = uv[o + v1, 1]
                if v2 == b0 or v2 == b1:
                    cx = nx
                    cy = ny
                else:
                    cx = uv[o + v2, 0]
                    cy = uv[o + v2, 1]
                den = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
                e0 = ((bx - px) * (cy - py) - (cx - px) * (by - py)) / den
                e1 = ((cx - px) * (ay - py) - (ax - px) * (cy - py)) / den
                e2 = ((ax - px) * (by - py) - (bx - px) * (ay - py)) / den
                mn = _min3(e0, e1, e2)
                if mn > bestmin:
                    bestmin = mn
                    bestt = t
                    c0 = e0
                    c1 = e1
                    c2 = e2
            if bestt < 0 or not (bestmin > -1.0):
                bad = 1
                break
            if bestmin < 0.0:
                if -bestmin > wq:
                    wq = -bestmin
                c0 = max(c0, 0.0)
                c1 = max(c1, 0.0)
                c2 = max(c2, 0.0)
            ssum = c0 + c1 + c2
            w0 = c0 / ssum
            w1 = c1 / ssum
            w2 = c2 / ssum
            v0 = face_local[fo + bestt, 0]
            v1 = face_local[fo + bestt, 1]
            v2 = face_local[fo + bestt, 2]
            l0 = labels[o + (b0 if v0 == b1 else v0)]
            l1 = labels[o + (b0 if v1 == b1 else v1)]
            l2 = labels[o + (b0 if v2 == b1 else v2)]
            f = face_ids[fo + bestt]
        status[qi] = bad
        worst[qi] = wq
        out_face[qi] = f
        out_labels[qi, 0] = l0
        out_labels[qi, 1] = l1
        out_labels[qi, 2] = l2
        out_bary[qi, 0] = w0
        out_bary[qi, 1] = w1
        out_bary[qi, 2] = w2
        out_steps[qi] = steps


def _status(status: np.ndarray, worst: np.ndarray) -> tuple[int, int, float]:
    """First failing query (code, index) and the worst clamp over all queries."""
    badq = np.flatnonzero(status)
    w = float(worst.max()) if len(worst) else 0.0
    if len(badq):
        return int(status[badq[0]]), int(badq[0]), w
    return 0, 0, w


def _raise(code: int, qi: int, worst: float, direction: str) -> None:
    if code == 1:
        raise GeometryError(
            f"{direction} point location failed for query {qi}: no face of a collapse record "
            "contains the point (the records are inconsistent with this mesh)"
        )
    if code == 2:
        raise GeometryError(
            f"{direction} query {qi}: a face label is missing from a collapse record (the query "
            "face and the records do not belong together)"
        )
    if worst > CLAMP_TOLERANCE:
        raise GeometryError(
            f"{direction} mapping clamped a barycentric of -{worst:.3g}, beyond the tolerance "
            f"{CLAMP_TOLERANCE:g}: a point fell outside every face of a record"
        )


def _records(dec: Decimation):
    return (dec.label_off, dec.labels, dec.uv, dec.new_uv, dec.b, dec.face_off, dec.face_ids,
            dec.face_local, dec.face_rec_off, dec.face_rec)


def _check_bary(face: np.ndarray, bary: np.ndarray, n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    face = np.ascontiguousarray(face, dtype=np.int64).ravel()
    bary = np.ascontiguousarray(bary, dtype=np.float64).reshape(-1, 3)
    if len(face) != len(bary):
        raise GeometryError(f"{len(face)} faces but {len(bary)} barycentric rows")
    if len(face) and (face.min() < 0 or face.max() >= n_faces):
        raise GeometryError(f"face ids must lie in 0..{n_faces - 1}")
    return face, bary


#: Batches at least this large are walked in face order (records of nearby faces share cache
#: lines, which makes a random batch several times faster) and returned in the caller's order.
SORT_MIN = 4096


def _locality_order(face: np.ndarray) -> np.ndarray | None:
    if len(face) < SORT_MIN or bool(np.all(face[1:] >= face[:-1])):
        return None
    return np.argsort(face, kind="stable")


def _unpermute(order: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    out = []
    for a in arrays:
        r = np.empty_like(a)
        r[order] = a
        out.append(r)
    return tuple(out)


def coarse_to_fine(dec: Decimation, coarse_face: np.ndarray, barycentric: np.ndarray
                   ) -> MappedPoints:
    """Map points of the coarse surface to the original (cleaned) surface.

    Parameters
    ----------
    dec : Decimation
    coarse_face : (N,) int
        Coarse face of each point.
    barycentric : (N, 3) float
        Coordinates in that coarse face's corner order.

    Returns
    -------
    MappedPoints
        ``face`` indexes ``dec.fine_faces`` and ``barycentric`` refers to its corner order, so
        :func:`fine_points` gives the 3D points, exactly on the original surface.

    Raises
    ------
    GeometryError
        If a point cannot be located, or a clamp exceeds :data:`CLAMP_TOLERANCE`.
    """
    g, bary = _check_bary(coarse_face, barycentric, len(dec.faces))
    order = _locality_order(g)
    gs = g if order is None else g[order]
    bs = bary if order is None else bary[order]
    start_face = dec.face_birth[gs]
    start_labels = dec.vertex_labels[dec.faces[gs]]
    n = len(g)
    out_face = np.empty(n, dtype=np.int64)
    out_bary = np.empty((n, 3))
    steps = np.empty(n, dtype=np.int64)
    status = np.empty(n, dtype=np.int8)
    worst = np.empty(n)
    _coarse_to_fine(start_face, start_labels, bs, *_records(dec), out_face, out_bary, steps,
                    status, worst)
    code, qi, w = _status(status, worst)
    if order is not None:
        qi = int(order[qi])
        out_face, out_bary, steps = _unpermute(order, out_face, out_bary, steps)
    _raise(code, qi, w, "coarse->fine")
    return MappedPoints(out_face, out_bary, w, steps)


def fine_to_coarse(dec: Decimation, fine_face: np.ndarray, barycentric: np.ndarray
                   ) -> MappedPoints:
    """Map points of the original (cleaned) surface to the coarse surface.

    Parameters
    ----------
    dec : Decimation
    fine_face : (N,) int
        Face of ``dec.fine_faces`` holding each point.
    barycentric : (N, 3) float
        Coordinates in that face's corner order.

    Returns
    -------
    MappedPoints
        ``face`` indexes ``dec.faces``; ``barycentric`` is in that coarse face's corner order.

    Raises
    ------
    GeometryError
        If a point cannot be located, or a clamp exceeds :data:`CLAMP_TOLERANCE`.
    """
    f, bary = _check_bary(fine_face, barycentric, len(dec.fine_faces))
    order = _locality_order(f)
    if order is not None:
        f, bary = f[order], bary[order]
    start_labels = dec.fine_faces[f]
    n = len(f)
    out_face = np.empty(n, dtype=np.int64)
    out_labels = np.empty((n, 3), dtype=np.int64)
    out_bary = np.empty((n, 3))
    steps = np.empty(n, dtype=np.int64)
    status = np.empty(n, dtype=np.int8)
    worst = np.empty(n)
    _fine_to_coarse(f, start_labels, bary, *_records(dec), out_face, out_labels, out_bary, steps,
                    status, worst)
    code, qi, w = _status(status, worst)
    if order is not None:
        qi = int(order[qi])
        out_face, out_bary, steps, out_labels = _unpermute(order, out_face, out_bary, steps,
                                                           out_labels)
    _raise(code, qi, w, "fine->coarse")
    coarse = dec.face_to_coarse[out_face]
    if np.any(coarse < 0):
        raise GeometryError("fine->coarse ended on a collapsed face: the records are inconsistent")
    # The walk's labels are the coarse face's row in the same corner order.
    expect = dec.vertex_labels[dec.faces[coarse]]
    if not np.array_equal(expect, out_labels):
        raise GeometryError("fine->coarse labels do not match the coarse faces")
    return MappedPoints(coarse, out_bary, w, steps)


def fine_points(dec: Decimation, face: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
    """3D points ``sum_i beta_i X[F[face, i]]`` on the cleaned original mesh; (N, 3) float64."""
    tri = dec.fine_vertices[dec.fine_faces[face]]
    return np.einsum("ni,nij->nj", barycentric, tri)


def coarse_points(dec: Decimation, face: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
    """3D points on the coarse mesh (QSlim positions); (N, 3) float64."""
    tri = dec.vertices[dec.faces[face]]
    return np.einsum("ni,nij->nj", barycentric, tri)


def vertex_queries(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """One (face, one-hot barycentric) query per vertex, using its lowest-numbered face.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    face : (V,) int64
        -1 for unreferenced vertices.
    barycentric : (V, 3) float64
    """
    flat = np.asarray(faces, dtype=np.int64).ravel()
    order = np.argsort(flat, kind="stable")
    vids = flat[order]
    starts = np.r_[0, np.flatnonzero(np.diff(vids)) + 1]
    face = np.full(n_vertices, -1, dtype=np.int64)
    corner = np.zeros(n_vertices, dtype=np.int64)
    face[vids[starts]] = order[starts] // 3
    corner[vids[starts]] = order[starts] % 3
    bary = np.zeros((n_vertices, 3))
    ok = face >= 0
    bary[np.flatnonzero(ok), corner[ok]] = 1.0
    return face, bary
