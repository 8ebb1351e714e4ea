"""An exactly specified range coder: static integer models and a 32-bit byte-wise rANS coder.

Entropy coding of the weight symbols (paper §3.5) and of the wavelet coefficients. Every step is
integer arithmetic written out in docs/format.md §4.4 (frequency tables) and §4.5 (the coder), so
an independent decoder reproduces it bit for bit; this module is the reference implementation.

**Frequency table** (:func:`quantize_counts`). From non-negative integer weights ``c_0..c_{K-1}``
(transmitted counts, or the integer geometric weights of a wavelet context), a table of ``K``
frequencies ``f_i >= 1`` with ``sum f = M`` (the *total*, ``K <= M``; ``max c * M < 2^53``)::

    S = sum c                     (if S == 0: every c_i counts as 1, S = K)
    f_i = 1 + floor(c_i * (M - K) / S)
    d   = M - sum f               (0 <= d < K)
    add 1 to the d symbols with the largest remainder (c_i * (M - K)) mod S,
    ties broken by the lower index

Cumulative frequencies are ``C_0 = 0``, ``C_{i+1} = C_i + f_i``. All products stay below 2^53.

**Coder** (rANS, range variant of asymmetric numeral systems, byte-wise renormalization). State
``x`` is an integer in ``[L, 2^31)`` with ``L = 2^23``; a symbol ``s`` of a model of precision
``P`` (``M = 2^P``, ``P <= 18``) has frequency ``f = f_s`` and start ``c = C_s``. Encoding runs
over the symbols in *reverse* order, starting from ``x = L``; bytes are produced back to front::

    encode(s):  x_max = 2^(31 - P) * f
                while x >= x_max: emit x & 255 (in front of the bytes so far); x = x >> 8
                x = (x // f) * 2^P + (x mod f) + c
    finish:     put the 4 bytes of x, little-endian, in front

The decoder reads that byte string front to back::

    start:      x = u32 little-endian of bytes 0..3; require L <= x < 2^31
    decode():   slot = x mod 2^P; s = the symbol with C_s <= slot < C_s + f_s
                x = f_s * (x >> P) + slot - C_s
                while x < L: x = x * 256 + next byte   (no byte left: corrupt)
    end:        require x == L and no byte left

Decoding is the exact inverse of encoding, so a stream that ends in state ``L`` with every byte
read is the encoding of what it decodes to; truncated or altered streams fail these checks (or
decode to other symbols, which the container's CRC has already excluded). Work is bounded by the
symbol count, never by the data.
"""

from __future__ import annotations

import numpy as np

from nmc.errors import ConfigError, CorruptFileError
from nmc.kernels import numba_kernel

__all__ = [
    "RANS_L",
    "RansDecoder",
    "RansEncoder",
    "cumulative",
    "quantize_counts",
]

RANS_L = 1 << 23
"""Lower bound of the normalized coder state."""
MAX_PRECISION = 18
"""Largest model precision P (total 2^P) the coder supports with a 32-bit state."""


@numba_kernel
def _quantize(counts, total):  # pragma: no cover - numba
    k = counts.size
    c = counts.astype(np.int64)
    s = np.int64(0)
    for i in range(k):
        s += c[i]
    if s == 0:
        c[:] = 1
        s = k
    spare = np.int64(total - k)
    f = np.empty(k, np.int64)
    rem = np.empty(k, np.int64)
    used = np.int64(0)
    for i in range(k):
        prod = c[i] * spare
        f[i] = 1 + prod // s
        rem[i] = prod % s
        used += f[i]
    d = total - used
    if d > 0:
        # stable sort by descending remainder: ties keep the lower index first
        order = np.argsort(-rem, kind="mergesort")
        for j in range(d):
            f[order[j]] += 1
    return f


def quantize_counts(counts: np.ndarray, total: int) -> np.ndarray:
    """Frequency table of ``len(counts)`` entries, each >= 1, summing to ``total``.

    Parameters
    ----------
    counts : (K,) int
        Non-negative integer weights, ``max(counts) * total < 2^53``, ``sum(counts) < 2^53``.
    total : int
        ``M >= K``.

    Returns
    -------
    (K,) int64
        The frequencies of the rule in the module docstring.
    """
    c = np.ascontiguousarray(counts, dtype=np.int64).reshape(-1)
    if c.size == 0 or c.size > total:
        raise ConfigError(f"a frequency table of {c.size} symbols cannot sum to {total}")
    if (c < 0).any():
        raise ConfigError("frequency counts must be non-negative")
    if float(c.max()) * total >= 2.0 ** 53 or float(c.sum()) >= 2.0 ** 53:
        raise ConfigError("frequency counts are too large for exact arithmetic")
    return _quantize(c, np.int64(total))


def cumulative(freqs: np.ndarray) -> np.ndarray:
    """(K + 1,) int64 cumulative frequencies ``C_0 = 0, C_{i+1} = C_i + f_i``."""
    return np.concatenate([[0], np.cumsum(np.asarray(freqs, dtype=np.int64))])


@numba_kernel
def _enc_chunk(x, out, pos, sym, freq, cum, prec):  # pragma: no cover - numba
    """Encode ``sym`` back to front into ``out[:pos]`` (filled from the end); new (x, pos)."""
    for i in range(sym.size - 1, -1, -1):
        s = sym[i]
        f = freq[s]
        x_max = (np.int64(1) << (31 - prec)) * f
        while x >= x_max:
            pos -= 1
            out[pos] = x & 255
            x >>= 8
        x = (x // f << prec) + x % f + cum[s]
    return x, pos


@numba_kernel
def _dec_chunk(x, data, pos, n, freq, cum, prec):  # pragma: no cover - numba
    """Decode ``n`` symbols; (symbols, x, pos, status) with status < 0 when the data ends."""
    out = np.empty(n, np.int32)
    mask = (np.int64(1) << prec) - 1
    k = freq.size
    for i in range(n):
        slot = x & mask
        lo = 0
        hi = k  # cum[lo] <= slot < cum[hi]
        while hi - lo > 1:
            mid = (lo + hi) >> 1
            if cum[mid] <= slot:
                lo = mid
            else:
                hi = mid
        out[i] = lo
        x = freq[lo] * (x >> prec) + slot - cum[lo]
        while x < 8388608:  # RANS_L
            if pos >= data.size:
                return out, x, pos, -1
            x = (x << 8) | data[pos]
            pos += 1
    return out, x, pos, 0


def _check_model(freq: np.ndarray, precision: int) -> tuple[np.ndarray, np.ndarray]:
    f = np.ascontiguousarray(freq, dtype=np.int64)
    if not 1 <= precision <= MAX_PRECISION:
        raise ConfigError(f"model precision must be in 1..{MAX_PRECISION}, got {precision}")
    c = cumulative(f)
    if f.size == 0 or (f < 1).any() or c[-1] != 1 << precision:
        raise ConfigError(f"frequencies must be >= 1 and sum to 2^{precision}")
    return f, c


class RansEncoder:
    """Collects (symbols, model) chunks in stream order; :meth:`finish` codes them all.

    rANS codes back to front, so the chunks are buffered and encoded in reverse at the end.
    """

    def __init__(self) -> None:
        self._chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []

    def encode(self, symbols: np.ndarray, freq: np.ndarray, precision: int) -> None:
        """Append symbol indices (N,) coded under frequencies ``freq`` (sum 2^precision)."""
        f, c = _check_model(freq, precision)
        s = np.ascontiguousarray(symbols, dtype=np.int64).reshape(-1)
        if s.size and (s.min() < 0 or s.max() >= f.size):
            raise ConfigError(f"symbol indices must lie in 0..{f.size - 1}")
        self._chunks.append((s, f, c, int(precision)))

    def finish(self) -> bytes:
        """The byte stream of every chunk encoded so far."""
        n = sum(ch[0].size for ch in self._chunks)
        out = np.zeros(3 * n + 4, dtype=np.uint8)  # at most ceil(18 / 8) bytes per symbol
        x, pos = np.int64(RANS_L), out.size
        for s, f, c, p in reversed(self._chunks):
            x, pos = _enc_chunk(x, out, pos, s, f, c, np.int64(p))
        pos -= 4
        out[pos:pos + 4] = np.frombuffer(int(x).to_bytes(4, "little"), dtype=np.uint8)
        return out[pos:].tobytes()


class RansDecoder:
    """Decodes a stream of :class:`RansEncoder` chunk by chunk; CorruptFileError on bad data.

    Parameters
    ----------
    data : bytes-like
        The whole coder stream.
    what : str
        Name used in error messages.
    """

    def __init__(self, data: bytes | memoryview, what: str = "range-coded data") -> None:
        self.what = what
        self._data = np.frombuffer(bytes(data), dtype=np.uint8)
        if self._data.size < 4:
            raise CorruptFileError(f"{what}: shorter than the coder's 4-byte state")
        self._x = np.int64(int.from_bytes(self._data[:4].tobytes(), "little"))
        if not RANS_L <= self._x < 1 << 31:
            raise CorruptFileError(f"{what}: initial coder state out of range")
        self._pos = 4

    def decode(self, n: int, freq: np.ndarray, precision: int) -> np.ndarray:
        """The next ``n`` symbol indices (int32) under frequencies ``freq``."""
        try:
            f, c = _check_model(freq, precision)
        except ConfigError as e:
            raise CorruptFileError(f"{self.what}: impossible model ({e})") from None
        sym, x, pos, status = _dec_chunk(self._x, self._data, self._pos, int(n), f, c,
                                         np.int64(precision))
        if status < 0:
            raise CorruptFileError(f"{self.what}: the data ends before its last symbol")
        self._x, self._pos = x, pos
        return sym

    def finish(self) -> None:
        """Check that the stream ended exactly: final state L and every byte read."""
        if self._x != RANS_L or self._pos != self._data.size:
            raise CorruptFileError(
                f"{self.what}: the coded data is truncated, altered or has trailing bytes "
                f"(final state {int(self._x)}, {self._data.size - self._pos} bytes unread)"
            )
