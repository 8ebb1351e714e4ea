"""Point maps between the original and the decimated surface through the SSP collapse records.

Implements the query side of successive self-parameterization (§3.1 of *Mesh Compression with
Quantized Neural Displacement Fields*; the map f_SSP of §3.3). A point is a (face id, barycentric)
pair; the face's current vertex labels define the corner order. A query walks the records that
touched its face, forward (fine -> coarse) or backward (coarse -> fine). At each step the point is
converted to the record's UV, located among the faces of the other side by the largest minimum
barycentric, clamped and renormalised. The worst clamped negative barycentric is tracked; anything
beyond :data:`CLAMP_TOLERANCE` raises :class:`nmc.errors.GeometryError`, since it would mean a
location failure rather than round-off.

Both directions run the same walk (:func:`_walk`); they differ only in which side of a record the
point starts on::

    direction      records visited                point UV         located among
    fine->coarse   ascending, after the last one  pre              post faces
    coarse->fine   descending, before the last    post             pre faces

The post side of record r is its pre side with rows b0 and b1 (merged into b0) at ``new_uv[r]``
and without the two faces that held both.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import literally, njit, prange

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


#: The collapse records and the face -> record index of a :class:`Decimation` (module docstring of
#: :mod:`nmc.decimate.ssp`), as the walk kernel reads them.
Records = namedtuple("Records", "label_off labels uv new_uv b face_off face_ids face_local "
                                "face_rec_off face_rec")

#: Points of a walk: ``face`` (N,) int64 face ids, ``labels`` (N, 3) int64 the face's vertex
#: labels in corner order, ``bary`` (N, 3) float64 coordinates in that order.
Points = namedtuple("Points", "face labels bary")

#: Per-query results of a walk besides its end :class:`Points`: ``steps`` (N,) int64 records
#: passed, ``status`` (N,) int8 (0 ok, 1 point location failed, 2 label missing from a record)
#: and ``worst`` (N,) float64 largest clamped negative barycentric.
WalkStats = namedtuple("WalkStats", "steps status worst")

#: Status codes of :data:`WalkStats`.
WALK_OK, WALK_NOT_LOCATED, WALK_LABEL_MISSING = 0, 1, 2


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


@njit(cache=True, error_model="numpy", inline="always")
def _next_record(face_rec_off, face_rec, f, last, forward):
    """The record of face ``f`` after ``last`` (forward) or before it (backward); -1 if none."""
    lo = face_rec_off[f]
    hi = face_rec_off[f + 1]
    # First slot holding a record >= t (records of a face are ascending).
    t = last + 1 if forward else last
    a = lo
    z = hi
    while a < z:
        mid = (a + z) >> 1
        if face_rec[mid] < t:
            a = mid + 1
        else:
            z = mid
    if forward:
        return face_rec[a] if a < hi else -1
    return face_rec[a - 1] if a > lo else -1


@njit(cache=True, error_model="numpy", inline="always")
def _uv_row(uv, new_uv, r, o, i, merged):
    """UV of local vertex ``i`` of record ``r``; row ``merged`` sits at the merged vertex."""
    if i == merged:
        return new_uv[r, 0], new_uv[r, 1]
    return uv[o + i, 0], uv[o + i, 1]


#: Queries per task of the parallel loop.
_BATCH = 256


@njit(cache=True, error_model="numpy", parallel=True)
def _walk(rec, start, forward, end, stats):
    """Walk every query through the records of its face (parallel over batches of queries).

    Parameters
    ----------
    rec : Records
    start : Points
        Start face, its labels and the barycentrics, (N,), (N, 3), (N, 3).
    forward : bool
        Fine -> coarse (records ascending, pre -> post) or coarse -> fine (descending,
        post -> pre).
    end : Points
        Receives the end face, labels and barycentrics.
    stats : WalkStats
        Receives steps, status and the worst clamp of every query.
    """
    n = start.face.shape[0]
    nb = (n + _BATCH - 1) // _BATCH
    # A constant direction per call: each direction compiles to its own loop.
    if forward:
        for j in prange(nb):
            _walk_batch(rec, start, True, end, stats, j * _BATCH, min(n, (j + 1) * _BATCH))
    else:
        for j in prange(nb):
            _walk_batch(rec, start, False, end, stats, j * _BATCH, min(n, (j + 1) * _BATCH))


@njit(cache=True, error_model="numpy")
def _walk_batch(rec, start, forward, end, stats, q0, q1):
    """Walk queries ``q0 .. q1-1`` (see :func:`_walk`); compiled once per direction."""
    literally(forward)
    label_off = rec.label_off
    labels = rec.labels
    uv = rec.uv
    new_uv = rec.new_uv
    b = rec.b
    face_off = rec.face_off
    face_ids = rec.face_ids
    face_local = rec.face_local
    face_rec_off = rec.face_rec_off
    face_rec = rec.face_rec
    # The point's sum starts from -0.0 forward and +0.0 backward (the sign of an all-zero sum).
    zero = -0.0 if forward else 0.0
    for qi in range(q0, q1):
        f = start.face[qi]
        l0 = start.labels[qi, 0]
        l1 = start.labels[qi, 1]
        l2 = start.labels[qi, 2]
        w0 = start.bary[qi, 0]
        w1 = start.bary[qi, 1]
        w2 = start.bary[qi, 2]
        last = -1 if forward else label_off.shape[0] - 1
        nsteps = 0
        bad = WALK_OK
        wq = 0.0
        while True:
            r = _next_record(face_rec_off, face_rec, f, last, forward)
            if r < 0:
                break
            last = r
            nsteps += 1
            o = label_off[r]
            k = label_off[r + 1] - o
            b0 = b[r, 0]
            b1 = b[r, 1]
            i0 = _lookup(labels, o, k, l0)
            i1 = _lookup(labels, o, k, l1)
            i2 = _lookup(labels, o, k, l2)
            if i0 < 0 or i1 < 0 or i2 < 0:
                bad = WALK_LABEL_MISSING
                break
            # The point's UV: pre side forward; post side backward, where row b0 is the merged
            # vertex (post labels never hold b1).
            m0 = -1 if forward else b0
            ax, ay = _uv_row(uv, new_uv, r, o, i0, m0)
            bx, by = _uv_row(uv, new_uv, r, o, i1, m0)
            cx, cy = _uv_row(uv, new_uv, r, o, i2, m0)
            px = zero + w0 * ax + w1 * bx + w2 * cx
            py = zero + w0 * ay + w1 * by + w2 * cy
            # Locate it among the target side's faces: largest minimum barycentric.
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
                ax = uv[o + v0, 0]
                ay = uv[o + v0, 1]
                bx = uv[o + v1, 0]
                by = uv[o + v1, 1]
                cx = uv[o + v2, 0]
                cy = uv[o + v2, 1]
                if forward:
                    if ((v0 == b0 or v1 == b0 or v2 == b0)
                            and (v0 == b1 or v1 == b1 or v2 == b1)):
                        continue  # collapsed with the edge: not a post face
                    # Post corners: b1 becomes b0, which sits at the merged vertex's UV.
                    if v0 == b0 or v0 == b1:
                        ax, ay = new_uv[r, 0], new_uv[r, 1]
                    if v1 == b0 or v1 == b1:
                        bx, by = new_uv[r, 0], new_uv[r, 1]
                    if v2 == b0 or v2 == b1:
                        cx, cy = new_uv[r, 0], new_uv[r, 1]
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
                bad = WALK_NOT_LOCATED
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
            # Labels of the face found; on the post side b1 is relabelled to b0.
            v0 = face_local[fo + bestt, 0]
            v1 = face_local[fo + bestt, 1]
            v2 = face_local[fo + bestt, 2]
            if forward:
                v0 = b0 if v0 == b1 else v0
                v1 = b0 if v1 == b1 else v1
                v2 = b0 if v2 == b1 else v2
            l0 = labels[o + v0]
            l1 = labels[o + v1]
            l2 = labels[o + v2]
            f = face_ids[fo + bestt]
        stats.status[qi] = bad
        stats.worst[qi] = wq
        stats.steps[qi] = nsteps
        end.face[qi] = f
        end.labels[qi, 0] = l0
        end.labels[qi, 1] = l1
        end.labels[qi, 2] = l2
        end.bary[qi, 0] = w0
        end.bary[qi, 1] = w1
        end.bary[qi, 2] = w2


def _status(stats: WalkStats) -> tuple[int, int, float]:
    """First failing query (code, index) and the worst clamp over all queries."""
    badq = np.flatnonzero(stats.status)
    w = float(stats.worst.max()) if len(stats.worst) else 0.0
    if len(badq):
        return int(stats.status[badq[0]]), int(badq[0]), w
    return WALK_OK, 0, w


def _raise(code: int, qi: int, worst: float, direction: str) -> None:
    if code == WALK_NOT_LOCATED:
        raise GeometryError(
            f"{direction} point location failed for query {qi}: no face of a collapse record "
            "contains the point (the records are inconsistent with this mesh)"
        )
    if code == WALK_LABEL_MISSING:
        raise GeometryError(
            f"{direction} query {qi}: a face label is missing from a collapse record (the query "
            "face and the records do not belong together)"
        )
    if worst > CLAMP_TOLERANCE:
        raise GeometryError(
            f"{direction} mapping clamped a barycentric of -{worst:.3g}, beyond the tolerance "
            f"{CLAMP_TOLERANCE:g}: a point fell outside every face of a record"
        )


def _records(dec: Decimation) -> Records:
    return Records(dec.label_off, dec.labels, dec.uv, dec.new_uv, dec.b, dec.face_off,
                   dec.face_ids, dec.face_local, dec.face_rec_off, dec.face_rec)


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


def _map(dec: Decimation, face: np.ndarray, bary: np.ndarray, forward: bool
         ) -> tuple[Points, WalkStats, float]:
    """Walk checked queries in face-locality order; results in the caller's order.

    ``face`` (N,) holds fine face ids (forward) or coarse face indices (backward). Returns the
    end points (fine face ids and labels), the per-query stats and the worst clamp.
    """
    direction = "fine->coarse" if forward else "coarse->fine"
    order = _locality_order(face)
    if order is not None:
        face, bary = face[order], bary[order]
    if forward:
        start = Points(face, dec.fine_faces[face], bary)
    else:
        start = Points(dec.face_birth[face], dec.vertex_labels[dec.faces[face]], bary)
    n = len(face)
    end = Points(np.empty(n, dtype=np.int64), np.empty((n, 3), dtype=np.int64),
                 np.empty((n, 3)))
    stats = WalkStats(np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int8), np.empty(n))
    _walk(_records(dec), start, forward, end, stats)
    code, qi, w = _status(stats)
    if order is not None:
        qi = int(order[qi])
        end = Points(*_unpermute(order, *end))
        stats = stats._replace(steps=_unpermute(order, stats.steps)[0])
    _raise(code, qi, w, direction)
    return end, stats, w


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
    end, stats, w = _map(dec, g, bary, forward=False)
    return MappedPoints(end.face, end.bary, w, stats.steps)


def fine_to_coarse(dec: Decimation, fine_face: np.ndarray, barycentric: np.ndarray
                   ) -> MappedPoints:
    """Map points of the original (cleaned) surface to the coarse surface.

    The inverse direction of :func:`coarse_to_fine`, with the same errors: ``fine_face`` (N,)
    int is the face of ``dec.fine_faces`` holding each point and ``barycentric`` (N, 3) its
    coordinates in that face's corner order. In the result ``face`` indexes ``dec.faces`` and
    ``barycentric`` is in that coarse face's corner order.
    """
    f, bary = _check_bary(fine_face, barycentric, len(dec.fine_faces))
    end, stats, w = _map(dec, f, bary, forward=True)
    coarse = dec.face_to_coarse[end.face]
    if np.any(coarse < 0):
        raise GeometryError("fine->coarse ended on a collapsed face: the records are inconsistent")
    # The walk's labels are the coarse face's row in the same corner order.
    expect = dec.vertex_labels[dec.faces[coarse]]
    if not np.array_equal(expect, end.labels):
        raise GeometryError("fine->coarse labels do not match the coarse faces")
    return MappedPoints(coarse, end.bary, w, stats.steps)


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

    ``faces`` (F, 3) int index ``0..n_vertices - 1``. Returns ``face`` (V,) int64, -1 for
    unreferenced vertices, and ``barycentric`` (V, 3) float64, the one-hot corner of the vertex.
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
