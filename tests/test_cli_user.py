"""The command line as a new user meets it, through ``python -m nmc`` in a subprocess.

Small procedural meshes written here; every run of a real compression is the wavelet coder or
Draco on a 2,562-vertex sphere (seconds).
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, icosphere

from nmc.mesh.core import Mesh
from nmc.mesh.io import load_mesh, save_mesh

ENV = dict(os.environ, PYTHONPATH=str(REPO / "src"), OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
WAVELET = ("--codec", "wavelet", "--size", "4KB")


def nmc(*args, cwd: Path, stdin: bytes | None = None, umask: int = 0o022):
    """``python -m nmc ARGS`` in ``cwd``; returns (exit status, stdout bytes, stderr text)."""
    p = subprocess.run([sys.executable, "-m", "nmc", *map(str, args)], cwd=cwd, input=stdin,
                       capture_output=True, env=ENV, timeout=600, umask=umask)
    return p.returncode, p.stdout, p.stderr.decode()


def one_line_error(code: int, err: str, *words: str) -> None:
    """Exit status 2 and one error line (log lines may come before it) holding ``words``."""
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert err.endswith("\n") and lines[-1].startswith("nmc"), err
    assert sum("error" in line for line in lines) == 1, err
    for w in words:
        assert w in lines[-1], (w, err)


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder with ``s.ply`` (bumpy sphere), ``tri.obj`` and ``s.nmc`` (wavelet, 4 KB)."""
    d = tmp_path_factory.mktemp("user")
    v, f = icosphere(3)
    v = v * (1 + 0.08 * np.sin(5 * v[:, :1]) * np.cos(3 * v[:, 1:2]))
    save_mesh(d / "s.ply", Mesh(v, f))
    save_mesh(d / "tri.obj", Mesh(*icosphere(1)))
    code, _, err = nmc("compress", "s.ply", "-o", "s.nmc", *WAVELET, cwd=d)
    assert code == 0, err
    return d


# --- 1. outputs that cannot be written ----------------------------------------------------------


@pytest.mark.parametrize("output,force", [("/proc/x.nmc", False), ("tri.obj/x.nmc", False),
                                          ("folder", True)])
def test_unwritable_output_is_a_one_line_error(work, tmp_path, output, force):
    for name in ("s.ply", "tri.obj"):
        (tmp_path / name).write_bytes((work / name).read_bytes())
    (tmp_path / "folder").mkdir()
    before = listing(tmp_path)
    code, _, err = nmc("compress", "s.ply", "-o", output, *WAVELET, *(["--force"] * force),
                       cwd=tmp_path)
    one_line_error(code, err, output)
    assert listing(tmp_path) == before  # no temporary file, no folder


@pytest.mark.parametrize("value", ["0", "-10"])
def test_render_size_zero_or_negative(work, tmp_path, value):
    for option in ("--pixels", "--size"):
        code, _, err = nmc("render", work / "tri.obj", "-o", "r.png", option, value,
                           cwd=tmp_path)
        one_line_error(code, err, option)
    assert listing(tmp_path) == []


# --- 2. batch reruns with other settings --------------------------------------------------------


def test_batch_rerun_with_other_settings_redoes_files(work, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "s.ply").write_bytes((work / "s.ply").read_bytes())
    code, out, err = nmc("compress-batch", "in", "-o", "out", "--size", "8KB", "--codec",
                         "draco", "--json", cwd=tmp_path)
    assert code == 0, err
    assert json.loads(out)[0]["codec"] == "draco"
    code, out, err = nmc("compress-batch", "in", "-o", "out", "--size", "16KB", "--codec",
                         "wavelet", "--base-coding", "raw", "--max-faces", "none", "--json",
                         cwd=tmp_path)  # uncapped: the small mesh fills 16 KB
    assert code == 0, err
    row = json.loads(out)[0]
    assert row["status"] == "ok" and row["codec"] == "wavelet"
    assert "settings changed" in row["redone"] and "16000" in row["redone"]
    assert 8000 < (tmp_path / "out" / "s.nmc").stat().st_size <= 16000
    code, out, _ = nmc("info", "out/s.nmc", "--json", cwd=tmp_path)
    assert json.loads(out)["base_mesh_coding"].startswith("raw")  # --base-coding got through
    code, out, err = nmc("compress-batch", "in", "-o", "out", "--size", "16KB", "--codec",
                         "wavelet", "--base-coding", "raw", "--max-faces", "none", "--json",
                         cwd=tmp_path)  # uncapped: the small mesh fills 16 KB
    assert json.loads(out)[0]["status"] == "skipped", err


# --- 3. two commands writing one output ---------------------------------------------------------


def test_two_commands_writing_one_output(work, tmp_path):
    (tmp_path / "s.ply").write_bytes((work / "s.ply").read_bytes())
    argv = [sys.executable, "-m", "nmc", "compress", "s.ply", "-o", "x.nmc", *WAVELET]
    procs = [subprocess.Popen(argv + extra, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE)
             for extra in ([], ["--size", "3KB"])]
    results = [(p.wait(timeout=600), p.stdout.read().decode(), p.stderr.read().decode())
               for p in procs]
    codes = sorted(r[0] for r in results)
    assert codes == [0, 2], results
    winner = next(r for r in results if r[0] == 0)
    loser = next(r for r in results if r[0] == 2)
    assert "wrote" in winner[1] and "wrote" not in loser[1]
    one_line_error(2, loser[2], "x.nmc")
    reported = int(winner[1].split("(", 1)[1].split(" bytes", 1)[0])
    assert (tmp_path / "x.nmc").stat().st_size == reported  # the winner's file stayed
    assert listing(tmp_path) == ["s.ply", "x.nmc"]


# --- 4. progress and verbosity ------------------------------------------------------------------


def test_redirected_stderr_has_no_carriage_returns(work, tmp_path):
    log = tmp_path / "log"
    with log.open("wb") as fh:
        p = subprocess.run([sys.executable, "-m", "nmc", "compress", work / "s.ply", "-o",
                            tmp_path / "x.nmc", *WAVELET], env=ENV, stdout=subprocess.PIPE,
                           stderr=fh, timeout=600)
    assert p.returncode == 0
    text = log.read_bytes()
    assert b"\r" not in text
    assert b"SSP decimation" in text  # one line for the stage instead of a bar


def test_quiet_prints_nothing(work, tmp_path):
    code, out, err = nmc("compress", work / "s.ply", "-o", "x.nmc", *WAVELET, "-q",
                         cwd=tmp_path)
    assert code == 0 and out == b"" and err == ""
    code, out, err = nmc("-q", "decompress", "x.nmc", "-o", "x.ply", cwd=tmp_path)
    assert code == 0 and out == b"" and err == ""
    code, out, err = nmc("compress", "nothing.ply", "-o", "y.nmc", *WAVELET, "-q",
                         cwd=tmp_path)
    one_line_error(code, err, "nothing.ply")


# --- 5. standard input and output; eval of .nmc; info checks ------------------------------------


def test_stdin_and_stdout(work, tmp_path):
    code, data, err = nmc("compress", "-", "--input-format", "ply", "-o", "-", *WAVELET,
                          cwd=tmp_path, stdin=(work / "s.ply").read_bytes())
    assert code == 0, err
    assert data == (work / "s.nmc").read_bytes()  # the encoder is deterministic
    assert "wrote standard output" in err
    code, ply, err = nmc("decompress", "-", "-o", "-", "--format", "ply", cwd=tmp_path,
                         stdin=data)
    assert code == 0, err
    (tmp_path / "r.ply").write_bytes(ply)
    code, _, err = nmc("decompress", work / "s.nmc", "-o", "f.ply", cwd=tmp_path)
    a, b = load_mesh(tmp_path / "r.ply"), load_mesh(tmp_path / "f.ply")
    assert np.array_equal(a.faces, b.faces) and np.array_equal(a.vertices, b.vertices)
    (tmp_path / "f.ply").unlink()
    code, _, err = nmc("compress", "-", "-o", "x.nmc", *WAVELET, cwd=tmp_path, stdin=b"")
    one_line_error(code, err, "--input-format")
    code, _, err = nmc("decompress", work / "s.nmc", "-o", "-", cwd=tmp_path)
    one_line_error(code, err, "--format")
    assert listing(tmp_path) == ["r.ply"]


def test_eval_decodes_an_nmc_file(work, tmp_path):
    code, out, err = nmc("eval", work / "s.ply", work / "s.nmc", "--samples", "5000", "--json",
                         cwd=tmp_path)
    assert code == 0, err
    d = json.loads(out)
    assert 0 < d["d_pm_x1e4"] < 50 and 0 < d["d_norm_deg"] < 20  # a 4 KB file of a unit sphere


def test_info_verifies_section_checksums(work, tmp_path):
    data = bytearray((work / "s.nmc").read_bytes())
    data[-5] ^= 0x10  # inside the last section's payload: the header stays valid
    (tmp_path / "bad.nmc").write_bytes(bytes(data))
    code, _, err = nmc("info", "bad.nmc", cwd=tmp_path)
    one_line_error(code, err, "bad.nmc", "CRC")


# --- 6. messages, modes, folders ----------------------------------------------------------------


def test_messages_use_option_names_and_name_files(work, tmp_path):
    code, _, err = nmc("compress", work / "s.ply", "-o", "t.nmc", "--size", "4KB", "--codec",
                       "neural", "--threads", "0", cwd=tmp_path)
    one_line_error(code, err, "--threads must be at least 1")
    code, _, err = nmc("compress", work / "s.ply", "-o", "t.nmc", "--size", "4KB", "--codec",
                       "neural", "--weight-bits", "12", cwd=tmp_path)
    one_line_error(code, err, "--weight-bits")
    assert "weight_bits" not in err
    code, _, err = nmc("remesh", work / "tri.obj", "--coarse-vertices", "2", "--subdivisions",
                       "1", "-o", "r.ply", cwd=tmp_path)
    one_line_error(code, err, "--coarse-vertices")
    assert "target_vertices" not in err
    (tmp_path / "x.nmc").write_bytes(b"definitely not an nmc file")
    for cmd in (["info", "x.nmc"], ["decompress", "x.nmc", "-o", "x.ply"]):
        code, _, err = nmc(*cmd, cwd=tmp_path)
        one_line_error(code, err, "x.nmc: not an .nmc file")
    assert listing(tmp_path) == ["x.nmc"]


def test_remesh_prints_no_unexplained_numbers(work, tmp_path):
    code, out, err = nmc("remesh", work / "s.ply", "--coarse-vertices", "200", "--subdivisions",
                         "1", "-o", "gt.ply", cwd=tmp_path)
    assert code == 0, err
    assert b"worst clamp" not in out and "worst clamp" not in err
    assert load_mesh(tmp_path / "gt.ply").n_faces == 4 * (2 * 200 - 4)  # closed genus 0


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_outputs_follow_the_umask(work, tmp_path, umask):
    code, _, err = nmc("decompress", work / "s.nmc", "-o", "x.ply", cwd=tmp_path, umask=umask)
    assert code == 0, err
    code, _, err = nmc("example", "-o", "e.obj", "--resolution", "small", cwd=tmp_path,
                       umask=umask)
    assert code == 0, err
    code, _, err = nmc("compress", work / "s.ply", "-o", "x.nmc", *WAVELET, cwd=tmp_path,
                       umask=umask)
    assert code == 0, err
    for name in ("x.ply", "e.obj", "x.nmc"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask, name


def test_failed_command_removes_the_folders_it_made(work, tmp_path):
    (tmp_path / "empty.obj").write_text("")
    code, _, err = nmc("compress", "empty.obj", "-o", "new/deeper/x.nmc", *WAVELET,
                       cwd=tmp_path)
    one_line_error(code, err, "empty")
    code, _, err = nmc("decompress", "empty.obj", "-o", "new/x.ply", cwd=tmp_path)
    one_line_error(code, err, "empty.obj")
    assert listing(tmp_path) == ["empty.obj"]


# --- 7. arguments are checked before the mesh is read ----------------------------------------


def test_arguments_are_checked_before_reading_the_mesh(tmp_path):
    (tmp_path / "empty.obj").write_text("")  # reading it would fail with "empty"
    cases = [
        (["compress", "empty.obj", "-o", "x.nmc", "--size", "abc"], "--size"),
        (["baseline", "qsdrc", "empty.obj", "--size", "abc"], "--size"),
        (["baseline", "qsdrc", "empty.obj"], "--size"),
        (["remesh", "empty.obj", "--coarse-vertices", "100", "--subdivisions", "-1", "-o",
          "r.ply"], "--subdivisions"),
        (["compress", "empty.obj", "-o", "x.nmc", "--size", "4KB", "--epochs", "0", "--codec",
          "neural"], "--epochs"),
        (["decompress", "empty.obj", "-o", "x.abc"], "-o"),
        (["compress", "empty.obj", "-o", "x.ply", "--size", "4KB"], "x.nmc"),
        (["render", "empty.obj", "-o", "r.png", "--labels", "a,b"], "--labels"),
    ]
    t0 = time.perf_counter()
    for argv, option in cases:
        code, _, err = nmc(*argv, cwd=tmp_path)
        one_line_error(code, err, option)
        assert "empty" not in err.replace("empty.obj", ""), err
    assert listing(tmp_path) == ["empty.obj"]
    assert time.perf_counter() - t0 < 60 * len(cases)


def test_device_cuda_without_cuda_is_checked_first(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("CUDA is available here")
    (tmp_path / "empty.obj").write_text("")
    code, _, err = nmc("compress", "empty.obj", "-o", "x.nmc", "--size", "4KB", "--codec",
                       "neural", "--device", "cuda", cwd=tmp_path)
    one_line_error(code, err, "--device cuda")


# --- 8. help --------------------------------------------------------------------------------


def help_entries(text: str) -> dict[str, str]:
    """``{"--size": "its help text", ...}`` from argparse's ``--help`` output."""
    entries: dict[str, str] = {}
    key = None
    for line in text.splitlines():
        if line.startswith("  -"):
            names = [w.strip(",") for w in line.split() if w.startswith("-")]
            key = names[-1]
            entries[key] = line
        elif key is not None and line.startswith("   "):
            entries[key] += " " + line.strip()
        else:
            key = None
    return {k: " ".join(v.split()) for k, v in entries.items()}


def test_help_shows_defaults_and_the_preset_codec(tmp_path):
    code, out, _ = nmc("compress", "--help", cwd=tmp_path)
    assert code == 0
    h = help_entries(out.decode())
    for option in ("--size", "--epochs", "--preset", "--weight-bits", "--threads", "--codec"):
        assert "(default:" in h[option], (option, h[option])
    assert "selects the neural codec" in h["--preset"]
    code, out, _ = nmc("decompress", "--help", cwd=tmp_path)
    assert "(default: off" in help_entries(out.decode())["--activation-bits"]
    code, out, _ = nmc("render", "--help", cwd=tmp_path)
    h = help_entries(out.decode())
    assert "--pixels" in h and "--size" not in h
    code, out, _ = nmc("compress-batch", "--help", cwd=tmp_path)
    h = help_entries(out.decode())
    for option in ("--force", "--threads", "--base-coding", "--with-neural", "--size"):
        assert option in h, option


def test_preset_names_match_the_library():
    from nmc.cli import PRESET_NAMES
    from nmc.field import PRESETS

    assert sorted(PRESET_NAMES) == sorted(PRESETS)


def test_unknown_preset_lists_the_names(work, tmp_path):
    code, _, err = nmc("compress", work / "tri.obj", "-o", "x.nmc", "--preset", "nonexistent",
                       cwd=tmp_path)
    one_line_error(code, err, "--preset", "paper-85KB")


def test_base_bits_option_reaches_the_file(work, tmp_path):
    """``--base-bits`` sets the Draco bits of the base mesh, read back from the header by info."""
    code, _, err = nmc("compress", work / "s.ply", "-o", "b.nmc", *WAVELET, "--base-bits", "13",
                       cwd=tmp_path)
    assert code == 0, err
    code, out, err = nmc("info", "b.nmc", "--json", cwd=tmp_path)
    assert code == 0, err
    assert json.loads(out)["base_mesh_bits"] == 13
    code, _, err = nmc("compress", work / "s.ply", "-o", "c.nmc", "--size", "4KB",
                       "--base-bits", "3", cwd=tmp_path)
    one_line_error(code, err, "--base-bits", "between 4 and 24")
    assert not (tmp_path / "c.nmc").exists()
