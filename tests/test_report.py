"""benchmarks/report.py: BD-rate (Bjøntegaard) on synthetic curves, tables, README markers."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import icosphere

from nmc.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


def _load_report():
    spec = importlib.util.spec_from_file_location("report", REPO / "benchmarks" / "report.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["report"] = mod  # dataclasses look their module up here
    spec.loader.exec_module(mod)
    return mod


report = _load_report()
schema = sys.modules["results_schema"]  # imported by report.py from benchmarks/

RATES = np.array([8_000, 16_000, 32_000, 64_000, 130_000], dtype=float)
DIST = 40.0 / np.sqrt(RATES / 1000.0)  # a smooth decreasing RD curve (d_pm-like)


# --- BD-rate ----------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["pchip", "cubic"])
def test_bd_rate_identical_curves_is_zero(method):
    assert report.bd_rate(RATES, DIST, RATES, DIST, method=method) == pytest.approx(0, abs=1e-9)


@pytest.mark.parametrize("method", ["pchip", "cubic"])
@pytest.mark.parametrize("factor, expected", [(0.5, -50.0), (2.0, 100.0), (0.8, -20.0)])
def test_bd_rate_scaled_rate(method, factor, expected):
    got = report.bd_rate(RATES * factor, DIST, RATES, DIST, method=method)
    assert got == pytest.approx(expected, abs=1e-6)


def test_bd_rate_half_rate_on_a_different_budget_grid():
    # the test codec's points sit at other distortions; same underlying curve at half the rate
    rt = np.array([5_000, 11_000, 23_000, 47_000, 90_000], dtype=float)
    dt = 40.0 / np.sqrt(2 * rt / 1000.0)
    got = report.bd_rate(rt, dt, RATES, DIST, method="pchip")
    assert got == pytest.approx(-50.0, abs=2.0)
    assert report.bd_rate(rt, dt, RATES, DIST, method="cubic") == pytest.approx(-50.0, abs=2.0)


def test_bd_rate_sign_and_order_independence():
    perm = np.array([3, 0, 4, 1, 2])
    worse = report.bd_rate(RATES * 1.3, DIST, RATES, DIST)
    assert worse > 0
    assert report.bd_rate(RATES[perm] * 1.3, DIST[perm], RATES, DIST) == pytest.approx(worse)


def test_bd_rate_pchip_integral_matches_scipy():
    from scipy.interpolate import PchipInterpolator

    x = np.array([0.3, 1.0, 1.7, 4.0, 9.0])
    y = np.array([5.0, 3.2, 3.1, 1.0, 0.2])
    want = PchipInterpolator(x, y).integrate(0.5, 6.0)
    assert report._pchip_integral(x, y, 0.5, 6.0) == pytest.approx(want, rel=1e-12)


def test_bd_rate_not_available():
    assert report.bd_rate(RATES[:2], DIST[:2], RATES, DIST) is None  # too few points
    assert report.bd_rate(RATES[:3], DIST[:3], RATES, DIST, method="cubic") is None
    assert report.bd_rate(RATES[:3], DIST[:3], RATES, DIST, method="pchip") is not None
    assert report.bd_rate(RATES, DIST + 100, RATES, DIST) is None  # no distortion overlap
    with pytest.raises(ConfigError, match="pchip"):
        report.bd_rate(RATES, DIST, RATES, DIST, method="linear")


# --- synthetic results folder -----------------------------------------------------------------


def _run(budget, nbytes, d_pm, d_norm, enc=1.0):
    return {"budget": budget, "bytes": nbytes, "d_pm_x1e4": d_pm, "d_norm_deg": d_norm,
            "hausdorff_x1e4": 10 * d_pm, "encode_s": enc, "decode_s": 0.1, "peak_mb": 100.0,
            "config": {}}


@pytest.fixture
def results(tmp_path):
    rd = tmp_path / "rd"
    rd.mkdir()
    budgets = [8000, 16000, 32000, 64000]
    nmc = [_run(b, b - 5, d, 10 - i, 60.0) for i, (b, d) in
           enumerate(zip(budgets, [5.0, 3.0, 2.5, 0.4]))]
    qs = [_run(b, b - 20, d, 11 - i, 20.0) for i, (b, d) in
          enumerate(zip(budgets, [7.0, 4.0, 1.0, 0.3]))]
    ngf = [_run(159_968, 159_968, 4.1, 3.0, None)]
    docs = {"toy__nmc": ("nmc", nmc), "toy__qsdrc": ("qsdrc", qs), "toy__ngf": ("ngf", ngf),
            "solo__qsdrc": ("qsdrc", qs[:2])}
    for name, (codec, runs) in docs.items():
        doc = {"mesh": name.split("__")[0], "codec": codec, "vertices": 100, "faces": 196,
               "samples": 1000, "runs": runs}
        if name == "toy__nmc":
            doc["failures"] = [{"budget": 130000, "error": "boom"}]
        (rd / f"{name}.json").write_text(json.dumps(doc))
    return rd


def test_table_layout(results):
    series = report.load_results(results)
    table = report.rd_table(series)
    lines = table.splitlines()
    assert lines[0].split(" | ")[2:] == ["8 KB", "16 KB", "32 KB", "64 KB", "130 KB",
                                         "other sizes |"]
    row = next(ln for ln in lines if "| nmc |" in ln)
    assert "**5.00** / 10.0° (7,995 B)" in row  # nmc best at 8 KB
    assert "2.50 / 8.0°" in row and "**2.50**" not in row  # QS-DRC best at 32 KB
    assert row.rstrip(" |").endswith("failed")
    ngf_row = next(ln for ln in lines if "| NGF |" in ln)
    assert "4.10 / 3.0° @ 159,968 B" in ngf_row
    assert "toy (196)" in table and "solo (196)" in table


def test_wins_and_losses_per_budget(results):
    series = report.load_results(results)
    res = {(o.mesh, o.budget): o.result for o in report.outcomes(series)}
    assert res == {("toy", 8000): "win", ("toy", 16000): "win", ("toy", 32000): "loss",
                   ("toy", 64000): "loss"}
    line = report.wins_line(series)
    assert "beats QS-DRC in 2 of 4" in line and "loses in 2" in line
    assert "toy @ 32 KB (2.50 vs 1.00)" in line


def test_bd_table_and_runtime(results):
    series = report.load_results(results)
    rows = report.bd_table(series)
    assert [(r.mesh, r.codec) for r in rows] == [("toy", "nmc")]
    assert rows[0].d_pm is not None and rows[0].d_norm is not None
    assert rows[0].d_norm < 0  # nmc's d_norm is 1 degree lower at every rate
    assert "n/a" in report.bd_markdown(
        report.bd_table(series, method="cubic") + [report.BDRow("x", "nmc", None, None, 2, 2)],
        "cubic")
    capped = report.bd_table(series, max_budget=16_000)
    assert (capped[0].points, capped[0].anchor_points) == (2, 2)
    assert capped[0].d_pm != rows[0].d_pm
    upper = report.bd_table(series, min_budget=16_000)
    assert (upper[0].points, upper[0].anchor_points) == (3, 3)  # 16, 32 and 64 KB
    rt = report.runtime_table(series)
    assert "| toy | NGF | 1 | n/a | 0.100 | 100 |" in rt
    assert "| toy | nmc | 4 | 60.0 |" in rt


def test_readme_markers(results, tmp_path, capsys):
    series = report.load_results(results)
    text = f"# title\n\nintro\n\n{report.BEGIN}\nold stuff\n{report.END}\n\ntail\n"
    new = report.replace_between_markers(text, report.readme_section(series))
    assert new.startswith("# title\n\nintro\n\n" + report.BEGIN + "\n")
    assert new.endswith(report.END + "\n\ntail\n")
    assert "old stuff" not in new and "beats QS-DRC in 2 of 4" in new
    # idempotent
    assert report.replace_between_markers(new, report.readme_section(series)) == new
    with pytest.raises(report.MissingMarkersError, match="add the two markers"):
        report.replace_between_markers("# no markers\n", "x")

    readme = tmp_path / "README.md"
    readme.write_text("# no markers here\n")
    rc = report.main(["--results", str(results), "--out", str(tmp_path / "out"),
                      "--readme", str(readme), "--no-plots"])
    assert rc == 2
    assert "add the two markers" in capsys.readouterr().err
    assert readme.read_text() == "# no markers here\n"

    readme.write_text(text)
    assert report.main(["--results", str(results), "--out", str(tmp_path / "out"),
                        "--readme", str(readme), "--no-plots"]) == 0
    assert "| toy (196) | nmc |" in readme.read_text()
    assert (tmp_path / "out" / "REPORT.md").exists()


def test_report_with_plots_and_missing_renders(results, tmp_path):
    out = tmp_path / "out"
    path = report.write_report(results, out, renders=True)
    text = path.read_text()
    assert (out / "rd_toy.png").stat().st_size > 1000
    assert "![rd_toy](rd_toy.png)" in text
    assert "toy: no render" in text and "toy__{nmc,qsdrc}__8000.ply" in text


def test_renders_from_saved_meshes(results, tmp_path, monkeypatch):
    from nmc.mesh import Mesh
    from nmc.mesh.io import save_mesh

    v, f = icosphere(2)
    (results / "meshes").mkdir()
    for codec in ("nmc", "qsdrc"):
        save_mesh(results / "meshes" / f"toy__{codec}__16000.ply", Mesh(v * 0.98, f))
    monkeypatch.setattr(report, "_load_original", lambda mesh: Mesh(v, f))
    series = report.load_results(results)
    written, notes = report.render_meshes(series, results, tmp_path, size=64)
    assert written == [tmp_path / "render_toy.png"]
    assert notes == ["solo: no render, it needs both nmc and QS-DRC results"]
    from PIL import Image

    assert Image.open(written[0]).size[0] == 3 * 64


# --- ablation tables --------------------------------------------------------------------------


def _lever(lever, variant, mesh, budget, d_pm, d_norm, nbytes=None):
    return {"lever": lever, "variant": variant, "key": variant, "mesh": mesh, "budget": budget,
            "bytes": budget - 10 if nbytes is None else nbytes, "d_pm_x1e4": d_pm,
            "d_norm_deg": d_norm, "config": {}, "seconds": 1.0, "load": 0.5}


def test_ablation_section_renders_levers(results, tmp_path):
    abl = tmp_path / "ablation"
    abl.mkdir()
    rows = [  # deliberately out of display order
        _lever("3 displacement parametrization", "SSP targets", "toy", 16000, 3.0, 5.0),
        _lever("reference", "QS-DRC", "toy", 16000, 4.0, 6.0),
        _lever("reference", "nmc (auto)", "toy", 16000, 2.0, 4.0),
        _lever("reference", "nmc (auto)", "toy", 32000, 1.0, 3.0),
        _lever("1 bit allocation", "fixed", "toy", 16000, 2.5, 4.5),
        _lever("1 bit allocation", "fixed", "toy", 32000, 1.1, 3.1, nbytes=32001),
        _lever("3 displacement parametrization", "SSP targets", "toy", 32000, None, None),
    ]
    (abl / "levers.json").write_text(json.dumps({"samples": 1000, "rows": rows}))
    neural = [_lever("2 weight bits", "6 bits", "toy", 85000, 6.0, 9.0),
              _lever("2 weight bits", "baseline (8 bits)", "toy", 85000, 5.0, 8.0)]
    (abl / "neural_levers.json").write_text(json.dumps({"samples": 1000, "rows": neural}))

    text = report.write_report(results, tmp_path / "out", plots=False).read_text()
    assert text.index("## BD-rate") < text.index("## Ablations") \
        < text.index("## nmc against QS-DRC per budget")
    runs = schema.ResultsFile.from_dict({"samples": 1000, "rows": rows}, "levers.json").runs
    table = report.lever_table(runs, lambda r: r.variant == "nmc (auto)")
    lines = table.splitlines()
    assert lines[0] == ("| lever | variant | toy @ 16 KB | toy @ 32 KB | mean Δ d_pm |")
    assert [ln.split(" | ")[1] for ln in lines[2:]] == [
        "nmc (auto)", "QS-DRC", "fixed", "SSP targets"]
    assert lines[2] == "| reference | nmc (auto) | 2.00 / 4.0° | 1.00 / 3.0° |  |"
    assert "| 4.00 / 6.0° (+100.0%) |  | +100.0% |" in lines[3]
    assert "2.50 / 4.5° (+25.0%) | 1.10 / 3.1° ! (+10.0%) | +17.5% |" in lines[4]
    assert lines[5].endswith("| 3.00 / 5.0° (+50.0%) | failed | +50.0% |")
    assert table in text
    # the neural table has its own reference: the "baseline" row
    assert "| 2 weight bits | baseline (8 bits) | 5.00 / 8.0° @ 84,990 B |  |" in text
    assert "| 2 weight bits | 6 bits | 6.00 / 9.0° @ 84,990 B (+20.0%) | +20.0% |" in text


def test_ablation_section_renders_the_subdivision_table(tmp_path):
    rows = [{"mesh": "toy", "budget": 16000, "coarse_vertices": 200, "subdivisions": 3,
             "variant": v, "bytes": 15990, "d_pm_x1e4": pm, "d_norm_deg": dn}
            for v, pm, dn in (("midpoint", 5.0, 9.0), ("loop", 4.0, 7.5))]
    (tmp_path / "subdivision.json").write_text(json.dumps({"samples": 1000, "rows": rows}))
    text = report.ablation_section(tmp_path)
    assert "| toy @ 16 KB (200, 3) | midpoint | 15,990 | 5.00 | 9.0 |" in text
    assert "| toy @ 16 KB (200, 3) | loop | 15,990 | 4.00 | 7.5 |" in text


def test_ablation_section_renders_the_quantizer_table(tmp_path):
    doc = schema.ResultsFile("quantizer", meta={"samples": 1000})
    for mesh, pm, dn in (("a", 4.0, 8.0), ("b", 2.0, 4.0)):
        for variant, f_pm, f_dn in (("dead zone 1/3", 1.0, 1.0), ("RDO 0.1", 0.9, 1.05)):
            doc.runs.append(schema.Run(
                mesh=mesh, codec="nmc-wavelet", budget=16000, bytes=15990,
                metrics={"d_pm_x1e4": pm * f_pm, "d_norm_deg": dn * f_dn},
                config={"coarse_vertices": 100, "subdivisions": 3}, lever="quantizer",
                variant=variant))
    doc.save(tmp_path / "quantizer.json")
    text = report.ablation_section(tmp_path)
    assert "| a @ 16 KB (100, 3) | 4.000 / 8.00° | 3.600 / 8.40° |" in text
    # product 0.9 * 1.05 = 0.945 in both cells
    assert "| +0.0 % / +0.0 % / +0.0 % | -10.0 % / +5.0 % / -5.5 % |" in text


def test_ablation_section_renders_base_coding_and_fullres_predictor(tmp_path):
    (tmp_path / "ablation").mkdir()
    doc = schema.ResultsFile("base_coding", meta={"samples": 1000})
    for variant, pm, dn in (("predictive 9, share 0.2 (default)", 3.0, 6.0),
                            ("Draco 10 bits", 4.0, 8.0)):
        doc.runs.append(schema.Run(
            mesh="a", codec="nmc-wavelet", budget=8000, bytes=7990,
            metrics={"d_pm_x1e4": pm, "d_norm_deg": dn},
            config={"coarse_vertices": 100, "subdivisions": 3}, lever="base coding",
            variant=variant))
    doc.save(tmp_path / "ablation" / "base_coding.json")
    fp = schema.ResultsFile("fullres_predictor", meta={"samples": 1000})
    for codec, geometry, pm in (("fullres-parallelogram", 1000, 2.0), ("fullres-multi", 900, 2.1)):
        fp.runs.append(schema.Run(
            mesh="b", codec=codec, bytes=geometry + 100,
            metrics={"d_pm_x1e4": pm, "d_norm_deg": 1.0},
            config={"tangent": 4.0, "bits": 12, "sections": {"GEOMETRY": geometry}},
            lever="predictor", variant="q12 t4"))
    fp.save(tmp_path / "fullres" / "predictor.json")
    text = report.ablation_section(tmp_path / "ablation")
    # the reference (Draco) comes first whatever the file order; 3/4 and 6/8: -25 %, product -43.75
    assert "| a @ 8 KB (100, 3) | 4.000 / 8.00° | 3.000 / 6.00° |" in text
    assert "| +0.0 % / +0.0 % / +0.0 % | -25.0 % / -25.0 % / -43.8 % |" in text
    assert "| b | 12 | 0.900 (1.050, 1.000) |" in text


def test_ablation_section_renders_the_refine_cells_with_a_failed_variant(tmp_path):
    (tmp_path / "ablation").mkdir()
    doc = schema.ResultsFile("refine", meta={"samples": 1000})
    for variant, pm, dn in (("adaptive to the cap (default)", 2.0, 5.0),
                            ("uniform s - 1", 2.5, 5.0), ("adaptive to the input's faces", 0, 0)):
        run = dict(bytes=15990, metrics={"d_pm_x1e4": pm, "d_norm_deg": dn}) if pm else dict(
            error="ConfigError: more than max_faces")
        doc.runs.append(schema.Run(
            mesh="a", codec="nmc-wavelet", budget=16000, lever="adaptive finest level",
            config={"coarse_vertices": 200, "subdivisions": 3}, variant=variant, **run))
    doc.save(tmp_path / "ablation" / "refine.json")
    text = report.ablation_section(tmp_path / "ablation")
    # the reference first; 2.0 against 2.5: -20 %; the failed variant leaves its cell empty
    assert "| a @ 16 KB (200, 3) | 2.500 / 5.00° | 2.000 / 5.00° |  |" in text
    assert "| +0.0 % / +0.0 % / +0.0 % | -20.0 % / +0.0 % / -20.0 % |  /  /  |" in text


def test_ablation_section_skipped_without_files(results, tmp_path):
    assert report.ablation_section(tmp_path / "nowhere") == ""
    (tmp_path / "ablation").mkdir()
    (tmp_path / "ablation" / "levers.json").write_text("{not json")  # still being written
    text = report.write_report(results, tmp_path / "out", plots=False).read_text()
    assert "Ablations" not in text


def test_lever_table_can_show_bytes():
    rows = [{"lever": "baseline", "variant": "baseline", "mesh": "m", "budget": 1000,
             "bytes": 1200, "d_pm_x1e4": 2.0, "d_norm_deg": 3.0},
            {"lever": "2 QAT", "variant": "qat-5bit", "mesh": "m", "budget": 1000,
             "bytes": 900, "d_pm_x1e4": 2.2, "d_norm_deg": 3.1}]
    runs = [schema.Run.from_flat(r, codec="nmc-neural") for r in rows]
    t = report.lever_table(runs, lambda r: r.variant == "baseline", show_bytes=True)
    assert "2.00 / 3.0° @ 1,200 B !" in t and "2.20 / 3.1° @ 900 B (+10.0%)" in t
    assert "@ 900 B" not in report.lever_table(runs, lambda r: r.variant == "baseline")


# --- results schema ---------------------------------------------------------------------------

RESULTS_DIR = REPO / "benchmarks" / "results"


#: Caches of benchmark inputs under results/ (not in git, not results).
CACHES = ("web_corpus", "rd/meshes")


def _result_files() -> list[Path]:
    return sorted(p for p in RESULTS_DIR.rglob("*.json")
                  if not any(p.relative_to(RESULTS_DIR).as_posix().startswith(c + "/")
                             for c in CACHES))


@pytest.mark.parametrize("path", _result_files(), ids=lambda p: str(p.relative_to(RESULTS_DIR)))
def test_every_results_file_loads_through_the_schema(path):
    rel = str(path.relative_to(RESULTS_DIR))
    if rel in schema.NOT_RUN_FILES or path.parent.name in schema.NOT_RUN_FOLDERS:
        with pytest.raises(schema.NotRunResultsError, match="not codec runs"):
            schema.ResultsFile.load(path)
        return
    doc = schema.ResultsFile.load(path)
    assert doc.runs, f"{rel}: no runs"
    raw = json.loads(path.read_text())
    records = raw.get("runs", raw.get("rows"))
    records = list(records.values()) if isinstance(records, dict) else records
    assert len(doc.runs) == len(records) + len(raw.get("failures", []))
    for r, rec in zip(doc.runs, records):  # the numbers are the file's, not re-derived
        assert r.mesh and r.codec
        for key in ("d_pm_x1e4", "d_norm_deg"):
            if isinstance(rec.get(key), float):
                assert r.metrics[key] == rec[key]
        if isinstance(rec.get("bytes"), int):
            assert r.bytes == rec["bytes"]
        if r.ok and r.codec != "field":
            assert r.bytes > 0 and np.isfinite(r.d_pm)
            assert r.d_norm is None or 0 <= r.d_norm <= 180
    # written in the schema and read back, nothing changes
    assert schema.ResultsFile.from_dict(json.loads(doc.to_json()), path.name) == doc


def test_the_list_of_files_without_runs_names_existing_files():
    # every other file must load as runs (the test above); the list itself must not go stale
    names = {str(p.relative_to(RESULTS_DIR)) for p in _result_files()}
    assert set(schema.NOT_RUN_FILES) <= names
    assert names - set(schema.NOT_RUN_FILES), "no codec runs in benchmarks/results"


def test_schema_round_trip_and_errors(tmp_path):
    run = schema.Run("toy", "nmc", budget=8000, bytes=7990,
                     metrics={"d_pm_x1e4": 2.5, "d_norm_deg": 7.0, "hausdorff_x1e4": float("nan")},
                     timings={"encode_s": 1.5}, decoded_faces=4096, config={"coarse_vertices": 9})
    assert run.metrics["hausdorff_x1e4"] is None  # JSON has no NaN
    doc = schema.ResultsFile("rd", [run], {"samples": 1000})
    p = doc.save(tmp_path / "toy__nmc.json")
    back = schema.ResultsFile.load(p)
    assert back == doc and back.runs[0].d_pm == 2.5 and not back.runs[0].over_budget
    doc.upsert(schema.Run("toy", "nmc", budget=8000, bytes=8100, metrics={"d_pm_x1e4": 2.0}))
    assert len(doc.runs) == 1 and doc.runs[0].over_budget and doc.has(budget=8000)
    raw = json.loads(p.read_text())
    raw["runs"][0]["dpm"] = 1.0
    with pytest.raises(ValueError, match="unknown run fields"):
        schema.ResultsFile.from_dict(raw)
    raw["schema"] = 99
    with pytest.raises(ValueError, match="schema 99"):
        schema.ResultsFile.from_dict(raw)
    with pytest.raises(ValueError, match="neither 'runs' nor 'rows'"):
        schema.ResultsFile.from_dict({"mesh": "x"}, "odd.json")


def test_report_reads_schema_files_like_the_old_shape(results, tmp_path):
    new = tmp_path / "rd_new"
    new.mkdir()
    for p in results.glob("*.json"):
        schema.ResultsFile.load(p).save(new / p.name)
        assert "schema" in json.loads((new / p.name).read_text())
    old_series, new_series = report.load_results(results), report.load_results(new)
    assert report.rd_table(new_series) == report.rd_table(old_series)
    assert report.bd_table(new_series) == report.bd_table(old_series)
    assert report.runtime_table(new_series) == report.runtime_table(old_series)
    failed = next(s for s in new_series if s.codec == "nmc").failures
    assert [(f.budget, f.error) for f in failed] == [(130000, "boom")]


def test_report_reads_the_stored_rd_results():
    rd = RESULTS_DIR / "rd"
    if not any(rd.glob("*__*.json")):
        pytest.skip("no stored rd results")
    series = report.load_results(rd)
    raw = json.loads((rd / "armadillo__nmc.json").read_text())
    arm = next(s for s in series if (s.mesh, s.codec) == ("armadillo", "nmc"))
    assert [(r.budget, r.bytes, r.d_pm) for r in arm.runs] == sorted(
        (r["budget"], r["bytes"], r.get("metrics", r)["d_pm_x1e4"]) for r in raw["runs"])
    assert "armadillo" in report.rd_table(series)
