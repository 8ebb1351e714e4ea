"""Encoder effort (nmc.effort): fast/default/best, the rate model, several budgets, QS-DRC memory.

Every check is against a bound or a second implementation: the budget, a brute-force bisection
of the step, the decoder's own reading of each file, call counts, the free-core rule's formula.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import icosphere

from nmc.codecs.wavelet import CODEC as WAVELET
from nmc.codecs.wavelet import WaveletParams
from nmc.decode import decompress
from nmc.effort import fit_step, plan_for, qsdrc_can_win, rank_candidates
from nmc.errors import ConfigError
from nmc.mesh.core import Mesh
from nmc.rate import MAX_FACES_RATIO, CompressConfig, compress, compress_sizes, fit_wavelet_step
from nmc.remesh import Remesher
from nmc.wavelet import WaveletConfig

TABLES = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "effort_tables"


def bumpy(level: int = 3) -> Mesh:
    v, f = icosphere(level)
    r = 1.0 + 0.08 * np.sin(5 * v[:, 0]) * np.cos(4 * v[:, 1]) + 0.04 * np.sin(9 * v[:, 2])
    return Mesh(v * r[:, None] * 3.0, f)


@pytest.fixture(scope="module")
def mesh() -> Mesh:
    return bumpy(4)  # 2562 vertices: several coarse sizes below a quarter of them


@pytest.fixture(scope="module")
def remesher(mesh) -> Remesher:
    return Remesher(mesh)


def _cfg(size, **kw) -> CompressConfig:
    return CompressConfig(codec=kw.pop("codec", "wavelet"), size=size, search_samples=5_000,
                          progress=False, **kw)


@pytest.mark.parametrize("effort", ["fast", "default", "best"])
def test_every_effort_fits_the_budget_and_decodes(mesh, remesher, effort):
    budget = 3000
    enc = compress(mesh, _cfg(budget, effort=effort), remesher=remesher)
    assert enc.n_bytes <= budget
    # as full as a bisection of the chosen configuration's step (outside compress: bisection)
    p = enc.params
    bf = fit_wavelet_step(remesher, WaveletParams(
        p["coarse_vertices"], p["subdivisions"], p["base_coding"], p["base_bits"],
        wavelet=WaveletConfig(scheme=p["wavelet"]["scheme"]),
        max_faces=int(MAX_FACES_RATIO * mesh.n_faces)), budget)  # the search's default cap
    if effort == "best":
        assert enc.n_bytes == bf.n_bytes
    else:
        assert enc.n_bytes >= min(bf.n_bytes, (1 - plan_for(effort).step_tol) * budget) - 2
    dec = decompress(enc.data)
    assert dec.n_faces == enc.mesh.n_faces and np.allclose(dec.vertices, enc.mesh.vertices)
    tried = [r for r in enc.candidates if "error" not in r]
    n_all = len([r for r in compress(mesh, _cfg(budget, effort="best"),
                                     remesher=remesher).candidates if "error" not in r])
    if effort == "fast":
        assert len(tried) <= plan_for("fast").top_k < n_all
    elif effort == "default":
        assert n_all >= 5 and len(tried) <= plan_for("default").top_k + 1 < n_all
    else:
        assert len(tried) == n_all


def test_fewer_sizings_than_bisection(mesh, remesher):
    best = compress(mesh, _cfg(3000, effort="best"), remesher=remesher)
    fast = compress(mesh, _cfg(3000, effort="default"), remesher=remesher)
    n_best = len([r for r in best.candidates if "error" not in r])
    n_def = len([r for r in fast.candidates if "error" not in r])
    assert best.params["step_sizings"] == 13 * n_best  # bisection: 13 sizings each
    assert fast.params["step_sizings"] <= plan_for("default").max_sizings * n_def
    assert fast.params["step_sizings"] < 0.6 * best.params["step_sizings"]


def _bisect(size_at, budget: int) -> tuple[float, int]:
    """Brute force: 40 halvings of the log2-step interval [-20, -2]."""
    lo, hi = -20.0, -2.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        s = size_at(2.0**mid)
        if s is not None and s <= budget:
            hi = mid
        else:
            lo = mid
    return 2.0**hi, size_at(2.0**hi)


@pytest.mark.parametrize("budget", [2200, 3000, 4500])
def test_rate_model_step_lands_within_the_budget(remesher, budget):
    sizer = WAVELET.sizer(remesher, WaveletParams(100, 2, "draco", 10))

    def size_at(step):
        try:
            return sizer(step)
        except ConfigError:
            return None

    step_bf, bytes_bf = _bisect(size_at, budget)
    res = fit_step(size_at, budget, sizer.fixed_bytes, tol=0.004, max_sizings=8)
    assert res.step is not None and res.sizings <= 8
    assert res.n_bytes == size_at(res.step) <= budget
    # as full as the brute-force file, to the tolerance (the bytes step in whole bytes)
    assert res.n_bytes >= min(bytes_bf, (1 - 0.004) * budget) - 2
    assert res.step >= step_bf * (1 - 1e-9)  # never finer than the finest fitting step


def test_sizer_equals_the_encoder(remesher):
    from dataclasses import replace

    p = WaveletParams(100, 2, "draco", 10)
    sizer = WAVELET.sizer(remesher, p)
    for step in (1e-2, 2e-3, 4e-4):
        enc = WAVELET.encode(remesher, replace(p, wavelet=replace(p.wavelet, step=step)),
                             decode=False)
        assert sizer(step) == enc.n_bytes


def test_rank_puts_the_model_optimum_first():
    faces = lambda v, s: 2 * v * 4**s  # noqa: E731
    pairs = [(500, 3), (1000, 3), (2000, 2), (3000, 2)]
    order = rank_candidates(pairs, 8000, 100_000, faces)
    assert sorted(order) == sorted(pairs)
    # a base taking half the budget (1000 vertices x 4 bytes) at full density comes first
    assert order[0] == (1000, 3)


def test_rd_model_ranks_the_stored_search_tables():
    """On the whole-search tables the constants were fitted on (benchmarks/fit_effort.py), the
    best of the model's first three Loop candidates is within 3 % of the best candidate's search
    score on every table, and within 1 % on average; the first alone within 13 % / 3 %."""
    paths = sorted(TABLES.glob("*_*KB.json"))
    assert len(paths) >= 15, f"the search tables are missing from {TABLES}"
    first, best3 = [], []
    for p in paths:
        t = json.loads(p.read_text())
        loop = [c for c in t["candidates"] if "error" not in c and c.get("scheme") == "loop"]
        score = {(c["coarse_vertices"], c["subdivisions"]):
                 c["search_d_pm_x1e4"] * c["search_d_norm_deg"] for c in loop}
        faces = {(c["coarse_vertices"], c["subdivisions"]): c["decoded_faces"] for c in loop}
        order = rank_candidates(list(score), t["budget"], t["input_faces"],
                                lambda v, s, faces=faces: faces[(v, s)])
        best = min(score.values())
        first.append(math.log(score[order[0]] / best))
        best3.append(min(math.log(score[c] / best) for c in order[:3]))
    assert max(best3) < math.log(1.03) and np.mean(best3) < math.log(1.01)
    assert max(first) < math.log(1.13) and np.mean(first) < math.log(1.03)


def test_shipped_rd_constants_are_the_fit_of_the_stored_tables():
    import importlib.util

    import nmc.effort as effort

    path = TABLES.parents[1] / "fit_effort.py"
    spec = importlib.util.spec_from_file_location("fit_effort", path)
    fe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fe)
    _, k = fe.fit(fe.load([str(p) for p in sorted(TABLES.glob("*_*KB.json"))]))
    assert k == (effort.RD_BEST_FRACTION, effort.RD_FRACTION_WEIGHT, effort.RD_DENSITY,
                 effort.RD_DENSITY_WEIGHT)
    from nmc.rate import BASE_BYTES_PER_VERTEX

    assert BASE_BYTES_PER_VERTEX == 4.0  # the base share the fit's penalty assumes


def test_several_budgets_share_the_work_and_each_fits(mesh, monkeypatch):
    import nmc.metrics as metrics
    import nmc.remesh as remesh

    calls = {"decimate": [], "evaluator": 0}
    real_dec = remesh.decimate_ladder
    real_ev = metrics.ReferenceEvaluator.__init__

    def counting_decimate(vertices, faces, counts, **kw):
        calls["decimate"].append(sorted(counts))
        return real_dec(vertices, faces, counts, **kw)

    def counting_ev(self, *a, **kw):
        calls["evaluator"] += 1
        return real_ev(self, *a, **kw)

    monkeypatch.setattr(remesh, "decimate_ladder", counting_decimate)
    monkeypatch.setattr(metrics.ReferenceEvaluator, "__init__", counting_ev)
    sizes = [2500, 4000]
    encs = compress_sizes(mesh, _cfg(sizes[0], effort="default"), sizes)
    assert len(encs) == 2
    for enc, size in zip(encs, sizes):
        assert enc.n_bytes <= size
        assert decompress(enc.data).n_faces == enc.mesh.n_faces
    # one decimation run, before either budget, for every coarse size they try
    tried = {r["coarse_vertices"] for e in encs for r in e.candidates if "error" not in r}
    assert len(calls["decimate"]) == 1 and set(calls["decimate"][0]) >= tried
    # one search metric for both budgets (5000 samples: no screening), not one per budget
    assert calls["evaluator"] == 1


def test_cli_several_sizes_write_one_file_each(tmp_path, mesh):
    from nmc.mesh.io import save_mesh

    src = tmp_path / "m.ply"
    save_mesh(src, mesh)
    env_py = [sys.executable, "-m", "nmc"]
    out = tmp_path / "o_{size}.nmc"
    r = subprocess.run([*env_py, "compress", str(src), "--size", "2500,4KB", "--codec",
                        "wavelet", "--effort", "fast", "-o", str(out), "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for name, size in (("o_2500.nmc", 2500), ("o_4KB.nmc", 4000)):
        data = (tmp_path / name).read_bytes()
        assert len(data) <= size
        assert decompress(data).n_faces > 0
    r = subprocess.run([*env_py, "compress", str(src), "--size", "2500,4KB", "-o",
                        str(tmp_path / "o.nmc")], capture_output=True, text=True)
    assert r.returncode != 0 and "{size}" in r.stderr
    # --json: standard output is one JSON list (status lines go to stderr)
    r = subprocess.run([*env_py, "compress", str(src), "--size", "2500,4KB", "--codec",
                        "wavelet", "--effort", "fast", "-o", str(tmp_path / "j_{size}.nmc"),
                        "--json"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert [row["budget"] for row in rows] == [2500, 4000]
    assert [row["bytes"] for row in rows] == [
        len((tmp_path / n).read_bytes()) for n in ("j_2500.nmc", "j_4KB.nmc")]
    assert "wrote" in r.stderr


def test_qslim_failure_is_detected_once(monkeypatch):
    import igl

    from nmc.baselines.qsdrc import QSDRCConfig, QSDRCSearch

    v, f = icosphere(3)
    calls = []

    def failing(*a, **kw):
        calls.append(a[2])
        raise MemoryError("std::bad_alloc")

    monkeypatch.setattr(igl, "qslim", failing)
    cfg = QSDRCConfig(face_fractions=(1.0, 0.5, 0.25, 0.12, 0.06), bits=(8, 10),
                      search_samples=2000, samples=2000, qslim_in_process=True)
    search = QSDRCSearch(Mesh(v, f), cfg, progress=False)
    res = search.run(4000)
    assert len(calls) == 1  # one failure, never retried per level
    decs = [search.decimation(t) for t in search.targets if t < len(f)]
    assert len(decs) == 4 and all(d.decimator == "fast_simplification" for d in decs)
    assert "bad_alloc" in search.qslim_failure and res.bytes <= 4000
    search.run(6000)  # another budget: still not called again
    assert len(calls) == 1


def test_qslim_child_failure_is_detected_once(monkeypatch):
    import nmc.baselines.qsdrc as qsdrc

    v, f = icosphere(3)
    runs = []
    real = subprocess.run

    def counting(*a, **kw):
        runs.append(a)
        return real(*a, **kw)

    monkeypatch.setattr(qsdrc.subprocess, "run", counting)
    # an address-space cap too small for the child to even import numpy: igl.qslim "fails"
    cfg = qsdrc.QSDRCConfig(face_fractions=(1.0, 0.5, 0.25, 0.12), bits=(8, 10),
                            search_samples=2000, samples=2000, memory_limit_bytes=20 * 2**20)
    search = qsdrc.QSDRCSearch(Mesh(v, f), cfg, progress=False)
    search.run(4000)
    assert len(runs) == 1 and search.qslim_failure
    assert all(search.decimation(t).decimator == "fast_simplification"
               for t in search.targets if t < len(f))


def test_qsdrc_is_tried_only_where_it_can_win(mesh, remesher):
    fine, rm = mesh, remesher  # 2562 vertices: 2000 bytes is under a byte per vertex
    n = fine.n_vertices
    assert not qsdrc_can_win(2000, n) and qsdrc_can_win(n, n)
    small = compress(fine, _cfg(2000, codec="auto", effort="default"), remesher=rm)
    rows = [r for r in small.candidates if r["codec"] == "draco"]
    assert len(rows) == 1 and rows[0].get("skipped") is True and not rows[0]["chosen"]
    best = compress(fine, _cfg(2000, codec="auto", effort="best"), remesher=rm)
    rows = [r for r in best.candidates if r["codec"] == "draco"]
    assert len(rows) == 1 and not rows[0].get("skipped")


@pytest.mark.parametrize("load,cores,want", [(0.0, 8, 8), (3.2, 8, 5), (7.6, 8, 1),
                                             (20.0, 2, 1), (0.4, 2, 2), (0.6, 2, 1)])
def test_free_core_rule(load, cores, want):
    from nmc.field.train import free_cores

    assert free_cores(load, cores) == want
    assert 1 <= free_cores(load, cores) <= cores
    assert free_cores(load, cores) == max(1, min(cores, math.floor(cores - load + 0.5)))


def test_free_cores_never_exceed_the_affinity():
    import os

    from nmc.field.train import free_cores

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert 1 <= free_cores() <= n


def test_unknown_effort_is_a_clear_error():
    with pytest.raises(ConfigError, match="effort must be one of fast, default, best"):
        CompressConfig(size=4000, effort="turbo")


@pytest.mark.parametrize("budget, cap, depth, target, climbs, chosen", [
    (3000, None, 2, 500, [494, 593], 494),        # the second step loses: the ascent stops
    (1500, 0, 3, 10_000, [247, 296, 355], 355),   # every step wins: it stops after three
])
def test_the_search_climbs_in_v_while_the_largest_base_wins(monkeypatch, budget, cap, depth,
                                                            target, climbs, chosen):
    """With a search score that prefers depth ``depth`` and V near ``target`` (real files,
    scored by that rule), the search tries 1.2 times the largest base of the winner's depth,
    again while the new one wins, at most EffortPlan.ascent times."""
    import math

    from conftest import torus

    import nmc.rate as rate

    def score(self, enc):
        v, s = enc.params["coarse_vertices"], enc.params["subdivisions"]
        return (1.0 + abs(math.log(v / target)) + 10.0 * (s != depth), 1.0)

    monkeypatch.setattr(rate._Scorer, "__call__", score)
    monkeypatch.setattr(rate._Scorer, "full", score)
    v, f = torus(64, 40)
    m = Mesh(v, f)
    assert plan_for("default").ascent == 3
    enc = compress(m, _cfg(budget, max_faces=cap))
    pairs = rate._wavelet_pairs(m, budget, None if cap == 0 else 2 * m.n_faces,
                                plan_for("default"))
    extra = [r["coarse_vertices"] for r in enc.candidates if r.get("scheme") == "loop"
             and (r["coarse_vertices"], r["subdivisions"]) not in pairs]
    assert extra == climbs
    assert max(w for w, t in pairs if t == depth) * 1.2 == pytest.approx(climbs[0], abs=1)
    assert (enc.params["coarse_vertices"], enc.params["subdivisions"]) == (chosen, depth)
