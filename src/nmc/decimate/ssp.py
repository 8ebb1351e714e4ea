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

Modules: :mod:`~nmc.decimate.prepare` (cleaning, splitting, welding), :mod:`~nmc.decimate.qslim`
(connectivity, quadrics, heap), :mod:`~nmc.decimate.flatten` (the joint flattening of one
collapse), :mod:`~nmc.decimate.collapse` (the greedy loop) and this driver.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from nmc.decimate.collapse import (
    STATUS_REACHED,
    STATUS_RUNNING,
    STATUS_STALLED,
    LoopSettings,
    run_collapses,
)
from nmc.decimate.flatten import DEGENERATE_3D, REJECT_NAMES, Limits
from nmc.decimate.prepare import clean_for_decimation, prepare, split_nonmanifold_vertices
from nmc.decimate.qslim import COST_MIDPOINT, COST_QSLIM, vertex_quadrics
from nmc.errors import ConfigError

__all__ = [
    "DEGENERATE_3D",
    "REJECT_NAMES",
    "STATUS_REACHED",
    "STATUS_RUNNING",
    "STATUS_STALLED",
    "Decimation",
    "SSPConfig",
    "clean_for_decimation",
    "decimate",
    "decimate_ladder",
    "record_uv_areas",
    "split_nonmanifold_vertices",
    "warmup",
]


@dataclass(frozen=True)
class SSPConfig:
    """Thresholds of the SSP collapse (defaults follow the reference method, §4.5 of the spec)."""

    boundary_quality: float = 0.3
    """Minimum 3D quality ``4 sqrt(3) A / sum(l^2)`` of post faces for collapses touching a
    boundary. 0.3 stalls long thin bordered parts; 0.1-0.2 goes further."""
    uv_min_area: float = 1e-10
    """Minimum UV cross product (twice the area) of every pre and post face; the collapsed edge
    has UV length 1."""
    angle_tol: float = 1e-10
    """Allowed excess of the UV angle sum at b0, b1 and the new vertex over 2 pi."""
    uv_min_quality: float = 0.01
    """Minimum UV triangle quality of every pre and post face."""
    regularizer: float = 1e-10
    """Weight of the per-vertex quadric pull ``w |x - X_v|^2``."""
    regularizer_relative: bool = True
    """If true, ``w = regularizer * diag^2`` (diag = bounding-box diagonal), which makes the
    placement scale-invariant; the reference method uses the absolute 1e-10."""
    max_patch: int = 120
    """Largest patch (vertices or faces) a collapse may have; larger ones are rejected."""
    ssp: bool = True
    """If false, run plain decimation without flattening or records (for tests and timing)."""
    weld_coincident: bool = True
    """Before decimating, collapse edges whose endpoints coincide exactly (as left by position
    quantization, e.g. Draco), wherever the link condition allows. Such edges make the conformal
    flattening singular, so no SSP collapse could ever remove them. The welded mesh has the same
    point set as the input; ``Decimation.fine_*`` describe it."""
    split_nonmanifold_vertices: bool = True
    """Give every fan of a non-manifold vertex (two boundary loops or two closed fans meeting at
    one vertex) its own copy of the vertex instead of refusing the mesh. Non-manifold edges are
    always refused."""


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


# --- driver -----------------------------------------------------------------------------------

_COSTS = {"qslim": COST_QSLIM, "midpoint": COST_MIDPOINT}


def _settings(cfg: SSPConfig, mode: int, target_faces: int, target_vertices: int
              ) -> LoopSettings:
    limits = Limits(float(cfg.boundary_quality), float(cfg.uv_min_area), float(cfg.angle_tol),
                    float(cfg.uv_min_quality))
    return LoopSettings(mode, target_faces, target_vertices, bool(cfg.ssp), int(cfg.max_patch),
                        limits)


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
    if target_vertices is None and target_faces is None:
        raise ConfigError("give target_vertices or target_faces")
    return _decimate(vertices, faces, target_vertices, target_faces, (), cost, config, progress,
                     callback)[0]


def decimate_ladder(vertices: np.ndarray, faces: np.ndarray, counts, *, cost: str = "qslim",
                    config: SSPConfig | None = None, progress: bool = False,
                    callback=None) -> dict[int, Decimation]:
    """The decimations to several vertex counts from one run of the greedy loop.

    The loop passes every larger count on its way to the smallest, and its target only decides
    where it ends, so each result is exactly ``decimate(..., target_vertices=count)`` (same
    coarse mesh, records and maps), at the cost of one decimation.

    Parameters
    ----------
    vertices, faces, cost, config, progress, callback
        As :func:`decimate`.
    counts : iterable of int
        Target vertex counts (at least 4 each).

    Returns
    -------
    dict[int, Decimation]
        One per distinct count.
    """
    counts = sorted({int(c) for c in counts})
    if not counts:
        raise ConfigError("give at least one vertex count")
    decs = _decimate(vertices, faces, counts[0], None, tuple(counts[1:]), cost, config,
                     progress, callback)
    return dict(zip(counts, decs, strict=True))


def _decimate(vertices, faces, target_vertices, target_faces, stops, cost, config, progress,
              callback) -> list[Decimation]:
    """The decimation to the target, then one per vertex count in ``stops``, ascending."""
    cfg = config or SSPConfig()
    if cost not in _COSTS:
        raise ConfigError(f"cost must be one of {sorted(_COSTS)}, got {cost!r}")
    t0 = time.perf_counter()
    v, f, vids, fids = clean_for_decimation(vertices, faces)
    tv = -1 if target_vertices is None else int(target_vertices)
    tf = -1 if target_faces is None else int(target_faces)
    if target_vertices is not None and tv < 4:
        raise ConfigError(f"target_vertices must be at least 4, got {target_vertices}")
    if target_faces is not None and tf < 4:
        raise ConfigError(f"target_faces must be at least 4, got {target_faces}")
    settings = _settings(cfg, _COSTS[cost], tf, tv)
    prep = prepare(v, f, vids, fids, len(np.asarray(vertices).reshape(-1, 3)),
                   split_vertices=cfg.split_nonmanifold_vertices,
                   weld=settings if cfg.weld_coincident else None)
    v, f = prep.vertices, prep.faces
    diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    w = cfg.regularizer * (diag * diag if cfg.regularizer_relative and diag > 0 else 1.0)
    q = vertex_quadrics(v, prep.conn.closed, len(f), w)
    x = np.vstack([v, np.full((1, 3), np.inf)])
    at_stop: dict[int, Decimation] = {}
    res = run_collapses(x, prep.conn, len(f), q, settings, progress=progress, callback=callback,
                        t0=t0, stops=stops,
                        on_stop=lambda n, r: at_stop.__setitem__(n, _result(r, prep, cost)))
    return [_result(res, prep, cost), *(at_stop[n] for n in sorted(at_stop))]


def _result(res, prep, cost: str) -> Decimation:
    """The :class:`Decimation` of the loop state ``res`` on the prepared mesh ``prep``."""
    v, f = prep.vertices, prep.faces
    nv, nf = len(v), len(f)
    # Coarse mesh.
    alive = np.flatnonzero(res.faces[:nf, 0] >= 0)
    cf_lab = res.faces[alive]
    used = np.unique(cf_lab.ravel())
    inv = np.full(nv + 1, -1, dtype=np.int64)
    inv[used] = np.arange(len(used))
    face_to_coarse = np.full(nf, -1, dtype=np.int64)
    face_to_coarse[alive] = np.arange(len(alive))
    # Face -> records index.
    rec = res.records
    nrec, n_lab, n_fc = res.n_records, res.n_labels, res.n_record_faces
    fc_id = rec.face_ids[:n_fc]
    rec_of = np.repeat(np.arange(nrec, dtype=np.int64), np.diff(rec.face_off[: nrec + 1]))
    order = np.argsort(fc_id, kind="stable")
    face_rec = rec_of[order].astype(np.int32)
    face_rec_off = np.zeros(nf + 1, dtype=np.int64)
    np.cumsum(np.bincount(fc_id, minlength=nf), out=face_rec_off[1:])
    rejections = {REJECT_NAMES[i]: int(res.rejections[i]) for i in range(1, len(REJECT_NAMES))}
    return Decimation(
        vertices=res.x[used].copy(),
        faces=inv[cf_lab],
        vertex_labels=used.astype(np.int64),
        face_birth=alive.astype(np.int64),
        face_to_coarse=face_to_coarse,
        fine_vertices=v,
        fine_faces=f,
        fine_vertex_ids=prep.vertex_ids,
        fine_face_ids=prep.face_ids,
        label_off=rec.label_off[: nrec + 1].copy(),
        labels=rec.labels[:n_lab].copy(),
        uv=rec.uv[:n_lab].copy(),
        new_uv=rec.new_uv[:nrec].copy(),
        b=rec.b[:nrec].copy(),
        face_off=rec.face_off[: nrec + 1].copy(),
        face_ids=fc_id.copy(),
        face_local=rec.face_local[:n_fc].copy(),
        face_rec_off=face_rec_off,
        face_rec=face_rec,
        reached=bool(res.status == STATUS_REACHED),
        cost=cost,
        rejections=rejections,
        timings=res.timings,
        input_to_fine=prep.input_to_fine,
        welded=prep.welded,
        split=prep.split,
    )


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
