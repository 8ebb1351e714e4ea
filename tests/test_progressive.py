"""Progressive wavelet files (docs/format.md §3.5, §6.5, §8.1): every prefix ending at a level
boundary decodes to that level, truncated files without ``partial`` fail cleanly.

Expectations are independent of the decoder under test: the byte offsets ``B_L`` are computed
here from the spec's formula on the raw bytes, and the level-L mesh of a prefix is computed with
the decoder written from the specification (``tests/golden/spec_decoder.py``) on the *whole*
file with the finer levels' coefficients set to zero.
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, icosphere

from nmc.codecs.wavelet import WaveletParams, encode_wavelet
from nmc.decode import decompress, decompress_partial, level_prefixes
from nmc.errors import ChecksumError, ConfigError, NMCError, TruncatedFileError
from nmc.mesh.core import Mesh
from nmc.remesh import Remesher
from nmc.wavelet import WaveletConfig

GOLDEN = REPO / "tests" / "golden"
sys.path.insert(0, str(GOLDEN))
import spec_decoder  # noqa: E402


def bumpy_sphere() -> Mesh:
    v, f = icosphere(4)
    v = v * (1.0 + 0.06 * np.sin(7 * v[:, :1]) * np.cos(5 * v[:, 1:2]))
    return Mesh(v, f)


@pytest.fixture(scope="module")
def remesher():
    return Remesher(bumpy_sphere())


def _encode(remesher, scheme: str, update: float, frame: str = "normal") -> bytes:
    p = WaveletParams(coarse_vertices=60, subdivisions=3,
                      wavelet=WaveletConfig(step=1e-3, scheme=scheme, update=update, frame=frame))
    return encode_wavelet(remesher, p, decode=False).data


@pytest.fixture(scope="module")
def files(remesher):
    return {(sch, u): _encode(remesher, sch, u) for sch in ("loop", "midpoint")
            for u in (0.0, 0.125)}


def spec_prefix_bytes(data: bytes) -> list[int]:
    """B_L of §3.5 from the raw bytes: sections BASE_MESH then DISPLACEMENTS."""
    (hsize,) = struct.unpack_from("<I", data, 8)
    s = data[18 + 1]  # header byte 1: subdivisions
    pos = 18 + hsize
    sid, size, _ = struct.unpack_from("<HII", data, pos)
    assert sid == 1
    pos += 10 + size
    sid, _, _ = struct.unpack_from("<HII", data, pos)
    assert sid == 5
    pos += 10 + 8 * (s + 1)
    out = []
    for lev in range(s + 1):
        pos += struct.unpack_from("<I", data, 18 + hsize + 10 + size + 10 + 8 * lev)[0]
        out.append(pos)
    return out


def spec_zeroed(data: bytes, level: int, keep: int | None = None):
    """The level-``level`` (vertices, faces) of the whole file with the coefficients of the
    levels after ``keep`` (default ``level``) zeroed, by the decoder written from the spec."""
    _, h, sec, _ = spec_decoder.parse_file(data)
    v, f = spec_decoder.base_mesh(sec[1], h["bmc"])
    loop = h["extra"].get("w.sub", 0) == 1
    p, faces, sizes, parents = spec_decoder.subdivide(v, f, h["s"], loop)
    q, top = spec_decoder.wavelet_coefficients(h, sec[5], sizes)
    assert top == h["s"]
    q[sizes[level if keep is None else keep]:] = 0
    d = spec_decoder.wavelet(h, q, p, faces, sizes, parents)
    n = sizes[level]
    faces_l = spec_decoder.subdivide(v, f, level, loop)[1]
    return (p[:n] + d[:n]) / h["scale"] + np.array(h["center"]), faces_l


@pytest.mark.parametrize("key", [("loop", 0.125), ("midpoint", 0.0)])
def test_prefix_at_each_level_boundary_decodes_to_the_zeroed_full_file(files, key):
    data = files[key]
    pre = level_prefixes(data)
    assert pre == spec_prefix_bytes(data)
    assert pre[-1] == len(data) and pre == sorted(pre)
    diag = np.ptp(decompress(data).vertices, axis=0).max()
    for lev, n in enumerate(pre):
        r = decompress_partial(data[:n])
        assert (r.level, r.levels, r.complete) == (lev, 3, n == len(data))
        v, f = spec_zeroed(data, lev)
        np.testing.assert_array_equal(r.mesh.faces, f)
        np.testing.assert_allclose(r.mesh.vertices, v, rtol=0, atol=1e-9 * diag)
        assert np.array_equal(decompress(data[:n], partial=True).vertices, r.mesh.vertices)


def test_without_update_a_prefix_equals_the_whole_files_level(files):
    """§6.5: with w.u = 0 the finer details do not touch coarser vertices."""
    for sch in ("loop", "midpoint"):
        data = files[(sch, 0.0)]
        for lev, n in enumerate(level_prefixes(data)):
            full = decompress(data, level=lev)
            part = decompress(data[:n], partial=True)
            assert np.array_equal(part.vertices, full.vertices)
            assert np.array_equal(part.faces, full.faces)


def test_with_update_a_prefix_differs_from_the_whole_files_level_but_stays_close(files):
    data = files[("loop", 0.125)]
    diag = np.ptp(decompress(data).vertices, axis=0).max()
    pre = level_prefixes(data)
    gaps = []
    for lev in range(3):
        full = decompress(data, level=lev)
        part = decompress(data[:pre[lev]], partial=True)
        assert np.array_equal(part.faces, full.faces)
        gaps.append(np.abs(part.vertices - full.vertices).max())
    # the coarse vertices of the whole file carry the finer details' updates (a level whose
    # finer levels quantize to zero gets none)
    assert gaps[0] > 0 and max(gaps) < 0.02 * diag, gaps


def test_every_cut_decodes_the_last_complete_level_or_fails_cleanly(files):
    data = files[("midpoint", 0.125)]
    pre = level_prefixes(data)
    rng = np.random.default_rng(0)
    cuts = sorted(set(rng.integers(0, len(data), 40).tolist()) | {n - 1 for n in pre}
                  | {n + 1 for n in pre[:-1]} | {0, 17, pre[0] - 1})
    for cut in cuts:
        want = max([lev for lev, n in enumerate(pre) if n <= cut], default=-1)
        with pytest.raises(TruncatedFileError):  # without partial: always a clean error
            decompress(data[:cut])
        if want < 0:
            with pytest.raises(TruncatedFileError):
                decompress(data[:cut], partial=True)
        else:
            assert decompress_partial(data[:cut]).level == want


def test_one_byte_short_fails_cleanly_and_names_the_option(files):
    data = files[("loop", 0.0)]
    with pytest.raises(TruncatedFileError, match="truncated.*partial"):
        decompress(data[:-1])
    assert decompress_partial(data[:-1]).level == 2


def test_levels_and_a_longer_prefix(files):
    data = files[("loop", 0.0)]
    pre = level_prefixes(data)
    r = decompress_partial(data[:pre[2]], level=1)
    assert r.level == 1 and len(r.mesh.vertices) == len(decompress(data, level=1).vertices)
    assert decompress_partial(data[:pre[0]], level=3).level == 0
    with pytest.raises(ConfigError, match="level"):
        decompress_partial(data[:pre[0]], level=4)
    whole = decompress_partial(data)
    assert whole.complete and np.array_equal(whole.mesh.vertices, decompress(data).vertices)
    assert level_prefixes(data[:pre[0]]) == pre  # a viewer reads the table from a prefix


def test_a_corrupt_segment_inside_the_prefix_is_a_checksum_error(files):
    data = files[("midpoint", 0.0)]
    pre = level_prefixes(data)
    bad = bytearray(data[:pre[1]])
    bad[pre[0] + 3] ^= 0x40  # inside segment 1
    with pytest.raises(ChecksumError, match="level 1"):
        decompress(bytes(bad), partial=True)
    table = bytearray(data[:pre[1]])
    table[pre[0] - 1] ^= 0x01  # last byte of segment 0
    with pytest.raises(ChecksumError, match="level 0"):
        decompress(bytes(table), partial=True)


def test_files_without_partial_levels_refuse_a_prefix_clearly():
    for name in ("neural_1_2.nmc", "draco_1_2.nmc"):
        data = (GOLDEN / name).read_bytes()
        with pytest.raises(TruncatedFileError, match="no partial levels"):
            decompress(data[:-1], partial=True)
        assert decompress(data, partial=True).n_faces == decompress(data).n_faces
    old = (GOLDEN / "wavelet_loop_1_1.nmc").read_bytes()
    with pytest.raises(TruncatedFileError, match="no\\s+partial levels"):
        decompress(old[:-1], partial=True)
    with pytest.raises(ConfigError, match="format 1.2"):
        level_prefixes(old)


def test_displacements_payload_is_the_table_and_crc_checked_segments(files):
    """§3.5 byte layout: 8 bytes per level, then the segments; an all-zero level is its context
    header and the 4-byte empty rANS stream ``00 00 80 00``."""
    from nmc.bitstream.container import read_container
    from nmc.bitstream.ids import SectionId

    for data in files.values():
        payload = read_container(data).section(SectionId.DISPLACEMENTS)
        table = [struct.unpack_from("<II", payload, 8 * lev) for lev in range(4)]
        assert 32 + sum(size for size, _ in table) == len(payload)
        pos = 32
        for size, crc in table:
            assert zlib.crc32(payload[pos:pos + size]) == crc
            pos += size
            seg = payload[pos - size:pos]
            if seg[0] & 1:  # frame normal: one context per level
                assert seg == b"\x01" + bytes(6) + b"\x00\x00\x80\x00"


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "nmc", *args], env=env, capture_output=True,
                          text=True, timeout=600, check=False)


def test_cli_partial(files, tmp_path: Path):
    data = files[("loop", 0.125)]
    pre = level_prefixes(data)
    cut = tmp_path / "cut.nmc"
    cut.write_bytes(data[:pre[1] + 7])
    out = tmp_path / "out.obj"
    r = _cli("decompress", str(cut), "-o", str(out), "--partial")
    assert r.returncode == 0, r.stderr
    assert "decoded level 1 of 0..3" in r.stderr
    n_faces = sum(1 for line in out.read_text().splitlines() if line.startswith("f "))
    assert n_faces == decompress(data[:pre[1]], partial=True).n_faces
    r = _cli("decompress", str(cut), "-o", str(tmp_path / "x.obj"))
    assert r.returncode != 0 and "truncated" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    neural = tmp_path / "neural.nmc"
    neural.write_bytes((GOLDEN / "neural_1_2.nmc").read_bytes()[:-3])
    r = _cli("decompress", str(neural), "-o", str(tmp_path / "n.obj"), "--partial")
    assert r.returncode != 0 and "no partial levels" in r.stderr and "Traceback" not in r.stderr


def test_errors_are_nmc_errors(files):
    data = files[("loop", 0.125)]
    for cut in (3, 10, 18, 40):
        with pytest.raises(NMCError):
            decompress(data[:cut], partial=True)
    with pytest.raises(NMCError, match="trailing"):
        decompress(data + b"\0", partial=True)


def test_fill_decodes_a_prefix_at_a_finer_level_with_zero_details(files):
    data = files[("loop", 0.125)]
    pre = level_prefixes(data)
    diag = np.ptp(decompress(data).vertices, axis=0).max()
    r = decompress_partial(data[:pre[1]], fill=True)
    assert (r.level, r.coded_level) == (3, 1)
    v, f = spec_zeroed(data, 3, keep=1)  # level 3 of the whole file with levels 2, 3 zeroed
    np.testing.assert_array_equal(r.mesh.faces, f)
    np.testing.assert_allclose(r.mesh.vertices, v, rtol=0, atol=1e-9 * diag)
    coarse = decompress(data[:pre[1]], partial=True).vertices  # the first vertices are level 1's
    assert np.abs(r.mesh.vertices[:len(coarse)] - coarse).max() <= 1e-9 * diag
    assert decompress_partial(data[:pre[1]], level=2, fill=True).level == 2
