"""The full-resolution codec (``nmc.codecs.fullres``) against Draco and the tuned QS-DRC.

Parts (``--parts``, default all):

* ``quant`` — Draco (compression level 10) at quantization bits 10–16 on each mesh, and FULLRES
  at the same step ``h = 1 / (2^q - 1)`` (unit frame) with tangent factors ``t = 1, 2, 4, 8``
  (``t > 1`` also at ``q = 17 … 19``, so that its curve reaches Draco's finest errors). For each
  Draco point: the FULLRES bytes at equal d_pm and at equal d_norm (log-bytes interpolated
  linearly in log-distortion along the FULLRES curve of that ``t``), and at ``t = 1`` the bytes
  at equal ``q``. Metric: ``--quant-samples`` samples per direction (default 200,000), seed 0.
* ``rd`` — at each budget (85, 130, 187, 260 KB) FULLRES fitted to the budget for each ``t`` of
  ``--tangents``; each file is decoded by :func:`nmc.decode.decompress`; the ``t`` with the lowest
  ``d_pm * d_norm`` under the search metric of ``--codec auto`` (100,000 samples, seed 0) is the
  run, re-measured with 1,000,000 samples (seed 0, the metric of ``benchmarks/rd.py``). The
  ``t`` rows are kept as ablation runs (lever ``tangent``; search-metric numbers). QS-DRC is read
  from ``benchmarks/results/rd/<mesh>__qsdrc.json``; budgets missing there are run here
  (``QSDRCSearch.run(budget)``, as ``rd.py`` does) and stored in this benchmark's file.
  BD-rate over 85–260 KB per mesh with ``benchmarks/report.py``'s :func:`bd_rate`.
* ``auto`` — ``nmc-fullres-auto``: the candidates ``--codec auto`` gets from
  :func:`nmc.codecs.fullres.fullres_candidates` (the input and, below 24 bits per input vertex,
  its QSlim decimations to 70 % and 50 % of the faces, each with ``t = 2, 4, 6, 8, 12, 16``) and
  the best of them fitted again with a tangent dead zone (:func:`fullres_retry`), the
  best by the search metric, re-measured with 1,000,000 samples; candidate rows as lever
  ``candidate``.
* ``predictor`` — one parallelogram against MULTI (the mean of a vertex's parallelograms, the
  encoder's) at equal ``h = 2^-q`` (q = 11, 12, 13) and ``t = 1, 2, 4, 8``: bytes and errors
  (``--quant-samples``). The ``quant`` part keeps one parallelogram, as when it was measured.
* ``ablation`` — at 130 KB with the ``t`` and tangent dead zone the rd run chose: midpoint
  prediction, the xyz frame (``t = 1``), the fan frame, ``t = 1``, the normal step rounded
  instead of snapped (``snap=False``), and no dead zone (plain tangent rounding at the ``t``
  that is best without one), each fitted to the budget and measured with 1,000,000 samples;
  the no-dead-zone row also at 85 KB, where the dead zone won.
  The rd part's run is the best ``t`` (plain rounding) or that ``t`` fitted again with the dead
  zone of ``--codec auto`` (:data:`nmc.codecs.fullres.AUTO_DEADZONE`, lever ``deadzone``),
  whichever has the lower ``d_pm * d_norm`` under the search metric.

Output: ``benchmarks/results/fullres/quant.json`` (benchmark ``fullres_quant``) and
``benchmarks/results/fullres/predictor.json`` (benchmark ``fullres_predictor``),
``benchmarks/results/fullres/rd.json`` (benchmark ``fullres_rd``: codec ``nmc-fullres`` runs,
``qsdrc`` runs measured here, lever rows) and ``benchmarks/results/fullres/auto.json``
(benchmark ``fullres_auto``: codec ``nmc-fullres-auto``), in the schema of
``benchmarks/results_schema.py``;
``timings.load`` is the 1-minute load average. Resumable: runs already in the files are skipped.

Usage::

    python benchmarks/bm_fullres.py                                   # everything
    python benchmarks/bm_fullres.py --parts quant --meshes armadillo
    python benchmarks/bm_fullres.py --summary                         # tables from the files
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from rd import load as load_mesh_named  # noqa: E402
from report import bd_rate, fullres_predictor_table  # noqa: E402
from results_schema import ResultsFile, Run  # noqa: E402

OUT = HERE / "results" / "fullres"
RD = HERE / "results" / "rd"
MESHES = ("armadillo", "lucy", "horse", "nefertiti")
BUDGETS_KB = (85, 130, 187, 260)
TANGENTS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0)
QUANT_T = (1.0, 2.0, 4.0, 8.0)
#: ``-log2 h`` of the predictor comparison (``h`` 2^-11 … 2^-13: the steps of 85–260 KB).
PREDICTOR_BITS = (11, 12, 13)
SEARCH_SAMPLES = 100_000
SAMPLES = 1_000_000


def _load_file(path: Path, benchmark: str) -> ResultsFile:
    return ResultsFile.open(path, benchmark)


def _metrics(ev, mesh) -> dict:
    m = ev.evaluate(mesh).to_json_dict()
    return {k: m[k] for k in ("d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4")}


def _load() -> float:
    return os.getloadavg()[0]


def part_quant(name: str, samples: int, rf: ResultsFile, path: Path) -> None:
    from nmc.baselines.draco import draco_decode, draco_encode
    from nmc.codecs.fullres import FullresCoder, FullresParams
    from nmc.decode import decompress
    from nmc.metrics import ReferenceEvaluator

    mesh = load_mesh_named(name)
    ev = ReferenceEvaluator(mesh, samples=samples, seed=0)
    coder = FullresCoder(mesh)
    for q in range(10, 20):
        if q <= 16 and not rf.has(mesh=name, codec="draco", variant=f"q{q}"):
            t0 = time.perf_counter()
            data = draco_encode(mesh, q, 10)
            rec = draco_decode(data)
            rf.upsert(Run(name, "draco", bytes=len(data), metrics=_metrics(ev, rec),
                          timings={"seconds": time.perf_counter() - t0, "load": _load()},
                          decoded_faces=rec.n_faces, config={"bits": q, "level": 10},
                          lever="quantization", variant=f"q{q}"))
            rf.save(path)
        for t in QUANT_T:
            if (q > 16 and t == 1.0) or rf.has(mesh=name, codec=f"fullres-t{t:g}",
                                                variant=f"q{q}"):
                continue
            t0 = time.perf_counter()
            enc = coder.encode(FullresParams(1.0 / (2 ** q - 1), t, "parallelogram"),
                               decode=False)
            rec = decompress(enc.data)
            rf.upsert(Run(name, f"fullres-t{t:g}", bytes=enc.n_bytes, metrics=_metrics(ev, rec),
                          timings={"seconds": time.perf_counter() - t0, "load": _load()},
                          decoded_faces=rec.n_faces,
                          config={**enc.params, "sections": enc.sections, "bits": q},
                          lever="quantization", variant=f"q{q}"))
            rf.save(path)
        print(f"{name} q{q} done", file=sys.stderr, flush=True)


def part_predictor(name: str, samples: int, rf: ResultsFile, path: Path) -> None:
    """One parallelogram against MULTI at equal ``(h, t)``: the files' bytes and errors."""
    from nmc.codecs.fullres import FullresCoder, FullresParams
    from nmc.decode import decompress
    from nmc.metrics import ReferenceEvaluator

    mesh = load_mesh_named(name)
    ev = ReferenceEvaluator(mesh, samples=samples, seed=0)
    coder = FullresCoder(mesh)
    for q in PREDICTOR_BITS:
        for t in QUANT_T:
            for pred in ("parallelogram", "multi"):
                variant = f"q{q} t{t:g}"
                if rf.has(mesh=name, codec=f"fullres-{pred}", variant=variant):
                    continue
                t0 = time.perf_counter()
                enc = coder.encode(FullresParams(2.0 ** -q, t, pred), decode=False)
                rec = decompress(enc.data)
                rf.upsert(Run(name, f"fullres-{pred}", bytes=enc.n_bytes,
                              metrics=_metrics(ev, rec),
                              timings={"seconds": time.perf_counter() - t0, "load": _load()},
                              decoded_faces=rec.n_faces,
                              config={**enc.params, "sections": enc.sections, "bits": q},
                              lever="predictor", variant=variant))
                rf.save(path)
        print(f"{name} q{q} done", file=sys.stderr, flush=True)


def _qsdrc_runs(name: str, rf: ResultsFile) -> dict[int, Run]:
    out = {}
    p = RD / f"{name}__qsdrc.json"
    if p.exists():
        for r in ResultsFile.load(p).runs:
            if r.ok and r.budget in {b * 1000 for b in BUDGETS_KB}:
                out[r.budget] = r
    for r in rf.runs:
        if (r.mesh == name and r.codec == "qsdrc" and r.lever is None and r.ok
                and r.budget not in out):
            out[r.budget] = r
    return out


def part_rd(name: str, rf: ResultsFile, path: Path, tangents: tuple[float, ...]) -> None:
    from nmc.baselines import draco_decode
    from nmc.codecs.draco import qsdrc_search
    from nmc.codecs.fullres import AUTO_DEADZONE, FullresCoder
    from nmc.decode import decompress
    from nmc.metrics import ReferenceEvaluator

    mesh = load_mesh_named(name)
    search_ev = ReferenceEvaluator(mesh, samples=SEARCH_SAMPLES, seed=0)
    ev = ReferenceEvaluator(mesh, samples=SAMPLES, seed=0)
    coder = FullresCoder(mesh)
    have = _qsdrc_runs(name, rf)
    search = None

    def trial(budget: int, t: float, deadzone: float, lever: str, variant: str) -> tuple:
        """Fit ``t`` (and ``deadzone``) to the budget, decode, score with the search
        metric, store the row; (score, t, file, decoded, encode s, decode s)."""
        t0 = time.perf_counter()
        enc = coder.fit(budget, t, deadzone=deadzone, decode=False)
        enc_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        rec = decompress(enc.data)
        dec_s = time.perf_counter() - t1
        m = _metrics(search_ev, rec)
        rf.upsert(Run(name, "nmc-fullres", budget=budget, bytes=enc.n_bytes, metrics=m,
                      timings={"encode_s": enc_s, "decode_s": dec_s, "load": _load()},
                      decoded_faces=rec.n_faces,
                      config={**enc.params, "sections": enc.sections,
                              "samples": SEARCH_SAMPLES},
                      lever=lever, variant=variant))
        rf.save(path)
        return m["d_pm_x1e4"] * m["d_norm_deg"], t, enc, rec, enc_s, dec_s

    for kb in BUDGETS_KB:
        budget = kb * 1000
        if budget not in have:
            search = search or qsdrc_search(mesh, seed=0)
            t0 = time.perf_counter()
            res = search.run(budget)
            rec = draco_decode(res.data)
            rf.upsert(Run(name, "qsdrc", budget=budget, bytes=len(res.data),
                          metrics=_metrics(ev, rec),
                          timings={"encode_s": time.perf_counter() - t0, "load": _load()},
                          decoded_faces=rec.n_faces,
                          config={"faces": res.faces, "vertices": res.vertices, "bits": res.bits,
                                  "target_fraction": res.target_fraction,
                                  "decimator": res.decimator}))
            rf.save(path)
        if rf.has(mesh=name, codec="nmc-fullres", budget=budget, lever=None):
            continue
        best = min((trial(budget, t, 0.0, "tangent", f"t{t:g}") for t in tangents),
                   key=lambda r: r[0])
        # the best t once more with the dead zone of --codec auto (nmc.rate._add_fullres)
        retry = trial(budget, best[1], AUTO_DEADZONE, "deadzone",
                      f"t{best[1]:g}-dz{AUTO_DEADZONE:g}")
        _, t, enc, rec, enc_s, dec_s = min([best, retry], key=lambda r: r[0])
        rf.upsert(Run(name, "nmc-fullres", budget=budget, bytes=enc.n_bytes,
                      metrics=_metrics(ev, rec),
                      timings={"encode_s": enc_s, "decode_s": dec_s, "load": _load()},
                      decoded_faces=rec.n_faces,
                      config={**enc.params, "sections": enc.sections, "chosen_tangent": t,
                              "chosen_deadzone": enc.params["deadzone"],
                              "plain_tangent": best[1], "tangents_tried": list(tangents)}))
        rf.save(path)
        print(f"{name} {kb} KB: t = {t:g}, dead zone {enc.params['deadzone']:g}",
              file=sys.stderr, flush=True)


def part_auto(name: str, rf: ResultsFile, path: Path) -> None:  # path: auto.json
    """``nmc-fullres-auto``: the candidates ``--codec auto`` gets (:func:`fullres_candidates`:
    the input and, below 24 bits per vertex, its QSlim decimations to 70 % and 50 %, each with
    t = 2, 4, 6, 8, 12, 16, then the best of them with a tangent dead zone,
    :func:`fullres_retry`), the best by the search metric, re-measured with 1M samples."""
    from nmc.codecs.fullres import fullres_candidates, fullres_retry
    from nmc.decode import decompress
    from nmc.metrics import ReferenceEvaluator

    mesh = load_mesh_named(name)
    search_ev = ReferenceEvaluator(mesh, samples=SEARCH_SAMPLES, seed=0)
    ev = None
    coders: dict = {}
    for kb in BUDGETS_KB:
        budget = kb * 1000
        if rf.has(mesh=name, codec="nmc-fullres-auto", budget=budget, lever=None):
            continue
        ev = ev or ReferenceEvaluator(mesh, samples=SAMPLES, seed=0)
        t0 = time.perf_counter()
        cands = fullres_candidates(mesh, budget, coders=coders)
        enc_s = time.perf_counter() - t0
        rows = []

        def score(enc, rows=rows, budget=budget) -> None:
            m = _metrics(search_ev, enc.mesh)
            rows.append((m["d_pm_x1e4"] * m["d_norm_deg"], enc))
            p = enc.params
            dz = f"-dz{p['deadzone']:g}" if p["deadzone"] else ""
            rf.upsert(Run(name, "nmc-fullres-auto", budget=budget, bytes=enc.n_bytes,
                          metrics=m, timings={"load": _load()}, decoded_faces=enc.mesh.n_faces,
                          config={**p, "samples": SEARCH_SAMPLES}, lever="candidate",
                          variant=f"f{p['face_fraction']:g}-t{p['tangent']:g}{dz}"))

        for enc in cands:
            score(enc)
        if rows:  # the best once more with a tangent dead zone, as --codec auto does
            t0 = time.perf_counter()
            retry = fullres_retry(min(rows, key=lambda r: r[0])[1], budget, coders)
            enc_s += time.perf_counter() - t0
            if retry is not None:
                score(retry)
                cands.append(retry)
        _, enc = min(rows, key=lambda r: r[0])
        t1 = time.perf_counter()
        rec = decompress(enc.data)
        dec_s = time.perf_counter() - t1
        rf.upsert(Run(name, "nmc-fullres-auto", budget=budget, bytes=enc.n_bytes,
                      metrics=_metrics(ev, rec),
                      timings={"encode_s": enc_s, "decode_s": dec_s, "load": _load()},
                      decoded_faces=rec.n_faces,
                      config={**enc.params, "sections": enc.sections,
                              "chosen_tangent": enc.params["tangent"],
                              "candidates": len(cands)}))
        rf.save(path)
        print(f"{name} {kb} KB auto: f = {enc.params['face_fraction']:g}, "
              f"t = {enc.params['tangent']:g}, dead zone {enc.params['deadzone']:g}",
              file=sys.stderr, flush=True)


def part_ablation(name: str, rf: ResultsFile, path: Path, kb: int = 130,
                  only: tuple[str, ...] | None = None) -> None:
    from nmc.codecs.fullres import FullresCoder
    from nmc.decode import decompress
    from nmc.metrics import ReferenceEvaluator

    budget = kb * 1000
    ref = [r for r in rf.runs if r.mesh == name and r.codec == "nmc-fullres"
           and r.budget == budget and r.lever is None]
    if not ref:
        print(f"{name}: no rd run at {kb} KB; run --parts rd first", file=sys.stderr)
        return
    t = float(ref[0].config["chosen_tangent"])
    if "chosen_deadzone" not in ref[0].config:
        print(f"{name}: the rd run at {kb} KB predates the dead zone; delete it and run "
              "--parts rd again", file=sys.stderr)
        return
    dz = float(ref[0].config["chosen_deadzone"])
    plain = float(ref[0].config["plain_tangent"])  # the best t of plain tangent rounding
    rows = {"midpoint": dict(tangent=t, predictor="midpoint", deadzone=dz),
            "frame-xyz": dict(tangent=1.0, frame="xyz"),
            "frame-fan": dict(tangent=t, frame="fan", deadzone=dz),
            "t1": dict(tangent=1.0, deadzone=dz),
            "no-snap": dict(tangent=t, snap=False, deadzone=dz),
            "no-deadzone": dict(tangent=plain)}
    mesh = load_mesh_named(name)
    ev = None
    coder = None
    for variant, kw in rows.items():
        if (only is not None and variant not in only) or rf.has(
                mesh=name, lever="ablation", variant=variant, budget=budget):
            continue
        ev = ev or ReferenceEvaluator(mesh, samples=SAMPLES, seed=0)
        coder = coder or FullresCoder(mesh)
        t0 = time.perf_counter()
        tan = kw.pop("tangent")
        enc = coder.fit(budget, tan, decode=False, **kw)
        rec = decompress(enc.data)
        rf.upsert(Run(name, "nmc-fullres", budget=budget, bytes=enc.n_bytes,
                      metrics=_metrics(ev, rec),
                      timings={"seconds": time.perf_counter() - t0, "load": _load()},
                      decoded_faces=rec.n_faces, config={**enc.params, "reference_tangent": t},
                      lever="ablation", variant=variant))
        rf.save(path)


def _interp_bytes(curve: list[tuple[float, float]], d: float) -> float | None:
    """Bytes at distortion ``d`` on a (bytes, distortion) curve, log-log linear; None outside."""
    pts = sorted((math.log(dd), math.log(b)) for b, dd in curve if dd and dd > 0)
    xs = np.array([p[0] for p in pts])
    ys = np.array([p[1] for p in pts])
    ld = math.log(d)
    if ld < xs.min() or ld > xs.max():
        return None
    return float(math.exp(np.interp(ld, xs, ys)))


def summary(meshes: tuple[str, ...]) -> str:
    """The tables of ``benchmarks/results/fullres/summary.md`` (per-t and candidate rows are in
    the JSON files only)."""
    lines = ["# FULLRES benchmark tables (`python benchmarks/bm_fullres.py --summary`; per-t and "
             "candidate rows omitted, they are in the JSON files)\n"]
    qf = OUT / "quant.json"
    if qf.exists():
        rf = ResultsFile.load(qf)
        lines.append("## Equal quantization and equal error against Draco cl10 "
                     "(FULLRES bytes / Draco bytes)\n")
        lines.append("| mesh | q | Draco B | d_pm / d_norm | t=1 equal q | "
                     + " | ".join(f"t={t:g} @d_pm / @d_norm" for t in QUANT_T) + " |")
        lines.append("|---|---|---|---|---|" + "---|" * len(QUANT_T))
        for name in meshes:
            dr = {r.config["bits"]: r for r in rf.runs if r.mesh == name and r.codec == "draco"}
            for q in sorted(dr):
                d = dr[q]
                cells = []
                t1 = [r for r in rf.runs if r.mesh == name and r.codec == "fullres-t1"
                      and r.config.get("bits") == q]
                eq = f"{t1[0].bytes / d.bytes:.3f}" if t1 else "-"
                for t in QUANT_T:
                    cur = [r for r in rf.runs if r.mesh == name and r.codec == f"fullres-t{t:g}"]
                    bp = _interp_bytes([(r.bytes, r.d_pm) for r in cur], d.d_pm)
                    bn = _interp_bytes([(r.bytes, r.d_norm) for r in cur], d.d_norm)
                    cells.append(("-" if bp is None else f"{bp / d.bytes:.3f}") + " / "
                                 + ("-" if bn is None else f"{bn / d.bytes:.3f}"))
                lines.append(f"| {name} | {q} | {d.bytes} | {d.d_pm:.3f} / {d.d_norm:.3f} | "
                             f"{eq} | " + " | ".join(cells) + " |")
        lines.append("")
    pp = OUT / "predictor.json"
    if pp.exists():
        lines += ["## MULTI against one parallelogram at equal (h = 2^-q, t): GEOMETRY bytes "
                  "ratio (d_pm, d_norm ratios)\n", fullres_predictor_table(ResultsFile.load(pp)),
                  ""]
    rp = OUT / "rd.json"
    if rp.exists():
        rf = ResultsFile.load(rp)
        af = OUT / "auto.json"
        sources = {"nmc-fullres": rf, "nmc-fullres-auto": ResultsFile.load(af)
                   if af.exists() else ResultsFile("fullres_auto")}
        for codec, src in sources.items():
            lines.append(f"## {codec} against QS-DRC (d_pm x1e4 / d_norm deg, bytes; 1M "
                         "samples)\n")
            lines.append("| mesh | budget | QS-DRC | FULLRES (faces fraction, t) | d_pm change "
                         "| d_norm change |")
            lines.append("|---|---|---|---|---|---|")
            bd = []
            for name in meshes:
                qs = _qsdrc_runs(name, rf)
                fr = {r.budget: r for r in src.runs if r.mesh == name and r.codec == codec
                      and r.lever is None and r.ok}
                for b in sorted(fr):
                    f, a = fr[b], qs.get(b)
                    if a is None:
                        continue
                    lines.append(
                        f"| {name} | {b // 1000} KB | {a.d_pm:.4f} / {a.d_norm:.4f}, {a.bytes} "
                        f"| {f.d_pm:.4f} / {f.d_norm:.4f}, {f.bytes} "
                        f"({f.config.get('face_fraction', 1.0):g}, "
                        f"t={f.config['chosen_tangent']:g}) | "
                        f"{100 * (f.d_pm / a.d_pm - 1):+.1f} % | "
                        f"{100 * (f.d_norm / a.d_norm - 1):+.1f} % |")
                ft = [fr[b] for b in sorted(fr)]
                at = [qs[b] for b in sorted(qs)]
                if len(ft) >= 3 and len(at) >= 3:
                    bd.append((name,
                               bd_rate([r.bytes for r in ft], [r.d_pm for r in ft],
                                       [r.bytes for r in at], [r.d_pm for r in at]),
                               bd_rate([r.bytes for r in ft], [r.d_norm for r in ft],
                                       [r.bytes for r in at], [r.d_norm for r in at])))
            lines.append(f"\nBD-rate of {codec} over 85–260 KB against QS-DRC (pchip, "
                         "benchmarks/report.py):\n")
            lines.append("| mesh | BD-rate d_pm | BD-rate d_norm |")
            lines.append("|---|---|---|")
            for name, p, n in bd:
                def fmt(v):
                    return "n/a" if v is None else f"{v:+.1f} %"
                lines.append(f"| {name} | {fmt(p)} | {fmt(n)} |")
            lines.append("")
        lines.append("\n## Ablations (1M samples)\n")
        lines.append("| mesh | budget | lever | variant | bytes | d_pm | d_norm |")
        lines.append("|---|---|---|---|---|---|---|")
        for r in sorted((r for r in rf.runs if r.lever == "ablation" and r.ok),
                        key=lambda r: (r.mesh, r.budget, r.lever, r.variant or "")):
            lines.append(f"| {r.mesh} | {r.budget // 1000} KB | {r.lever} | {r.variant} | "
                         f"{r.bytes} | {r.d_pm:.4f} | {r.d_norm:.4f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default=",".join(MESHES))
    ap.add_argument("--parts", default="quant,predictor,rd,auto,ablation")
    ap.add_argument("--quant-samples", type=int, default=200_000)
    ap.add_argument("--tangents", default=",".join(f"{t:g}" for t in TANGENTS))
    ap.add_argument("--summary", action="store_true", help="print the tables and exit")
    args = ap.parse_args(argv)
    meshes = tuple(m for m in args.meshes.split(",") if m)
    if args.summary:
        text = summary(meshes)
        if meshes == MESHES:  # the stored summary covers every mesh
            (OUT / "summary.md").write_text(text + "\n")
        print(text)
        return 0
    parts = set(args.parts.split(","))
    tangents = tuple(float(t) for t in args.tangents.split(","))
    qpath, rpath, apath = OUT / "quant.json", OUT / "rd.json", OUT / "auto.json"
    ppath = OUT / "predictor.json"
    for name in meshes:
        if "predictor" in parts:
            rf = _load_file(ppath, "fullres_predictor")
            rf.meta.update({"samples": args.quant_samples, "seed": 0})
            part_predictor(name, args.quant_samples, rf, ppath)
        if "quant" in parts:
            rf = _load_file(qpath, "fullres_quant")
            rf.meta.update({"samples": args.quant_samples, "seed": 0})
            part_quant(name, args.quant_samples, rf, qpath)
        if "rd" in parts:
            rf = _load_file(rpath, "fullres_rd")
            rf.meta.update({"samples": SAMPLES, "search_samples": SEARCH_SAMPLES, "seed": 0})
            part_rd(name, rf, rpath, tangents)
        if "auto" in parts:
            rf = _load_file(apath, "fullres_auto")
            rf.meta.update({"samples": SAMPLES, "search_samples": SEARCH_SAMPLES, "seed": 0})
            part_auto(name, rf, apath)
        if "ablation" in parts:
            rf = _load_file(rpath, "fullres_rd")
            part_ablation(name, rf, rpath)
            part_ablation(name, rf, rpath, kb=85, only=("no-deadzone",))  # where it won
    print(summary(meshes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
