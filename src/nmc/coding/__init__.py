"""Weight coding (paper §3.5): per-tensor quantization and entropy coding of the symbols."""

from __future__ import annotations

from nmc.coding.entropy import decode_symbols, empirical_entropy_bits, encode_symbols, stream_info
from nmc.coding.quantize import (
    QuantizedTensor,
    TensorParams,
    decode_tensors,
    dequantize,
    dynamic_quantize_activations,
    encode_tensors,
    fake_quantize,
    pack_tensor_params,
    quant_params,
    quantize_tensor,
    tensor_symbols,
    unpack_tensor_params,
)

__all__ = [
    "QuantizedTensor",
    "TensorParams",
    "decode_symbols",
    "decode_tensors",
    "dequantize",
    "dynamic_quantize_activations",
    "empirical_entropy_bits",
    "encode_symbols",
    "encode_tensors",
    "fake_quantize",
    "pack_tensor_params",
    "quant_params",
    "quantize_tensor",
    "stream_info",
    "tensor_symbols",
    "unpack_tensor_params",
]
