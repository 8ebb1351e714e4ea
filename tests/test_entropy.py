"""Tests of nmc.coding.entropy: round trips, Huffman optimality and length limit, sizes against
the entropy bound, and robustness of the decoder to corrupt streams."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmc.bitstream.ids import CoderId
from nmc.coding import entropy
from nmc.coding.entropy import (
    MAX_HUFFMAN_ALPHABET,
    MAX_HUFFMAN_LENGTH,
    MAX_SYMBOLS,
    decode_symbols,
    empirical_entropy_bits,
    encode_symbols,
    stream_info,
)
from nmc.errors import ConfigError, CorruptFileError

METHODS = ["huffman", "range", "auto"]


def pruned_laplace(n: int, seed: int = 0, scale: float = 18.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.clip(np.rint(rng.laplace(0, scale, n)), -127, 127).astype(np.int64)
    x[rng.random(n) < 0.5] = 0
    return x


@settings(max_examples=120, deadline=None)
@given(
    st.lists(st.integers(-40, 40), max_size=400)
    | st.lists(st.integers(-(2**31) + 1, 2**31 - 1), max_size=60)
    | st.lists(st.sampled_from([-(2**31) + 1, 0, 7, 2**31 - 1]), max_size=200),
    st.sampled_from(METHODS),
)
def test_round_trip_arbitrary(symbols, method):
    x = np.array(symbols, dtype=np.int64)
    data = encode_symbols(x, method)
    y = decode_symbols(data)
    assert y.dtype == np.int64 and np.array_equal(x, y)
    if method != "auto":
        assert data[0] == (CoderId.HUFFMAN if method == "huffman" else CoderId.RANGE)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n", [0, 1, 2, 3, 17, 1000])
def test_small_and_constant_arrays(method, n):
    for x in (np.zeros(n, np.int64), np.full(n, -5), np.arange(n) % 3):
        assert np.array_equal(decode_symbols(encode_symbols(x, method)), x)


def test_auto_keeps_the_smaller():
    for n in (50, 5000, 60000):
        x = pruned_laplace(n, seed=n)
        h, r, a = (encode_symbols(x, m) for m in METHODS)
        assert len(a) == min(len(h), len(r))
        assert a in (h, r)


def _reference_huffman_bits(counts: np.ndarray) -> int:
    """Naive Huffman cost: the sum of all merged weights."""
    heap = [int(c) for c in counts]
    heapq.heapify(heap)
    total = 0
    while len(heap) > 1:
        a, b = heapq.heappop(heap), heapq.heappop(heap)
        total += a + b
        heapq.heappush(heap, a + b)
    return total


@pytest.mark.parametrize("seed", range(5))
def test_huffman_lengths_are_optimal_when_not_limited(seed):
    rng = np.random.default_rng(seed)
    counts = rng.integers(1, 1000, size=rng.integers(2, 300))
    lengths = entropy._huffman_lengths(counts)
    assert lengths.max() <= MAX_HUFFMAN_LENGTH
    assert np.sum(2.0 ** -lengths.astype(float)) == 1.0
    assert int((counts * lengths).sum()) == _reference_huffman_bits(counts)


def test_huffman_length_limit():
    # Fibonacci counts give a maximally deep tree (depth K - 1 = 29 without the limit).
    fib = [1, 1]
    while len(fib) < 30:
        fib.append(fib[-1] + fib[-2])
    counts = np.array(fib, dtype=np.int64)
    lengths = entropy._huffman_lengths(counts)
    assert lengths.max() == MAX_HUFFMAN_LENGTH
    assert np.sum(2.0 ** -lengths.astype(float)) == 1.0
    x = np.repeat(np.arange(30), counts)
    np.random.default_rng(0).shuffle(x)
    assert np.array_equal(decode_symbols(encode_symbols(x, "huffman")), x)


def test_huffman_alphabet_limit():
    x = np.arange(MAX_HUFFMAN_ALPHABET)
    assert np.array_equal(decode_symbols(encode_symbols(x, "huffman")), x)
    y = np.arange(MAX_HUFFMAN_ALPHABET + 1)
    with pytest.raises(ConfigError, match="Huffman"):
        encode_symbols(y, "huffman")
    d = encode_symbols(y, "auto")
    assert d[0] == CoderId.RANGE and np.array_equal(decode_symbols(d), y)


@pytest.mark.parametrize(
    ("n", "huff_tol", "range_tol"), [(60_000, 0.012, 0.008), (200_000, 0.01, 0.004)]
)
def test_sizes_near_entropy(n, huff_tol, range_tol):
    x = pruned_laplace(n)
    bound = empirical_entropy_bits(x) / 8
    h = len(encode_symbols(x, "huffman"))
    r = len(encode_symbols(x, "range"))
    assert bound < h < bound * (1 + huff_tol)
    assert bound < r < bound * (1 + range_tol)
    info = stream_info(encode_symbols(x, "range"))
    assert info.n_symbols == n and info.table_bytes + info.data_bytes == r


def test_sparse_alphabet_uses_list_mode():
    x = np.array([0, 1_000_000, -1_000_000, 0, 0] * 20)
    for m in METHODS:
        d = encode_symbols(x, m)
        assert len(d) < 60  # a dense table over 2M values would take > 100 kB
        assert np.array_equal(decode_symbols(d), x)


@pytest.mark.parametrize(
    "bad",
    [np.array([0.5, 1.0]), np.array([2**31]), np.array([-(2**31)]), np.array(["a"])],
)
def test_encode_input_errors(bad):
    with pytest.raises(ConfigError):
        encode_symbols(bad)


def test_encode_method_error():
    with pytest.raises(ConfigError, match="method"):
        encode_symbols([1, 2], "arith")


def test_symbol_limit(monkeypatch):
    monkeypatch.setattr(entropy, "MAX_SYMBOLS", 10)
    with pytest.raises(ConfigError, match="limit"):
        encode_symbols(np.zeros(11, np.int64))


# --- corrupt streams ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["huffman", "range"])
def test_every_truncation_raises(method):
    data = encode_symbols(pruned_laplace(300), method)
    for cut in range(len(data)):
        with pytest.raises(CorruptFileError):
            decode_symbols(data[:cut])


@pytest.mark.parametrize("method", ["huffman", "range"])
def test_trailing_bytes_raise(method):
    data = encode_symbols(pruned_laplace(300), method)
    with pytest.raises(CorruptFileError):
        decode_symbols(data + b"\x00\x00\x00\x00")


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b, v = v & 0x7F, v >> 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def test_header_field_errors():
    with pytest.raises(CorruptFileError, match="coder id"):
        decode_symbols(b"\x07\x00")
    with pytest.raises(CorruptFileError, match="symbol count"):
        decode_symbols(bytes([CoderId.HUFFMAN]) + _varint(MAX_SYMBOLS + 1))
    with pytest.raises(CorruptFileError, match="longer than 10"):
        decode_symbols(bytes([CoderId.RANGE]) + b"\xff" * 11)
    with pytest.raises(CorruptFileError, match="alphabet mode"):
        decode_symbols(bytes([CoderId.HUFFMAN, 5, 9]))
    with pytest.raises(CorruptFileError, match="span"):
        decode_symbols(bytes([CoderId.HUFFMAN, 5, 0, 0]) + _varint(1 << 30))


def test_inflated_count_is_rejected_before_decoding():
    """A symbol count far beyond what the payload can hold is refused up front (bounded work)."""
    for method in ("huffman", "range"):
        data = encode_symbols(pruned_laplace(1000), method)
        n_len = len(_varint(1000))
        forged = data[:1] + _varint(MAX_SYMBOLS) + data[1 + n_len :]
        with pytest.raises(CorruptFileError, match="cannot"):
            decode_symbols(forged)


def test_single_symbol_stream_is_bounded():
    # K = 1 needs no payload, so the count alone sets the work: it is capped by MAX_SYMBOLS.
    d = encode_symbols(np.full(5, 3))
    forged = d[:1] + _varint(MAX_SYMBOLS) + d[2:]
    assert decode_symbols(forged).size == MAX_SYMBOLS


def test_oversubscribed_huffman_lengths():
    # Dense alphabet {0, 1, 2}, all with 1-bit codes: Kraft sum 1.5.
    data = bytes([CoderId.HUFFMAN]) + _varint(4) + bytes([0, 0]) + _varint(3) + bytes([0x11, 0x01])
    with pytest.raises(CorruptFileError, match="over-subscribed"):
        decode_symbols(data + b"\x00")


def test_random_streams_only_raise_corrupt():
    rng = np.random.default_rng(0)
    good = [
        encode_symbols(pruned_laplace(500, seed=s), m)
        for s in range(3)
        for m in ("huffman", "range")
    ]
    for i in range(600):
        base = bytearray(good[i % len(good)])
        kind = i % 3
        if kind == 0:
            for _ in range(rng.integers(1, 4)):
                j = rng.integers(len(base))
                base[j] ^= 1 << rng.integers(8)
        elif kind == 1:
            j = rng.integers(1, len(base))
            base[j : j + 4] = rng.integers(0, 256, 4, dtype=np.uint8).tobytes()
        else:
            base = bytearray(rng.integers(0, 256, rng.integers(0, 64), dtype=np.uint8).tobytes())
            if base:
                base[0] = 1 + (i % 2)
        try:
            out = decode_symbols(bytes(base))
        except CorruptFileError:
            continue
        assert out.dtype == np.int64 and out.size <= MAX_SYMBOLS
