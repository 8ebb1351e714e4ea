"""Bounded decoded meshes: ``max_faces`` at encode (rate control) and at decode (level choice)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import icosphere
from test_cli import run

from nmc.codecs.wavelet import WaveletParams, encode_wavelet
from nmc.decode import decompress
from nmc.errors import ConfigError
from nmc.mesh.core import Mesh
from nmc.mesh.io import load_mesh, save_mesh
from nmc.rate import MAX_FACES_RATIO, CompressConfig, _wavelet_candidates, compress
from nmc.remesh import Remesher
from nmc.wavelet import WaveletConfig


def bumpy(level: int = 3) -> Mesh:
    v, f = icosphere(level)
    r = 1.0 + 0.08 * np.sin(5 * v[:, 0]) * np.cos(4 * v[:, 1]) + 0.04 * np.sin(9 * v[:, 2])
    return Mesh(v * r[:, None] * 4.0 + [1.0, 2.0, -1.0], f)


@pytest.fixture(scope="module")
def mesh() -> Mesh:
    return bumpy(3)  # 642 vertices, 1280 faces


@pytest.fixture(scope="module")
def remesher(mesh) -> Remesher:
    return Remesher(mesh)


def test_default_cap_is_twice_the_input_and_zero_lifts_it():
    assert CompressConfig(size=1000).face_cap(1280) == int(MAX_FACES_RATIO * 1280) == 2560
    assert CompressConfig(size=1000, max_faces=0).face_cap(1280) is None
    assert CompressConfig(size=1000, max_faces=77).face_cap(1280) == 77
    with pytest.raises(ConfigError, match="max_faces"):
        CompressConfig(size=1000, max_faces=-1)


@pytest.mark.parametrize("n_vertices, budget", [(50_000, 8000), (50_000, 32_000),
                                                 (35_000, 16_000), (2000, 4000)])
@pytest.mark.parametrize("ratio", [1.0, 2.0, 0.3])
def test_candidates_stay_within_the_cap(n_vertices, budget, ratio):
    n_faces = 2 * n_vertices
    cap = int(ratio * n_faces)
    free = _wavelet_candidates(n_vertices, budget, n_faces, None)
    capped = _wavelet_candidates(n_vertices, budget, n_faces, cap)
    assert capped and len(set(capped)) == len(capped)
    for v, s in capped:  # a closed mesh keeps 2 faces per vertex: 2 V 4^s faces
        # level s - 1 within the cap; level s refined to it where it exceeds the cap
        assert 2 * v * 4 ** max(0, s - 1) <= cap
    for v in {v for v, _ in capped}:
        # the deepest s of each V: the uncapped search's, or the deepest refinable one
        s_max = max(s for w, s in capped if w == v)
        refinable = max(s for s in range(5) if 2 * v * 4 ** max(0, s - 1) <= cap)
        assert s_max == min(max((t for w, t in free if w == v), default=s_max), refinable)
    assert any(2 * v * 4**s > cap for v, s in free) or set(capped) <= set(free)


@pytest.mark.parametrize("budget", [1500, 3000, 6000])
def test_compressed_file_never_decodes_to_more_than_the_cap(mesh, remesher, budget):
    cap = mesh.n_faces  # tighter than the default: the uncapped search goes beyond it
    enc = compress(mesh, CompressConfig(codec="wavelet", size=budget, search_samples=5000,
                                        max_faces=cap, progress=False), remesher=remesher)
    out = decompress(enc.data)
    assert out.n_faces <= cap and enc.n_bytes <= budget
    rows = enc.candidates
    assert all(r["decoded_faces"] <= cap for r in rows if "error" not in r)
    chosen = next(r for r in rows if r["chosen"])
    assert chosen["decoded_faces"] == out.n_faces
    skipped = [r for r in rows if "max_faces" in r.get("error", "")]
    assert all(r["decoded_faces"] > cap for r in skipped)


def test_without_a_cap_the_search_goes_beyond_it(mesh, remesher):
    # the case above binds: with no cap, some candidate decodes to more than the input's faces
    enc = compress(mesh, CompressConfig(codec="wavelet", size=3000, search_samples=5000,
                                        max_faces=0, progress=False), remesher=remesher)
    assert max(r["decoded_faces"] for r in enc.candidates if "error" not in r) > mesh.n_faces


def test_decode_max_faces_picks_the_finest_level_within(remesher):
    enc = encode_wavelet(remesher, WaveletParams(40, 3, wavelet=WaveletConfig(step=1e-3)))
    f0 = len(remesher.decimation(40)[0].faces)  # the base mesh, from the encoder's side
    counts = [f0 * 4**level for level in range(4)]
    for level, n in enumerate(counts):
        assert decompress(enc.data, level=level).n_faces == n
    for cap in (f0, f0 + 1, 4 * f0 - 1, 4 * f0, 20 * f0, 64 * f0, 10**9):
        want = max(lv for lv, n in enumerate(counts) if n <= cap)
        got = decompress(enc.data, max_faces=cap)
        assert got.n_faces == counts[want] <= cap
        assert np.array_equal(got.vertices, decompress(enc.data, level=want).vertices)
    with pytest.raises(ConfigError, match="level 0"):
        decompress(enc.data, max_faces=f0 - 1)
    with pytest.raises(ConfigError, match="not both"):
        decompress(enc.data, level=1, max_faces=10**6)


def test_cli_max_faces(capsys, tmp_path, mesh):
    src = tmp_path / "m.ply"
    save_mesh(src, mesh)
    f = tmp_path / "m.nmc"
    code, out, err = run(capsys, "compress", src, "-o", f, "--size", "3KB", "--codec",
                         "wavelet", "--max-faces", "1000", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["decoded_faces"] <= 1000
    assert all("decoded_faces" in r for r in d["candidates"])
    ply = tmp_path / "m.ply.out.ply"
    code, _, err = run(capsys, "decompress", f, "-o", ply, "--max-faces", "300")
    base = decompress(f.read_bytes(), level=0).n_faces
    if base <= 300:
        assert code == 0, err
        assert load_mesh(ply).n_faces <= 300
    else:
        assert code == 2 and "max_faces" in err
    code, _, err = run(capsys, "decompress", f, "-o", tmp_path / "x.ply", "--max-faces",
                       "300", "--level", "0")
    assert code == 2 and "--level and --max-faces" in err
    for bad in ("many", "-5"):
        code, _, err = run(capsys, "compress", src, "-o", tmp_path / "y.nmc", "--size", "3KB",
                           "--max-faces", bad)
        assert code == 2 and "--max-faces" in err and bad in err
    code, _, err = run(capsys, "decompress", f, "-o", tmp_path / "z.ply", "--max-faces", "0")
    assert code == 2 and "--max-faces" in err


def _report():
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "report.py"
    if "report" not in sys.modules:
        spec = importlib.util.spec_from_file_location("report", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules["report"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["report"]


def test_report_shows_decoded_faces_where_runs_have_them():
    report = _report()
    schema = __import__("sys").modules["results_schema"]

    def run(codec, budget, faces=None, config=None):
        return schema.Run("toy", codec, budget=budget, bytes=budget - 10,
                          metrics={"d_pm_x1e4": 2.0, "d_norm_deg": 5.0}, decoded_faces=faces,
                          config=config or {})

    nmc = report.Series("toy", "nmc", [run("nmc", 8000, 4000), run("nmc", 16000)], faces=2000)
    drc = report.Series("toy", "qsdrc", [run("qsdrc", 8000, config={"faces": 900})], faces=2000)
    old = report.Series("toy", "ngf", [run("ngf", 8000)], faces=2000)
    table = report.faces_table([nmc, drc, old])
    lines = table.splitlines()
    assert lines[0].startswith("| mesh (faces) | codec | 8 KB | 16 KB")
    assert "| toy (2,000) | nmc | 4,000 (2.0×) |  |" in table
    assert "| qsdrc | 900 (0.5×) |" in table.replace("QS-DRC", "qsdrc")
    assert "ngf" not in table.lower()  # no counts: left out
    assert report.faces_table([old]) == ""
    assert "Decoded faces" in report.build_report([nmc, drc])
