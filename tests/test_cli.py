"""The command line end to end, on small procedural meshes written to a temporary folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import icosphere

from nmc.cli import main
from nmc.mesh.core import Mesh
from nmc.mesh.io import load_mesh, save_mesh


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    v, f = icosphere(3)
    v = v * (1 + 0.08 * np.sin(5 * v[:, :1]) * np.cos(3 * v[:, 1:2]))
    path = tmp_path_factory.mktemp("cli") / "bumpy.ply"
    save_mesh(path, Mesh(v * 3.0, f))
    return path


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_compress_info_decompress_eval(capsys, tmp_path, mesh_file):
    nmc_path = tmp_path / "out.nmc"
    code, out, err = run(capsys, "compress", mesh_file, "-o", nmc_path, "--size", "2KB",
                         "--codec", "wavelet", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["bytes"] == nmc_path.stat().st_size <= 2000
    code, out, _ = run(capsys, "info", nmc_path, "--json")
    assert code == 0
    i = json.loads(out)
    assert sum(i["parts"].values()) == i["file_bytes"] == nmc_path.stat().st_size
    code, out, _ = run(capsys, "info", nmc_path)
    assert "base mesh" in out and "sum" in out
    ply = tmp_path / "out.ply"
    code, _, err = run(capsys, "decompress", nmc_path, "-o", ply)
    assert code == 0, err
    rec = load_mesh(ply)
    assert rec.n_faces > 0
    code, out, _ = run(capsys, "eval", mesh_file, ply, "--samples", "5000", "--json")
    assert code == 0
    assert set(json.loads(out)) == {"d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4"}
    lod = tmp_path / "lod0.ply"
    code, _, _ = run(capsys, "decompress", nmc_path, "-o", lod, "--level", "0")
    assert code == 0
    assert load_mesh(lod).n_faces < rec.n_faces


def test_refuses_to_overwrite(capsys, tmp_path, mesh_file):
    out = tmp_path / "x.nmc"
    out.write_bytes(b"precious")
    code, _, err = run(capsys, "compress", mesh_file, "-o", out, "--size", "2KB", "--codec",
                       "wavelet")
    assert code == 2 and "--force" in err
    assert out.read_bytes() == b"precious"
    code, _, err = run(capsys, "compress", mesh_file, "-o", mesh_file, "--size", "2KB",
                       "--force")
    assert code == 2 and "input" in err


def test_bad_inputs_are_one_line_errors(capsys, tmp_path, mesh_file):
    junk = tmp_path / "junk.nmc"
    junk.write_bytes(b"hello world, not an nmc file")
    code, _, err = run(capsys, "decompress", junk, "-o", tmp_path / "j.ply")
    assert code == 2 and err.startswith("nmc: error:") and err.count("\n") == 1
    code, _, err = run(capsys, "info", tmp_path / "missing.nmc")
    assert code == 2 and "does not exist" in err
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    code, _, err = run(capsys, "compress", empty, "-o", tmp_path / "e.nmc", "--size", "8KB")
    assert code == 2 and err.startswith("nmc: error:")
    code, _, err = run(capsys, "compress", mesh_file, "-o", tmp_path / "n.nmc")
    assert code == 2 and "--size" in err
    assert not (tmp_path / "n.nmc").exists()


def test_baseline_and_remesh(capsys, tmp_path, mesh_file):
    drc = tmp_path / "b.drc"
    code, out, err = run(capsys, "baseline", "qsdrc", mesh_file, "--size", "3KB", "-o", drc,
                         "--samples", "5000", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert {"bytes", "faces", "bits", "d_pm_x1e4", "d_norm_deg"} <= set(d)
    assert d["bytes"] == drc.stat().st_size <= 3000
    gt = tmp_path / "gt.ply"
    coarse = tmp_path / "coarse.ply"
    code, _, err = run(capsys, "remesh", mesh_file, "--coarse-vertices", "100",
                       "--subdivisions", "2", "-o", gt, "--coarse-out", coarse)
    assert code == 0, err
    assert load_mesh(gt).n_faces == 16 * load_mesh(coarse).n_faces


def test_compress_batch_resumes_and_reports_failures(capsys, tmp_path, mesh_file):
    src = tmp_path / "in"
    src.mkdir()
    (src / "a.ply").write_bytes(mesh_file.read_bytes())
    (src / "bad.obj").write_text("")
    out = tmp_path / "out"
    code, text, _ = run(capsys, "compress-batch", src, "-o", out, "--size", "2KB", "--codec",
                        "wavelet")
    assert code == 1
    assert "a.ply" in text and "bad.obj" in text and "failed" in text
    first = (out / "a.nmc").read_bytes()
    code, text, _ = run(capsys, "compress-batch", src, "-o", out, "--size", "2KB", "--codec",
                        "wavelet", "--json")
    rows = {r["input"].rsplit("/", 1)[-1]: r for r in json.loads(text)}
    assert rows["a.ply"]["status"] == "skipped" and rows["bad.obj"]["status"] == "failed"
    assert (out / "a.nmc").read_bytes() == first


def test_bad_thread_count_is_a_clear_error(capsys, tmp_path, mesh_file):
    code, _, err = run(capsys, "compress", mesh_file, "-o", tmp_path / "t.nmc", "--size", "2KB",
                       "--codec", "neural", "--threads", "0")
    assert code == 2
    assert "--threads must be at least 1" in err
    assert not (tmp_path / "t.nmc").exists()


def test_internal_errors_are_one_line_unless_verbose(capsys, tmp_path, mesh_file, monkeypatch):
    import nmc.rate

    def boom(mesh, cfg):
        raise ValueError("synthetic")

    monkeypatch.setattr(nmc.rate, "compress", boom)
    out = tmp_path / "new" / "x.nmc"
    code, _, err = run(capsys, "compress", mesh_file, "-o", out, "--size", "2KB")
    assert code == 1 and err == ("nmc: internal error: ValueError: synthetic (rerun with -v "
                                 "for the traceback)\n")
    assert not (tmp_path / "new").exists()  # the folder it made is gone
    code, _, err = run(capsys, "-v", "compress", mesh_file, "-o", out, "--size", "2KB")
    assert code == 1 and "Traceback" in err and "boom" in err


def test_exclusive_name_without_hard_links(tmp_path, monkeypatch):
    import errno
    import os

    from nmc.cli_files import link_exclusive

    def no_links(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_links)
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_bytes(b"first")
    link_exclusive(a, b)
    assert b.read_bytes() == b"first" and not a.exists()
    a.write_bytes(b"second")
    with pytest.raises(FileExistsError):
        link_exclusive(a, b)
    assert b.read_bytes() == b"first"


def test_library_warnings_do_not_reach_stderr(capsys, tmp_path, monkeypatch):
    import warnings

    import nmc.decode
    from nmc.errors import CorruptFileError

    def noisy(data, *a, **kw):
        warnings.warn("overflow encountered in cast", RuntimeWarning, stacklevel=1)
        raise CorruptFileError("the decoded vertices are not finite")

    monkeypatch.setattr(nmc.decode, "decompress", noisy)
    src = tmp_path / "x.nmc"
    src.write_bytes(b"NMC\x00")
    code, _, err = run(capsys, "decompress", src, "-o", tmp_path / "x.ply")
    assert code == 2 and err == f"nmc: error: {src}: the decoded vertices are not finite\n"
    code, _, err = run(capsys, "-v", "decompress", src, "-o", tmp_path / "x.ply")
    lines = err.splitlines()
    assert len(lines) == 2 and "RuntimeWarning: overflow" in lines[0]


_IMPORTS = """
import runpy, sys
sys.argv = ["nmc", *sys.argv[1:]]
try:
    runpy.run_module("nmc", run_name="__main__")
except SystemExit as e:
    assert not e.code, e.code
print(" ".join(sorted(sys.modules)))
"""


def test_wavelet_decompress_and_info_load_only_what_they_use(tmp_path, mesh_file):
    """A wavelet decode to PLY imports no torch, no scipy, no numba (a small file decodes on
    the numpy kernels), no progress bars, no other mesh format."""
    import os
    import subprocess
    import sys

    from conftest import REPO

    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    f = tmp_path / "w.nmc"
    f.write_bytes(encode_wavelet(Remesher(load_mesh(mesh_file)), WaveletParams(
        60, 2, wavelet=WaveletConfig(step=1e-3, scheme="loop"))).data)
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "OMP_NUM_THREADS": "1"}
    banned = ("torch", "scipy", "numba", "tqdm", "trimesh", "nmc.progress",
              "nmc.mesh.io.obj", "nmc.mesh.io.gltf", "nmc.mesh.io.stl", "nmc.rate")
    for argv in (["decompress", f, "-o", tmp_path / "w.ply"], ["info", f]):
        proc = subprocess.run([sys.executable, "-c", _IMPORTS, *map(str, argv)], env=env,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        mods = proc.stdout.strip().splitlines()[-1].split()
        loaded = sorted(m for m in mods if m in banned
                        or any(m.startswith(b + ".") for b in banned))
        assert loaded == [], (argv[0], loaded)
    from nmc.decode import decompress

    assert load_mesh(tmp_path / "w.ply").n_faces == decompress(f.read_bytes()).n_faces


def test_format_table_matches_the_registered_formats():
    from nmc.mesh.io import BUILTIN_FORMATS, READ_FORMATS
    from nmc.mesh.io._common import FORMATS

    assert READ_FORMATS  # loads every built-in format
    assert {k: FORMATS[k].extensions for k in BUILTIN_FORMATS} == BUILTIN_FORMATS
