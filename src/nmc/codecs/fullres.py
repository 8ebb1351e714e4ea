"""The full-resolution codec (CodecKind.FULLRES, format 1.3; the MULTI predictor 1.4; valence
connectivity 1.6): the input's own faces, as a valence stream or by Draco, and its vertex
positions coded by :mod:`nmc.meshcoder` (docs/format.md §12).

This is the high-rate end of paper §4's comparison: where a budget holds the whole mesh, the
QS-DRC baseline barely decimates and spends most bytes on the two position components *along*
the surface, which neither d_pm nor d_norm measures. This codec keeps every face and quantizes a
vertex's residual with step ``h`` along its gate triangle's normal and ``t * h`` along the
surface (``t >= 1``), choosing ``(h, t)`` per budget by the search metric ``d_pm * d_norm``.

* **Connectivity** (BASE_MESH, :func:`nmc.basemesh.encode_connectivity`). The input's faces
  as nmc's valence stream (:mod:`nmc.coding.valence`; header ``base_mesh_coding`` VALENCE,
  format 1.6) or, where that is larger or the mesh is not manifold, one Draco mesh bitstream
  (edgebreaker, the smaller of compression levels 8 and 10; DRACO) with its positions all
  quantized onto one grid point: 1 bit over a range of 2^12 with every input coordinate in
  ``[0, 2^10)`` (the vertex index spread over three axes, so that Draco merges no two
  vertices). Only the decoded faces and the vertex count are used, in the order the decoder
  gives them; unreferenced vertices are not coded. The encoder finds the decoded order of its
  own vertices by a second Draco encoding of the same faces with the index coordinates kept
  exactly (11 bits over a range of 2047) and checks that both decode to the same faces.
* **Positions** (GEOMETRY): :func:`nmc.meshcoder.pack_residuals` of the closed-loop residuals.

The format codes whatever mesh it is given; for ``--codec auto`` at low budgets the encoder also
codes QSlim decimations of the input (:func:`fullres_candidates`), the same decimations QS-DRC
uses, so that fewer vertices get a finer step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmc.basemesh import (
    CONNECTIVITY_BITS,
    connectivity_coding,
    decode_connectivity,
    encode_connectivity,
)
from nmc.bitstream.container import Container, Header
from nmc.bitstream.ids import (
    BaseMeshCoding,
    CodecKind,
    FullresFrameId,
    FullresPredictorId,
    SectionId,
)
from nmc.codecs.base import Codec, Encoded, ExtraKey, HeaderFields
from nmc.codecs.surface import decode_base
from nmc.errors import (
    BudgetError,
    ConfigError,
    CorruptFileError,
    EmptyMeshError,
    GeometryError,
)
from nmc.mesh.core import Frame, Mesh, bbox_frame, unit_normals
from nmc.meshcoder import (
    FRAMES,
    PREDICTORS,
    Traversal,
    check_deadzone,
    code_positions,
    decode_positions,
    pack_residuals,
    traverse,
)

__all__ = [
    "CONNECTIVITY_BITS",
    "FullresCodec",
    "FullresCoder",
    "FullresFields",
    "FullresParams",
    "fullres_candidates",
    "fullres_retry",
]

#: Steps the rate search tries, log2 in the unit frame.
STEP_RANGE_LOG2 = (-22.0, -3.0)
#: Tangent factors ``t`` of the candidates offered to ``--codec auto``
#: (``benchmarks/bm_fullres.py``, with snapping, chose 6-16 at 85-187 KB on the 100k-face meshes,
#: 1-6 at 260 KB).
AUTO_TANGENTS = (2.0, 4.0, 6.0, 8.0, 12.0, 16.0)
#: The tangent dead zone of the one retry :func:`fullres_retry` makes of ``--codec auto``'s best
#: FULLRES file (``benchmarks/bm_fullres.py --parts ablation``, variant ``no-deadzone``).
AUTO_DEADZONE = 0.1
#: Face fractions of the decimated inputs that ``--codec auto`` also codes, below
#: :data:`DECIMATE_BELOW_BPV` bits per input vertex.
AUTO_FRACTIONS = (0.7, 0.5)
DECIMATE_BELOW_BPV = 24.0
#: Fewest bits per input vertex at which ``--codec auto`` codes the whole input with FULLRES
#: (connectivity alone takes about 2.3; the wavelet coder wins below, benchmarks/results/rd).
MIN_BPV = 10.0
#: Fewest bits per vertex of a decimation (``f`` times the input's vertices) at which it is
#: coded: 14 is what the 70 % decimation gets at :data:`MIN_BPV`, so below 10 bits per input
#: vertex only the 50 % decimation is tried, from 7 (igea at 130 KB: d_pm 0.50 / d_norm 1.49°
#: against the wavelet coder's 0.50 / 2.00° and QS-DRC's 0.70 / 1.95°).
MIN_DECIMATED_BPV = 14.0
MAX_VERTICES = 1 << 26


@dataclass(frozen=True)
class FullresParams:
    """One FULLRES configuration.

    Attributes
    ----------
    step : float
        ``h``: quantization step along the gate normal (and of free vertices), unit frame.
    tangent : float
        ``t >= 1``: the steps along the gate edge and the bitangent are ``t * h``.
    predictor : str
        Gate prediction: ``"multi"`` (the mean of the parallelograms of the vertex's decoded
        faces; format 1.4), ``"parallelogram"`` or ``"midpoint"``.
    frame : str
        ``"fan"`` (residual in a frame whose normal sums the decoded faces around the gate
        edge's ends), ``"gate"`` (the parent triangle's normal) or ``"xyz"`` (axes, step ``h``).
    snap : bool
        Encoder only (the file does not record it): where a gate normal is within 60° of the
        input's vertex normal, choose the vertex's normal step so that it lands nearest the
        input's tangent plane (:func:`nmc.meshcoder.code_positions`) instead of rounding its
        normal component.
    deadzone : float
        Encoder only (the file does not record it), ``[0, 0.5)``: round a gate vertex's two
        tangent components toward zero by this share of their step
        (:func:`nmc.meshcoder.code_positions`); 0: plain rounding.
    """

    step: float
    tangent: float = 1.0
    predictor: str = "multi"
    frame: str = "gate"
    snap: bool = True
    deadzone: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.step) and 0 < self.step <= 1):
            raise ConfigError(f"the step must be in (0, 1] (unit frame), got {self.step}")
        if not (math.isfinite(self.tangent) and 1 <= self.tangent <= 1024):
            raise ConfigError(f"the tangent factor must be in [1, 1024], got {self.tangent}")
        if self.predictor not in PREDICTORS:
            raise ConfigError(f"predictor must be one of {PREDICTORS}, got {self.predictor!r}")
        if self.frame not in FRAMES:
            raise ConfigError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        if self.frame == "xyz" and self.tangent != 1:
            raise ConfigError("the xyz frame has one step for all axes: tangent must be 1")
        if not isinstance(self.snap, bool):
            raise ConfigError(f"snap must be True or False, got {self.snap!r}")
        check_deadzone(self.deadzone)
        if self.frame == "xyz" and self.deadzone:
            raise ConfigError("the xyz frame has no tangent components: deadzone must be 0")


@dataclass(frozen=True)
class FullresFields(HeaderFields):
    """Key/value entries of a FULLRES header (docs/format.md §3.6)."""

    step: float
    tangent: float
    predictor: FullresPredictorId
    frame: FullresFrameId

    KEYS = (
        ExtraKey("step", "r.h", float),
        ExtraKey("tangent", "r.t", float),
        ExtraKey("predictor", "r.pred", FullresPredictorId, what="FULLRES predictor"),
        ExtraKey("frame", "r.frame", FullresFrameId, what="FULLRES frame"),
    )

    def check(self) -> None:
        if not 2.0 ** -40 <= self.step <= 1.0:
            raise CorruptFileError(f"FULLRES step r.h = {self.step} is outside [2^-40, 1]")
        if not 1.0 <= self.tangent <= 1024.0:
            raise CorruptFileError(f"FULLRES tangent factor r.t = {self.tangent} is outside "
                                   "[1, 1024]")
        if self.frame == FullresFrameId.XYZ and self.tangent != 1.0:
            raise CorruptFileError("FULLRES xyz frame with a tangent factor other than 1")


@dataclass(frozen=True)
class _Prepared:
    frame: Frame
    connectivity: bytes
    faces: np.ndarray  # (F, 3) decoded order
    source: np.ndarray  # (V,) input vertex of each decoded vertex
    target: np.ndarray  # (V, 3) unit-frame positions in decoded order
    trav: Traversal
    normals: np.ndarray  # (V, 3) unit normals of target (0: no snapping there)


class FullresCoder:
    """One mesh prepared for FULLRES coding at many ``(h, t)`` (connectivity coded once).

    Parameters
    ----------
    mesh : Mesh
        The input, in its units. Its referenced vertices are coded; faces are kept as Draco
        keeps them.
    """

    def __init__(self, mesh: Mesh) -> None:
        if mesh.n_faces == 0:
            raise EmptyMeshError("the full-resolution codec needs a mesh with faces")
        if mesh.n_vertices > MAX_VERTICES:
            raise ConfigError(f"{mesh.n_vertices} vertices; the format allows {MAX_VERTICES}")
        self.mesh = mesh
        frame = bbox_frame(mesh.vertices, mesh.faces)
        conn, faces, source = encode_connectivity(mesh.faces, mesh.n_vertices)
        target = frame.apply(mesh.vertices[source])
        self._p = _Prepared(frame, conn, faces, source, target, traverse(faces, len(source)),
                            unit_normals(target, faces))

    @property
    def connectivity_bytes(self) -> int:
        return len(self._p.connectivity)

    @property
    def source(self) -> np.ndarray:
        """(V,) the input vertex of each decoded vertex."""
        return self._p.source

    @property
    def traversal(self) -> Traversal:
        return self._p.trav

    def header(self, params: FullresParams) -> Header:
        f = self._p.frame
        fields = FullresFields(float(params.step), float(params.tangent),
                               FullresPredictorId[params.predictor.upper()],
                               FullresFrameId[params.frame.upper()])
        return Header(codec=CodecKind.FULLRES, center=tuple(float(c) for c in f.center),
                      scale=float(f.scale),
                      base_mesh_coding=connectivity_coding(self._p.connectivity),
                      base_mesh_bits=CONNECTIVITY_BITS, extra=fields.to_extra())

    def residuals(self, params: FullresParams) -> tuple[np.ndarray, np.ndarray]:
        """(decoded unit-frame positions (V, 3), residuals (V, 3) per traversal step)."""
        return code_positions(self._p.trav, params.step, params.tangent,
                              target=self._p.target, predictor=params.predictor,
                              frame=params.frame,
                              normal=self._p.normals if params.snap else None,
                              deadzone=float(params.deadzone))

    def encode(self, params: FullresParams, *, decode: bool = True) -> Encoded:
        """The FULLRES file of ``params`` (``decode``: also its reconstruction, by the decoder)."""
        t0 = time.perf_counter()
        _, q = self.residuals(params)
        sections = [(SectionId.BASE_MESH, self._p.connectivity),
                    (SectionId.GEOMETRY, pack_residuals(self._p.trav, q))]
        desc = {"codec": CODEC.name, "step": float(params.step),
                "tangent": float(params.tangent), "predictor": params.predictor,
                "frame": params.frame, "snap": bool(params.snap),
                "deadzone": float(params.deadzone),
                "vertices": int(self._p.target.shape[0]),
                "faces": int(self._p.faces.shape[0])}
        return CODEC.finish(self.header(params), sections, desc, t0, decode=decode)

    def fit(self, budget: int, tangent: float = 1.0, *, predictor: str = "multi",
            frame: str = "gate", snap: bool = True, deadzone: float = 0.0,
            iterations: int = 12, decode: bool = True) -> Encoded:
        """The file of the smallest step ``h`` (bisection in log2 h) that fits ``budget`` bytes.

        Raises :class:`~nmc.errors.BudgetError` when even the coarsest step does not fit.
        """
        lo, hi = STEP_RANGE_LOG2

        def size(e: float) -> int:
            return self.encode(FullresParams(2.0 ** e, tangent, predictor, frame, snap,
                                             deadzone), decode=False).n_bytes

        if size(hi) > budget:
            raise BudgetError(f"the full-resolution mesh needs more than {budget} bytes "
                              f"(connectivity alone {self.connectivity_bytes})")
        if size(lo) <= budget:
            hi = lo
        else:
            for _ in range(iterations):
                mid = 0.5 * (lo + hi)
                if size(mid) <= budget:
                    hi = mid
                else:
                    lo = mid
        return self.encode(FullresParams(2.0 ** hi, tangent, predictor, frame, snap, deadzone),
                           decode=decode)


class FullresCodec(Codec):
    """The input's connectivity (a valence stream or Draco's) + local-frame predictive positions
    (docs/format.md §12)."""

    kind = CodecKind.FULLRES
    name = "fullres"
    fields = FullresFields

    def encode(self, remesher: Any, params: FullresParams, **options: Any) -> Encoded:
        """Code ``remesher.mesh`` (the input) at full resolution under ``params``."""
        return FullresCoder(remesher.mesh).encode(params)

    def info(self, header: Header) -> dict[str, Any]:
        f = self.header_fields(header)
        return {"step": f.step, "tangent": f.tangent, "predictor": f.predictor.name.lower(),
                "frame": f.frame.name.lower()}

    def decode(self, container: Container, level: int | None, *,
               activation_bits: int | None = None) -> Mesh:
        if level not in (None, 0):
            raise ConfigError("a FULLRES file has a single level (0)")
        if container.version < (1, 3):
            raise CorruptFileError(f"codec FULLRES in a format {container.version[0]}."
                                   f"{container.version[1]} file (it needs 1.3)")
        h = container.header
        f = self.header_fields(h)
        f.check()
        if f.predictor == FullresPredictorId.MULTI and container.version < (1, 4):
            raise CorruptFileError("FULLRES predictor MULTI in a format "
                                   f"{container.version[0]}.{container.version[1]} file (it "
                                   "needs 1.4)")
        if h.base_mesh_coding == BaseMeshCoding.DRACO:
            pts, faces = decode_base(container, h)  # checked: faces, finite points, indices < V
            nv = len(pts)
        elif h.base_mesh_coding == BaseMeshCoding.VALENCE:
            faces, nv = decode_connectivity(container.section(SectionId.BASE_MESH),
                                            BaseMeshCoding.VALENCE)
        else:
            raise CorruptFileError("a FULLRES file's BASE_MESH must be a Draco or valence "
                                   "stream")
        if nv > MAX_VERTICES:
            raise CorruptFileError(f"BASE_MESH: {nv} vertices; the format allows {MAX_VERTICES}")
        P = decode_positions(faces, nv, container.section(SectionId.GEOMETRY), f.step, f.tangent,
                             predictor=f.predictor.name.lower(), frame=f.frame.name.lower())
        if not np.isfinite(P).all():
            raise CorruptFileError("GEOMETRY decodes to non-finite positions")
        return Mesh(Frame(np.asarray(h.center, np.float64), h.scale).invert(P), faces)


#: The codec instance (also in :mod:`nmc.codecs.registry`).
CODEC = FullresCodec()


def fullres_candidates(mesh: Mesh, budget: int, cap: int | None = None,
                       tangents: tuple[float, ...] = AUTO_TANGENTS,
                       fractions: tuple[float, ...] = AUTO_FRACTIONS,
                       coders: dict | None = None) -> list[Encoded]:
    """FULLRES files for ``--codec auto``: one per tangent factor, each the finest that fits.

    The input is coded as it is from :data:`MIN_BPV` bits per input vertex and, below
    :data:`DECIMATE_BELOW_BPV` bits per input vertex, also after QSlim to each fraction ``f`` of
    ``fractions`` of its faces (:func:`nmc.baselines.qsdrc.decimate`, the decimator of QS-DRC)
    that gets at least :data:`MIN_DECIMATED_BPV` bits per vertex (``f`` times the input's
    vertices). Empty when nothing fits ``budget`` bytes, when ``cap`` (a face cap) is below the
    input's face count, or when Draco cannot code the faces. ``coders`` (a dict
    the caller keeps) carries the prepared meshes over to later budgets.
    """
    coders = {} if coders is None else coders
    if cap is not None and mesh.n_faces > cap:
        return []  # a face cap below the input
    bits, n = budget * 8, mesh.n_vertices
    fracs = [1.0] if bits >= MIN_BPV * n else []
    if bits < DECIMATE_BELOW_BPV * n:
        fracs += [f for f in fractions if bits >= MIN_DECIMATED_BPV * f * n]
    out = []
    for frac in fracs:
        if frac not in coders:
            m, decimator = mesh, "none"
            if frac < 1.0:
                from nmc.baselines.qsdrc import decimate

                d = decimate(mesh, max(4, int(round(frac * mesh.n_faces))))
                m, decimator = d.mesh, d.decimator
            try:
                coders[frac] = (FullresCoder(m), decimator)
            except (GeometryError, ConfigError, EmptyMeshError):
                coders[frac] = (None, decimator)
        coder, decimator = coders[frac]
        if coder is None:
            continue
        for t in tangents:
            try:
                enc = coder.fit(budget, t)
            except BudgetError:
                break
            enc.params.update(face_fraction=frac, decimator=decimator)
            out.append(enc)
    return out


def fullres_retry(best: Encoded, budget: int, coders: dict,
                  deadzone: float = AUTO_DEADZONE) -> Encoded | None:
    """``best`` (a file of :func:`fullres_candidates` with the same ``coders``) fitted again
    to ``budget`` with the tangent dead zone ``deadzone`` (``(0, 0.5)``; ConfigError
    otherwise). None when none of ``coders`` made it (its face fraction's coder codes another
    mesh), when it already has a dead zone, when its frame is xyz, or when nothing fits.

    A dead zone gives smaller tangent residuals, hence a finer ``h`` in the same bytes, for a
    little more error along the surface (horse at 85 KB, t = 12, 1M samples: d_pm 0.148 ->
    0.139, d_norm 0.478 -> 0.457°); whether that wins depends on the mesh, so the search scores
    it like any other candidate.
    """
    check_deadzone(deadzone, zero=False)
    p = best.params
    entry = coders.get(p.get("face_fraction"))
    if entry is None or entry[0] is None or p.get("deadzone", 0.0) or p["frame"] == "xyz":
        return None
    coder, decimator = entry
    if p["vertices"] != coder.source.size or p["faces"] != coder.traversal.faces.shape[0]:
        return None
    try:
        enc = coder.fit(budget, float(p["tangent"]), predictor=p["predictor"],
                        frame=p["frame"], snap=bool(p["snap"]), deadzone=deadzone)
    except BudgetError:
        return None
    enc.params.update(face_fraction=p["face_fraction"], decimator=decimator)
    return enc
