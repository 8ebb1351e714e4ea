"""Per-tensor affine weight quantization and dynamic activation quantization.

Paper §3.5 quantizes every parameter to 8 bits after normalizing to [0, 1] ("scaled by 256",
which is one level too many: b bits give 2^b - 1 steps) and quantizes activations dynamically from
their range at inference. Here each tensor gets

    scale = (max(w, 0) - min(w, 0)) / (2^b - 1)        stored as float32, rounded up
    zero_point = round(-min(w, 0) / scale)              integer in [0, 2^b - 1]
    q = clamp(round(w / scale) + zero_point, 0, 2^b - 1)
    w_hat = (q - zero_point) * scale

so 0.0 is a reconstruction level: a pruned weight comes back as exactly 0.0, and every weight is
reconstructed within scale / 2. The range always contains 0 for that reason.

For the bitstream, :func:`encode_tensors` writes the QUANT_PARAMS section (bits, shape, zero
point, scale per tensor) and the WEIGHTS section (one entropy stream of the *centred* symbols
``q - zero_point`` of all tensors, concatenated, so that 0.0 is the symbol 0 in every tensor).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nmc.bitstream.primitives import ByteReader, ByteWriter
from nmc.coding.entropy import MAX_SYMBOLS, Method, decode_symbols, encode_symbols
from nmc.errors import ConfigError, CorruptFileError

if TYPE_CHECKING:  # pragma: no cover
    import torch

__all__ = [
    "MAX_BITS",
    "MIN_BITS",
    "QuantizedTensor",
    "decode_tensors",
    "dequantize",
    "dynamic_quantize_activations",
    "encode_tensors",
    "fake_quantize",
    "pack_tensor_params",
    "quant_params",
    "quantize_tensor",
    "tensor_symbols",
    "unpack_tensor_params",
]

MIN_BITS = 2
MAX_BITS = 16
MAX_TENSORS = 4096
MAX_NDIM = 8


#: Largest weight magnitude a decoder accepts (docs/format.md §3.3): with it and the ring-weight
#: bound no binary32 sum of the network can overflow, whatever the summation order.
MAX_WEIGHT = 2.0 ** 32


def _check_bits(bits: int) -> int:
    if isinstance(bits, bool) or not isinstance(bits, int | np.integer):
        raise ConfigError(f"bits must be an integer, got {bits!r}")
    if not MIN_BITS <= bits <= MAX_BITS:
        raise ConfigError(f"bits={bits} is out of range; use {MIN_BITS}–{MAX_BITS} (8 is usual)")
    return int(bits)


def quant_params(w_min: float, w_max: float, bits: int) -> tuple[np.float32, int]:
    """Scale and zero point for a tensor whose values lie in [w_min, w_max].

    Parameters
    ----------
    w_min, w_max : float
        Range of the tensor; widened to contain 0.
    bits : int
        Bit width b in [2, 16]; 2^b - 1 quantization steps.

    Returns
    -------
    scale : float32
        Step size, > 0. Rounded up to the next float32 so that ``scale * (2^b - 1)`` covers
        the range. An all-zero tensor gets scale 1.
    zero_point : int
        The integer that represents 0.0, in [0, 2^b - 1].
    """
    bits = _check_bits(bits)
    lo, hi = min(float(w_min), 0.0), max(float(w_max), 0.0)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(
            "weights contain NaN or infinity; training diverged: lower the learning rate"
        )
    levels = (1 << bits) - 1
    exact = (hi - lo) / levels
    if exact == 0.0:
        return np.float32(1.0), 0
    scale = np.float32(exact)
    if float(scale) < exact:
        scale = np.nextafter(scale, np.float32(np.inf))
    if not np.isfinite(scale) or scale <= 0:
        raise ConfigError(f"weight range [{lo}, {hi}] cannot be quantized in float32")
    zp = int(np.clip(np.rint(-lo / float(scale)), 0, levels))
    return scale, zp


@dataclass(frozen=True)
class QuantizedTensor:
    """One quantized tensor.

    Attributes
    ----------
    q : (N,) uint16
        Quantized integers in [0, 2^bits - 1], C order of the original tensor.
    scale : float32
        Step size.
    zero_point : int
        Integer that represents 0.0.
    shape : tuple of int
        Shape of the original tensor (prod(shape) == N).
    bits : int
        Bit width.
    """

    q: np.ndarray
    scale: np.float32
    zero_point: int
    shape: tuple[int, ...]
    bits: int

    @property
    def levels(self) -> int:
        return (1 << self.bits) - 1

    @property
    def size(self) -> int:
        return int(self.q.size)


def quantize_tensor(w, bits: int = 8) -> QuantizedTensor:
    """Quantize a float tensor per tensor with ``bits`` bits and an integer zero point.

    Parameters
    ----------
    w : array-like (any shape) of float, or a torch tensor
        The weights.
    bits : int
        Bit width in [2, 16].

    Returns
    -------
    QuantizedTensor
        ``dequantize`` of it is within ``scale / 2`` of ``w`` everywhere and exactly 0 where
        ``w == 0``.
    """
    if hasattr(w, "detach"):
        w = w.detach().cpu().numpy()
    a = np.asarray(w, dtype=np.float64)
    shape = tuple(int(d) for d in a.shape)
    flat = a.reshape(-1)
    if flat.size and not np.isfinite(flat).all():
        raise ConfigError(
            "weights contain NaN or infinity; training diverged: lower the learning rate"
        )
    lo = float(flat.min()) if flat.size else 0.0
    hi = float(flat.max()) if flat.size else 0.0
    scale, zp = quant_params(lo, hi, bits)
    levels = (1 << bits) - 1
    q = np.clip(np.rint(flat / np.float64(scale)) + zp, 0, levels).astype(np.uint16)
    return QuantizedTensor(q=q, scale=scale, zero_point=zp, shape=shape, bits=int(bits))


def dequantize(qt: QuantizedTensor) -> np.ndarray:
    """Reconstruct the float32 tensor ``(q - zero_point) * scale`` with its original shape."""
    d = qt.q.astype(np.int64) - qt.zero_point
    return (d * np.float64(qt.scale)).astype(np.float32).reshape(qt.shape)


# --- torch helpers -----------------------------------------------------------------------------


def fake_quantize(
    w: torch.Tensor, bits: int = 8, scale: float | None = None, zero_point: int | None = None
) -> torch.Tensor:
    """Quantize-dequantize in the forward pass with a straight-through gradient.

    The forward value equals ``dequantize(quantize_tensor(w, bits))`` (same scale, zero point and
    rounding); the backward pass treats the operation as the identity, for quantization-aware
    fine-tuning.

    Parameters
    ----------
    w : torch.Tensor (any shape), float
    bits : int
        Bit width in [2, 16].
    scale, zero_point : optional
        Fixed quantization parameters; by default they are computed from ``w``'s range.

    Returns
    -------
    torch.Tensor
        Same shape and dtype as ``w``.
    """
    import torch

    bits = _check_bits(bits)
    if scale is None or zero_point is None:
        with torch.no_grad():
            wd = w.detach()
            lo = float(wd.min()) if wd.numel() else 0.0
            hi = float(wd.max()) if wd.numel() else 0.0
        scale, zero_point = quant_params(lo, hi, bits)
    levels = (1 << bits) - 1
    with torch.no_grad():
        w64 = w.detach().to(torch.float64)
        q = torch.clamp(torch.round(w64 / float(scale)) + zero_point, 0, levels)
        deq = ((q - zero_point) * float(scale)).to(w.dtype)
    return w + (deq - w).detach()


def dynamic_quantize_activations(x: torch.Tensor, bits: int = 8) -> torch.Tensor:
    """Quantize a layer's activations on the fly from their own range (paper §3.5).

    The range is taken from the tensor itself (per layer, per call, i.e. per decoded batch), so no
    activation statistics are stored in the file. Values are mapped to ``bits``-bit integers with
    the affine scheme of :func:`quant_params` (zeros stay exactly zero) and returned dequantized,
    so the function can sit between layers of a float model at decode time.

    Parameters
    ----------
    x : torch.Tensor (any shape), float
        Activations of one layer.
    bits : int
        Activation bit width, 8 by default.

    Returns
    -------
    torch.Tensor
        Same shape and dtype as ``x``, within ``scale / 2`` of it, ``scale = range / (2^bits-1)``.
        Gradients pass straight through.

    Notes
    -----
    The arithmetic runs in ``x``'s own dtype (no float64 copy of a large activation tensor), so
    the bound holds up to that dtype's rounding.
    """
    import torch

    bits = _check_bits(bits)
    levels = (1 << bits) - 1
    with torch.no_grad():
        xd = x.detach()
        lo = float(xd.min()) if xd.numel() else 0.0
        hi = float(xd.max()) if xd.numel() else 0.0
        scale, zp = quant_params(lo, hi, bits)
        s = float(scale)
        deq = (torch.clamp(torch.round(xd / s) + zp, 0, levels) - zp) * s
    if x.requires_grad and torch.is_grad_enabled():
        return x + (deq - x).detach()
    return deq


# --- QUANT_PARAMS / WEIGHTS sections -----------------------------------------------------------


def pack_tensor_params(tensors: Sequence[QuantizedTensor]) -> bytes:
    """QUANT_PARAMS payload: tensor count, then per tensor bits, ndim, dims, zero point, scale."""
    if len(tensors) > MAX_TENSORS:
        raise ConfigError(f"{len(tensors)} tensors exceed the limit of {MAX_TENSORS}")
    w = ByteWriter()
    w.varint(len(tensors))
    for t in tensors:
        if len(t.shape) > MAX_NDIM:
            raise ConfigError(f"tensor of shape {t.shape} has more than {MAX_NDIM} dimensions")
        w.u8(_check_bits(t.bits))
        w.u8(len(t.shape))
        for d in t.shape:
            w.varint(d)
        w.varint(t.zero_point)
        w.f32(float(t.scale))
    return w.getvalue()


@dataclass(frozen=True)
class TensorParams:
    """Quantization parameters of one tensor, as read from QUANT_PARAMS."""

    bits: int
    shape: tuple[int, ...]
    zero_point: int
    scale: np.float32

    @property
    def size(self) -> int:
        return math.prod(self.shape)


def unpack_tensor_params(payload: bytes) -> list[TensorParams]:
    """Parse a QUANT_PARAMS payload; CorruptFileError on impossible values."""
    r = ByteReader(payload, "QUANT_PARAMS section", CorruptFileError)
    n = r.varint(max_value=min(MAX_TENSORS, r.remaining), name="tensor count")
    out: list[TensorParams] = []
    total = 0
    for i in range(n):
        bits = r.u8()
        if not MIN_BITS <= bits <= MAX_BITS:
            raise CorruptFileError(f"QUANT_PARAMS: tensor {i} has bits={bits}")
        ndim = r.u8()
        if ndim > MAX_NDIM:
            raise CorruptFileError(f"QUANT_PARAMS: tensor {i} has {ndim} dimensions")
        shape = tuple(r.varint(max_value=MAX_SYMBOLS, name="dimension") for _ in range(ndim))
        zp = r.varint(max_value=(1 << bits) - 1, name="zero point")
        scale = np.float32(r.f32())
        if not (np.isfinite(scale) and scale > 0):
            raise CorruptFileError(f"QUANT_PARAMS: tensor {i} has scale {scale}")
        p = TensorParams(bits, shape, zp, scale)
        total += p.size
        if total > MAX_SYMBOLS:
            raise CorruptFileError(f"QUANT_PARAMS: tensors hold more than {MAX_SYMBOLS} values")
        out.append(p)
    if r.remaining:
        raise CorruptFileError(f"QUANT_PARAMS: {r.remaining} trailing bytes")
    return out


def tensor_symbols(tensors: Sequence[QuantizedTensor]) -> np.ndarray:
    """Centred symbols ``q - zero_point`` of all tensors, concatenated: (sum N_i,) int64."""
    if not tensors:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([t.q.astype(np.int64) - t.zero_point for t in tensors])


def encode_tensors(
    tensors: Sequence[QuantizedTensor], method: Method = "auto"
) -> tuple[bytes, bytes]:
    """Serialize quantized tensors into the QUANT_PARAMS and WEIGHTS section payloads.

    Returns
    -------
    params : bytes
        QUANT_PARAMS payload.
    weights : bytes
        WEIGHTS payload: one entropy stream of :func:`tensor_symbols`.
    """
    return pack_tensor_params(tensors), encode_symbols(tensor_symbols(tensors), method=method)


def decode_tensors(params: bytes, weights: bytes) -> list[QuantizedTensor]:
    """Inverse of :func:`encode_tensors`; CorruptFileError when the two sections disagree."""
    ps = unpack_tensor_params(params)
    sym = decode_symbols(weights)
    total = sum(p.size for p in ps)
    if sym.size != total:
        raise CorruptFileError(
            f"WEIGHTS holds {sym.size} values but QUANT_PARAMS describes {total}"
        )
    out: list[QuantizedTensor] = []
    off = 0
    for i, p in enumerate(ps):
        q = sym[off : off + p.size] + p.zero_point
        off += p.size
        if q.size and (q.min() < 0 or q.max() > (1 << p.bits) - 1):
            raise CorruptFileError(f"WEIGHTS: tensor {i} has values outside its {p.bits}-bit range")
        peak = float(max(abs(int(q.max()) - p.zero_point), abs(int(q.min()) - p.zero_point))
                     ) * float(p.scale) if q.size else 0.0
        if peak > MAX_WEIGHT:
            raise CorruptFileError(f"QUANT_PARAMS: tensor {i} dequantizes to a weight of magnitude "
                                   f"{peak:.3g} > 2^32 (scale {p.scale:.6g}): corrupt")
        out.append(QuantizedTensor(q.astype(np.uint16), p.scale, p.zero_point, p.shape, p.bits))
    return out
