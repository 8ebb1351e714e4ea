"""Tests of nmc.coding.quantize: affine per-tensor quantization, fake/dynamic quantization, and
the QUANT_PARAMS/WEIGHTS section payloads."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nmc.coding.quantize import (
    QuantizedTensor,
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
from nmc.errors import ConfigError, CorruptFileError

F32 = st.floats(-2.0**100, 2.0**100, width=32, allow_nan=False, allow_subnormal=False)


def _bound(w: np.ndarray, qt: QuantizedTensor) -> np.ndarray:
    """scale/2 plus float32 rounding of the result."""
    return float(qt.scale) / 2 * (1 + 1e-6) + np.abs(w) * 2.0**-23 + 1e-45


@settings(max_examples=150, deadline=None)
@given(
    arrays(np.float32, st.integers(0, 300), elements=F32),
    st.integers(2, 16),
    st.floats(0, 0.9),
)
def test_error_bound_and_exact_zeros(w, bits, prune):
    w = w.copy()
    if w.size:
        w[np.argsort(np.abs(w))[: int(prune * w.size)]] = 0.0
    qt = quantize_tensor(w, bits)
    d = dequantize(qt)
    assert d.dtype == np.float32 and d.shape == w.shape
    assert qt.q.min(initial=0) >= 0 and qt.q.max(initial=0) <= (1 << bits) - 1
    assert np.all(np.abs(d.astype(np.float64) - w) <= _bound(w, qt))
    assert np.all(d[w == 0] == 0.0)
    assert 0 <= qt.zero_point <= (1 << bits) - 1
    assert np.float32(qt.scale) == qt.scale and qt.scale > 0


def test_uses_two_pow_b_minus_one_levels():
    w = np.linspace(0.0, 2.0, 1001)
    qt = quantize_tensor(w, 8)
    assert qt.zero_point == 0 and qt.q.min() == 0 and qt.q.max() == 255
    assert len(np.unique(qt.q)) == 256
    sym = quantize_tensor(np.linspace(-1.0, 1.0, 1001), 8)
    assert float(sym.scale) * 255 >= 2.0  # range covered, scale rounded up to float32
    assert float(sym.scale) == pytest.approx(2.0 / 255, rel=1e-6)  # not 2 / 256


def test_pruned_zero_with_asymmetric_range_is_exact():
    # The min-max scheme without a zero point would reconstruct 0 as ~scale/2 here.
    w = np.array([-0.3, 0.0, 0.0, 0.2, 1.0], dtype=np.float32)
    d = dequantize(quantize_tensor(w, 8))
    assert d[1] == 0.0 and d[2] == 0.0
    assert np.abs(d - w).max() <= (1.3 / 255) / 2 + 1e-7


@pytest.mark.parametrize(
    ("w", "zp"),
    [(np.zeros(7), 0), (np.full(5, 2.5), 0), (np.full(5, -2.5), 255), (np.array([1.0, 3.0]), 0)],
)
def test_degenerate_ranges(w, zp):
    qt = quantize_tensor(w, 8)
    assert qt.zero_point == zp
    assert np.all(np.abs(dequantize(qt) - w) <= float(qt.scale) / 2 + 1e-6)


def test_scalar_and_torch_input():
    qt = quantize_tensor(np.float32(0.5), 6)
    assert qt.shape == () and dequantize(qt).shape == ()
    t = torch.randn(4, 3, requires_grad=True)
    qt2 = quantize_tensor(t, 8)
    assert qt2.shape == (4, 3)


@pytest.mark.parametrize("bits", [0, 1, 17, 2.5, True])
def test_bad_bits(bits):
    with pytest.raises(ConfigError, match="bits"):
        quantize_tensor(np.ones(3), bits)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_weights(bad):
    with pytest.raises(ConfigError, match="NaN or infinity"):
        quantize_tensor(np.array([0.0, bad]), 8)


@pytest.mark.parametrize("bits", [4, 6, 8])
def test_fake_quantize_matches_and_is_straight_through(bits):
    g = torch.Generator().manual_seed(0)
    w = torch.randn(50, 20, generator=g)
    w[w.abs() < 0.5] = 0.0
    w.requires_grad_(True)
    y = fake_quantize(w, bits)
    ref = dequantize(quantize_tensor(w, bits))
    assert torch.equal(y.detach(), torch.from_numpy(ref))
    y.sum().backward()
    assert torch.equal(w.grad, torch.ones_like(w))


def test_fake_quantize_with_fixed_params():
    w = torch.tensor([-1.0, 0.0, 0.4, 5.0])
    scale, zp = quant_params(-1.0, 1.0, 8)
    y = fake_quantize(w, 8, scale=scale, zero_point=zp)
    assert y[1] == 0 and y[3] == pytest.approx((255 - zp) * float(scale))  # clamped


def test_dynamic_activation_quantization():
    g = torch.Generator().manual_seed(1)
    x = torch.relu(torch.randn(2048, 56, generator=g) * 3)
    y = dynamic_quantize_activations(x, bits=8)
    assert y.shape == x.shape and y.dtype == x.dtype
    scale, _ = quant_params(float(x.min()), float(x.max()), 8)
    assert (y - x).abs().max() <= float(scale) / 2 * (1 + 1e-6) + 1e-6
    assert torch.all(y[x == 0] == 0)
    assert len(torch.unique(y)) <= 256
    # The range follows the data: a batch 10x smaller in magnitude gets a 10x finer grid.
    y_small = dynamic_quantize_activations(x / 10, bits=8)
    assert (y_small - x / 10).abs().max() <= float(scale) / 20 * (1 + 1e-5) + 1e-7
    xg = x.clone().requires_grad_(True)
    dynamic_quantize_activations(xg).sum().backward()
    assert torch.equal(xg.grad, torch.ones_like(x))
    with pytest.raises(ConfigError):
        dynamic_quantize_activations(x, bits=1)


def _tensors(seed: int = 0) -> list[QuantizedTensor]:
    rng = np.random.default_rng(seed)
    shapes = [(56, 60), (56,), (3, 56), (), (0, 4)]
    out = []
    for i, s in enumerate(shapes):
        w = rng.laplace(0, 0.05, s)
        if w.size:
            w[np.abs(w) < np.quantile(np.abs(w), 0.5)] = 0
        out.append(quantize_tensor(w, [8, 6, 4, 8, 5][i]))
    return out


@pytest.mark.parametrize("method", ["auto", "huffman", "range"])
def test_tensor_sections_round_trip(method):
    ts = _tensors()
    params, weights = encode_tensors(ts, method=method)
    back = decode_tensors(params, weights)
    assert len(back) == len(ts)
    for a, b in zip(ts, back, strict=True):
        assert a.shape == b.shape and a.bits == b.bits and a.zero_point == b.zero_point
        assert a.scale == b.scale and np.array_equal(a.q, b.q)
        assert np.array_equal(dequantize(a), dequantize(b))
    # The centred symbols put every tensor's zero at symbol 0.
    sym = tensor_symbols(ts)
    zeros = np.concatenate([dequantize(t).reshape(-1) == 0 for t in ts])
    assert np.all(sym[zeros] == 0)


def test_empty_tensor_list():
    params, weights = encode_tensors([])
    assert decode_tensors(params, weights) == []


def test_sections_that_disagree_raise():
    ts = _tensors()
    params, weights = encode_tensors(ts)
    _, other = encode_tensors(ts[:2])
    with pytest.raises(CorruptFileError, match="describes"):
        decode_tensors(params, other)
    # Same count, but a value outside tensor 0's 8-bit range.
    sym = tensor_symbols(ts)
    sym[0] = 10_000
    from nmc.coding.entropy import encode_symbols

    with pytest.raises(CorruptFileError, match="outside"):
        decode_tensors(params, encode_symbols(sym))


def test_params_payload_errors():
    good = pack_tensor_params(_tensors())
    assert len(unpack_tensor_params(good)) == 5
    with pytest.raises(CorruptFileError, match="trailing"):
        unpack_tensor_params(good + b"\x00")
    with pytest.raises(CorruptFileError):
        unpack_tensor_params(good[:-1])
    bad_bits = bytearray(good)
    bad_bits[1] = 40
    with pytest.raises(CorruptFileError, match="bits"):
        unpack_tensor_params(bytes(bad_bits))
    one = pack_tensor_params([quantize_tensor(np.ones(3), 8)])
    nan_scale = one[:-4] + np.float32(np.nan).tobytes()
    with pytest.raises(CorruptFileError, match="scale"):
        unpack_tensor_params(nan_scale)
    huge = b"\x01\x08\x02" + b"\xff\xff\xff\x07" * 2 + b"\x00" + np.float32(1).tobytes()
    with pytest.raises(CorruptFileError):
        unpack_tensor_params(huge)
