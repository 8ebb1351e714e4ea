"""The ``.nmc`` container: magic, format version, header and CRC-checked sections.

This is the file layout of the compressed representation of paper §3.5 ("the coded weights of
the overfitted network and the coarse mesh"); docs/format.md is its specification, field by
field. The container is generic: it frames a :class:`Header` and an ordered list of
``(SectionId, bytes)`` payloads and knows nothing about how a payload was produced.

Layout (all integers little-endian)::

    +--------------------- preamble, 18 bytes --------------------------------+
    | magic "NMC\\0" | major u8 | minor u8 | flags u16 | header_size u32      |
    | section_count u16 | header_crc32 u32                                    |
    +--------------------- header block (header_size bytes) ------------------+
    | fixed fields (45 bytes) | key/value area                              |
    +--------------------- section_count x section ---------------------------+
    | id u16 | size u32 | crc32 u32 | payload (size bytes)                     |
    +-------------------------------------------------------------------------+

Every count and length read from a file is checked against the bytes that are actually there
and against fixed limits *before* anything is allocated, so a corrupt or hostile file costs at
most its own size in memory and raises a :class:`nmc.errors.BitstreamError` subclass.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from nmc.bitstream.ids import (
    ActivationId,
    BaseMeshCoding,
    CodecKind,
    FullresPredictorId,
    SectionId,
    ValueType,
)
from nmc.bitstream.primitives import ByteReader, ByteWriter
from nmc.errors import (
    ChecksumError,
    ConfigError,
    CorruptFileError,
    NotAnNMCFileError,
    TruncatedFileError,
    UnsupportedVersionError,
)

__all__ = [
    "FORMAT_VERSION",
    "file_version",
    "MAGIC",
    "Container",
    "ContainerInfo",
    "Header",
    "Section",
    "SectionInfo",
    "SectionSize",
    "metadata_from_bytes",
    "metadata_to_bytes",
    "pack_raw_mesh",
    "read_container",
    "read_container_prefix",
    "read_header",
    "unpack_raw_mesh",
    "write_container",
]

MAGIC = b"NMC\x00"
"""The first four bytes of every ``.nmc`` file."""

FORMAT_VERSION = (1, 6)
"""(major, minor) of the newest format this module reads and writes. Independent of
``nmc.__version__``. Each file is written with the lowest version that describes it
(:func:`file_version`): 1.6 for a VALENCE base mesh (faces as nmc's valence stream), 1.5 for a
wavelet file with an adaptive finest level (``w.rt``), 1.4
for a PREDICTIVE base mesh or the FULLRES predictor MULTI, 1.3 for other CodecKind.FULLRES
files, 1.2 for every other file.

A decoder reads every file whose major equals its own, whatever the minor: minor versions only
append header fields, add key/value entries or add optional section ids, all of which an older
decoder skips. A newer major is refused with :class:`UnsupportedVersionError`."""

_FULLRES = int(CodecKind.FULLRES)
_WAVELET = int(CodecKind.WAVELET)
_MULTI = int(FullresPredictorId.MULTI)
PREAMBLE_SIZE = 18
SECTION_FRAMING_SIZE = 10
MAX_HEADER_SIZE = 1 << 20
"""Largest header block a decoder accepts (1 MiB); a real header is well under 1 KiB."""
MAX_SECTIONS = 256
MAX_KV_ENTRIES = 1024
MAX_KEY_LENGTH = 255
MAX_RAW_VERTICES = 1 << 26
MAX_RAW_FACES = 1 << 27

_PREAMBLE = struct.Struct("<4sBBHIHI")
_FRAMING = struct.Struct("<HII")
_FIXED = struct.Struct("<BBBHHHBB3ddBB")


# --- header ------------------------------------------------------------------------------------

ExtraValue = int | float | str | bytes


@dataclass(frozen=True)
class Header:
    """Everything a decoder needs before it reads any section payload.

    The fixed fields are always present (0 where not applicable); anything else goes in
    ``extra``, a key/value area written in sorted key order.

    Attributes
    ----------
    codec : CodecKind
        Which decoder reconstructs the file.
    subdivisions : int
        Number of midpoint subdivision steps s applied to the base mesh, 0–255.
    pe_frequencies : int
        Positional-encoding frequency count Q, 0–255.
    layers : int
        Hidden layers l of the displacement MLP, 0–65535.
    width : int
        Features per hidden layer k, 0–65535.
    ring_layers : int
        Number g of leading layers with one-ring feature accumulation, 0–65535.
    activation : ActivationId
        Activation function of the MLP.
    weight_bits : int
        Default weight bit width (each tensor also carries its own in QUANT_PARAMS), 0–255.
    center : (3,) float
        Center of the normalization frame of the input, ``x_n = (x - center) * scale``.
    scale : float
        Scale of that frame, finite and > 0.
    base_mesh_coding : BaseMeshCoding
        How the BASE_MESH section is coded.
    base_mesh_bits : int
        Draco position quantization bits (0 for raw coding), 0–255.
    extra : dict[str, int | float | str | bytes]
        Extensible key/value area. Keys are 1–255 bytes of UTF-8; bools are stored as int.
    """

    codec: CodecKind = CodecKind.NEURAL_FIELD
    subdivisions: int = 0
    pe_frequencies: int = 0
    layers: int = 0
    width: int = 0
    ring_layers: int = 0
    activation: ActivationId = ActivationId.NONE
    weight_bits: int = 0
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0
    base_mesh_coding: BaseMeshCoding = BaseMeshCoding.NONE
    base_mesh_bits: int = 0
    extra: dict[str, ExtraValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "codec", CodecKind(self.codec))
            object.__setattr__(self, "activation", ActivationId(self.activation))
            object.__setattr__(self, "base_mesh_coding", BaseMeshCoding(self.base_mesh_coding))
        except ValueError as e:
            raise ConfigError(f"header: {e}; use a member of nmc.bitstream.ids") from e
        limits = {
            "subdivisions": 0xFF, "pe_frequencies": 0xFF, "layers": 0xFFFF, "width": 0xFFFF,
            "ring_layers": 0xFFFF, "weight_bits": 0xFF, "base_mesh_bits": 0xFF,
        }
        for name, hi in limits.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or not 0 <= v <= hi:
                raise ConfigError(f"header field {name}={v!r} must be an integer in [0, {hi}]")
            object.__setattr__(self, name, int(v))
        c = tuple(float(x) for x in np.asarray(self.center, dtype=np.float64).reshape(-1))
        if len(c) != 3 or not all(math.isfinite(x) for x in c):
            raise ConfigError(f"header center={self.center!r} must be 3 finite numbers")
        object.__setattr__(self, "center", c)
        s = float(self.scale)
        if not (math.isfinite(s) and s > 0):
            raise ConfigError(f"header scale={self.scale!r} must be finite and > 0")
        object.__setattr__(self, "scale", s)
        extra = dict(self.extra)
        for k, v in extra.items():
            kb = k.encode("utf-8") if isinstance(k, str) else b""
            if not 1 <= len(kb) <= MAX_KEY_LENGTH:
                raise ConfigError(f"header extra key {k!r} must be a 1–255 byte string")
            if isinstance(v, bool | np.bool_):
                extra[k] = int(v)
            elif isinstance(v, np.integer):
                extra[k] = int(v)
            elif isinstance(v, np.floating):
                extra[k] = float(v)
            elif not isinstance(v, int | float | str | bytes):
                raise ConfigError(
                    f"header extra[{k!r}] has type {type(v).__name__}; use int, float, str or "
                    "bytes (put anything larger in the METADATA section)"
                )
            if isinstance(extra[k], int) and not -(1 << 63) <= extra[k] < (1 << 63):
                raise ConfigError(f"header extra[{k!r}]={v} does not fit in int64")
        if len(extra) > MAX_KV_ENTRIES:
            raise ConfigError(f"header extra has {len(extra)} entries, at most {MAX_KV_ENTRIES}")
        object.__setattr__(self, "extra", extra)

    @classmethod
    def from_any(cls, header: Header | Mapping[str, Any]) -> Header:
        """Accept a Header or a mapping of its field names (unknown names raise ConfigError)."""
        if isinstance(header, Header):
            return header
        if isinstance(header, Mapping):
            known = {f.name for f in fields(cls)}
            unknown = sorted(set(header) - known)
            if unknown:
                raise ConfigError(
                    f"unknown header fields {unknown}; put extra values under 'extra'"
                )
            return cls(**dict(header))
        raise ConfigError(f"header must be a Header or a mapping, not {type(header).__name__}")

    def to_bytes(self) -> bytes:
        """The header block (docs/format.md, "Header block")."""
        w = ByteWriter()
        w.raw(
            _FIXED.pack(
                int(self.codec), self.subdivisions, self.pe_frequencies, self.layers, self.width,
                self.ring_layers, int(self.activation), self.weight_bits, *self.center,
                self.scale, int(self.base_mesh_coding), self.base_mesh_bits,
            )
        )
        w.varint(len(self.extra))
        for key in sorted(self.extra):
            v = self.extra[key]
            w.blob(key.encode("utf-8"))
            if isinstance(v, int):
                w.u8(ValueType.INT)
                w.svarint(v)
            elif isinstance(v, float):
                w.u8(ValueType.FLOAT)
                w.f64(v)
            elif isinstance(v, str):
                w.u8(ValueType.STR)
                w.blob(v.encode("utf-8"))
            else:
                w.u8(ValueType.BYTES)
                w.blob(bytes(v))
        return w.getvalue()

    @classmethod
    def from_bytes(cls, block: bytes | memoryview, minor: int = FORMAT_VERSION[1]) -> Header:
        """Parse a header block; raise CorruptFileError on any impossible value."""
        r = ByteReader(block, "header block", CorruptFileError)
        vals = _FIXED.unpack(r.raw(_FIXED.size))
        codec, s, q, layers, width, g, act, wbits, cx, cy, cz, scale, bmc, bmb = vals
        try:
            codec = CodecKind(codec)
            act = ActivationId(act)
            bmc = BaseMeshCoding(bmc)
        except ValueError as e:
            raise CorruptFileError(f"header: {e}; the file is corrupt") from e
        need = {BaseMeshCoding.PREDICTIVE: 4, BaseMeshCoding.VALENCE: 6}.get(bmc, 0)
        if minor < need:
            raise CorruptFileError(f"header: base-mesh coding {bmc.name} in a format 1.{minor} "
                                   f"file (it needs 1.{need}); the file is corrupt")
        center = (cx, cy, cz)
        if not all(math.isfinite(x) for x in center) or not (math.isfinite(scale) and scale > 0):
            raise CorruptFileError(
                f"header: normalization center={center}, scale={scale} is not finite/positive"
            )
        n_kv = r.varint(max_value=min(MAX_KV_ENTRIES, r.remaining), name="key/value count")
        extra: dict[str, ExtraValue] = {}
        prev = None
        for _ in range(n_kv):
            kb = r.blob(MAX_KEY_LENGTH, "key")
            try:
                key = kb.decode("utf-8")
            except UnicodeDecodeError as e:
                raise CorruptFileError(f"header: key/value key {kb!r} is not UTF-8") from e
            if not key or (prev is not None and key <= prev):
                raise CorruptFileError(
                    f"header: key/value keys must be non-empty, unique and sorted (got {key!r})"
                )
            prev = key
            t = r.u8()
            if t == ValueType.INT:
                extra[key] = r.svarint(limit=(1 << 63), name=f"value of {key!r}")
            elif t == ValueType.FLOAT:
                extra[key] = r.f64()
            elif t == ValueType.STR:
                raw = r.blob(r.remaining, f"value of {key!r}")
                try:
                    extra[key] = raw.decode("utf-8")
                except UnicodeDecodeError as e:
                    raise CorruptFileError(f"header: value of {key!r} is not UTF-8") from e
            elif t == ValueType.BYTES:
                extra[key] = r.blob(r.remaining, f"value of {key!r}")
            else:
                raise CorruptFileError(f"header: unknown value type {t} for key {key!r}")
        if r.remaining and minor <= FORMAT_VERSION[1]:
            # Trailing header bytes are only legal as fields appended by a newer minor version.
            raise CorruptFileError(f"header block has {r.remaining} unexplained trailing bytes")
        try:
            return cls(
                codec=codec, subdivisions=s, pe_frequencies=q, layers=layers, width=width,
                ring_layers=g, activation=act, weight_bits=wbits, center=center, scale=scale,
                base_mesh_coding=bmc, base_mesh_bits=bmb, extra=extra,
            )
        except ConfigError as e:
            raise CorruptFileError(f"header: {e}") from e


# --- container ---------------------------------------------------------------------------------


def _section_id(v: int) -> SectionId | int:
    """Known ids become SectionId; ids from a newer minor version stay plain ints."""
    try:
        return SectionId(v)
    except ValueError:
        return int(v)


def _section_name(sid: SectionId | int) -> str:
    return sid.name if isinstance(sid, SectionId) else f"SECTION_{int(sid)}"


@dataclass(frozen=True)
class _Identified:
    """The section id (unknown ids stay plain ints) and its name, ``SECTION_<id>`` if unknown."""

    id: SectionId | int

    @property
    def name(self) -> str:
        return _section_name(self.id)


@dataclass(frozen=True)
class SectionInfo(_Identified):
    """Where a section sits in the file (payload not read)."""

    offset: int
    """Byte offset of the payload's first byte."""
    size: int
    """Payload size in bytes."""
    crc32: int
    """Stored CRC32 of the id, size and payload."""


@dataclass(frozen=True)
class Section(_Identified):
    """A section with its verified payload."""

    payload: bytes


@dataclass(frozen=True)
class SectionSize:
    """One row of the byte breakdown: ``payload + framing`` bytes of one part of the file."""

    name: str
    payload: int
    framing: int

    @property
    def total(self) -> int:
        return self.payload + self.framing


@dataclass(frozen=True)
class ContainerInfo:
    """What :func:`read_header` returns: version, header and the section table."""

    version: tuple[int, int]
    header: Header
    header_size: int
    """Size of the header block (without the 18-byte preamble)."""
    sections: tuple[SectionInfo, ...]
    file_size: int

    def section_sizes(self) -> list[SectionSize]:
        """Byte breakdown whose totals add up exactly to ``file_size``.

        The first row, ``"header"``, has the header block as payload and the preamble as framing;
        each section row has its payload and its 10-byte framing.
        """
        rows = [SectionSize("header", self.header_size, PREAMBLE_SIZE)]
        rows += [SectionSize(s.name, s.size, SECTION_FRAMING_SIZE) for s in self.sections]
        return rows


@dataclass(frozen=True)
class Container:
    """A fully read and checksum-verified ``.nmc`` file."""

    info: ContainerInfo
    sections: tuple[Section, ...]
    complete: bool = True
    """False only from :func:`read_container_prefix` of a file that ends before its last
    section does; ``sections`` then holds the complete sections before the cut."""
    truncated: Section | None = None
    """With ``complete`` False: the section whose payload the file ends inside, with the bytes
    that are present (not CRC-checked); None when the file ends at or inside a framing."""

    @property
    def header(self) -> Header:
        return self.info.header

    @property
    def version(self) -> tuple[int, int]:
        return self.info.version

    def section_sizes(self) -> list[SectionSize]:
        """See :meth:`ContainerInfo.section_sizes`."""
        return self.info.section_sizes()

    def has(self, sid: SectionId | int) -> bool:
        return any(s.id == sid for s in self.sections)

    def get(self, sid: SectionId | int, default: bytes | None = None) -> bytes | None:
        """Payload of section ``sid``, or ``default`` when the file has none."""
        for s in self.sections:
            if s.id == sid:
                return s.payload
        return default

    def section(self, sid: SectionId | int) -> bytes:
        """Payload of a section the decoder requires; CorruptFileError when it is missing."""
        p = self.get(sid)
        if p is None:
            raise CorruptFileError(
                f"the file has no {_section_name(sid)} section, which this codec needs"
            )
        return p


def _section_crc(sid: int, size: int, payload: bytes | memoryview) -> int:
    return zlib.crc32(payload, zlib.crc32(struct.pack("<HI", sid, size))) & 0xFFFFFFFF


def file_version(header: Header) -> tuple[int, int]:
    """The lowest format version that describes a file with ``header``: (1, 6) for a VALENCE
    base mesh (new in 1.6), (1, 5) for a wavelet file with an adaptive finest level (key
    ``w.rt``, new in 1.5), (1, 4) for a PREDICTIVE base
    mesh or the FULLRES predictor MULTI (new in 1.4), (1, 3) for CodecKind.FULLRES (its GEOMETRY
    section is new in 1.3), (1, 2) otherwise."""
    if header.base_mesh_coding == BaseMeshCoding.VALENCE:
        return (1, 6)
    if int(header.codec) == _WAVELET and header.extra.get("w.rt") is not None:
        return (1, 5)
    if header.base_mesh_coding == BaseMeshCoding.PREDICTIVE or (
            int(header.codec) == _FULLRES and header.extra.get("r.pred") == _MULTI):
        return (1, 4)
    return (1, 3) if int(header.codec) == _FULLRES else (1, 2)


def write_container(
    header: Header | Mapping[str, Any],
    sections: Iterable[tuple[SectionId | int, bytes]],
) -> bytes:
    """Serialize a header and an ordered list of sections to ``.nmc`` bytes.

    Parameters
    ----------
    header : Header or mapping
        The header; a mapping is passed to ``Header(**mapping)``.
    sections : iterable of (SectionId, bytes)
        Payloads in file order. Ids must be unique and fit in u16; sizes must be < 4 GiB.

    Returns
    -------
    bytes
        The complete file.
    """
    h = Header.from_any(header)
    block = h.to_bytes()
    secs = [(int(sid), bytes(p)) for sid, p in sections]
    if len(secs) > MAX_SECTIONS:
        raise ConfigError(f"{len(secs)} sections given, at most {MAX_SECTIONS}")
    ids = [sid for sid, _ in secs]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"section ids must be unique, got {ids}")
    out = ByteWriter()
    major, minor = file_version(h)
    pre = _PREAMBLE.pack(MAGIC, major, minor, 0, len(block), len(secs), 0)
    crc = zlib.crc32(block, zlib.crc32(pre[:14])) & 0xFFFFFFFF
    out.raw(pre[:14] + struct.pack("<I", crc))
    out.raw(block)
    for sid, payload in secs:
        if not 0 <= sid <= 0xFFFF:
            raise ConfigError(f"section id {sid} does not fit in u16")
        if len(payload) > 0xFFFFFFFF:
            raise ConfigError(f"section {sid} payload of {len(payload)} bytes exceeds 4 GiB")
        out.raw(_FRAMING.pack(sid, len(payload), _section_crc(sid, len(payload), payload)))
        out.raw(payload)
    return out.getvalue()


def _parse(data: bytes | bytearray | memoryview, verify: bool,
           partial: bool = False) -> tuple[ContainerInfo, list, bool, Section | None]:
    mv = memoryview(data).cast("B")
    n = len(mv)
    if n < len(MAGIC):
        if bytes(mv) == MAGIC[:n]:
            raise TruncatedFileError(f"file is only {n} bytes long; an .nmc file has >= 18")
        raise NotAnNMCFileError("not an .nmc file: it does not start with the bytes 'NMC\\0'")
    if bytes(mv[:4]) != MAGIC:
        raise NotAnNMCFileError(
            f"not an .nmc file: it starts with {bytes(mv[:4])!r}, expected b'NMC\\x00'"
        )
    if n < PREAMBLE_SIZE:
        raise TruncatedFileError(f"file is only {n} bytes long; the preamble alone has 18")
    _, major, minor, flags, hsize, nsec, hcrc = _PREAMBLE.unpack(mv[:PREAMBLE_SIZE])
    if major != FORMAT_VERSION[0]:
        raise UnsupportedVersionError(
            f"file has format version {major}.{minor}; this nmc reads {FORMAT_VERSION[0]}.x "
            f"(up to {FORMAT_VERSION[0]}.{FORMAT_VERSION[1]}): "
            + ("upgrade nmc" if major > FORMAT_VERSION[0] else "the file is corrupt")
        )
    if flags and minor <= FORMAT_VERSION[1]:
        raise CorruptFileError(
            f"preamble flags {flags:#06x} are set; format 1.{FORMAT_VERSION[1]} defines none")
    if hsize > MAX_HEADER_SIZE:
        raise CorruptFileError(f"header size {hsize} exceeds the limit of {MAX_HEADER_SIZE}")
    if nsec > MAX_SECTIONS:
        raise CorruptFileError(f"section count {nsec} exceeds the limit of {MAX_SECTIONS}")
    if PREAMBLE_SIZE + hsize > n:
        raise TruncatedFileError(
            f"file ends inside the header: needs {PREAMBLE_SIZE + hsize} bytes, has {n}"
        )
    block = mv[PREAMBLE_SIZE : PREAMBLE_SIZE + hsize]
    crc = zlib.crc32(block, zlib.crc32(mv[:14])) & 0xFFFFFFFF
    if crc != hcrc:
        raise ChecksumError(
            f"header CRC32 mismatch (stored {hcrc:#010x}, computed {crc:#010x}): file is corrupt"
        )
    header = Header.from_bytes(block, minor=minor)
    pos = PREAMBLE_SIZE + hsize
    infos: list[SectionInfo] = []
    payloads: list[memoryview] = []
    seen: set[int] = set()
    for i in range(nsec):
        if partial and pos + SECTION_FRAMING_SIZE > n:  # ends inside (or before) a framing
            info = ContainerInfo((major, minor), header, hsize, tuple(infos), n)
            return info, payloads, False, None
        if pos + SECTION_FRAMING_SIZE > n:
            raise TruncatedFileError(
                f"file ends inside the framing of section {i + 1} of {nsec} (offset {pos})"
            )
        sid, size, scrc = _FRAMING.unpack(mv[pos : pos + SECTION_FRAMING_SIZE])
        pos += SECTION_FRAMING_SIZE
        if partial and size > n - pos:
            if sid in seen:
                raise CorruptFileError(f"section id {sid} occurs twice")
            info = ContainerInfo((major, minor), header, hsize, tuple(infos), n)
            return info, payloads, False, Section(_section_id(sid), bytes(mv[pos:]))
        if size > n - pos:
            raise TruncatedFileError(
                f"section {_section_name(_section_id(sid))} announces {size} bytes but only "
                f"{n - pos} remain: the file is truncated"
            )
        payload = mv[pos : pos + size]
        if verify:
            c = _section_crc(sid, size, payload)
            if c != scrc:
                raise ChecksumError(
                    f"section {_section_name(_section_id(sid))} CRC32 mismatch (stored "
                    f"{scrc:#010x}, computed {c:#010x}): the file is corrupt"
                )
        if sid in seen:
            raise CorruptFileError(f"section id {sid} occurs twice")
        seen.add(sid)
        infos.append(SectionInfo(_section_id(sid), pos, size, scrc))
        payloads.append(payload)
        pos += size
    if pos != n:
        raise CorruptFileError(
            f"{n - pos} trailing bytes after the last section: the file is corrupt"
        )
    info = ContainerInfo((major, minor), header, hsize, tuple(infos), n)
    return info, payloads, True, None


def read_header(data: bytes | bytearray | memoryview) -> ContainerInfo:
    """Read preamble, header and section table without reading or checking section payloads.

    Raises
    ------
    NotAnNMCFileError, UnsupportedVersionError, TruncatedFileError, ChecksumError (header CRC),
    CorruptFileError
    """
    info, _, _, _ = _parse(data, verify=False)
    return info


def read_container(data: bytes | bytearray | memoryview) -> Container:
    """Read a whole ``.nmc`` file and verify the CRC32 of the header and of every section.

    Raises
    ------
    NotAnNMCFileError, UnsupportedVersionError, TruncatedFileError, ChecksumError,
    CorruptFileError
    """
    info, payloads, _, _ = _parse(data, verify=True)
    secs = tuple(Section(s.id, bytes(p)) for s, p in zip(info.sections, payloads, strict=True))
    return Container(info, secs)


def read_container_prefix(data: bytes | bytearray | memoryview) -> Container:
    """Read a ``.nmc`` file that may have been cut short (progressive decoding, §3.5).

    Preamble and header block must be complete and pass their CRC32; every section that is
    wholly present is CRC-checked as in :func:`read_container`. The section the data ends inside
    is returned as :attr:`Container.truncated` (payload prefix, unchecked), the sections after
    it are absent and :attr:`Container.complete` is False. A complete file reads exactly as with
    :func:`read_container`; trailing bytes after the last section are still *corrupt*.
    """
    info, payloads, complete, cut = _parse(data, verify=True, partial=True)
    secs = tuple(Section(s.id, bytes(p)) for s, p in zip(info.sections, payloads, strict=True))
    return Container(info, secs, complete, cut)


# --- small payload helpers ---------------------------------------------------------------------


def metadata_to_bytes(meta: Mapping[str, Any]) -> bytes:
    """METADATA payload: compact UTF-8 JSON with sorted keys (deterministic bytes)."""
    try:
        return json.dumps(meta, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as e:
        raise ConfigError(f"metadata is not JSON-serializable: {e}") from e


def metadata_from_bytes(payload: bytes) -> dict[str, Any]:
    """Parse a METADATA payload; CorruptFileError unless it is a UTF-8 JSON object."""
    try:
        meta = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise CorruptFileError(f"METADATA section is not UTF-8 JSON: {e}") from e
    if not isinstance(meta, dict):
        raise CorruptFileError("METADATA section is JSON but not an object")
    return meta


def pack_raw_mesh(vertices: np.ndarray, faces: np.ndarray, coding: BaseMeshCoding) -> bytes:
    """BASE_MESH payload in the raw layout (docs/format.md §3.1).

    ``u32 V, u32 F, positions[3V], u32 faces[3F]``, little-endian, positions as float32
    (RAW_F32) or float64 (RAW_F64); vertex and face order are kept exactly.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
        Vertex indices in ``[0, V)``.
    coding : BaseMeshCoding
        RAW_F32 or RAW_F64.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces).reshape(-1, 3)
    if coding not in (BaseMeshCoding.RAW_F32, BaseMeshCoding.RAW_F64):
        raise ConfigError(f"pack_raw_mesh needs RAW_F32 or RAW_F64, got {coding!r}")
    if len(v) > MAX_RAW_VERTICES or len(f) > MAX_RAW_FACES:
        raise ConfigError(f"base mesh too large for the raw layout ({len(v)} V, {len(f)} F)")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ConfigError("base mesh faces refer to vertices that do not exist")
    if not np.isfinite(v).all():
        raise ConfigError("base mesh vertices contain NaN or infinity")
    pos = v.astype("<f4" if coding == BaseMeshCoding.RAW_F32 else "<f8")
    if not np.isfinite(pos).all():
        raise ConfigError("base mesh vertices overflow float32; use RAW_F64")
    return struct.pack("<II", len(v), len(f)) + pos.tobytes() + f.astype("<u4").tobytes()


def unpack_raw_mesh(payload: bytes, coding: BaseMeshCoding) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_raw_mesh`; CorruptFileError on any inconsistency.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    """
    if coding not in (BaseMeshCoding.RAW_F32, BaseMeshCoding.RAW_F64):
        raise CorruptFileError(f"base mesh coding {coding!r} is not a raw layout")
    r = ByteReader(payload, "raw base mesh", CorruptFileError)
    nv, nf = r.u32(), r.u32()
    if nv > MAX_RAW_VERTICES or nf > MAX_RAW_FACES:
        raise CorruptFileError(f"raw base mesh: {nv} vertices / {nf} faces exceed the limits")
    vsz = 4 if coding == BaseMeshCoding.RAW_F32 else 8
    if r.remaining != nv * 3 * vsz + nf * 12:
        raise CorruptFileError(
            f"raw base mesh: {nv} vertices and {nf} faces need {8 + nv * 3 * vsz + nf * 12} "
            f"bytes, the section has {8 + r.remaining}"
        )
    v = np.frombuffer(r.view(nv * 3 * vsz), dtype="<f4" if vsz == 4 else "<f8")
    f = np.frombuffer(r.view(nf * 12), dtype="<u4")
    v = v.astype(np.float64).reshape(-1, 3)
    f = f.astype(np.int64).reshape(-1, 3)
    if not np.isfinite(v).all():
        raise CorruptFileError("raw base mesh: vertex coordinates are not finite")
    if f.size and f.max() >= nv:
        raise CorruptFileError("raw base mesh: a face refers to a vertex that does not exist")
    return v, f
