"""Batch compression (nmc.batch): outputs, resume, failures, duplicate stems, executors."""

from __future__ import annotations

import io
import json
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import icosphere

import nmc.rate
from nmc.batch import MANIFEST, collect_inputs, compress_batch, format_summary, output_is_valid
from nmc.decode import decompress
from nmc.errors import ConfigError, MissingDependencyError
from nmc.mesh.core import Mesh
from nmc.mesh.io import save_mesh
from nmc.rate import CompressConfig

# no face cap: these small meshes fill a larger budget only with remeshes finer than the input
CFG = CompressConfig(codec="wavelet", size=2000, search_samples=5000, max_faces=0,
                     progress=False)


def _mesh(k: int) -> Mesh:
    v, f = icosphere(2)
    r = 1.0 + 0.1 * np.sin((3 + k) * v[:, 0]) * np.cos(2 * v[:, 1])
    return Mesh(v * r[:, None], f)


@pytest.fixture
def meshes(tmp_path):
    d = tmp_path / "in"
    d.mkdir()
    for k, name in enumerate(["b.obj", "a.ply", "c.off"]):
        save_mesh(d / name, _mesh(k))
    (d / "notes.txt").write_text("not a mesh")
    return d


def _run(inputs, out, **kw):
    buf = io.StringIO()
    res = compress_batch(inputs, out, kw.pop("cfg", CFG), stream=buf, **kw)
    return res, buf.getvalue()


def test_batch_of_three(meshes, tmp_path):
    out = tmp_path / "out"
    res, text = _run(meshes, out)
    assert [r.input.name for r in res] == ["a.ply", "b.obj", "c.off"]  # sorted, .txt ignored
    assert [r.status for r in res] == ["ok"] * 3
    for r in res:
        assert r.output == out / f"{r.input.stem}.nmc"
        data = r.output.read_bytes()
        assert len(data) == r.n_bytes <= CFG.size and r.codec == "wavelet"
        assert decompress(data).n_faces > 0
    assert sorted(p.name for p in out.iterdir()) == ["a.nmc", "b.nmc", "c.nmc", MANIFEST]  # no temp
    lines = text.splitlines()
    assert sum(line.startswith("[") for line in lines) == 3
    assert "3 files: 3 compressed, 0 skipped, 0 failed" in text
    assert "file" in text and "status" in text and "codec" in text


def test_resume_skips_done_and_redoes_truncated(meshes, tmp_path):
    out = tmp_path / "out"
    first, _ = _run(meshes, out)
    b = out / "b.nmc"
    b_bytes = b.read_bytes()
    b.write_bytes(b_bytes[:-7])  # a partial write
    assert output_is_valid(b) is None
    a_mtime = (out / "a.nmc").stat().st_mtime_ns
    res, text = _run(meshes, out)
    assert [r.status for r in res] == ["skipped", "ok", "skipped"]
    assert (out / "a.nmc").stat().st_mtime_ns == a_mtime
    assert b.read_bytes() == b_bytes  # redone, and the encoder is deterministic
    assert res[0].n_bytes == first[0].n_bytes and res[0].codec == "wavelet"
    assert "2 skipped" in text
    res, _ = _run(meshes, out, resume=False)
    assert [r.status for r in res] == ["ok"] * 3


def test_failing_input_is_reported_and_the_rest_succeed(meshes, tmp_path):
    (meshes / "empty.obj").write_bytes(b"")
    out = tmp_path / "out"
    res, text = _run(meshes, out)
    by = {r.input.name: r for r in res}
    assert by["empty.obj"].status == "failed"
    assert "empty" in by["empty.obj"].error
    assert not (out / "empty.nmc").exists()
    assert all(by[n].status == "ok" for n in ("a.ply", "b.obj", "c.off"))
    assert "FAILED" in text and "1 failed" in text and "empty.obj" in text


def test_internal_errors_are_labelled(meshes, tmp_path, monkeypatch):
    def boom(mesh, cfg):
        raise ValueError("synthetic")

    monkeypatch.setattr(nmc.rate, "compress", boom)
    res, _ = _run([meshes / "a.ply"], tmp_path / "out")
    assert res[0].status == "failed"
    assert res[0].error == "internal error: ValueError: synthetic"


def test_duplicate_stems_are_refused(meshes, tmp_path):
    sub = meshes / "sub"
    sub.mkdir()
    save_mesh(sub / "a.obj", _mesh(5))
    with pytest.raises(ConfigError, match="share a file stem"):
        _run([meshes / "a.ply", sub / "a.obj"], tmp_path / "out")
    with pytest.raises(ConfigError, match=r"a\.nmc"):
        _run(str(meshes / "**" / "a.*"), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_inputs_glob_list_and_errors(meshes, tmp_path):
    assert [p.name for p in collect_inputs(str(meshes / "*.o*"))] == ["b.obj", "c.off"]
    assert collect_inputs([meshes / "c.off", meshes / "a.ply"]) == [meshes / "c.off",
                                                                     meshes / "a.ply"]
    with pytest.raises(ConfigError, match="matches no file"):
        collect_inputs(str(meshes / "*.stl"))
    with pytest.raises(ConfigError, match="no such"):
        collect_inputs(tmp_path / "missing")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(ConfigError, match="no mesh file"):
        collect_inputs(tmp_path / "empty_dir")
    with pytest.raises(ConfigError, match="workers"):
        _run(meshes, tmp_path / "o", workers=0)
    with pytest.raises(ConfigError, match="executor"):
        _run(meshes, tmp_path / "o", executor="ray")


def test_process_pool_gives_the_same_files(meshes, tmp_path):
    serial, _ = _run(meshes, tmp_path / "serial")
    pooled, text = _run(meshes, tmp_path / "pool", workers=2)
    assert [r.status for r in pooled] == ["ok"] * 3
    for a, b in zip(serial, pooled, strict=True):
        assert a.output.read_bytes() == b.output.read_bytes()
    assert "3 compressed" in text


def test_dask_local_mode(meshes, tmp_path):
    pytest.importorskip("dask", reason="dask is optional (pip install 'nmc[cluster]')")
    (meshes / "empty.obj").write_bytes(b"")
    res, text = _run(meshes, tmp_path / "out", executor="dask", workers=2)
    by = {r.input.name: r for r in res}
    assert [r.input.name for r in res] == ["a.ply", "b.obj", "c.off", "empty.obj"]
    assert all(by[n].status == "ok" for n in ("a.ply", "b.obj", "c.off"))
    assert by["empty.obj"].status == "failed" and "empty" in by["empty.obj"].error
    assert sum(line.startswith("[") for line in text.splitlines()) == 4
    res, _ = _run(meshes, tmp_path / "out", executor="dask", workers=2)
    assert [r.status for r in res] == ["skipped"] * 3 + ["failed"]


def test_dask_missing_is_a_clear_error(meshes, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask", None)  # what an absent package looks like
    with pytest.raises(MissingDependencyError, match=r"nmc\[cluster\]"):
        _run(meshes, tmp_path / "out", executor="dask")


def test_summary_table_columns():
    from pathlib import Path

    from nmc.batch import BatchResult

    rows = [BatchResult(Path("x.obj"), Path("o/x.nmc"), "ok", 1234, "wavelet", 1.25),
            BatchResult(Path("y.obj"), Path("o/y.nmc"), "failed", seconds=0.5, error="bad")]
    text = format_summary(rows, 2.0)
    head = text.splitlines()[0].split()
    assert head == ["file", "status", "bytes", "codec", "seconds"]
    assert "1234" in text and "1.2" in text and "y.obj: bad" in text
    assert "2 files: 1 compressed, 0 skipped, 1 failed" in text


# --- determinism (docs/determinism.md) ----------------------------------------------------------


def _decoded_bytes(data: bytes) -> bytes:
    m = decompress(data)
    return m.vertices.tobytes() + m.faces.tobytes()


def test_wavelet_compress_is_bit_identical_and_decodes_identically():
    m = _mesh(1)
    a = nmc.rate.compress(m, CFG)
    b = nmc.rate.compress(m, CFG)
    assert a.data == b.data
    assert _decoded_bytes(a.data) == _decoded_bytes(a.data) == _decoded_bytes(b.data)


def test_neural_with_fixed_threads_is_bit_identical():
    import torch

    from nmc.codecs.neural import NeuralParams, encode_neural
    from nmc.field import PRESETS, TrainConfig
    from nmc.remesh import Remesher

    p = PRESETS["smoke"]
    train = TrainConfig(epochs=2, batch_size=128, prune_epochs=(1,), schedule_epochs=2,
                        num_threads=1)
    m = _mesh(2)
    files = [encode_neural(Remesher(m), NeuralParams(40, 1, field=p.field, train=train),
                           seed=3, progress=False).data for _ in range(2)]
    assert files[0] == files[1]
    old = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        assert _decoded_bytes(files[0]) == _decoded_bytes(files[0])
    finally:
        torch.set_num_threads(old)


def test_rerun_with_other_settings_or_input_redoes_files(meshes, tmp_path):
    out = tmp_path / "out"
    _run(meshes, out)
    manifest = json.loads((out / MANIFEST).read_text())["files"]
    assert sorted(manifest) == ["a.nmc", "b.nmc", "c.nmc"]
    assert manifest["a.nmc"]["settings"]["size"] == 2000
    assert manifest["a.nmc"]["settings"]["codec"] == "wavelet"
    bigger = replace(CFG, size=3000)
    res, text = _run(meshes, out, cfg=bigger)
    assert [r.status for r in res] == ["ok"] * 3
    assert all(r.redone == "settings changed: size 2000 -> 3000" for r in res)
    assert all(2000 < r.n_bytes <= 3000 for r in res)
    assert "settings changed" in text
    save_mesh(meshes / "b.obj", _mesh(7), overwrite=True)
    res, _ = _run(meshes, out, cfg=bigger)
    assert [r.status for r in res] == ["skipped", "ok", "skipped"]
    assert res[1].redone == "input b.obj changed"


def test_unrecorded_output_is_replaced_only_with_force(meshes, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.nmc").write_bytes(b"someone else's file")
    res, text = _run([meshes / "a.ply"], out)
    assert res[0].status == "failed" and "--force" in res[0].error
    assert (out / "a.nmc").read_bytes() == b"someone else's file"
    res, _ = _run([meshes / "a.ply"], out, force=True)
    assert res[0].status == "ok"
    assert decompress((out / "a.nmc").read_bytes()).n_faces > 0
    assert sorted(p.name for p in out.iterdir()) == ["a.nmc", MANIFEST]
