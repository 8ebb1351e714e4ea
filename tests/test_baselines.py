"""Baseline codecs on small procedural meshes: Draco round trip, QS-DRC search, run_baseline and
their errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc.baselines import (
    DRACO_AUTO_BITS,
    BaselineResult,
    Codec,
    DracoCodec,
    QSDRCCodec,
    QSDRCConfig,
    QSDRCSearch,
    decimate,
    draco_decode,
    draco_encode,
    run_baseline,
    run_qsdrc,
)
from nmc.errors import BitstreamError, BudgetError, ConfigError
from nmc.mesh import Mesh
from nmc.metrics import ReferenceEvaluator
from nmc.units import parse_size

# a shorter grid keeps the tests fast (each decimation target is one igl.qslim child process)
SMALL = dict(search_samples=2000, samples=4000)
GRID = dict(face_fractions=(1.0, 0.5, 0.25, 0.12, 0.06), bits=(8, 10, 12, 14), **SMALL)
TINY = dict(face_fractions=(1.0, 0.25, 0.06), bits=(8, 10, 12), **SMALL)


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
    # every target's row was sized, but stopped at its first bits that do not fit
    assert len(search._data) <= len(search.targets) + 1
    assert {t for t, _b in search._data} == set(search.targets)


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


def test_qsdrc_pick_is_the_brute_force_minimum(ico):
    # every grid point sized and measured independently of QSDRCSearch and its pruning
    cfg = QSDRCConfig(**GRID)
    ev = ReferenceEvaluator(ico, samples=cfg.search_samples, seed=cfg.seed)
    full = len(draco_encode(ico, 16, 10))
    budget = int(0.3 * full)
    best = None
    for fr in cfg.face_fractions:
        coarse = decimate(ico, int(round(fr * ico.n_faces))).mesh
        for b in cfg.bits:
            data = draco_encode(coarse, b, 10)
            if len(data) <= budget:
                d = ev.evaluate(draco_decode(data)).d_pm
                if best is None or (d, len(data)) < best[:2]:
                    best = (d, len(data), coarse.n_faces, b)
    assert best is not None
    r = run_qsdrc(ico, budget, progress=False, config=cfg, **SMALL)
    assert (r.faces, r.bits, r.bytes) == best[2:] + (best[1],)
    assert r.search_d_pm_x1e4 == pytest.approx(best[0] * 1e4, rel=1e-12)


JSON_KEYS = {"bytes", "faces", "bits", "d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4"}


def test_run_baseline_qsdrc(ico):
    budget = 1500
    r = run_baseline("qsdrc", ico, budget_bytes=budget, bits=None, seed=0, samples=4000,
                     progress=False, search_samples=2000, config=QSDRCConfig(**TINY))
    assert isinstance(r, BaselineResult) and r.codec == "qsdrc"
    assert isinstance(r.data, bytes) and r.bytes == len(r.data) <= budget
    ref = run_qsdrc(ico, budget, progress=False, config=QSDRCConfig(**TINY), **SMALL)
    assert r.data == ref.data and r.bits == ref.bits and r.faces == ref.faces
    js = r.to_json_dict()
    assert JSON_KEYS <= set(js) and js["budget_bytes"] == budget
    assert np.isfinite(js["d_pm_x1e4"]) and js["d_pm_x1e4"] > 0
    assert js["hausdorff_x1e4"] >= js["d_pm_x1e4"] / 2
    # bits restrict the grid; the alias and a size string are accepted
    r10 = run_baseline("QS-DRC", ico, budget_bytes="1.5KB", bits=10, seed=0, samples=4000,
                       progress=False, search_samples=2000, config=QSDRCConfig(**TINY))
    assert r10.bits == 10 and r10.bytes <= 1500


def test_run_baseline_draco_bits_and_budget(ico):
    sizes = {b: len(draco_encode(ico, b, 10)) for b in DRACO_AUTO_BITS}
    r = run_baseline("draco", ico, budget_bytes=None, bits=12, seed=0, samples=3000,
                     progress=False)
    assert r.bits == 12 and r.bytes == sizes[12] and r.budget_bytes is None
    assert r.faces == ico.n_faces and r.vertices == ico.n_vertices
    assert JSON_KEYS <= set(r.to_json_dict()) and r.d_pm_x1e4 < 10
    # no bits: the largest bits <= 14 that fit
    assert sizes[11] < sizes[12]
    r11 = run_baseline("draco", ico, budget_bytes=sizes[11], bits=None, seed=0, samples=3000,
                       progress=False)
    assert r11.bits == 11 and r11.bytes == sizes[11]
    r14 = run_baseline("draco", ico, budget_bytes=10 * sizes[14], bits=None, seed=0,
                       samples=3000, progress=False)
    assert r14.bits == 14
    r_default = run_baseline("draco", ico, budget_bytes=None, bits=None, seed=0, samples=3000,
                             progress=False)
    assert r_default.bits == 14 and r_default.bytes == sizes[14]
    assert r11.d_pm_x1e4 > r14.d_pm_x1e4  # coarser quantization, larger error


def test_run_baseline_errors(ico):
    kw = dict(seed=0, samples=1000, progress=False)
    with pytest.raises(ConfigError, match="unknown baseline"):
        run_baseline("zip", ico, budget_bytes=4000, bits=None, **kw)
    with pytest.raises(ConfigError, match="needs a budget"):
        run_baseline("qsdrc", ico, budget_bytes=None, bits=None, **kw)
    for bad in (0, 31, 12.5, True, "12"):
        with pytest.raises(ConfigError, match="bits must be"):
            run_baseline("draco", ico, budget_bytes=None, bits=bad, **kw)
    with pytest.raises(ConfigError, match="invalid size"):
        run_baseline("draco", ico, budget_bytes="lots", bits=None, **kw)
    smallest = len(draco_encode(ico, DRACO_AUTO_BITS[-1], 10))
    with pytest.raises(BudgetError, match=rf"8 bits take {smallest} bytes; raise the budget"):
        run_baseline("draco", ico, budget_bytes=smallest - 1, bits=None, **kw)
    with pytest.raises(BudgetError, match="over the budget"):
        run_baseline("draco", ico, budget_bytes=smallest, bits=14, **kw)
    with pytest.raises(BudgetError, match="no QS-DRC configuration fits"):
        run_baseline("qsdrc", ico, budget_bytes=50, bits=None, search_samples=1000,
                     config=QSDRCConfig(**TINY), **kw)
