"""Tests of nmc.coding.entropy: round trips, Huffman optimality and length limit, sizes against
the entropy bound, and robustness of the decoder to corrupt streams."""

from __future__ import annotations

import heapq
import struct
import sys
import zlib
from pathlib import Path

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
        assert data[0] == (CoderId.HUFFMAN if method == "huffman" else CoderId.RANGE32)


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
    assert d[0] == CoderId.RANGE32 and np.array_equal(decode_symbols(d), y)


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


def _encoded(x: np.ndarray, method: str) -> bytes:
    """Stream of ``x`` by ``method``; "constriction" is the coder of formats 1.0/1.1."""
    if method == "constriction":
        return entropy.encode_range_constriction(x)
    return encode_symbols(x, method)


CODERS = ["huffman", "range", "constriction"]


@pytest.mark.parametrize("method", CODERS)
def test_every_truncation_raises(method):
    data = _encoded(pruned_laplace(300), method)
    for cut in range(len(data)):
        with pytest.raises(CorruptFileError):
            decode_symbols(data[:cut])


@pytest.mark.parametrize("method", CODERS)
def test_trailing_bytes_raise(method):
    data = _encoded(pruned_laplace(300), method)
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
    for method in CODERS:
        data = _encoded(pruned_laplace(1000), method)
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
    good = [_encoded(pruned_laplace(500, seed=s), m) for s in range(3) for m in CODERS]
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
                base[0] = 1 + (i % 3)
        try:
            out = decode_symbols(bytes(base))
        except CorruptFileError:
            continue
        assert out.dtype == np.int64 and out.size <= MAX_SYMBOLS


# --- the RANGE32 coder against a second, pure-Python implementation of docs/format.md §4.4-4.5 ---

from nmc.coding.rangecoder import RansDecoder, RansEncoder, quantize_counts  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent / "golden"))
import spec_decoder as spec  # noqa: E402  (the decoder written from docs/format.md alone)

_ref_frequencies = spec.frequencies
_ref_encode = spec.encode
_ref_model = spec.magnitude_model


def _ref_decode(data: bytes, chunks: list[tuple[int, list[int], int]]) -> list[list[int]]:
    """Decoder of §4.5 for chunks of (count, frequencies, P); asserts the end conditions."""
    dec = spec.RansDecoder(data)
    out = [dec.decode(n, freq, p) for n, freq, p in chunks]
    dec.finish()
    return out


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 5000), min_size=1, max_size=40), st.integers(6, 18))
def test_frequency_rule_matches_reference(counts, p):
    total = 1 << p
    if len(counts) > total:
        return
    f = quantize_counts(np.array(counts), total)
    assert f.tolist() == _ref_frequencies(counts, total)
    assert f.min() >= 1 and f.sum() == total


def test_frequency_rule_fixed_values():
    """Hand-computed: counts (3, 1, 0) to 8: spare 5, f = 1 + (15//4, 5//4, 0) = (4, 2, 1),
    d = 1 goes to the largest remainder (15 % 4 = 3, symbol 0)."""
    assert quantize_counts(np.array([3, 1, 0]), 8).tolist() == [5, 2, 1]
    assert quantize_counts(np.array([0, 0]), 4).tolist() == [2, 2]
    assert quantize_counts(np.array([1, 1, 1]), 4).tolist() == [2, 1, 1]  # tie: lower index


def _random_chunks(rng, n_chunks: int) -> list[tuple[list[int], list[int], int]]:
    chunks = []
    for _ in range(n_chunks):
        p = int(rng.integers(1, 19))
        k = int(rng.integers(1, min(1 << p, 12) + 1))
        counts = (rng.geometric(0.3, k) ** 3).tolist()
        freq = _ref_frequencies(counts, 1 << p)
        probs = np.array(freq) / (1 << p)
        syms = rng.choice(k, size=int(rng.integers(0, 300)), p=probs).tolist()
        chunks.append((syms, freq, p))
    return chunks


@pytest.mark.parametrize("seed", range(12))
def test_rans_matches_reference(seed):
    rng = np.random.default_rng(seed)
    chunks = _random_chunks(rng, int(rng.integers(1, 5)))
    enc = RansEncoder()
    for syms, freq, p in chunks:
        enc.encode(np.array(syms, dtype=np.int64), np.array(freq), p)
    data = enc.finish()
    assert data == _ref_encode(chunks)
    ref = _ref_decode(data, [(len(s), f, p) for s, f, p in chunks])
    dec = RansDecoder(data)
    for (syms, freq, p), r in zip(chunks, ref, strict=True):
        got = dec.decode(len(syms), np.array(freq), p)
        assert got.tolist() == syms == r
    dec.finish()
    # Size bound: the information content, 1 % of rounding loss (rANS divides a state of at
    # least 2^23 by frequencies of at most 2^18) and the 4-byte final state plus byte padding.
    info = sum(np.log2((1 << p) / np.array(f)[s]).sum() for s, f, p in chunks if s)
    assert info <= 8 * len(data) <= 1.01 * info + 48


def test_rans_fixed_bytes():
    """Two symbols of (1, 3)/4, then one of (1, 1)/2, by hand with §4.5: from x = 2^23 back to
    front: symbol 1 of (1,1)/2: x = 2^24 + 1; symbol 0 of (1,3)/4: x = 2^26 + 4; symbol 1:
    x = ((2^26 + 4) // 3) * 4 + (2^26 + 4) % 3 + 1 (no renormalization: x < 2^29 * 3)."""
    enc = RansEncoder()
    enc.encode(np.array([1, 0]), np.array([1, 3]), 2)
    enc.encode(np.array([1]), np.array([1, 1]), 1)
    x = ((2**26 + 4) // 3) * 4 + (2**26 + 4) % 3 + 1
    assert enc.finish() == x.to_bytes(4, "little")


def test_rans_corrupt_streams_raise():
    rng = np.random.default_rng(5)
    freq = np.array(_ref_frequencies([50, 20, 5, 1], 1 << 16))
    syms = rng.choice(4, size=2000, p=freq / freq.sum())
    enc = RansEncoder()
    enc.encode(syms, freq, 16)
    data = enc.finish()
    for cut in range(0, len(data), 7):
        with pytest.raises(CorruptFileError):
            d = RansDecoder(data[:cut])
            d.decode(len(syms), freq, 16)
            d.finish()
    flips = 0
    for _ in range(300):
        bad = bytearray(data)
        bad[int(rng.integers(len(bad)))] ^= 1 << int(rng.integers(8))
        try:
            d = RansDecoder(bytes(bad))
            out = d.decode(len(syms), freq, 16)
            d.finish()
        except CorruptFileError:
            flips += 1
            continue
        assert not np.array_equal(out, syms)  # a valid stream of other symbols
    assert flips > 250
    with pytest.raises(CorruptFileError, match="impossible model"):
        RansDecoder(data).decode(3, np.array([1, 2]), 16)


def test_old_range_streams_still_decode():
    x = pruned_laplace(3000, seed=3)
    old = entropy.encode_range_constriction(x)
    assert old[0] == CoderId.RANGE and np.array_equal(decode_symbols(old), x)
    new = encode_symbols(x, "range")
    assert len(new) <= len(old) * 1.01  # the exact coder costs under 1 % more


# --- the wavelet coefficient stream (docs/format.md §3.5) --------------------------------------


@pytest.mark.parametrize(("p0", "ratio", "max_mag"),
                         [(1, 1, 1), (60000, 30000, 7), (65535, 65535, 300), (0, 0, 65535),
                          (40000, 65000, 2000)])
def test_wavelet_model_matches_reference(p0, ratio, max_mag):
    from nmc.wavelet import model_frequencies

    f = model_frequencies(p0, ratio, max_mag)
    assert f.tolist() == _ref_model(p0, ratio, max_mag) and f.sum() == 1 << 16


def _coefficients(seed: int = 0) -> tuple[np.ndarray, tuple[int, ...]]:
    rng = np.random.default_rng(seed)
    sizes = (40, 150, 600)
    q = np.rint(rng.laplace(0, 1.5, (600, 3)) * (rng.random((600, 3)) < 0.4)).astype(np.int64)
    q[:, 2] = 0  # an all-zero component
    return q, sizes


def test_wavelet_stream_matches_reference_and_old_streams_decode():
    from nmc.wavelet import (
        decode_coefficients,
        encode_coefficients,
        encode_coefficients_constriction,
    )

    q, sizes = _coefficients()
    data = encode_coefficients(q, sizes)
    bounds, pos = (0, *sizes), 8 * len(sizes)  # level table, then one segment per level
    for lev in range(len(sizes)):
        size, crc = struct.unpack_from("<II", data, 8 * lev)
        seg, pos, chunks = data[pos:pos + size], pos + size, []
        assert zlib.crc32(seg) == crc
        for c in range(3):
            flags, p0, ratio, mx = struct.unpack_from("<BHHH", seg, 7 * c)
            x = q[bounds[lev]:bounds[lev + 1], c]
            if flags & 1:
                assert not x.any()
                continue
            chunks.append((np.abs(x).tolist(), _ref_model(p0, ratio, mx), 16))
            chunks.append(((x[x != 0] < 0).astype(int).tolist(), [1 << 15, 1 << 15], 16))
        assert seg[21:] == _ref_encode(chunks)
    assert pos == len(data)
    head = 0
    assert np.array_equal(decode_coefficients(data, sizes, 3), q)
    old = encode_coefficients_constriction(q, sizes)
    assert np.array_equal(decode_coefficients(old, sizes, 3, version=(1, 1)), q)
    # the level table and one 4-byte rANS termination per extra level are the progressive cost
    assert len(data) - 8 * len(sizes) <= len(old) * 1.01 + 8 + 4 * (len(sizes) - 1)
    for cut in range(head, len(data), 5):
        with pytest.raises(CorruptFileError):
            decode_coefficients(data[:cut], sizes, 3)
    with pytest.raises(CorruptFileError):
        decode_coefficients(data + b"\x00", sizes, 3)
