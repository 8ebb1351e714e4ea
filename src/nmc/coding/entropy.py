"""Entropy coding of integer symbol arrays: canonical Huffman and a range coder.

Paper §3.5 entropy-codes the quantized weights with Huffman coding. This module implements that
coder (canonical, code lengths limited to 15 bits, table-driven numba decoder) and, as an
alternative, the exactly specified rANS range coder of :mod:`nmc.coding.rangecoder` (CoderId
RANGE32) with a static model built by an integer rule from transmitted counts, so encoder and
decoder build the identical model from the same integers. Streams of formats 1.0/1.1 may use
constriction 0.5's range coder (CoderId RANGE); they are still decoded, never written.
:func:`encode_symbols` returns one self-describing *entropy stream* (docs/format.md, "Entropy
stream"): its first byte names the coder, and the alphabet and the model/table travel inside it and
count in its size.

Decoding treats its input as hostile: every count is checked against the bytes present and against
fixed limits before anything is allocated, the work is bounded by ``MAX_SYMBOLS``, and every
failure raises :class:`nmc.errors.CorruptFileError`.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from nmc.bitstream.ids import CoderId
from nmc.bitstream.primitives import ByteReader, ByteWriter
from nmc.coding.rangecoder import RansDecoder, RansEncoder, quantize_counts
from nmc.errors import ConfigError, CorruptFileError, MissingDependencyError
from nmc.kernels import numba_kernel

__all__ = [
    "MAX_ALPHABET",
    "MAX_HUFFMAN_LENGTH",
    "MAX_SYMBOLS",
    "StreamInfo",
    "decode_symbols",
    "empirical_entropy_bits",
    "encode_symbols",
    "stream_info",
]

MAX_SYMBOLS = 1 << 24
"""Most symbols one stream may hold (16.7 M; a model has at most a few 100 k weights)."""
MAX_ALPHABET = 1 << 17
"""Most distinct symbol values (and the widest dense alphabet span) one stream may hold."""
MAX_HUFFMAN_LENGTH = 15
"""Longest Huffman code, in bits; the decoder's lookup table has 2^15 entries."""
MAX_HUFFMAN_ALPHABET = 1 << MAX_HUFFMAN_LENGTH
"""Most distinct values a Huffman stream can hold with 15-bit codes."""
MAX_RANGE_COUNT = 1 << 24
"""Largest transmitted count of the range coder's categorical model."""
SYMBOL_LIMIT = (1 << 31) - 1
"""Symbols must lie in [-SYMBOL_LIMIT, SYMBOL_LIMIT]."""

_CODERS = (CoderId.HUFFMAN, CoderId.RANGE, CoderId.RANGE32)
"""Coders a decoder reads (RANGE: formats 1.0 and 1.1 only; the encoder writes RANGE32)."""

_ALPHA_DENSE = 0
_ALPHA_LIST = 1

Method = Literal["auto", "huffman", "range"]


# --- alphabet ----------------------------------------------------------------------------------


def _write_alphabet(w: ByteWriter, values: np.ndarray, entries: np.ndarray, nibbles: bool) -> None:
    """Write the alphabet with one table entry (code length or count) per value.

    Dense mode covers [lo, hi] with an entry per integer (0 = value absent); list mode gives the
    values explicitly (lo, then gaps - 1). Whichever is smaller is used.
    """
    lo, hi = int(values[0]), int(values[-1])
    span = hi - lo + 1

    def table(ent: np.ndarray) -> bytes:
        tw = ByteWriter()
        if nibbles:
            e = ent.astype(np.uint8)
            if e.size % 2:
                e = np.append(e, np.uint8(0))
            tw.raw((e[0::2] | (e[1::2] << 4)).astype(np.uint8).tobytes())
        else:
            _write_exp_golomb(tw, ent)
        return tw.getvalue()

    list_w = ByteWriter()
    list_w.u8(_ALPHA_LIST)
    list_w.varint(len(values))
    list_w.svarint(lo)
    list_w.varints(np.diff(values) - 1)
    list_w.raw(table(entries))
    best = list_w.getvalue()
    if span <= MAX_ALPHABET:
        dense = np.zeros(span, dtype=np.int64)
        dense[values - lo] = entries
        dense_w = ByteWriter()
        dense_w.u8(_ALPHA_DENSE)
        dense_w.svarint(lo)
        dense_w.varint(span)
        dense_w.raw(table(dense))
        if len(dense_w) <= len(best):
            best = dense_w.getvalue()
    w.raw(best)


def _read_alphabet(r: ByteReader, nibbles: bool, max_entry: int) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`_write_alphabet`: (values int64 sorted, entries int64 all > 0)."""
    mode = r.u8()
    if mode == _ALPHA_DENSE:
        lo = r.svarint(limit=SYMBOL_LIMIT, name="alphabet start")
        span = r.varint(max_value=MAX_ALPHABET, name="alphabet span")
        if span < 1 or lo + span - 1 > SYMBOL_LIMIT:
            raise CorruptFileError(f"entropy stream: alphabet span {span} from {lo} is impossible")
        entries = _read_table(r, span, nibbles, max_entry)
        present = np.flatnonzero(entries)
        if present.size == 0:
            raise CorruptFileError("entropy stream: the alphabet is empty")
        return present.astype(np.int64) + lo, entries[present]
    if mode == _ALPHA_LIST:
        k = r.varint(max_value=min(MAX_ALPHABET, r.remaining), name="alphabet size")
        if k < 1:
            raise CorruptFileError("entropy stream: the alphabet is empty")
        lo = r.svarint(limit=SYMBOL_LIMIT, name="alphabet start")
        gaps = r.varints(k - 1, max_value=2 * SYMBOL_LIMIT, name="alphabet gaps") + 1
        values = lo + np.concatenate([[0], np.cumsum(gaps)])
        if values[-1] > SYMBOL_LIMIT:
            raise CorruptFileError("entropy stream: alphabet value out of range")
        entries = _read_table(r, k, nibbles, max_entry)
        if (entries == 0).any():
            raise CorruptFileError("entropy stream: a listed alphabet value has no code")
        return values.astype(np.int64), entries
    raise CorruptFileError(f"entropy stream: unknown alphabet mode {mode}")


def _read_table(r: ByteReader, n: int, nibbles: bool, max_entry: int) -> np.ndarray:
    if nibbles:
        nb = (n + 1) // 2
        if nb > r.remaining:
            raise CorruptFileError(f"entropy stream: code-length table needs {nb} bytes")
        b = np.frombuffer(r.view(nb), dtype=np.uint8)
        e = np.zeros(2 * nb, dtype=np.int64)
        e[0::2] = b & 0x0F
        e[1::2] = b >> 4
        if n % 2 and e[-1] != 0:
            raise CorruptFileError("entropy stream: padding nibble of the code-length table set")
        return e[:n]
    return _read_exp_golomb(r, n, max_entry)


# --- Exp-Golomb tables (range-coder counts) ----------------------------------------------------

_MAX_EG_ORDER = 24


def _exp_golomb_bits(v: np.ndarray, k: int) -> np.ndarray:
    """Length in bits of the order-k Exp-Golomb code of each v >= 0."""
    u = v.astype(np.int64) + (1 << k)
    nb = np.floor(np.log2(u.astype(np.float64))).astype(np.int64)
    return 2 * nb - k + 1


def _exp_golomb_cost(v: np.ndarray) -> tuple[int, int]:
    """(best order k, table bits) over k in 0..16."""
    costs = [int(_exp_golomb_bits(v, k).sum()) for k in range(17)]
    k = int(np.argmin(costs))
    return k, costs[k]


def _write_exp_golomb(w: ByteWriter, v: np.ndarray) -> None:
    """Order-k Exp-Golomb codes of ``v`` (k searched), MSB-first: k u8, byte length varint, bits."""
    v = v.astype(np.int64)
    k, total = _exp_golomb_cost(v)
    u = v + (1 << k)
    lengths = _exp_golomb_bits(v, k)
    w.u8(k)
    w.varint((total + 7) // 8)
    # The code is (len - bits(u)) zeros followed by u, i.e. u itself written in `len` bits.
    w.raw(_bits_pack(u, lengths, (total + 7) // 8).tobytes())


@numba_kernel
def _bits_pack(codes, lengths, nbytes):  # pragma: no cover - numba
    out = np.zeros(nbytes, np.uint8)
    acc = 0
    nacc = 0
    pos = 0
    for i in range(codes.size):
        ln = lengths[i]
        c = codes[i]
        # Emit in chunks of at most 32 bits so the accumulator never overflows.
        while ln > 0:
            take = min(ln, 32)
            ln -= take
            acc = (acc << take) | ((c >> ln) & ((1 << take) - 1))
            nacc += take
            while nacc >= 8:
                nacc -= 8
                out[pos] = (acc >> nacc) & 0xFF
                pos += 1
            acc &= (1 << nacc) - 1
    if nacc > 0:
        out[pos] = (acc << (8 - nacc)) & 0xFF
    return out


@numba_kernel
def _exp_golomb_unpack(data, n, k, max_value):  # pragma: no cover - numba
    """Decode n order-k Exp-Golomb values; status < 0 on a malformed or out-of-range code."""
    out = np.zeros(n, np.int64)
    total = 8 * data.size
    bit = 0
    for i in range(n):
        zeros = 0
        while True:
            if bit >= total:
                return out, -1
            b = (data[bit >> 3] >> (7 - (bit & 7))) & 1
            bit += 1
            if b:
                break
            zeros += 1
            if zeros + k > 40:
                return out, -2
        nrest = zeros + k
        if bit + nrest > total:
            return out, -1
        u = 1
        for _ in range(nrest):
            u = (u << 1) | ((data[bit >> 3] >> (7 - (bit & 7))) & 1)
            bit += 1
        v = u - (1 << k)
        if v > max_value:
            return out, -3
        out[i] = v
    return out, bit


def _read_exp_golomb(r: ByteReader, n: int, max_value: int) -> np.ndarray:
    k = r.u8()
    if k > _MAX_EG_ORDER:
        raise CorruptFileError(f"entropy stream: Exp-Golomb order {k} is impossible")
    nbytes = r.varint(max_value=r.remaining, name="count table length")
    if n > 8 * nbytes:  # every code is at least one bit long
        raise CorruptFileError(f"entropy stream: {n} counts cannot fit in {nbytes} bytes")
    data = np.frombuffer(r.view(nbytes), dtype=np.uint8)
    v, status = _exp_golomb_unpack(data, n, k, max_value)
    if status < 0:
        raise CorruptFileError("entropy stream: malformed count table")
    if (status + 7) // 8 != nbytes:
        raise CorruptFileError("entropy stream: count table has trailing bytes")
    return v


# --- Huffman -----------------------------------------------------------------------------------


def _huffman_lengths(counts: np.ndarray) -> np.ndarray:
    """Code lengths (<= MAX_HUFFMAN_LENGTH) of a Huffman code for ``counts`` (all > 0).

    Plain Huffman via a heap over the alphabet (ties broken by index, so deterministic), then, if
    the longest code exceeds the limit, the length-limiting step of JPEG (ITU T.81 Annex K.3),
    and lengths re-assigned to symbols by decreasing count.
    """
    k = len(counts)
    if k == 1:
        return np.zeros(1, dtype=np.int64)
    heap = [(int(c), i, (i,)) for i, c in enumerate(counts)]
    heapq.heapify(heap)
    depth = np.zeros(k, dtype=np.int64)
    tick = k
    while len(heap) > 1:
        c1, _, s1 = heapq.heappop(heap)
        c2, _, s2 = heapq.heappop(heap)
        merged = s1 + s2 if len(s1) >= len(s2) else s2 + s1
        depth[list(merged)] += 1
        heapq.heappush(heap, (c1 + c2, tick, merged))
        tick += 1
    if depth.max() <= MAX_HUFFMAN_LENGTH:
        return depth
    bits = np.bincount(depth, minlength=depth.max() + 1)
    for i in range(len(bits) - 1, MAX_HUFFMAN_LENGTH, -1):
        while bits[i] > 0:
            j = i - 2
            while bits[j] == 0:
                j -= 1
            bits[i] -= 2
            bits[i - 1] += 1
            bits[j + 1] += 2
            bits[j] -= 1
    order = np.lexsort((np.arange(k), -counts))  # most frequent first, ties by index
    lengths = np.zeros(k, dtype=np.int64)
    lengths[order] = np.repeat(np.arange(len(bits)), bits)[: k]
    return lengths


def _canonical_codes(lengths: np.ndarray) -> np.ndarray:
    """Canonical codes: ordered by (length, symbol index), consecutive integers per length."""
    order = np.lexsort((np.arange(len(lengths)), lengths))
    codes = np.zeros(len(lengths), dtype=np.int64)
    code = 0
    prev = int(lengths[order[0]])
    for idx in order:
        ln = int(lengths[idx])
        code <<= ln - prev
        codes[idx] = code
        code += 1
        prev = ln
    return codes


@numba_kernel
def _huff_unpack(data, n, table_sym, table_len, nbits_table):  # pragma: no cover - numba
    """Decode n symbols; returns (indices, bits used) or bits used < 0 on a corrupt stream."""
    out = np.zeros(n, np.int32)
    nbytes = data.size
    limit = 8 * nbytes
    acc = 0
    nacc = 0
    pos = 0
    used = 0
    mask = (1 << nbits_table) - 1
    for i in range(n):
        while nacc < nbits_table:
            b = 0
            if pos < nbytes:
                b = data[pos]
            pos += 1
            acc = (acc << 8) | b
            nacc += 8
        peek = (acc >> (nacc - nbits_table)) & mask
        ln = table_len[peek]
        if ln == 0:
            return out, -1
        out[i] = table_sym[peek]
        nacc -= ln
        acc &= (1 << nacc) - 1
        used += ln
        if used > limit:
            return out, -2
    return out, used


def _huffman_table(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lookup table indexed by the next 15 bits: (symbol index, code length; 0 = invalid)."""
    codes = _canonical_codes(lengths)
    size = 1 << MAX_HUFFMAN_LENGTH
    table_sym = np.zeros(size, dtype=np.int32)
    table_len = np.zeros(size, dtype=np.int64)
    shift = MAX_HUFFMAN_LENGTH - lengths
    starts = codes << shift
    spans = np.int64(1) << shift
    # Vectorised fill: every table slot in [start, start + span) belongs to that code.
    owner = np.repeat(np.arange(len(lengths)), spans)
    slots = np.repeat(starts - np.cumsum(spans) + spans, spans) + np.arange(int(spans.sum()))
    table_sym[slots] = owner
    table_len[slots] = lengths[owner]
    return table_sym, table_len


def _encode_huffman(n: int, values: np.ndarray, idx: np.ndarray, counts: np.ndarray) -> bytes:
    lengths = _huffman_lengths(counts)
    w = ByteWriter()
    w.u8(CoderId.HUFFMAN)
    w.varint(n)
    if len(values) == 1:
        _write_alphabet(w, values, np.ones(1, dtype=np.int64), nibbles=True)
        return w.getvalue()
    _write_alphabet(w, values, lengths, nibbles=True)
    codes = _canonical_codes(lengths)
    total_bits = int((counts * lengths).sum())
    w.raw(_bits_pack(codes[idx], lengths[idx], (total_bits + 7) // 8).tobytes())
    return w.getvalue()


def _decode_huffman(r: ByteReader, n: int) -> np.ndarray:
    values, lengths = _read_alphabet(r, nibbles=True, max_entry=MAX_HUFFMAN_LENGTH)
    if len(values) > MAX_HUFFMAN_ALPHABET:
        raise CorruptFileError(f"entropy stream: Huffman alphabet of {len(values)} values")
    if len(values) == 1:
        if lengths[0] != 1 or r.remaining:
            raise CorruptFileError("entropy stream: single-symbol Huffman stream has a payload")
        return np.full(n, values[0], dtype=np.int64)
    kraft = np.sum(np.float64(2.0) ** -lengths.astype(np.float64))
    if kraft > 1.0:
        raise CorruptFileError("entropy stream: Huffman code lengths are over-subscribed")
    payload = np.frombuffer(r.rest(), dtype=np.uint8)
    if n > 8 * payload.size:  # every code is at least one bit long
        raise CorruptFileError(
            f"entropy stream: {n} symbols cannot fit in {payload.size} payload bytes"
        )
    table_sym, table_len = _huffman_table(lengths)
    idx, used = _huff_unpack(payload, n, table_sym, table_len, MAX_HUFFMAN_LENGTH)
    if used < 0:
        raise CorruptFileError("entropy stream: invalid Huffman code or data ends early")
    if (used + 7) // 8 != payload.size:
        raise CorruptFileError(
            f"entropy stream: Huffman data has {payload.size - (used + 7) // 8} trailing bytes"
        )
    return values[idx]


# --- range coders ------------------------------------------------------------------------------


def _quantize_counts(counts: np.ndarray, total: int) -> np.ndarray:
    n = counts.sum()
    return np.maximum(1, np.rint(counts * (total / n))).astype(np.int64)


def range_precision(k: int) -> int:
    """Model precision P of a RANGE32 stream with ``k`` alphabet values (docs/format.md §4.3)."""
    return 16 if k <= 1 << 15 else 18


def range_frequencies(counts: np.ndarray) -> tuple[np.ndarray, int]:
    """(frequencies summing to 2^P, P) of a RANGE32 stream built from its transmitted counts."""
    p = range_precision(len(counts))
    return quantize_counts(counts, 1 << p), p


def _best_range_counts(counts: np.ndarray, exact: bool) -> np.ndarray:
    """Transmitted counts that minimise (table bytes + estimated coded bytes).

    Candidates are scalings to totals 2^4 … 2^20 and the exact counts; the estimate is the
    cross-entropy of the data under the model the decoder builds from them (``exact``: the
    RANGE32 frequency table; otherwise the counts' own proportions).
    """
    n = int(counts.sum())
    cands = [counts] if counts.max() <= MAX_RANGE_COUNT else []
    cands += [_quantize_counts(counts, 1 << p) for p in range(4, 21)]
    best, best_cost = None, math.inf
    for c in cands:
        f = range_frequencies(c)[0] if exact else c
        bits = -np.sum(counts * np.log2(f / f.sum()))
        cost = (_exp_golomb_cost(c)[1] + bits) / 8.0
        if cost < best_cost - 1e-9:
            best, best_cost = c, cost
    assert best is not None and n > 0
    return best


def _range_head(coder: CoderId, n: int, values: np.ndarray, counts: np.ndarray,
                exact: bool) -> tuple[ByteWriter, np.ndarray | None]:
    """Coder id, count, alphabet and count table of a range stream; (writer, sent counts), the
    counts None when a single value needs no data."""
    w = ByteWriter()
    w.u8(coder)
    w.varint(n)
    if n == 0:
        return w, None
    if len(values) == 1:
        _write_alphabet(w, values, np.ones(1, dtype=np.int64), nibbles=False)
        return w, None
    q = _best_range_counts(counts, exact=exact)
    _write_alphabet(w, values, q, nibbles=False)
    return w, q


def _read_range_head(r: ByteReader, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    """(values, counts) of a range stream; counts None when its single value is returned."""
    values, counts = _read_alphabet(r, nibbles=False, max_entry=MAX_RANGE_COUNT)
    if len(values) == 1:
        if counts[0] != 1 or r.remaining:
            raise CorruptFileError("entropy stream: single-symbol range stream has a payload")
        return np.full(n, values[0], dtype=np.int64), None
    return values, counts


def _encode_range32(n: int, values: np.ndarray, idx: np.ndarray, counts: np.ndarray) -> bytes:
    w, q = _range_head(CoderId.RANGE32, n, values, counts, exact=True)
    if q is not None:
        enc = RansEncoder()
        enc.encode(idx, *range_frequencies(q))
        w.raw(enc.finish())
    return w.getvalue()


def _decode_range32(r: ByteReader, n: int) -> np.ndarray:
    values, counts = _read_range_head(r, n)
    if counts is None:
        return values
    freq, prec = range_frequencies(counts)
    # Each symbol costs at least P - log2(max f) bits: bound n by the bits present first.
    payload = r.rest()
    if n * (prec - math.log2(float(freq.max()))) * 0.99 > 8 * len(payload) + 64:
        raise CorruptFileError(
            f"entropy stream: {n} symbols cannot be coded in {len(payload)} bytes under its model"
        )
    dec = RansDecoder(payload, "entropy stream")
    idx = dec.decode(n, freq, prec)
    dec.finish()
    return values[idx]


def _constriction():
    try:
        import constriction
    except ImportError as e:  # pragma: no cover - a hard dependency
        msg = "decoding a format-1.0/1.1 range stream needs constriction: pip install constriction"
        raise MissingDependencyError(msg) from e
    return constriction


def _categorical(counts: np.ndarray):
    c = _constriction()
    probs = counts.astype(np.float64) / float(counts.sum())
    return c.stream.model.Categorical(probs, perfect=False)


def encode_range_constriction(symbols) -> bytes:
    """An entropy stream with the coder of formats 1.0/1.1 (CoderId.RANGE, constriction 0.5).

    Not written by the encoder any more; kept to measure against and to make old streams in tests.
    """
    n, values, idx, counts = _prepare(symbols)
    w, q = _range_head(CoderId.RANGE, n, values, counts, exact=False)
    if q is not None:
        enc = _constriction().stream.queue.RangeEncoder()
        enc.encode(idx, _categorical(q))
        w.raw(np.asarray(enc.get_compressed(), dtype="<u4").tobytes())
    return w.getvalue()


def _decode_range(r: ByteReader, n: int) -> np.ndarray:
    """CoderId.RANGE (formats 1.0 and 1.1): constriction's queue range coder."""
    values, counts = _read_range_head(r, n)
    if counts is None:
        return values
    payload = r.rest()
    if len(payload) % 4:
        raise CorruptFileError("entropy stream: range-coded data is not a whole number of words")
    # Each symbol costs at least -log2(p_max) bits; bound n by the bits present (with slack for
    # the coder's fixed-point model and its final word) before decoding anything.
    min_bits = -math.log2(float(counts.max()) / float(counts.sum()))
    if n * min_bits * 0.9 > 8 * len(payload) + 256:
        raise CorruptFileError(
            f"entropy stream: {n} symbols cannot be coded in {len(payload)} bytes under its model"
        )
    words = np.frombuffer(payload, dtype="<u4").astype(np.uint32)
    model = _categorical(counts)
    try:
        dec = _constriction().stream.queue.RangeDecoder(words)
        idx = np.asarray(dec.decode(model, n), dtype=np.int32)
        # The range coder cannot tell truncated or altered data from valid data by itself, but
        # its output is canonical: a valid payload is exactly the encoding of what it decodes to.
        enc = _constriction().stream.queue.RangeEncoder()
        enc.encode(idx, model)
        canonical = np.asarray(enc.get_compressed(), dtype=np.uint32)
    except Exception as e:  # constriction signals invalid data with assorted exception types
        raise CorruptFileError(f"entropy stream: range decoder failed: {e}") from e
    if idx.shape != (n,) or (n and (idx.min() < 0 or idx.max() >= len(values))):
        raise CorruptFileError("entropy stream: range decoder returned symbols off the alphabet")
    if not np.array_equal(canonical, words):
        raise CorruptFileError(
            "entropy stream: range-coded data is truncated or altered (it does not re-encode "
            "to itself)"
        )
    return values[idx]


# --- public API --------------------------------------------------------------------------------


def _prepare(symbols) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    s = np.asarray(symbols)
    if s.dtype.kind not in "iub" and s.size:
        raise ConfigError(f"symbols must be an integer array, got dtype {s.dtype}")
    s = s.reshape(-1).astype(np.int64)
    if s.size > MAX_SYMBOLS:
        raise ConfigError(f"{s.size} symbols exceed the per-stream limit of {MAX_SYMBOLS}")
    if s.size and (s.min() < -SYMBOL_LIMIT or s.max() > SYMBOL_LIMIT):
        raise ConfigError(f"symbols must lie in [-{SYMBOL_LIMIT}, {SYMBOL_LIMIT}]")
    values, inv, counts = np.unique(s, return_inverse=True, return_counts=True)
    if len(values) > MAX_ALPHABET:
        raise ConfigError(f"{len(values)} distinct symbols exceed the limit of {MAX_ALPHABET}")
    return s.size, values, inv.astype(np.int32).reshape(-1), counts.astype(np.int64)


def encode_symbols(symbols, method: Method = "auto") -> bytes:
    """Entropy-code an integer array into a self-describing entropy stream.

    Parameters
    ----------
    symbols : (N,) int array
        Any integers in [-(2^31 - 1), 2^31 - 1], N <= MAX_SYMBOLS, at most MAX_ALPHABET distinct
        values. Multi-dimensional input is flattened in C order.
    method : {"auto", "huffman", "range"}
        "auto" encodes with both coders and keeps the smaller stream (Huffman on a tie).

    Returns
    -------
    bytes
        Coder id, symbol count, alphabet, code-length/count table and coded data.
    """
    if method not in ("auto", "huffman", "range"):
        raise ConfigError(f"unknown entropy coding method {method!r}; use auto, huffman or range")
    n, values, idx, counts = _prepare(symbols)
    if n == 0:
        w = ByteWriter()
        w.u8(CoderId.HUFFMAN if method != "range" else CoderId.RANGE32)
        w.varint(0)
        return w.getvalue()
    out = []
    huffman_ok = len(values) <= MAX_HUFFMAN_ALPHABET
    if method == "huffman" and not huffman_ok:
        raise ConfigError(
            f"{len(values)} distinct symbols exceed Huffman's limit of {MAX_HUFFMAN_ALPHABET} "
            "(15-bit codes); use method='range' or 'auto'"
        )
    if method in ("auto", "huffman") and huffman_ok:
        out.append(_encode_huffman(n, values, idx, counts))
    if method in ("auto", "range"):
        out.append(_encode_range32(n, values, idx, counts))
    return min(out, key=len)


def decode_symbols(data: bytes | memoryview) -> np.ndarray:
    """Decode an entropy stream written by :func:`encode_symbols`.

    Returns
    -------
    symbols : (N,) int64

    Raises
    ------
    CorruptFileError
        On any malformed, truncated or inconsistent input.
    """
    r = ByteReader(data, "entropy stream", CorruptFileError)
    coder = r.u8()
    if coder not in _CODERS:
        raise CorruptFileError(f"entropy stream: unknown coder id {coder}")
    n = r.varint(max_value=MAX_SYMBOLS, name="symbol count")
    if n == 0:
        if r.remaining:
            raise CorruptFileError("entropy stream: empty stream has trailing bytes")
        return np.zeros(0, dtype=np.int64)
    if coder == CoderId.HUFFMAN:
        return _decode_huffman(r, n)
    if coder == CoderId.RANGE32:
        return _decode_range32(r, n)
    return _decode_range(r, n)


@dataclass(frozen=True)
class StreamInfo:
    """Summary of an entropy stream, read without decoding the data."""

    coder: CoderId
    n_symbols: int
    alphabet_size: int
    table_bytes: int
    """Bytes of coder id, count, alphabet and table (the side information)."""
    data_bytes: int
    """Bytes of the coded symbols."""


def stream_info(data: bytes | memoryview) -> StreamInfo:
    """Parse the head of an entropy stream (for byte accounting); CorruptFileError if invalid."""
    r = ByteReader(data, "entropy stream", CorruptFileError)
    coder = r.u8()
    if coder not in _CODERS:
        raise CorruptFileError(f"entropy stream: unknown coder id {coder}")
    n = r.varint(max_value=MAX_SYMBOLS, name="symbol count")
    k = 0
    if n:
        huff = coder == CoderId.HUFFMAN
        values, _ = _read_alphabet(
            r, nibbles=huff, max_entry=MAX_HUFFMAN_LENGTH if huff else MAX_RANGE_COUNT
        )
        k = len(values)
    return StreamInfo(CoderId(coder), n, k, r.pos, r.remaining)


def empirical_entropy_bits(symbols) -> float:
    """Order-0 empirical entropy of ``symbols`` times their count, in bits (the coding bound)."""
    s = np.asarray(symbols).reshape(-1)
    if s.size == 0:
        return 0.0
    _, counts = np.unique(s, return_counts=True)
    p = counts / s.size
    return float(-(counts * np.log2(p)).sum())
