"""The neural-field codec (CodecKind.NEURAL_FIELD): paper §3.4 (network) and §3.5 (coding).

Encoder::

    remesh (decoded base mesh, subdivision, SSP targets; nmc.remesh)
      --fit a displacement field (nmc.field)--> prune (``extra_density``) --quantize per tensor
      (nmc.coding)--> entropy code --> QUANT_PARAMS + WEIGHTS, BASE_MESH

The network's shape and activation go in the fixed header fields; its input/output normalization
in :class:`NeuralFields`. Decoder: the field is evaluated on the subdivided decoded base mesh
(optionally with dynamically quantized activations, §3.5) and added to it. torch is imported only
when a neural file is coded or decoded.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from nmc.bitstream.container import Container, Header
from nmc.bitstream.ids import ActivationId, CodecKind, SectionId
from nmc.codecs import surface
from nmc.codecs.base import Encoded, ExtraKey
from nmc.errors import ConfigError, CorruptFileError
from nmc.subdivide import Subdivision, edge_lengths, one_ring

__all__ = [
    "ACTIVATIONS",
    "ACTIVATION_NAMES",
    "DECODE_CHUNK",
    "NeuralCodec",
    "NeuralFields",
    "NeuralParams",
    "density",
    "encode_neural",
    "extra_prune",
    "field_displacements",
    "model_tensors",
    "quantize_model",
]

#: Activation names of :class:`nmc.field.FieldConfig` and their header ids.
ACTIVATIONS = {"relu": ActivationId.RELU, "silu": ActivationId.SILU, "gelu": ActivationId.GELU}
ACTIVATION_NAMES = {v: k for k, v in ACTIVATIONS.items()}

#: Vertices evaluated per forward pass at decode (bounds the activations' memory).
DECODE_CHUNK = 1 << 16


@dataclass(frozen=True)
class NeuralParams(surface.RemeshParams):
    """One neural-field configuration (paper §4 hyper-parameters plus nmc's coding choices)."""

    coarse_vertices: int = 2000
    subdivisions: int = 2
    weight_bits: int = 8
    field: Any = None
    """:class:`nmc.field.FieldConfig` (None: the paper-85KB network)."""
    train: Any = None
    """:class:`nmc.field.TrainConfig` (None: the fast schedule)."""
    extra_density: float = 1.0
    """Fraction of the trained non-zero weights kept by a last magnitude pruning (rate control)."""


@dataclass(frozen=True, kw_only=True)
class NeuralFields(surface.SurfaceFields):
    """The field's normalization (:class:`nmc.field.Normalization`) in the header."""

    cx: float
    cy: float
    cz: float
    scale: float
    edge_scale: float
    out_scale: float
    KEYS = (surface.SEAMS, ExtraKey("cx", "f.cx", float), ExtraKey("cy", "f.cy", float),
            ExtraKey("cz", "f.cz", float), ExtraKey("scale", "f.s", float),
            ExtraKey("edge_scale", "f.e", float), ExtraKey("out_scale", "f.o", float))

    @classmethod
    def of(cls, norm: Any, seams: int = 0) -> NeuralFields:
        """From a :class:`nmc.field.Normalization`."""
        return cls(seams=seams, cx=norm.center[0], cy=norm.center[1], cz=norm.center[2],
                   scale=norm.scale, edge_scale=norm.edge_scale, out_scale=norm.out_scale)

    def normalization(self):
        from nmc.field import Normalization

        return Normalization(center=np.array([self.cx, self.cy, self.cz]), scale=self.scale,
                             edge_scale=self.edge_scale, out_scale=self.out_scale)


def model_tensors(model) -> list[tuple[str, Any]]:
    """(name, parameter) of every stored tensor of a field, in the fixed file order."""
    return list(model.named_parameters())


def quantize_model(model, bits: int):
    """Quantize every parameter tensor of ``model`` per tensor with ``bits`` bits.

    Returns the list of :class:`~nmc.coding.quantize.QuantizedTensor` in file order.
    """
    from nmc.coding.quantize import quantize_tensor

    return [quantize_tensor(p.detach(), bits) for _, p in model_tensors(model)]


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


def density(model) -> float:
    """Non-zero fraction of the prunable (Linear) weights of ``model``."""
    w = [p for _, p in model.prunable()]
    return float(sum(int((x != 0).sum()) for x in w) / max(1, sum(x.numel() for x in w)))


def field_displacements(model, sub: Subdivision, n_out: int,
                        activation_bits: int | None = None) -> np.ndarray:
    """(n_out, 3) displacements the field gives the first ``n_out`` subdivided vertices."""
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


class NeuralCodec(surface.SurfaceCodec):
    """Base mesh + subdivision + a quantized neural displacement field."""

    kind = CodecKind.NEURAL_FIELD
    name = "neural"
    fields = NeuralFields

    def encode(self, remesher: Any, params: NeuralParams, *, device: str = "auto",
               seed: int = 0, progress: bool = True, fitted: Any = None) -> Encoded:
        """Train (or reuse ``fitted``), prune, quantize and code a displacement field.

        ``fitted`` is a field already trained on this remesh (rate control re-codes it at other
        densities); the returned :attr:`Encoded.fitted` holds the training result.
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
        qparams, weights = encode_tensors(quantize_model(model, params.weight_bits))
        header = Header(
            **surface.base_header(rm, remesher, self.kind),
            pe_frequencies=fcfg.frequencies,
            layers=fcfg.hidden_layers,
            width=fcfg.width,
            ring_layers=fcfg.ring_layers,
            activation=ACTIVATIONS[fcfg.activation],
            weight_bits=params.weight_bits,
            extra=NeuralFields.of(model.normalization, int(remesher.split)).to_extra(),
        )
        sections = [(SectionId.BASE_MESH, rm.coded.data), (SectionId.QUANT_PARAMS, qparams),
                    (SectionId.WEIGHTS, weights)]
        desc = {
            **surface.remesh_params(self.name, params, rm),
            "weight_bits": params.weight_bits,
            "field": asdict(fcfg),
            "train": dict(asdict(tcfg)),
            "extra_density": params.extra_density,
            "density": density(model),
            "fit_seconds": fitted.seconds,
            "fit_loss": float(fitted.loss_history[-1]),
            "decimate_seconds": rm.decimate_seconds,
        }
        enc = self.finish(header, sections, desc, t0)
        enc.fitted = fitted
        return enc

    def model(self, container: Container, fields: NeuralFields | None = None):
        """The :class:`nmc.field.DisplacementField` stored in ``container`` (eval mode)."""
        import torch

        from nmc.coding.quantize import decode_tensors, dequantize
        from nmc.field import DisplacementField, FieldConfig

        header = container.header
        fields = fields or self.header_fields(header)
        act = ACTIVATION_NAMES.get(header.activation)
        if act is None:
            raise CorruptFileError(f"unsupported activation {header.activation.name}")
        try:
            cfg = FieldConfig(hidden_layers=header.layers, width=header.width,
                              ring_layers=header.ring_layers, frequencies=header.pe_frequencies,
                              activation=act)
        except ConfigError as e:
            raise CorruptFileError(f"header describes an impossible network: {e}") from e
        if cfg.width > 4096 or cfg.hidden_layers > 256:
            raise CorruptFileError(
                f"network {cfg.hidden_layers}x{cfg.width} exceeds decoder limits")
        model = DisplacementField(cfg, fields.normalization())
        tensors = decode_tensors(container.section(SectionId.QUANT_PARAMS),
                                 container.section(SectionId.WEIGHTS))
        named = model_tensors(model)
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

    def displacements(self, container: Container, fields: NeuralFields, sub: Subdivision,
                      n: int, activation_bits: int | None) -> np.ndarray:
        return field_displacements(self.model(container, fields), sub, n, activation_bits)

    def info(self, header: Header) -> dict[str, Any]:
        return {"network": {
            "hidden_layers": header.layers, "width": header.width,
            "ring_layers": header.ring_layers, "pe_frequencies": header.pe_frequencies,
            "activation": header.activation.name.lower(), "weight_bits": header.weight_bits,
        }}


#: The codec instance (also in :mod:`nmc.codecs.registry`).
CODEC = NeuralCodec()


def encode_neural(remesher: Any, params: NeuralParams, **kw: Any) -> Encoded:
    """:meth:`NeuralCodec.encode` (see there)."""
    return CODEC.encode(remesher, params, **kw)


def field_parameters(hidden_layers: int, width: int, ring_layers: int, frequencies: int) -> int:
    """Parameter count of a :class:`~nmc.field.DisplacementField` (all stored tensors)."""
    k, d, g, l_ = width, 6 * frequencies, ring_layers, hidden_layers
    main = (d * k + k) + (l_ - 1) * (k * k + k) + 2 * k * l_
    aux = 0 if g == 0 else (d * k + k) + (g - 1) * (k * k + k) + 2 * k * (g - 1)
    return main + aux + 3 * k + 3


def bits_per_parameter(weight_bits: int) -> float:
    """Coded bits per stored parameter at density 0.5 (the size model of
    :func:`nmc.rate.neural_params_for`).

    Measured on trained armadillo fields: 5.07 (paper-85KB, 3500 epochs) and 5.2 (the 32 KB
    network, 72 epochs) at 8 bits; each bit fewer saves about 0.55 (4.1 at 6 bits, 3.0 at 4).
    """
    return 5.2 - 0.55 * (8 - weight_bits)
