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
from numba import njit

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


@njit(cache=True, error_model="numpy")
def _bary2(px, py, ax, ay, bx, by, cx, cy, out):
    den = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    out[0] = ((bx - px) * (cy - py) - (cx - px) * (by - py)) / den
    out[1] = ((cx - px) * (ay - py) - (ax - px) * (cy - py)) / den
    out[2] = ((ax - px) * (by - py) - (bx - px) * (ay - py)) / den


@njit(cache=True, error_model="numpy")
def _lookup(labels, o, k, v):
    lo, hi = o, o + k
    while lo < hi:
        mid = (lo + hi) // 2
        if labels[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    if lo < o + k and labels[lo] == v:
        return lo - o
    return -1


@njit(cache=True, error_model="numpy")
def _coarse_to_fine(start_face, start_labels, bary, label_off, labels, uv, new_uv, b, face_off,
                    face_ids, face_local, face_rec_off, face_rec, out_face, out_bary, out_steps,
                    worst):
    n = start_face.shape[0]
    nrec = label_off.shape[0] - 1
    lb = np.empty(3, dtype=np.int64)
    loc = np.empty(3, dtype=np.int64)
    beta = np.empty(3)
    cand = np.empty(3)
    best = np.empty(3)
    for qi in range(n):
        f = start_face[qi]
        for c in range(3):
            lb[c] = start_labels[qi, c]
            beta[c] = bary[qi, c]
        last = nrec
        steps = 0
        while True:
            # Largest record of face f below `last`.
            lo = face_rec_off[f]
            hi = face_rec_off[f + 1]
            a, z = lo, hi
            while a < z:
                mid = (a + z) // 2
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
            for c in range(3):
                li = _lookup(labels, o, k, lb[c])
                if li < 0:
                    return 2, qi
                loc[c] = li
            px = 0.0
            py = 0.0
            for c in range(3):
                li = loc[c]
                if li == b0:
                    ux, uy = new_uv[r, 0], new_uv[r, 1]
                else:
                    ux, uy = uv[o + li, 0], uv[o + li, 1]
                px += beta[c] * ux
                py += beta[c] * uy
            fo = face_off[r]
            nf = face_off[r + 1] - fo
            bestmin = -np.inf
            bestt = -1
            for t in range(nf):
                i0 = face_local[fo + t, 0]
                i1 = face_local[fo + t, 1]
                i2 = face_local[fo + t, 2]
                _bary2(px, py, uv[o + i0, 0], uv[o + i0, 1], uv[o + i1, 0], uv[o + i1, 1],
                       uv[o + i2, 0], uv[o + i2, 1], cand)
                mn = min(cand[0], min(cand[1], cand[2]))
                if mn > bestmin:
                    bestmin = mn
                    bestt = t
                    best[0] = cand[0]
                    best[1] = cand[1]
                    best[2] = cand[2]
            if bestt < 0 or not (bestmin > -1.0):
                return 1, qi
            ssum = 0.0
            for c in range(3):
                if best[c] < 0.0:
                    if -best[c] > worst[0]:
                        worst[0] = -best[c]
                    best[c] = 0.0
                ssum += best[c]
            for c in range(3):
                beta[c] = best[c] / ssum
                lb[c] = labels[o + face_local[fo + bestt, c]]
            f = face_ids[fo + bestt]
        out_face[qi] = f
        for c in range(3):
            out_bary[qi, c] = beta[c]
        out_steps[qi] = steps
    return 0, 0


@njit(cache=True, error_model="numpy")
def _fine_to_coarse(start_face, start_labels, bary, label_off, labels, uv, new_uv, b, face_off,
                    face_ids, face_local, face_rec_off, face_rec, out_face, out_labels, out_bary,
                    out_steps, worst):
    n = start_face.shape[0]
    lb = np.empty(3, dtype=np.int64)
    loc = np.empty(3, dtype=np.int64)
    beta = np.empty(3)
    cand = np.empty(3)
    best = np.empty(3)
    post = np.empty(3, dtype=np.int64)
    bestpost = np.empty(3, dtype=np.int64)
    for qi in range(n):
        f = start_face[qi]
        for c in range(3):
            lb[c] = start_labels[qi, c]
            beta[c] = bary[qi, c]
        last = -1
        steps = 0
        while True:
            lo = face_rec_off[f]
            hi = face_rec_off[f + 1]
            a, z = lo, hi
            while a < z:
                mid = (a + z) // 2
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
            for c in range(3):
                li = _lookup(labels, o, k, lb[c])
                if li < 0:
                    return 2, qi
                loc[c] = li
            px = 0.0
            py = 0.0
            for c in range(3):
                px += beta[c] * uv[o + loc[c], 0]
                py += beta[c] * uv[o + loc[c], 1]
            fo = face_off[r]
            nf = face_off[r + 1] - fo
            bestmin = -np.inf
            bestt = -1
            for t in range(nf):
                hb0 = False
                hb1 = False
                for c in range(3):
                    v = face_local[fo + t, c]
                    hb0 = hb0 or v == b0
                    hb1 = hb1 or v == b1
                    post[c] = b0 if v == b1 else v
                if hb0 and hb1:
                    continue
                ax = new_uv[r, 0] if post[0] == b0 else uv[o + post[0], 0]
                ay = new_uv[r, 1] if post[0] == b0 else uv[o + post[0], 1]
                bx = new_uv[r, 0] if post[1] == b0 else uv[o + post[1], 0]
                by = new_uv[r, 1] if post[1] == b0 else uv[o + post[1], 1]
                cx = new_uv[r, 0] if post[2] == b0 else uv[o + post[2], 0]
                cy = new_uv[r, 1] if post[2] == b0 else uv[o + post[2], 1]
                _bary2(px, py, ax, ay, bx, by, cx, cy, cand)
                mn = min(cand[0], min(cand[1], cand[2]))
                if mn > bestmin:
                    bestmin = mn
                    bestt = t
                    for c in range(3):
                        best[c] = cand[c]
                        bestpost[c] = post[c]
            if bestt < 0 or not (bestmin > -1.0):
                return 1, qi
            ssum = 0.0
            for c in range(3):
                if best[c] < 0.0:
                    if -best[c] > worst[0]:
                        worst[0] = -best[c]
                    best[c] = 0.0
                ssum += best[c]
            for c in range(3):
                beta[c] = best[c] / ssum
                lb[c] = labels[o + bestpost[c]]
            f = face_ids[fo + bestt]
        out_face[qi] = f
        for c in range(3):
            out_labels[qi, c] = lb[c]
            out_bary[qi, c] = beta[c]
        out_steps[qi] = steps
    return 0, 0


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
    start_face = dec.face_birth[g]
    start_labels = dec.vertex_labels[dec.faces[g]]
    n = len(g)
    out_face = np.empty(n, dtype=np.int64)
    out_bary = np.empty((n, 3))
    steps = np.empty(n, dtype=np.int64)
    worst = np.zeros(1)
    code, qi = _coarse_to_fine(start_face, start_labels, bary, *_records(dec), out_face,
                               out_bary, steps, worst)
    _raise(int(code), int(qi), float(worst[0]), "coarse->fine")
    return MappedPoints(out_face, out_bary, float(worst[0]), steps)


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
    start_labels = dec.fine_faces[f]
    n = len(f)
    out_face = np.empty(n, dtype=np.int64)
    out_labels = np.empty((n, 3), dtype=np.int64)
    out_bary = np.empty((n, 3))
    steps = np.empty(n, dtype=np.int64)
    worst = np.zeros(1)
    code, qi = _fine_to_coarse(f, start_labels, bary, *_records(dec), out_face, out_labels,
                               out_bary, steps, worst)
    _raise(int(code), int(qi), float(worst[0]), "fine->coarse")
    coarse = dec.face_to_coarse[out_face]
    if np.any(coarse < 0):
        raise GeometryError("fine->coarse ended on a collapsed face: the records are inconsistent")
    # The walk's labels are the coarse face's row in the same corner order.
    expect = dec.vertex_labels[dec.faces[coarse]]
    if not np.array_equal(expect, out_labels):
        raise GeometryError("fine->coarse labels do not match the coarse faces")
    return MappedPoints(coarse, out_bary, float(worst[0]), steps)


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
