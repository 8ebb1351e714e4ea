"""Tests of nmc.bitstream.container: round trips, byte accounting, frozen ids, every error class,
forward compatibility within a major version, and a golden byte string."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nmc.bitstream import (
    FORMAT_VERSION,
    MAGIC,
    ActivationId,
    BaseMeshCoding,
    CodecKind,
    CoderId,
    Header,
    SectionId,
    ValueType,
    metadata_from_bytes,
    metadata_to_bytes,
    pack_raw_mesh,
    read_container,
    read_header,
    unpack_raw_mesh,
    write_container,
)
from nmc.bitstream.container import (
    PREAMBLE_SIZE,
    SECTION_FRAMING_SIZE,
    read_container_prefix,
)
from nmc.bitstream.primitives import ByteReader, ByteWriter, decode_varints, encode_varints
from nmc.errors import (
    BitstreamError,
    ChecksumError,
    ConfigError,
    CorruptFileError,
    NotAnNMCFileError,
    TruncatedFileError,
    UnsupportedVersionError,
)

HEADER = Header(
    codec=CodecKind.NEURAL_FIELD, subdivisions=2, pe_frequencies=10, layers=20, width=56,
    ring_layers=4, activation=ActivationId.RELU, weight_bits=8, center=(0.125, -2.0, 3.5),
    scale=0.25, base_mesh_coding=BaseMeshCoding.DRACO, base_mesh_bits=12,
    extra={"seed": 7, "lr": 1e-3, "name": "bunny", "blob": b"\x00\x01"},
)
SECTIONS = [
    (SectionId.BASE_MESH, b"draco-bytes"),
    (SectionId.QUANT_PARAMS, b"\x01\x08\x01\x03\x80\x00\x00\x80\x3f"),
    (SectionId.WEIGHTS, bytes(range(40))),
    (SectionId.METADATA, b'{"seed":7}'),
]


def _file() -> bytes:
    return write_container(HEADER, SECTIONS)


def _recrc_header(buf: bytearray) -> bytearray:
    hsize = struct.unpack_from("<I", buf, 8)[0]
    crc = zlib.crc32(bytes(buf[PREAMBLE_SIZE : PREAMBLE_SIZE + hsize]), zlib.crc32(bytes(buf[:14])))
    struct.pack_into("<I", buf, 14, crc)
    return buf


def test_round_trip_and_sizes():
    data = _file()
    c = read_container(data)
    assert c.version == (1, 2) and c.header == HEADER  # the lowest version of this file
    assert [(s.id, s.payload) for s in c.sections] == SECTIONS
    assert c.section(SectionId.WEIGHTS) == bytes(range(40))
    assert c.get(99) is None and c.has(SectionId.METADATA)
    sizes = c.section_sizes()
    assert sum(r.total for r in sizes) == len(data)
    assert [r.name for r in sizes] == ["header", "BASE_MESH", "QUANT_PARAMS", "WEIGHTS", "METADATA"]
    assert sizes[2].payload == len(SECTIONS[1][1]) and sizes[2].framing == 10
    info = read_header(data)
    assert info.section_sizes() == sizes and info.file_size == len(data)
    assert [(s.id, data[s.offset : s.offset + s.size]) for s in info.sections] == SECTIONS


def test_header_from_mapping_and_defaults():
    d = {"codec": 3, "base_mesh_coding": 1, "base_mesh_bits": 11}
    c = read_container(write_container(d, [(SectionId.BASE_MESH, b"x")]))
    assert c.header.codec is CodecKind.DRACO and c.header.base_mesh_coding is BaseMeshCoding.DRACO
    assert c.header.scale == 1.0 and c.header.extra == {}
    with pytest.raises(ConfigError, match="unknown header fields"):
        write_container({"codec": 1, "bogus": 2}, [])
    with pytest.raises(CorruptFileError, match="no WEIGHTS"):
        c.section(SectionId.WEIGHTS)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"codec": 9}, {"subdivisions": 256}, {"layers": -1}, {"width": 2.5}, {"scale": 0.0},
        {"scale": float("nan")}, {"center": (0, 0)}, {"center": (0, 0, float("inf"))},
        {"extra": {"": 1}}, {"extra": {"x": [1, 2]}}, {"extra": {"k" * 300: 1}},
        {"extra": {"big": 2**70}}, {"activation": 77},
    ],
)
def test_bad_header_values_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        Header(**kwargs)


def test_bad_sections_raise_config_error():
    with pytest.raises(ConfigError, match="unique"):
        write_container(HEADER, [(1, b""), (1, b"")])
    with pytest.raises(ConfigError, match="u16"):
        write_container(HEADER, [(70000, b"")])
    with pytest.raises(ConfigError):
        write_container("header", [])


extra_values = st.one_of(
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False),
    st.text(max_size=20),
    st.binary(max_size=20),
    st.booleans(),
)


@settings(max_examples=100, deadline=None)
@given(
    st.dictionaries(st.sampled_from(list(SectionId) + [17, 300, 65535]), st.binary(max_size=300)),
    st.dictionaries(st.text(min_size=1, max_size=12), extra_values, max_size=6),
    st.integers(0, 255),
    st.tuples(*[st.floats(-1e300, 1e300, allow_nan=False)] * 3),
    st.floats(1e-300, 1e300),
)
def test_round_trip_arbitrary(sections, extra, subdiv, center, scale):
    h = Header(subdivisions=subdiv, center=center, scale=scale, extra=extra)
    secs = list(sections.items())
    data = write_container(h, secs)
    c = read_container(data)
    assert c.header == h
    assert [(int(s.id), s.payload) for s in c.sections] == [(int(i), p) for i, p in secs]
    assert sum(r.total for r in c.section_sizes()) == len(data)
    assert write_container(c.header, [(s.id, s.payload) for s in c.sections]) == data


def test_ids_are_frozen():
    """The numeric values are part of the format: this test must never be edited to pass."""
    assert {m.name: int(m) for m in SectionId} == {
        "BASE_MESH": 1, "WEIGHTS": 2, "QUANT_PARAMS": 3, "METADATA": 4, "DISPLACEMENTS": 5,
        "GEOMETRY": 6}
    assert {m.name: int(m) for m in CodecKind} == {"NEURAL_FIELD": 1, "WAVELET": 2, "DRACO": 3,
                                                   "FULLRES": 4}
    assert {m.name: int(m) for m in ActivationId} == {
        "NONE": 0, "RELU": 1, "SILU": 2, "GELU": 3, "SINE": 4, "TANH": 5, "LEAKY_RELU": 6}
    assert {m.name: int(m) for m in BaseMeshCoding} == {
        "NONE": 0, "DRACO": 1, "RAW_F32": 2, "RAW_F64": 3, "PREDICTIVE": 4, "VALENCE": 5}
    assert {m.name: int(m) for m in CoderId} == {"HUFFMAN": 1, "RANGE": 2, "RANGE32": 3}
    assert {m.name: int(m) for m in ValueType} == {"INT": 0, "FLOAT": 1, "STR": 2, "BYTES": 3}
    assert MAGIC == b"NMC\x00" and FORMAT_VERSION == (1, 6)


# Checked field by field against docs/format.md: preamble | fixed header fields | 1 key/value
# entry ("name" = STR "bop") | METADATA (empty) | WEIGHTS (b"+").
GOLDEN_HEX = (
    "4e4d4300" "0102" "0000" "38000000" "0200" "bbe19a98"
    "01020a140038000400" "0108"
    "000000000000c03f" "0000000000000000" "000000000000f03f" "000000000000d03f" "010c"
    "01" "046e616d65" "02" "03626f70"
    "0400" "00000000" "b5e3532a"
    "0200" "01000000" "a71e2f9b" "2b"
)


def test_golden_bytes():
    """Format 1.2 bytes of a fixed file; a change here is a format change (bump the version)."""
    h = Header(
        subdivisions=2, pe_frequencies=10, layers=20, width=56, ring_layers=4,
        activation=ActivationId.RELU, weight_bits=8, center=(0.125, 0.0, 1.0), scale=0.25,
        base_mesh_coding=BaseMeshCoding.DRACO, base_mesh_bits=12, extra={"name": "bop"},
    )
    data = write_container(h, [(SectionId.METADATA, b""), (SectionId.WEIGHTS, b"+")])
    assert data.hex() == GOLDEN_HEX


# --- errors ------------------------------------------------------------------------------------


def test_not_an_nmc_file():
    for bad in (b"PK\x03\x04" + b"\x00" * 30, b"NMC\x01" + _file()[4:], b"x", b"\x89PNG"):
        with pytest.raises(NotAnNMCFileError, match="not an .nmc file"):
            read_container(bad)


def test_unsupported_version():
    buf = bytearray(_file())
    buf[4] = FORMAT_VERSION[0] + 1
    with pytest.raises(UnsupportedVersionError, match="upgrade nmc"):
        read_header(bytes(buf))
    buf[4] = 0
    with pytest.raises(UnsupportedVersionError):
        read_container(bytes(buf))


def test_newer_minor_is_read():
    """A newer minor may append header fields and add section ids; this decoder skips them."""
    base = write_container(HEADER, SECTIONS)
    hsize = struct.unpack_from("<I", base, 8)[0]
    block = base[PREAMBLE_SIZE : PREAMBLE_SIZE + hsize] + b"\x05future"
    new_sec = struct.pack("<HI", 40, 3) + b"abc"
    new_sec = new_sec[:6] + struct.pack("<I", zlib.crc32(b"abc", zlib.crc32(new_sec[:6]))) + b"abc"
    buf = bytearray(base[:PREAMBLE_SIZE] + block + base[PREAMBLE_SIZE + hsize :] + new_sec)
    buf[5] = FORMAT_VERSION[1] + 1
    struct.pack_into("<I", buf, 8, len(block))
    struct.pack_into("<H", buf, 12, len(SECTIONS) + 1)
    c = read_container(bytes(_recrc_header(buf)))
    assert c.header == HEADER and c.version == (1, FORMAT_VERSION[1] + 1)
    assert c.get(40) == b"abc" and c.sections[-1].name == "SECTION_40"
    # The same file claiming the current minor has unexplained bytes: corrupt.
    buf[5] = FORMAT_VERSION[1]
    with pytest.raises(CorruptFileError, match="trailing"):
        read_container(bytes(_recrc_header(buf)))


def test_every_truncation_raises_truncated():
    data = _file()
    for cut in range(len(data)):
        with pytest.raises(TruncatedFileError):
            read_container(data[:cut])
        with pytest.raises(TruncatedFileError):
            read_header(data[:cut])


def test_every_prefix_reads_as_its_complete_sections_and_the_cut_one():
    """read_container_prefix: complete sections as written, the cut section's bytes present."""
    data = _file()
    info = read_header(data)
    start = PREAMBLE_SIZE + info.header_size
    for cut in range(len(data) + 1):
        if cut < start:
            with pytest.raises(TruncatedFileError):
                read_container_prefix(data[:cut])
            continue
        c = read_container_prefix(data[:cut])
        done = [(sid, p) for (sid, p), s in zip(SECTIONS, info.sections, strict=True)
                if s.offset + s.size <= cut]
        assert [(s.id, s.payload) for s in c.sections] == done
        assert c.complete == (cut == len(data)) and c.header == HEADER
        inside = [s for s in info.sections if s.offset <= cut < s.offset + s.size]
        if inside:  # the framing is complete, the payload is not
            assert c.truncated.id == inside[0].id
            assert c.truncated.payload == data[inside[0].offset:cut]
        else:  # at a section boundary or inside a framing
            assert c.truncated is None
    assert read_container_prefix(data).sections == read_container(data).sections


def test_prefix_reading_still_checks_what_is_complete():
    data = _file()
    info = read_header(data)
    w = info.sections[1]
    buf = bytearray(data)
    buf[w.offset] ^= 0x10  # QUANT_PARAMS is complete in the prefix below
    with pytest.raises(ChecksumError, match="QUANT_PARAMS"):
        read_container_prefix(bytes(buf[:info.sections[2].offset + 5]))
    c = read_container_prefix(bytes(buf[:w.offset + 2]))  # now it is the cut section: unchecked
    assert c.truncated.id == SectionId.QUANT_PARAMS and not c.complete
    with pytest.raises(CorruptFileError, match="trailing"):
        read_container_prefix(data + b"\x00")
    c = read_container_prefix(data[:w.offset - SECTION_FRAMING_SIZE + 3])  # inside a framing
    assert not c.complete and c.truncated is None and len(c.sections) == 1


def test_checksum_errors():
    data = _file()
    info = read_header(data)
    w = info.sections[2]
    buf = bytearray(data)
    buf[w.offset + 5] ^= 0x10
    assert read_header(bytes(buf)).sections[2].size == w.size  # payloads are not touched
    with pytest.raises(ChecksumError, match="WEIGHTS"):
        read_container(bytes(buf))
    buf = bytearray(data)
    buf[PREAMBLE_SIZE + 3] ^= 0x01  # header block
    with pytest.raises(ChecksumError, match="header"):
        read_header(bytes(buf))
    buf = bytearray(data)
    buf[w.offset - 10] ^= 0x01  # the section id is covered by the CRC as well
    with pytest.raises(ChecksumError):
        read_container(bytes(buf))


def test_corrupt_values():
    data = _file()
    with pytest.raises(CorruptFileError, match="trailing"):
        read_container(data + b"\x00")
    buf = bytearray(data)
    buf[6] = 1  # flags
    with pytest.raises(CorruptFileError, match="flags"):
        read_container(bytes(buf))
    buf = bytearray(data)
    struct.pack_into("<I", buf, 8, 0xFFFFFFFF)  # header size huge
    with pytest.raises(CorruptFileError, match="header size"):
        read_container(bytes(buf))
    buf = bytearray(data)
    struct.pack_into("<H", buf, 12, 60000)  # section count huge
    with pytest.raises(CorruptFileError, match="section count"):
        read_container(bytes(buf))
    buf = bytearray(data)
    buf[PREAMBLE_SIZE] = 200  # codec kind, CRC fixed up
    with pytest.raises(CorruptFileError, match="CodecKind"):
        read_container(bytes(_recrc_header(buf)))
    buf = bytearray(data)
    struct.pack_into("<d", buf, PREAMBLE_SIZE + 35, -1.0)  # scale
    with pytest.raises(CorruptFileError, match="scale"):
        read_container(bytes(_recrc_header(buf)))
    dup = bytearray(write_container(HEADER, [(1, b"a"), (2, b"b")]))
    off = read_header(bytes(dup)).sections[1].offset - 10
    crc = zlib.crc32(b"b", zlib.crc32(struct.pack("<HI", 1, 1)))
    dup[off : off + 10] = struct.pack("<HII", 1, 1, crc)
    with pytest.raises(CorruptFileError, match="twice"):
        read_container(bytes(dup))


def test_huge_section_length_is_truncation_not_allocation():
    data = bytearray(_file())
    off = read_header(bytes(data)).sections[0].offset - 10
    struct.pack_into("<I", data, off + 2, 0xFFFFFFFF)
    with pytest.raises(TruncatedFileError, match="announces"):
        read_container(bytes(data))


def test_all_errors_are_bitstream_errors():
    for cls in (NotAnNMCFileError, UnsupportedVersionError, TruncatedFileError, ChecksumError,
                CorruptFileError):
        assert issubclass(cls, BitstreamError)


# --- helpers -----------------------------------------------------------------------------------


def test_varints():
    w = ByteWriter()
    vals = [0, 1, 127, 128, 300, 2**32, 2**64 - 1]
    svals = [0, -1, 1, -(2**63), 2**63 - 1]
    for v in vals:
        w.varint(v)
    for v in svals:
        w.svarint(v)
    r = ByteReader(w.getvalue(), "test")
    assert [r.varint() for _ in vals] == vals
    assert [r.svarint() for _ in svals] == svals
    assert r.remaining == 0
    with pytest.raises(CorruptFileError, match="limit"):
        ByteReader(b"\x80\x01", "t").varint(max_value=100)
    with pytest.raises(ConfigError):
        ByteWriter().varint(-1)


def test_metadata():
    meta = {"seed": 3, "config": {"lr": 0.001, "steps": [1, 2]}, "version": "0.1.0"}
    b = metadata_to_bytes(meta)
    assert metadata_from_bytes(b) == meta and b == metadata_to_bytes(dict(reversed(meta.items())))
    for bad in (b"\xff\xfe", b"{", b"[1, 2]"):
        with pytest.raises(CorruptFileError):
            metadata_from_bytes(bad)
    with pytest.raises(ConfigError):
        metadata_to_bytes({"x": float("nan")})


@pytest.mark.parametrize("coding", [BaseMeshCoding.RAW_F32, BaseMeshCoding.RAW_F64])
@pytest.mark.parametrize("nv", [3, 70000])
def test_raw_mesh(coding, nv):
    rng = np.random.default_rng(0)
    v = rng.normal(size=(nv, 3))
    f = rng.integers(0, nv, size=(50, 3))
    p = pack_raw_mesh(v, f, coding)
    v2, f2 = unpack_raw_mesh(p, coding)
    assert np.array_equal(f2, f) and f2.dtype == np.int64
    tol = 0 if coding == BaseMeshCoding.RAW_F64 else 1e-6
    assert np.allclose(v2, v, atol=tol, rtol=tol)
    with pytest.raises(CorruptFileError):
        unpack_raw_mesh(p[:-1], coding)
    with pytest.raises(CorruptFileError):
        unpack_raw_mesh(p, BaseMeshCoding.DRACO)


def test_raw_mesh_errors():
    v = np.zeros((3, 3))
    with pytest.raises(ConfigError, match="do not exist"):
        pack_raw_mesh(v, [[0, 1, 3]], BaseMeshCoding.RAW_F32)
    with pytest.raises(ConfigError, match="NaN"):
        pack_raw_mesh(np.full((3, 3), np.nan), [[0, 1, 2]], BaseMeshCoding.RAW_F32)
    p = bytearray(pack_raw_mesh(v, [[0, 1, 2]], BaseMeshCoding.RAW_F32))
    p[-4:] = struct.pack("<I", 9)
    with pytest.raises(CorruptFileError, match="does not exist"):
        unpack_raw_mesh(bytes(p), BaseMeshCoding.RAW_F32)
    with pytest.raises(CorruptFileError, match="exceed the limits"):
        unpack_raw_mesh(b"\xff\xff\xff\xff\x7f\x00\x00\x00", BaseMeshCoding.RAW_F32)
    with pytest.raises(CorruptFileError, match="need"):
        unpack_raw_mesh(b"\x01\x00\x00\x00\x00\x00\x00\x00", BaseMeshCoding.RAW_F32)


@pytest.mark.parametrize("coding", [BaseMeshCoding.RAW_F32, BaseMeshCoding.RAW_F64])
def test_raw_mesh_layout_is_the_documented_one(coding):
    """docs/format.md §3.1, written out by hand: u32 V, u32 F, positions, u32 indices."""
    v = np.array([[0.5, -1.0, 2.0], [3.0, 4.25, -0.125], [1.0, 0.0, 1.0]])
    f = np.array([[0, 1, 2], [2, 1, 0]])
    fmt = "f" if coding == BaseMeshCoding.RAW_F32 else "d"
    expect = struct.pack("<II", 3, 2) + struct.pack(f"<9{fmt}", *v.ravel()) + struct.pack(
        "<6I", *f.ravel())
    assert pack_raw_mesh(v, f, coding) == expect
    v2, f2 = unpack_raw_mesh(expect, coding)
    assert np.array_equal(v2, v) and np.array_equal(f2, f)


def test_format_doc_lists_every_id():
    """docs/format.md and nmc.bitstream.ids agree on every frozen id."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "format.md").read_text()
    for m in SectionId:
        assert f"| {int(m)} | `{m.name}` |" in doc, m
    for enum in (CodecKind, ActivationId, BaseMeshCoding, CoderId, ValueType):
        for m in enum:
            assert f"{int(m)} = {m.name}" in doc, m


def test_array_varints_match_the_scalar_ones():
    rng = np.random.default_rng(1)
    vals = np.concatenate([[0, 1, 127, 128, 16383, 16384, (1 << 63) - 1],
                           rng.integers(0, 1 << 40, 200), rng.integers(0, 300, 200)])
    w = ByteWriter()
    for v in vals.tolist():
        w.varint(v)
    assert encode_varints(vals) == w.getvalue()
    got, used = decode_varints(w.getvalue())
    assert np.array_equal(got, vals) and used == len(w.getvalue())
    r = ByteReader(w.getvalue() + b"\x05", "test")
    assert np.array_equal(r.varints(len(vals), 1 << 63), vals) and r.u8() == 5
    with pytest.raises(CorruptFileError, match="ends inside"):
        decode_varints(b"\x05\x80")
    with pytest.raises(CorruptFileError, match="longer than 9"):
        decode_varints(b"\xff" * 9 + b"\x01")
    with pytest.raises(CorruptFileError, match="needs 3"):
        decode_varints(b"\x01\x02", 3)
    with pytest.raises(CorruptFileError, match="limit"):
        ByteReader(b"\x01\x7f", "test").varints(2, 100)


def test_predictive_base_mesh_needs_format_1_4():
    """Written as 1.4 (the lowest version that has it), and corrupt in a file of minor <= 3."""
    h = Header(codec=CodecKind.WAVELET, subdivisions=1, base_mesh_coding=BaseMeshCoding.PREDICTIVE,
               base_mesh_bits=9)
    data = bytearray(write_container(h, [(SectionId.BASE_MESH, b"x")]))
    assert read_header(bytes(data)).version == (1, 4)
    assert read_header(write_container(
        Header(codec=CodecKind.WAVELET, base_mesh_coding=BaseMeshCoding.DRACO, base_mesh_bits=10),
        [(SectionId.BASE_MESH, b"x")])).version == (1, 2)
    data[5] = 3
    hsize = struct.unpack_from("<I", data, 8)[0]
    struct.pack_into("<I", data, 14,
                     zlib.crc32(bytes(data[18:18 + hsize]), zlib.crc32(bytes(data[:14]))))
    with pytest.raises(CorruptFileError, match="PREDICTIVE.*1.4"):
        read_header(bytes(data))
