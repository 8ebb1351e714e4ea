"""The nmc codec: ``compress``, ``decompress`` and ``info`` (paper §3.2, §3.3, §3.5).

Encoder, for one configuration (``encode_with``)::

    mesh --normalize--> unit frame (largest bbox side 1; stored as center, scale)
         --SSP decimate (nmc.decimate)--> coarse mesh + bijective map to the original
         --code base mesh (nmc.basemesh: Draco or raw)--> BASE_MESH, *decoded* base mesh
         --subdivide decoded base s times (nmc.subdivide)--> points p
         --SSP map of every p (through the decoded->original face correspondence)--> targets f(p)
         --displacements d = f(p) - p, coded by one of:
             neural   fit a displacement field (nmc.field), prune, quantize (nmc.coding),
                      entropy code -> QUANT_PARAMS + WEIGHTS
             wavelet  lifting transform + dead-zone quantizer + range coder (nmc.wavelet)
                      -> DISPLACEMENTS
         (or draco: the tuned QSlim + Draco baseline, nmc.baselines, in BASE_MESH alone)
         --> .nmc container (nmc.bitstream), then decoded once to report what a receiver sees.

Decoder (``decompress``) repeats exactly what the encoder did after the base mesh was coded: it
decodes the base mesh, subdivides it in the same sorted-edge order, evaluates the field (or the
inverse wavelet) and adds the displacements, then maps back into the input's frame. Because the
encoder trains on the decoded base mesh, both sides see identical inputs.

Rate control (``--size``) lives in :mod:`nmc.rate`; ``--codec auto`` tries several codecs there and
keeps the lowest error.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from nmc.basemesh import CodedBaseMesh, code_base_mesh, decode_base_mesh
from nmc.bitstream.container import (
    Header,
    read_container,
    read_header,
    write_container,
)
from nmc.bitstream.ids import ActivationId, BaseMeshCoding, CodecKind, SectionId
from nmc.errors import (
    ConfigError,
    CorruptFileError,
    EmptyMeshError,
    InvalidCoordinatesError,
    InvalidFaceIndexError,
    NMCError,
)
from nmc.mesh.core import Frame, Mesh, bbox_frame
from nmc.subdivide import Subdivision, edge_lengths, one_ring, subdivide
from nmc.wavelet import WaveletConfig

log = logging.getLogger(__name__)

__all__ = [
    "CODECS",
    "Encoded",
    "NeuralParams",
    "Remesh",
    "Remesher",
    "WaveletParams",
    "decompress",
    "encode_draco",
    "encode_neural",
    "qsdrc_search",
    "encode_wavelet",
    "info",
]

#: Codec names accepted by ``nmc compress --codec``.
CODECS = ("auto", "neural", "wavelet", "draco")

_ACTIVATIONS = {"relu": ActivationId.RELU, "silu": ActivationId.SILU, "gelu": ActivationId.GELU}
_ACTIVATION_NAMES = {v: k for k, v in _ACTIVATIONS.items()}
_BASE_CODING = {"draco": BaseMeshCoding.DRACO, "raw": BaseMeshCoding.RAW_F32}

#: Largest subdivided vertex count a file may ask the decoder to build.
MAX_DECODED_VERTICES = 1 << 23
#: ... and at most this many per byte of the file (real files need under 20; a larger ratio is a
#: corrupt header asking for a memory bomb).
MAX_VERTICES_PER_BYTE = 256


# --- the shared front end: remeshing and targets ---------------------------------------------


@dataclass(frozen=True)
class Remesh:
    """The decoded base mesh, its subdivision and the SSP targets, in the unit frame.

    Attributes
    ----------
    coded : CodedBaseMesh
        The coded base mesh (``coded.data`` is the BASE_MESH payload) and its decoded form.
    subdivision : Subdivision
        Subdivision of the decoded base mesh (what the decoder builds).
    targets : (N, 3) float64
        SSP image on the original surface of every subdivided vertex.
    coarse_vertices, subdivisions : int
    decimate_seconds : float
        Time of the SSP decimation this remesh was built from (0 when cached).
    """

    coded: CodedBaseMesh
    subdivision: Subdivision
    targets: np.ndarray
    coarse_vertices: int
    subdivisions: int
    decimate_seconds: float = 0.0

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) subdivided positions of the decoded base mesh."""
        return self.subdivision.vertices

    @property
    def displacements(self) -> np.ndarray:
        """(N, 3) ``targets - positions``."""
        return self.targets - self.subdivision.vertices


class Remesher:
    """SSP remeshes of one mesh (in its unit frame), cached by configuration.

    Decimation is the expensive step; it is run once per coarse vertex count and shared by every
    subdivision level and base-mesh quantization tried on it.

    Parameters
    ----------
    mesh : Mesh
        The input mesh in its own units.
    progress : bool
        Show progress bars during decimation.
    """

    def __init__(self, mesh: Mesh, progress: bool = False) -> None:
        if mesh.n_faces == 0:
            raise EmptyMeshError("the mesh has no faces; nothing to compress")
        if mesh.faces.min() < 0 or mesh.faces.max() >= mesh.n_vertices:
            raise InvalidFaceIndexError(
                f"face indices must lie in [0, {mesh.n_vertices}); fix the mesh's faces")
        if not np.isfinite(mesh.vertices[np.unique(mesh.faces)]).all():
            raise InvalidCoordinatesError(
                "the mesh has NaN or infinite vertex coordinates; remove or fix those vertices")
        from nmc.mesh.manifold import make_manifold

        self.mesh = mesh
        self.frame: Frame = bbox_frame(mesh.vertices, mesh.faces)
        manifold, self.manifold_info = make_manifold(Mesh(self.frame.apply(mesh.vertices),
                                                          mesh.faces))
        #: Whether non-manifold edges or vertices were split: the decoder then closes the seams.
        self.split = self.manifold_info.n_added_vertices > 0
        self.unit = manifold
        self.progress = progress
        self._decimations: dict[int, tuple[Any, float]] = {}
        self._remeshes: dict[tuple, Remesh] = {}

    def decimation(self, coarse_vertices: int):
        """The SSP :class:`~nmc.decimate.Decimation` to ``coarse_vertices`` (cached)."""
        from nmc.decimate import decimate

        if coarse_vertices not in self._decimations:
            t0 = time.perf_counter()
            dec = decimate(self.unit.vertices, self.unit.faces, target_vertices=coarse_vertices,
                           progress=self.progress)
            self._decimations[coarse_vertices] = (dec, time.perf_counter() - t0)
        return self._decimations[coarse_vertices]

    def clear_remeshes(self) -> None:
        """Forget the cached remeshes (large: subdivisions and targets); decimations stay."""
        self._remeshes.clear()

    def remesh(self, coarse_vertices: int, subdivisions: int, base_coding: str = "draco",
               base_bits: int = 11, targets: str = "ssp", scheme: str = "midpoint") -> Remesh:
        """Decimate, code the base mesh, subdivide the decoded base and map every vertex.

        ``targets="ssp"`` keeps the SSP images (the paper's); ``"normal"`` moves each one to
        where the vertex's normal line meets the original (:mod:`nmc.targets`). ``scheme`` is
        the subdivision's position rule (:func:`nmc.subdivide.subdivide`); the SSP images are
        those of the parametric positions under either rule.
        """
        from nmc.decimate import coarse_to_fine, fine_points

        if targets not in ("ssp", "normal"):
            raise ConfigError(f"targets must be 'ssp' or 'normal', got {targets!r}")
        key = (coarse_vertices, subdivisions, base_coding, base_bits if base_coding == "draco"
               else 0, targets, scheme)
        if key in self._remeshes:
            return self._remeshes[key]
        if targets == "normal":
            from nmc.targets import normal_targets

            rm = self.remesh(coarse_vertices, subdivisions, base_coding, base_bits, "ssp",
                             scheme)
            pts, _ = normal_targets(rm.subdivision, rm.targets, self.unit)
            rm = replace(rm, targets=pts)
            self._remeshes[key] = rm
            return rm
        if not 0 <= subdivisions <= 6:
            raise ConfigError(f"subdivisions must be in 0..6, got {subdivisions}")
        dec, seconds = self.decimation(coarse_vertices)
        twin = next((r for k, r in self._remeshes.items() if k[:-1] == key[:-1]), None)
        if twin is not None:  # the other scheme: same base mesh, same parametric SSP images
            coded, targets = twin.coded, twin.targets
            sub = subdivide(coded.vertices, coded.faces, subdivisions, scheme)
        else:
            coded = code_base_mesh(dec.vertices, dec.faces, base_coding, base_bits)
            sub = subdivide(coded.vertices, coded.faces, subdivisions, scheme)
            face, bary = coded.to_original_barycentric(sub.coarse_face, sub.barycentric)
            mapped = coarse_to_fine(dec, face, bary)
            targets = fine_points(dec, mapped.face, mapped.barycentric)
        rm = Remesh(coded, sub, targets, coarse_vertices, subdivisions, seconds)
        self._remeshes[key] = rm
        return rm


# --- encoded result ---------------------------------------------------------------------------


@dataclass
class Encoded:
    """A compressed mesh and what the decoder makes of it.

    Attributes
    ----------
    data : bytes
        The ``.nmc`` file.
    codec : str
        ``"neural"``, ``"wavelet"`` or ``"draco"``.
    params : dict
        The configuration that produced ``data`` (JSON-serializable).
    mesh : Mesh
        ``decompress(data)``: the reconstruction, in the input's units.
    seconds : float
        Encoder wall-clock time for this configuration.
    sections : dict[str, int]
        Payload bytes per section.
    candidates : list of dict
        Configurations tried by rate control / ``--codec auto`` (size, search error, choice).
    """

    data: bytes
    codec: str
    params: dict[str, Any]
    mesh: Mesh
    seconds: float = 0.0
    sections: dict[str, int] = field(default_factory=dict)
    candidates: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n_bytes(self) -> int:
        return len(self.data)


def _finish(codec: str, header: Header, sections: list[tuple[SectionId, bytes]],
            params: dict[str, Any], t0: float, decode: bool = True) -> Encoded:
    data = write_container(header, sections)
    mesh = decompress(data) if decode else Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    return Encoded(
        data=data,
        codec=codec,
        params=params,
        mesh=mesh,
        seconds=time.perf_counter() - t0,
        sections={SectionId(sid).name: len(p) for sid, p in sections},
    )


def _base_header(rm: Remesh, remesher: Remesher, codec: CodecKind) -> dict[str, Any]:
    coding = _BASE_CODING[rm.coded.method]
    frame = remesher.frame
    return dict(
        codec=codec,
        subdivisions=rm.subdivisions,
        center=tuple(frame.center),
        scale=frame.scale,
        base_mesh_coding=coding,
        base_mesh_bits=rm.coded.bits,
    )


def _seam_extra(remesher: Remesher) -> dict[str, int]:
    return {"seams": 1} if remesher.split else {}


#: Seam gaps the decoder closes, as a fraction of the mean edge of the decoded mesh.
SEAM_TOLERANCE = 0.25


def _close_seams(pts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from nmc.mesh.manifold import close_cracks

    h = float(np.mean(np.linalg.norm(pts[faces[:, 0]] - pts[faces[:, 1]], axis=1)))
    if not h > 0:
        return pts, faces
    v, f, _ = close_cracks(pts, faces, SEAM_TOLERANCE * h)
    return v, f


# --- neural field -----------------------------------------------------------------------------


@dataclass(frozen=True)
class NeuralParams:
    """One neural-field configuration (paper §4 hyper-parameters plus nmc's coding choices)."""

    coarse_vertices: int = 2000
    subdivisions: int = 2
    base_coding: str = "draco"
    base_bits: int = 11
    weight_bits: int = 8
    field: Any = None
    """:class:`nmc.field.FieldConfig` (None: the paper-85KB network)."""
    train: Any = None
    """:class:`nmc.field.TrainConfig` (None: the fast schedule)."""
    extra_density: float = 1.0
    """Fraction of the trained non-zero weights kept by a last magnitude pruning (rate control)."""


def _model_tensors(model) -> list[tuple[str, Any]]:
    """(name, parameter) of every stored tensor of a field, in the fixed file order."""
    return list(model.named_parameters())


def quantize_model(model, bits: int):
    """Quantize every parameter tensor of ``model`` per tensor with ``bits`` bits.

    Returns the list of :class:`~nmc.coding.quantize.QuantizedTensor` in file order.
    """
    from nmc.coding.quantize import quantize_tensor

    return [quantize_tensor(p.detach(), bits) for _, p in _model_tensors(model)]


def extra_prune(model, keep: float) -> None:
    """Zero the smallest-magnitude Linear weights so that ``keep`` of the non-zero ones remain."""
    import torch

    if keep >= 1.0:
        return
    weights = [p for _, p in model.prunable()]
    with torch.no_grad():
        mags = torch.cat([w.abs().flatten() for w in weights])
        nz = mags[mags > 0]
        n_keep = int(round(len(nz) * keep))
        if n_keep >= len(nz):
            return
        thr = torch.sort(nz, descending=True).values[max(0, n_keep - 1)]
        for w in weights:
            w.mul_((w.abs() >= thr).to(w.dtype))


def encode_neural(remesher: Remesher, params: NeuralParams, *, device: str = "auto",
                  seed: int = 0, progress: bool = True, fitted=None) -> Encoded:
    """Train (or reuse ``fitted``), prune, quantize and code a displacement field.

    Parameters
    ----------
    remesher : Remesher
    params : NeuralParams
    device : {"auto", "cpu", "cuda"}
    seed : int
    progress : bool
    fitted : FitResult, optional
        A field already trained on this remesh (rate control re-codes it at other densities).

    Returns
    -------
    Encoded
        ``params`` holds the training time and final loss; the training result itself is
        attached as ``Encoded.fitted`` so rate control can re-code it at other densities.
    """
    import copy

    from nmc.coding.quantize import encode_tensors
    from nmc.field import PRESETS, FieldData, fit, target_normals

    t0 = time.perf_counter()
    fcfg = params.field or PRESETS["paper-85KB"].field
    tcfg = params.train or PRESETS["fast"].train
    if params.weight_bits < 8 and tcfg.qat_bits is None:  # fine-tune for the stored precision
        tcfg = replace(tcfg, qat_bits=params.weight_bits)
    rm = remesher.remesh(params.coarse_vertices, params.subdivisions, params.base_coding,
                         params.base_bits)
    if fitted is None:
        sub = rm.subdivision
        indptr, indices = one_ring(sub.faces, len(sub.vertices))
        normals = None
        if tcfg.plane_weight > 0:
            unit = remesher.unit
            normals = target_normals(rm.targets, unit.vertices, unit.faces)
        data = FieldData(rm.positions, rm.displacements, indptr, indices,
                         edge_lengths(rm.positions, indptr, indices), normals)
        fitted = fit(data, fcfg, tcfg, device=device, seed=seed, progress=progress)
    model = copy.deepcopy(fitted.model)
    extra_prune(model, params.extra_density)
    tensors = quantize_model(model, params.weight_bits)
    qparams, weights = encode_tensors(tensors)
    norm = model.normalization
    header = Header(
        **_base_header(rm, remesher, CodecKind.NEURAL_FIELD),
        pe_frequencies=fcfg.frequencies,
        layers=fcfg.hidden_layers,
        width=fcfg.width,
        ring_layers=fcfg.ring_layers,
        activation=_ACTIVATIONS[fcfg.activation],
        weight_bits=params.weight_bits,
        extra={
            **_seam_extra(remesher),
            "f.cx": float(norm.center[0]),
            "f.cy": float(norm.center[1]),
            "f.cz": float(norm.center[2]),
            "f.s": float(norm.scale),
            "f.e": float(norm.edge_scale),
            "f.o": float(norm.out_scale),
        },
    )
    sections = [(SectionId.BASE_MESH, rm.coded.data), (SectionId.QUANT_PARAMS, qparams),
                (SectionId.WEIGHTS, weights)]
    desc = {
        "codec": "neural",
        "coarse_vertices": params.coarse_vertices,
        "subdivisions": params.subdivisions,
        "base_coding": params.base_coding,
        "base_bits": rm.coded.bits,
        "weight_bits": params.weight_bits,
        "field": asdict(fcfg),
        "train": {k: v for k, v in asdict(tcfg).items()},
        "extra_density": params.extra_density,
        "density": _density(model),
        "fit_seconds": fitted.seconds,
        "fit_loss": float(fitted.loss_history[-1]),
        "decimate_seconds": rm.decimate_seconds,
    }
    enc = _finish("neural", header, sections, desc, t0)
    enc.fitted = fitted  # type: ignore[attr-defined]
    return enc


def _density(model) -> float:
    w = [p for _, p in model.prunable()]
    return float(sum(int((x != 0).sum()) for x in w) / max(1, sum(x.numel() for x in w)))


# --- wavelet ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class WaveletParams:
    """One explicit-coder configuration."""

    coarse_vertices: int = 1000
    subdivisions: int = 3
    base_coding: str = "draco"
    base_bits: int = 11
    wavelet: WaveletConfig = field(default_factory=WaveletConfig)
    targets: str = "normal"
    """``"normal"``: along the base normal (nmc.targets; measured better for the normal frame,
    benchmarks/bm_wavelet_ablation.py) or ``"ssp"`` (the paper's targets)."""


_WAVELET_FRAMES = {"normal": 0, "local": 1, "xyz": 2}
_WAVELET_FRAME_NAMES = {v: k for k, v in _WAVELET_FRAMES.items()}
#: ``w.sub`` ids (format 1.1; a file without the entry is midpoint, as every 1.0 file).
_WAVELET_SCHEMES = {"midpoint": 0, "loop": 1}
_WAVELET_SCHEME_NAMES = {v: k for k, v in _WAVELET_SCHEMES.items()}


def encode_wavelet(remesher: Remesher, params: WaveletParams, decode: bool = True) -> Encoded:
    """Code the SSP displacements of a remesh with the lifting-wavelet coder.

    ``decode=False`` skips decoding the file (``Encoded.mesh`` is then empty): rate control uses
    it to measure sizes.
    """
    from nmc.wavelet import encode_displacements

    t0 = time.perf_counter()
    w = params.wavelet
    rm = remesher.remesh(params.coarse_vertices, params.subdivisions, params.base_coding,
                         params.base_bits, params.targets, w.scheme)
    stream, _ = encode_displacements(rm.displacements, rm.subdivision, w)
    header = Header(
        **_base_header(rm, remesher, CodecKind.WAVELET),
        extra={
            **_seam_extra(remesher),
            "w.step": float(w.step),
            "w.lf": float(w.level_factor),
            "w.tf": float(w.tangent_factor),
            "w.frame": _WAVELET_FRAMES[w.frame],
            "w.p": float(w.predict),
            "w.u": float(w.update),
            "w.dz": float(w.deadzone),
            "w.sub": _WAVELET_SCHEMES[w.scheme],
        },
    )
    sections = [(SectionId.BASE_MESH, rm.coded.data), (SectionId.DISPLACEMENTS, stream)]
    desc = {
        "codec": "wavelet",
        "coarse_vertices": params.coarse_vertices,
        "subdivisions": params.subdivisions,
        "base_coding": params.base_coding,
        "base_bits": rm.coded.bits,
        "wavelet": asdict(w),
        "targets": params.targets,
        "decimate_seconds": rm.decimate_seconds,
    }
    return _finish("wavelet", header, sections, desc, t0, decode)


# --- plain decimation + Draco -----------------------------------------------------------------


def qsdrc_search(mesh: Mesh, *, seed: int = 0, search_samples: int = 100_000,
                 progress: bool = False):
    """A :class:`~nmc.baselines.QSDRCSearch` for ``mesh`` (reusable across budgets)."""
    from nmc.baselines import QSDRCConfig, QSDRCSearch

    cfg = QSDRCConfig(seed=seed, search_samples=search_samples, samples=search_samples)
    return QSDRCSearch(mesh, cfg, progress=progress)


def encode_draco(mesh: Mesh, budget_bytes: int, *, seed: int = 0, search_samples: int = 100_000,
                 progress: bool = False, search=None) -> Encoded:
    """The tuned QS-DRC baseline inside an ``.nmc`` file (CodecKind.DRACO).

    The grid search of :mod:`nmc.baselines.qsdrc` runs with the budget minus the container's own
    overhead, so the whole file fits ``budget_bytes``. ``search`` (from :func:`qsdrc_search`)
    reuses decimations and scores across budgets.
    """
    t0 = time.perf_counter()
    overhead = len(write_container(_draco_header(0), [(SectionId.BASE_MESH, b"")]))
    if search is None:
        search = qsdrc_search(mesh, seed=seed, search_samples=search_samples, progress=progress)
    res = search.run(budget_bytes - overhead)
    header = _draco_header(res.bits)
    sections = [(SectionId.BASE_MESH, res.data)]
    desc = {"codec": "draco", "faces": res.faces, "vertices": res.vertices, "bits": res.bits,
            "target_fraction": res.target_fraction, "decimator": res.decimator}
    return _finish("draco", header, sections, desc, t0)


def _draco_header(bits: int) -> Header:
    return Header(codec=CodecKind.DRACO, base_mesh_coding=BaseMeshCoding.DRACO,
                  base_mesh_bits=bits)


# --- decoder ----------------------------------------------------------------------------------


def _extra(header: Header, key: str, kind: type) -> Any:
    v = header.extra.get(key)
    if v is None or not isinstance(v, kind) or isinstance(v, bool):
        raise CorruptFileError(f"header lacks the {kind.__name__} entry {key!r}")
    if isinstance(v, float) and not np.isfinite(v):
        raise CorruptFileError(f"header entry {key!r} is not finite")
    return v


def _decode_base(container, header: Header) -> tuple[np.ndarray, np.ndarray]:
    coding = header.base_mesh_coding
    if coding == BaseMeshCoding.DRACO:
        method = "draco"
    elif coding == BaseMeshCoding.RAW_F32:
        method = "raw"
    else:
        raise CorruptFileError(f"unsupported base-mesh coding {coding.name}")
    try:
        v, f = decode_base_mesh(container.section(SectionId.BASE_MESH), method)
    except NMCError:
        raise
    except Exception as e:  # noqa: BLE001 - third-party decoder on untrusted bytes
        raise CorruptFileError(f"BASE_MESH does not decode: {e}") from e
    if len(f) == 0:
        raise CorruptFileError("BASE_MESH holds no faces")
    if not np.isfinite(v).all():
        raise CorruptFileError("BASE_MESH holds non-finite coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise CorruptFileError("BASE_MESH face indices out of range")
    return v, f


def subdivided_vertex_count(faces: np.ndarray, n_vertices: int, levels: int) -> int:
    """Vertices after ``levels`` midpoint subdivisions, from the base mesh's counts alone.

    Every level adds one vertex per edge; each edge splits in two and each face adds three
    interior edges: ``V' = V + E``, ``E' = 2 E + 3 F``, ``F' = 4 F``.
    """
    from nmc.subdivide import unique_edges

    v, f = int(n_vertices), len(faces)
    e = len(unique_edges(np.asarray(faces, dtype=np.int64), n_vertices)[0])
    for _ in range(levels):
        v, e, f = v + e, 2 * e + 3 * f, 4 * f
    return v


def _subdivide_checked(v: np.ndarray, f: np.ndarray, s: int, file_bytes: int,
                       scheme: str = "midpoint") -> Subdivision:
    if s > 8:
        raise CorruptFileError(f"header asks for {s} subdivisions; at most 8 are supported")
    n = subdivided_vertex_count(f, len(v), s)
    limit = min(MAX_DECODED_VERTICES, MAX_VERTICES_PER_BYTE * file_bytes)
    if n > limit:
        raise CorruptFileError(
            f"{len(f)} base faces subdivided {s} times give {n} vertices, more than this "
            f"{file_bytes}-byte file can describe (limit {limit}); the header is corrupt"
        )
    return subdivide(v, f, s, scheme)


def _field_from(container, header: Header):
    import torch

    from nmc.coding.quantize import decode_tensors, dequantize
    from nmc.field import DisplacementField, FieldConfig, Normalization

    act = _ACTIVATION_NAMES.get(header.activation)
    if act is None:
        raise CorruptFileError(f"unsupported activation {header.activation.name}")
    try:
        cfg = FieldConfig(hidden_layers=header.layers, width=header.width,
                          ring_layers=header.ring_layers, frequencies=header.pe_frequencies,
                          activation=act)
    except ConfigError as e:
        raise CorruptFileError(f"header describes an impossible network: {e}") from e
    if cfg.width > 4096 or cfg.hidden_layers > 256:
        raise CorruptFileError(f"network {cfg.hidden_layers}x{cfg.width} exceeds decoder limits")
    norm = Normalization(
        center=np.array([_extra(header, f"f.c{a}", float) for a in "xyz"]),
        scale=_extra(header, "f.s", float),
        edge_scale=_extra(header, "f.e", float),
        out_scale=_extra(header, "f.o", float),
    )
    model = DisplacementField(cfg, norm)
    tensors = decode_tensors(container.section(SectionId.QUANT_PARAMS),
                             container.section(SectionId.WEIGHTS))
    named = _model_tensors(model)
    if len(tensors) != len(named):
        raise CorruptFileError(f"WEIGHTS holds {len(tensors)} tensors, the network has "
                               f"{len(named)}")
    with torch.no_grad():
        for (name, p), t in zip(named, tensors, strict=True):
            if tuple(t.shape) != tuple(p.shape):
                raise CorruptFileError(f"tensor {name} has shape {t.shape}, expected "
                                       f"{tuple(p.shape)}")
            p.copy_(torch.from_numpy(dequantize(t)))
    return model.eval()


#: Vertices evaluated per forward pass at decode (bounds the activations' memory).
DECODE_CHUNK = 1 << 16


def _field_displacements(model, sub: Subdivision, n_out: int,
                         activation_bits: int | None = None) -> np.ndarray:
    import torch

    indptr, indices = one_ring(sub.faces, len(sub.vertices))
    lengths = edge_lengths(sub.vertices, indptr, indices)
    out = np.empty((n_out, 3), dtype=np.float32)
    with torch.no_grad():
        gamma = model.encode(sub.vertices)
        graph = model.graph(indptr, indices, lengths) if model.cfg.ring_layers else None
        for a in range(0, n_out, DECODE_CHUNK):
            rows = torch.arange(a, min(n_out, a + DECODE_CHUNK))
            if activation_bits:
                o = _forward_dynamic_quant(model, gamma, graph, rows, activation_bits)
            else:
                o = model(gamma, graph, rows)
            out[a:a + len(rows)] = o.numpy()
    return out.astype(np.float64) * float(model.out_scale)


def _forward_dynamic_quant(model, gamma, graph, rows, bits: int):
    """Forward pass with every hidden activation dynamically quantized (paper §3.5)."""
    from nmc.coding.quantize import dynamic_quantize_activations

    handles = [m.register_forward_hook(lambda _m, _i, out: dynamic_quantize_activations(out, bits))
               for m in (*model.norms, *model.aux_norms)]
    try:
        return model(gamma, graph, rows)
    finally:
        for h in handles:
            h.remove()


def _wavelet_config(header: Header) -> WaveletConfig:
    frame = _WAVELET_FRAME_NAMES.get(_extra(header, "w.frame", int))
    if frame is None:
        raise CorruptFileError("unknown wavelet frame id")
    scheme = _WAVELET_SCHEME_NAMES.get(_extra(header, "w.sub", int) if "w.sub" in header.extra
                                       else 0)
    if scheme is None:
        raise CorruptFileError("unknown wavelet subdivision scheme id")
    try:
        return WaveletConfig(
            step=_extra(header, "w.step", float),
            level_factor=_extra(header, "w.lf", float),
            tangent_factor=_extra(header, "w.tf", float),
            frame=frame,
            predict=_extra(header, "w.p", float),
            update=_extra(header, "w.u", float),
            deadzone=_extra(header, "w.dz", float),
            scheme=scheme,
        )
    except ConfigError as e:
        raise CorruptFileError(f"header holds an impossible wavelet configuration: {e}") from e


def decompress(data: bytes, level: int | None = None, *,
               activation_bits: int | None = None) -> Mesh:
    """Reconstruct the mesh stored in ``data``.

    Parameters
    ----------
    data : bytes
        An ``.nmc`` file.
    level : int, optional
        Subdivision level to reconstruct, ``0 <= level <= s`` (default ``s``). A lower level gives
        the coarser mesh of the same hierarchy (progressive level of detail): its vertices are the
        first vertices of the full mesh, at the same displaced positions.
    activation_bits : int, optional
        Neural field only: quantize hidden activations dynamically to this many bits at decode
        (the paper's §3.5 option); None keeps float32 activations.

    Returns
    -------
    Mesh
        In the input mesh's units (float64 vertices, int64 faces).

    Raises
    ------
    NMCError
        ``NotAnNMCFileError``, ``UnsupportedVersionError``, ``TruncatedFileError``,
        ``ChecksumError`` or ``CorruptFileError`` for bad input; ``ConfigError`` for a bad level.
    """
    c = read_container(data)
    h = c.header
    if h.codec == CodecKind.DRACO:
        from nmc.baselines import draco_decode

        if level not in (None, 0):
            raise ConfigError("a DRACO-coded file has a single level (0)")
        try:
            return draco_decode(c.section(SectionId.BASE_MESH))
        except NMCError as e:
            raise CorruptFileError(f"BASE_MESH does not decode: {e}") from e
        except Exception as e:  # noqa: BLE001 - third-party decoder on untrusted bytes
            raise CorruptFileError(f"BASE_MESH does not decode: {e}") from e
    s = h.subdivisions
    if level is None:
        level = s
    if not 0 <= level <= s:
        raise ConfigError(f"level must be in 0..{s} for this file, got {level}")
    v, f = _decode_base(c, h)
    w = _wavelet_config(h) if h.codec == CodecKind.WAVELET else None
    sub = _subdivide_checked(v, f, s, len(data), w.scheme if w else "midpoint")
    n = sub.level_sizes[level]
    if h.codec == CodecKind.NEURAL_FIELD:
        model = _field_from(c, h)
        disp = _field_displacements(model, sub, n, activation_bits)
    elif h.codec == CodecKind.WAVELET:
        from nmc.wavelet import decode_displacements

        disp = decode_displacements(c.section(SectionId.DISPLACEMENTS), sub, w, c.version)[:n]
    else:  # pragma: no cover - CodecKind has three members
        raise CorruptFileError(f"unsupported codec {h.codec.name}")
    pts = sub.vertices[:n] + disp
    if not np.isfinite(pts).all():
        raise CorruptFileError("the decoded vertices are not finite")
    faces = sub.faces if level == s else subdivide(v, f, level).faces
    if h.extra.get("seams") == 1:
        pts, faces = _close_seams(pts, faces)
    frame = Frame(center=np.asarray(h.center, dtype=np.float64), scale=h.scale)
    return Mesh(frame.invert(pts), faces)


# --- info -------------------------------------------------------------------------------------


def info(data: bytes) -> dict[str, Any]:
    """Header fields and bytes per section, read without decoding any payload.

    Returns a JSON-serializable dict: ``format_version``, ``file_bytes``, ``codec``, the header
    fields, ``parts`` (``header`` and each section, framing included: they add up to
    ``file_bytes``), ``sections`` (payload bytes) and the split ``base_mesh_bytes`` /
    ``displacement_bytes`` (neural weights and their parameters, or wavelet coefficients).
    """
    ci = read_header(data)
    h = ci.header
    sections = {s.name: s.size for s in ci.sections}
    total = len(data)
    out = {
        "format_version": ".".join(map(str, ci.version)),
        "file_bytes": total,
        "codec": {CodecKind.NEURAL_FIELD: "neural", CodecKind.WAVELET: "wavelet",
                  CodecKind.DRACO: "draco"}[h.codec],
        "subdivisions": h.subdivisions,
        "base_mesh_coding": h.base_mesh_coding.name.lower(),
        "base_mesh_bits": h.base_mesh_bits,
        "center": list(h.center),
        "scale": h.scale,
        "parts": {row.name: row.total for row in ci.section_sizes()},
        "sections": sections,
        "base_mesh_bytes": sections.get("BASE_MESH", 0),
        "displacement_bytes": sum(v for k, v in sections.items()
                                  if k in ("WEIGHTS", "QUANT_PARAMS", "DISPLACEMENTS")),
    }
    if h.codec == CodecKind.NEURAL_FIELD:
        out["network"] = {
            "hidden_layers": h.layers, "width": h.width, "ring_layers": h.ring_layers,
            "pe_frequencies": h.pe_frequencies, "activation": h.activation.name.lower(),
            "weight_bits": h.weight_bits,
        }
    if h.codec == CodecKind.WAVELET:
        out["wavelet"] = asdict(_wavelet_config(h))
    return out
