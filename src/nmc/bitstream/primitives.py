"""Byte-level primitives of the ``.nmc`` format: little-endian fields and LEB128 varints.

docs/format.md §1 (Conventions). :class:`ByteWriter` / :class:`ByteReader` write and read the
scalar fields; :func:`encode_varints` / :func:`decode_varints` handle arrays of varints without a
Python loop. Every read is bounds-checked and raises a :class:`nmc.errors.BitstreamError`
subclass on data that ends early or is malformed.
"""

from __future__ import annotations

import struct

import numpy as np

from nmc.errors import ConfigError, CorruptFileError

__all__ = ["ByteReader", "ByteWriter", "decode_varints", "encode_varints"]

_U64_MAX = (1 << 64) - 1

MAX_ARRAY_VARINT_BYTES = 9
"""Longest varint of :func:`decode_varints` (63-bit values, so they fit int64)."""


def encode_varints(values: np.ndarray) -> bytes:
    """Unsigned LEB128 of each value of a (N,) non-negative integer array, concatenated.

    The same bytes as N calls of :meth:`ByteWriter.varint`, without a Python loop.
    """
    v = np.asarray(values).reshape(-1)
    if v.size and (v.min() < 0):
        raise ConfigError("varint values must be non-negative")
    v = v.astype(np.uint64)
    if len(v) == 0:
        return b""
    nbits = np.zeros(len(v), dtype=np.int64)
    x = v.copy()
    while np.any(x):
        nz = x > 0
        nbits[nz] += 1
        x >>= np.uint64(1)
    nbytes = np.maximum(1, (nbits + 6) // 7)
    owner = np.repeat(np.arange(len(v)), nbytes)
    pos = np.arange(int(nbytes.sum())) - np.repeat(np.cumsum(nbytes) - nbytes, nbytes)
    byte = (v[owner] >> (np.uint64(7) * pos.astype(np.uint64))) & np.uint64(0x7F)
    more = pos < nbytes[owner] - 1
    return (byte.astype(np.uint8) | (more.astype(np.uint8) << 7)).tobytes()


def decode_varints(data: bytes | memoryview, count: int | None = None,
                   what: str = "varint array") -> tuple[np.ndarray, int]:
    """Decode ``count`` varints (all of ``data`` when None) of at most 9 bytes each.

    Returns
    -------
    values : (count,) int64
    used : int
        Bytes consumed.

    Raises
    ------
    CorruptFileError
        When the data ends inside a varint, holds fewer than ``count`` varints, or a varint is
        longer than 9 bytes.
    """
    b = np.frombuffer(bytes(data), dtype=np.uint8)
    ends = np.flatnonzero(b < 0x80)
    if count is None:
        if len(b) and (len(ends) == 0 or ends[-1] != len(b) - 1):
            raise CorruptFileError(f"{what}: the data ends inside a varint; the file is corrupt")
        count = len(ends)
    if count == 0:
        return np.zeros(0, dtype=np.int64), 0
    if len(ends) < count:
        raise CorruptFileError(f"{what}: needs {count} varints, the data holds {len(ends)}")
    ends = ends[:count]
    starts = np.concatenate([[0], ends[:-1] + 1])
    lens = ends - starts + 1
    if lens.max() > MAX_ARRAY_VARINT_BYTES:
        raise CorruptFileError(f"{what}: a varint is longer than 9 bytes; the file is corrupt")
    used = int(ends[-1]) + 1
    pos = np.arange(used) - np.repeat(starts, lens)
    part = (b[:used] & 0x7F).astype(np.uint64) << (np.uint64(7) * pos.astype(np.uint64))
    return np.add.reduceat(part, starts).astype(np.int64), used


class ByteWriter:
    """Append-only little-endian writer with LEB128 varints (docs/format.md, Conventions)."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def u8(self, v: int) -> None:
        self._buf += struct.pack("<B", v)

    def u16(self, v: int) -> None:
        self._buf += struct.pack("<H", v)

    def u32(self, v: int) -> None:
        self._buf += struct.pack("<I", v)

    def f32(self, v: float) -> None:
        self._buf += struct.pack("<f", v)

    def f64(self, v: float) -> None:
        self._buf += struct.pack("<d", v)

    def varint(self, v: int) -> None:
        """Unsigned LEB128: 7 bits per byte, low bits first, high bit = "more bytes follow"."""
        v = int(v)
        if v < 0 or v > _U64_MAX:
            raise ConfigError(f"varint value {v} is outside [0, 2^64)")
        while True:
            b = v & 0x7F
            v >>= 7
            if v:
                self._buf.append(b | 0x80)
            else:
                self._buf.append(b)
                return

    def svarint(self, v: int) -> None:
        """Signed integer as a zigzag-mapped varint (0, -1, 1, -2, ... -> 0, 1, 2, 3, ...)."""
        v = int(v)
        if not -(1 << 63) <= v < (1 << 63):
            raise ConfigError(f"signed varint value {v} is outside the int64 range")
        self.varint((v << 1) if v >= 0 else ((-v) << 1) - 1)

    def raw(self, b: bytes | bytearray | memoryview) -> None:
        self._buf += b

    def varints(self, values: np.ndarray) -> None:
        """Many varints at once (:func:`encode_varints`)."""
        self._buf += encode_varints(values)

    def blob(self, b: bytes) -> None:
        """A varint length followed by the bytes."""
        self.varint(len(b))
        self._buf += b

    def getvalue(self) -> bytes:
        return bytes(self._buf)

    def __len__(self) -> int:
        return len(self._buf)


class ByteReader:
    """Bounds-checked reader over a bytes-like object.

    Parameters
    ----------
    data : bytes-like
        The bytes to read.
    what : str
        Name of the structure being read, used in error messages.
    error : type
        The :class:`nmc.errors.BitstreamError` subclass raised when the data ends early.
    """

    def __init__(
        self, data: bytes | memoryview, what: str, error: type[Exception] = CorruptFileError
    ) -> None:
        self._mv = memoryview(data).cast("B")
        self.pos = 0
        self.what = what
        self.error = error

    @property
    def remaining(self) -> int:
        return len(self._mv) - self.pos

    def _take(self, n: int) -> memoryview:
        if n < 0 or n > self.remaining:
            raise self.error(
                f"{self.what} ends early: needs {n} more bytes at offset {self.pos}, "
                f"{self.remaining} left; the file is truncated or corrupt, re-create it"
            )
        out = self._mv[self.pos : self.pos + n]
        self.pos += n
        return out

    def u8(self) -> int:
        return self._take(1)[0]

    def u16(self) -> int:
        return struct.unpack("<H", self._take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self._take(4))[0]

    def f32(self) -> float:
        return struct.unpack("<f", self._take(4))[0]

    def f64(self) -> float:
        return struct.unpack("<d", self._take(8))[0]

    def varint(self, max_value: int = _U64_MAX, name: str = "value") -> int:
        """Read an unsigned LEB128 varint of at most 10 bytes, and check it is <= max_value."""
        v = 0
        for i in range(10):
            b = self.u8()
            v |= (b & 0x7F) << (7 * i)
            if not b & 0x80:
                break
        else:
            raise CorruptFileError(f"{self.what}: varint {name} is longer than 10 bytes")
        if v > max_value:
            raise CorruptFileError(
                f"{self.what}: {name} = {v} exceeds its limit {max_value}; the file is corrupt"
            )
        return v

    def svarint(self, limit: int = 1 << 63, name: str = "value") -> int:
        """Read a zigzag varint and check that |value| <= limit."""
        z = self.varint(name=name)
        v = (z >> 1) if not z & 1 else -((z + 1) >> 1)
        if abs(v) > limit:
            raise CorruptFileError(f"{self.what}: {name} = {v} is outside +-{limit}")
        return v

    def varints(self, count: int, max_value: int, name: str = "values") -> np.ndarray:
        """``count`` varints at once, each <= max_value (:func:`decode_varints`), int64."""
        if count > self.remaining:  # every varint has at least one byte
            raise self.error(f"{self.what}: {count} {name} cannot fit in {self.remaining} bytes")
        v, used = decode_varints(self._mv[self.pos:], count, f"{self.what}: {name}")
        if v.size and v.max() > max_value:
            raise CorruptFileError(f"{self.what}: one of the {name} exceeds its limit {max_value}")
        self.pos += used
        return v

    def raw(self, n: int) -> bytes:
        return bytes(self._take(n))

    def view(self, n: int) -> memoryview:
        return self._take(n)

    def blob(self, max_size: int, name: str = "blob") -> bytes:
        n = self.varint(max_value=max_size, name=f"length of {name}")
        return self.raw(n)

    def rest(self) -> memoryview:
        return self._take(self.remaining)


