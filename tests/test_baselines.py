"""Baseline codecs on small procedural meshes: Draco round trip, QS-DRC search and its errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc.baselines import (
    Codec,
    DracoCodec,
    QSDRCCodec,
    QSDRCConfig,
    QSDRCSearch,
    decimate,
    draco_decode,
    draco_encode,
    run_qsdrc,
)
from nmc.errors import BitstreamError, BudgetError, ConfigError
from nmc.mesh import Mesh
from nmc.units import parse_size

# a shorter grid keeps the tests fast (each decimation target is one igl.qslim child process)
SMALL = dict(search_samples=2000, samples=4000)
GRID = dict(face_fractions=(1.0, 0.5, 0.25, 0.12, 0.06), bits=(8, 10, 12, 14), **SMALL)


@pytest.fixture(scope="module")
def ico() -> Mesh:
    v, f = icosphere(3)  # 642 V, 1280 F
    # a little relief so that decimation levels really differ
    v = v * (1 + 0.05 * np.sin(5 * v[:, :1]) * np.cos(3 * v[:, 1:2]))
    return Mesh(v, f)


def test_draco_round_trip(ico):
    codec = DracoCodec()
    assert isinstance(codec, Codec) and "DracoPy" in codec.description
    data = codec.encode(ico, quantization_bits=12, compression_level=10)
    assert isinstance(data, bytes) and 0 < len(data) < 0.5 * ico.n_vertices * 12
    out = codec.decode(data)
    assert out.n_faces == ico.n_faces and out.n_vertices == ico.n_vertices
    assert out.vertices.dtype == np.float64 and out.faces.dtype == np.int64
    # same point set up to quantization (order may differ): step = extent / (2^12 - 1)
    step = np.ptp(ico.vertices, axis=0).max() / (2**12 - 1)
    a = np.sort(ico.vertices[:, 0])
    b = np.sort(out.vertices[:, 0])
    assert np.abs(a - b).max() <= step
    run = codec.run(ico, samples=2000, quantization_bits=12)
    assert run.n_bytes == len(data) and run.metrics.d_pm < 1e-3
    assert set(run.to_json_dict()) >= {"bytes", "d_pm_x1e4", "enc_s", "dec_s"}


def test_draco_bytes_grow_with_bits(ico):
    sizes = [len(draco_encode(ico, b, 10)) for b in (8, 11, 14)]
    assert sizes[0] < sizes[1] < sizes[2]


def test_draco_bad_input():
    with pytest.raises(ConfigError, match="quantization_bits"):
        draco_encode(Mesh(*icosphere(0)), 31)
    with pytest.raises(ConfigError, match="compression_level"):
        draco_encode(Mesh(*icosphere(0)), 10, 11)
    with pytest.raises(BitstreamError, match="Draco"):
        draco_decode(b"not a draco file at all")


def test_decimate_qslim(ico):
    d = decimate(ico, 200)
    assert d.decimator == "qslim" and d.mesh.n_faces <= 200 and d.mesh.n_faces > 150
    assert decimate(ico, ico.n_faces).decimator == "none"


def test_decimate_falls_back_when_qslim_runs_out_of_memory(ico):
    # 64 MB of address space is too little for the child's interpreter: the child fails and
    # fast_simplification takes over
    d = decimate(ico, 200, memory_limit_bytes=64 * 1024**2)
    assert d.decimator == "fast_simplification" and "qslim" in d.note
    assert 100 < d.mesh.n_faces <= 260


def test_qsdrc_fits_budget_and_prefers_lower_error(ico):
    search = QSDRCSearch(ico, QSDRCConfig(**GRID), progress=False)
    full = len(draco_encode(ico, 16, 10))
    budget = int(0.5 * full)
    r = search.run(budget)
    assert r.bytes <= budget and r.bytes == len(r.data)
    assert r.faces == r.mesh.n_faces and r.bits in (8, 10, 12, 14)
    # the pick is the best fitting configuration by the search metric
    assert all(r.search_d_pm_x1e4 <= p.d_pm * 1e4 + 1e-12 for p in r.evaluated)
    assert all(p.n_bytes <= budget for p in r.evaluated)
    # a larger budget can only do as well or better (same cached grid, superset of configs)
    r2 = search.run(full)
    assert r2.search_d_pm_x1e4 <= r.search_d_pm_x1e4
    assert len(r2.evaluated) > len(r.evaluated)
    js = r.to_json_dict()
    assert {"bytes", "faces", "bits", "d_pm_x1e4", "d_norm_deg"} <= set(js)
    assert np.isfinite(js["d_pm_x1e4"]) and js["d_pm_x1e4"] > 0


def test_qsdrc_pruning_skips_unfit_configurations(ico):
    search = QSDRCSearch(ico, QSDRCConfig(**GRID), progress=False)
    smallest = search.smallest().n_bytes
    r = search.run(smallest)  # exactly the smallest configuration fits
    assert r.bytes == smallest and len(r.evaluated) == 1
    # only the first row was sized beyond its first entry; larger targets stopped at 8 bits
    assert len(search._data) <= len(search.config.bits) + 1


def test_run_qsdrc_and_codec(ico):
    r = run_qsdrc(ico, "4KB", seed=0, progress=False, config=QSDRCConfig(**GRID), **SMALL)
    assert r.bytes <= 4000
    codec = QSDRCCodec(QSDRCConfig(**GRID))
    data = codec.encode(ico, budget_bytes=4000)
    assert data == r.data  # deterministic: same grid, same seed, same bytes
    out = codec.decode(data)
    assert out.n_faces > 0
    one = codec.encode(ico, target_faces=300, bits=10)
    assert codec.decode(one).n_faces <= 300
    with pytest.raises(ConfigError):
        codec.encode(ico, budget_bytes=4000, bits=10)
    with pytest.raises(ConfigError):
        codec.encode(ico)


def test_budget_too_small(ico):
    with pytest.raises(BudgetError, match=r"no QS-DRC configuration fits .*at least \d+ bytes"):
        run_qsdrc(ico, 50, progress=False, config=QSDRCConfig(**GRID), **SMALL)


@pytest.mark.parametrize(
    "text, n",
    [("85KB", 85_000), ("85 kb", 85_000), ("1.5MB", 1_500_000), ("64KiB", 65_536),
     ("4000", 4000), ("4000B", 4000), (4000, 4000), ("2MiB", 2 * 1024**2), ("0.5KB", 500)],
)
def test_parse_size(text, n):
    assert parse_size(text) == n


@pytest.mark.parametrize("text", ["", "KB", "85XB", "-5KB", "0", "1e3", "five", "85 K B", True])
def test_parse_size_junk(text):
    with pytest.raises(ConfigError):
        parse_size(text)


def test_config_validation():
    with pytest.raises(ConfigError):
        QSDRCConfig(face_fractions=(0.0,))
    with pytest.raises(ConfigError):
        QSDRCConfig(bits=(40,))
    with pytest.raises(ConfigError):
        QSDRCConfig(samples=0)
