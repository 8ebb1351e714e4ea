"""Encoder time, memory and quality of ``nmc compress --effort`` against QS-DRC and the old search.

Per mesh and budget, each variant runs as its own child process (so its peak memory is its own):

* ``qsdrc``: ``python -m nmc baseline qsdrc MESH --size B -o X.drc``;
* ``fast``, ``default``, ``best``: ``python -m nmc compress MESH --size B --effort E -o F.nmc``;
* ``today`` (with ``--today-src DIR``): ``python -m nmc compress MESH --size B -o F.nmc`` with
  ``PYTHONPATH=DIR``, the ``src/`` of a checkout of the release before ``--effort`` (whose search
  is ``--effort best``'s, with its slower stages).

For each: wall time of the child and its peak resident memory (``ru_maxrss`` of ``os.wait4``: the
child and every process it waited for, e.g. the igl.qslim child), the one-minute load average
before it started, and then ``python -m nmc eval MESH OUT`` (``--samples`` per direction; the
paper's 1M by default) for d_pm and d_norm. A run's face cap (``--max-faces``; today had none)
is part of its identity. The summary (``meta.summary``, :func:`summary`) has, per mesh and
under one cap at a time: the times of fast and default relative to qsdrc (default cap) and to
today (no cap; or to best under the default cap when there is no today), fast's d_pm relative
to default's, default against best under the default cap (the search alone), and the BD-rate of
the variants against today (or best) over the budgets, on d_pm and on d_norm
(``report.bd_rate``, pchip; needs three budgets).

``--levers`` measures the levers one by one on the first mesh at the first budget, in this
process (``meta.levers``): the step of one wavelet candidate by bisection with full encodes (the
former path), by bisection on a :class:`~nmc.codecs.wavelet.StepSizer` and by the rate model
(seconds, sizings, bytes); one candidate's search metric at the screening and at the full sample
count; the QS-DRC search on its full and its reduced grid, and igl.qslim in one child per target
against one child for all; and the several-budget run (``compress --size 8KB,16KB,32KB``) against
one ``compress`` per budget (wall time of the child processes).

Usage::

    python benchmarks/bm_encode.py --meshes armadillo --budgets 8,16,32 --today-src ../main/src
    python benchmarks/bm_encode.py --meshes stanford_dragon --variants default,today \\
        --today-src ../release/src --max-faces none      # no face cap, as the release had
    python benchmarks/bm_encode.py --meshes armadillo --budgets 16 --levers
    python benchmarks/bm_encode.py --meshes armadillo,igea --budgets 16 --variants fast,default

Writes ``benchmarks/results/encode.json`` (``benchmarks/results_schema.py``; rows are upserted,
so runs add up) and prints a table. The machine's load changes every time: compare the times of
one mesh and budget, measured one after the other.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
from bm_decode import mesh_path  # noqa: E402
from results_schema import ResultsFile, Run  # noqa: E402

OUT = REPO / "benchmarks" / "results" / "encode.json"
VARIANTS = ("qsdrc", "fast", "default", "best", "today")


def run_child(cmd: list[str], env: dict[str, str]) -> tuple[int, float, float, str]:
    """(exit status, wall seconds, peak RSS in MB of the child and its children, stdout)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        text, tail = out.read().decode(), err.read().decode()
    if proc.returncode != 0:
        text = tail.strip().splitlines()[-1] if tail.strip() else f"exit {proc.returncode}"
    return proc.returncode, wall, usage.ru_maxrss / 1024.0, text


def measure(mesh: str, budget: int, variant: str, args, workdir: Path) -> Run:
    src = mesh_path(mesh)
    env = dict(os.environ)
    py = [sys.executable, "-m", "nmc"]
    if variant == "qsdrc":
        out = workdir / f"{mesh}_{budget}_{variant}.drc"
        cmd = [*py, "baseline", "qsdrc", str(src), "--size", str(budget), "-o", str(out),
               "--force", "--json"]
        codec = "qsdrc"
    else:
        out = workdir / f"{mesh}_{budget}_{variant}.nmc"
        cmd = [*py, "compress", str(src), "--size", str(budget), "-o", str(out), "--force",
               "--json"]
        if variant == "today":
            env["PYTHONPATH"] = str(Path(args.today_src).resolve())
        else:
            cmd += ["--effort", variant]
            if args.max_faces != "default":
                cmd += ["--max-faces", args.max_faces]
        codec = "nmc"
    load = os.getloadavg()[0]
    rc, wall, peak, text = run_child(cmd, env)
    timings = {"encode_s": wall, "peak_mb": peak, "load": load}
    cap = {} if variant == "qsdrc" else {
        "max_faces": "none (the release had no cap)" if variant == "today" else args.max_faces}
    if rc != 0:
        return Run(mesh, codec, budget, timings=timings, variant=variant, config=cap,
                   error=text[-300:])
    info = json.loads(text)
    config = {k: info.get(k) for k in ("codec", "params", "candidates", "faces", "bits")
              if k in info} | cap
    ev = subprocess.run([*py, "eval", str(src), str(out), "--json", "--samples",
                         str(args.samples)], capture_output=True, text=True, env=dict(os.environ))
    if ev.returncode != 0:
        return Run(mesh, codec, budget, bytes=out.stat().st_size, timings=timings,
                   variant=variant, config=config, error=f"eval: {ev.stderr.strip()[-300:]}")
    m = json.loads(ev.stdout)
    metrics = {k: m[k] for k in ("d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4")}
    return Run(mesh, codec, budget, bytes=out.stat().st_size, metrics=metrics, timings=timings,
               decoded_faces=info.get("decoded_faces", info.get("faces")), config=config,
               variant=variant)


def face_cap(run: Run) -> str:
    """``"default"``, ``"none"`` or N: the face cap a run was encoded under (QS-DRC: default;
    today: none, the release had no cap)."""
    if run.variant == "today":
        return "none"
    cap = str(run.config.get("max_faces", "default"))
    return "none" if cap.startswith("none") else cap


def identity(run: Run) -> tuple:
    """What a new run replaces: the same variant, mesh, budget and face cap."""
    return run.variant, run.mesh, run.budget, face_cap(run)


def summary(doc: ResultsFile, mesh: str) -> dict:
    """Time ratios, fast's d_pm against default's and BD-rates, from the stored runs.

    Runs are compared only under the same face cap: fast, default and QS-DRC under the
    encoder's default cap; the variants against today (which had none) under none
    (``--max-faces none`` runs), against best (without today) under the default cap.
    """
    from report import bd_rate

    mine = [r for r in doc.runs if r.mesh == mesh and r.ok]
    capped = {(r.variant, r.budget): r for r in mine if face_cap(r) == "default"}
    uncapped = {(r.variant, r.budget): r for r in mine if face_cap(r) == "none"}
    ref = "today" if any(v == "today" for v, _ in uncapped) else "best"
    same = uncapped if ref == "today" else capped  # runs compared with the reference
    out: dict = {"reference": ref, "budgets": {}}
    for b in sorted({r.budget for r in mine if r.budget is not None}):
        row = {}
        for v in ("fast", "default"):
            if (v, b) in capped and ("qsdrc", b) in capped:
                row[f"{v}_over_qsdrc_time"] = (capped[(v, b)].timings["encode_s"]
                                               / capped[("qsdrc", b)].timings["encode_s"])
            if (v, b) in same and (ref, b) in same:
                row[f"{v}_over_{ref}_time"] = (same[(v, b)].timings["encode_s"]
                                               / same[(ref, b)].timings["encode_s"])
        if ("fast", b) in capped and ("default", b) in capped:
            row["fast_over_default_d_pm"] = capped[("fast", b)].d_pm / capped[("default", b)].d_pm
        for v in ("fast", "default", "best"):
            if (v, b) in same and (ref, b) in same and v != ref:
                row[f"{v}_over_{ref}_d_pm"] = same[(v, b)].d_pm / same[(ref, b)].d_pm
        if ref == "today" and ("default", b) in capped and ("best", b) in capped:
            # the search alone: the same code and cap, default's candidates against all
            d, e = capped[("default", b)], capped[("best", b)]
            row["default_over_best_time"] = d.timings["encode_s"] / e.timings["encode_s"]
            row["default_over_best_d_pm"] = d.d_pm / e.d_pm
        out["budgets"][str(b)] = row
    anchor = [same[k] for k in sorted(same) if k[0] == ref]
    for v in ("fast", "default", "best"):
        test = [same[k] for k in sorted(same) if k[0] == v]
        if v == ref or not test:
            continue
        for key in ("d_pm_x1e4", "d_norm_deg"):
            out[f"bd_rate_{v}_vs_{ref}_{key}"] = bd_rate(
                [r.bytes for r in test], [r.metrics[key] for r in test],
                [r.bytes for r in anchor], [r.metrics[key] for r in anchor])
    return out


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def levers(mesh: str, budget: int, samples: int) -> dict:
    """Each lever alone (see the module docstring); seconds in this process."""
    from dataclasses import replace

    from nmc.baselines.qsdrc import QSDRCConfig, QSDRCSearch, decimate
    from nmc.codecs.wavelet import CODEC, WaveletParams
    from nmc.effort import fit_step, plan_for
    from nmc.mesh.io import load_mesh
    from nmc.metrics import ReferenceEvaluator
    from nmc.remesh import Remesher

    m = load_mesh(mesh_path(mesh))
    rm = Remesher(m)
    out: dict = {"mesh": mesh, "budget": budget, "load": os.getloadavg()[0]}
    p = WaveletParams(int(0.55 * budget / 4), 2, "draco", 10)
    rm.remesh(p.coarse_vertices, p.subdivisions, p.base_coding, p.base_bits, p.targets,
              p.wavelet.scheme)

    def bisect(size_at):
        lo, hi, n = -20.0, -2.0, 0
        for _ in range(13):
            mid = 0.5 * (lo + hi) if n else hi
            n += 1
            if size_at(2.0**mid) <= budget:
                hi = mid
            else:
                lo = mid
        return 2.0**hi, n

    def full(step):
        return CODEC.encode(rm, replace(p, wavelet=replace(p.wavelet, step=step)),
                            decode=False).n_bytes

    (step, n), t = _timed(lambda: bisect(full))
    out["step_bisect_full_encodes"] = {"seconds": t, "sizings": n, "bytes": full(step)}
    sizer = CODEC.sizer(rm, p)
    (step, n), t = _timed(lambda: bisect(sizer))
    out["step_bisect_sizer"] = {"seconds": t, "sizings": n, "bytes": sizer(step)}
    for eff in ("default", "fast"):
        pl = plan_for(eff)
        sizer = CODEC.sizer(rm, p)
        res, t = _timed(lambda s=sizer, pl=pl: fit_step(s, budget, s.fixed_bytes, tol=pl.step_tol,
                                                         max_sizings=pl.max_sizings))
        out[f"step_rate_model_{eff}"] = {"seconds": t, "sizings": res.sizings,
                                         "bytes": res.n_bytes}
    enc = CODEC.encode(rm, replace(p, wavelet=replace(p.wavelet, step=step)))
    for n_s in (plan_for("default").screen_samples, 100_000):
        ev, tb = _timed(lambda n_s=n_s: ReferenceEvaluator(rm.mesh, samples=n_s, seed=0))
        met, te = _timed(lambda ev=ev: ev.evaluate(enc.mesh))
        out[f"score_{n_s}"] = {"build_s": tb, "evaluate_s": te, "d_pm_x1e4": met.d_pm * 1e4}
    cfg = QSDRCConfig(search_samples=100_000, samples=100_000)
    search = QSDRCSearch(m, cfg, progress=False)
    _, t_dec = _timed(lambda: search.decimation(search.targets[0]))
    res, t_full = _timed(lambda: search.run(budget))
    search2 = QSDRCSearch(m, cfg, progress=False)
    search2._decimations = dict(search._decimations)
    res2, t_top = _timed(lambda: search2.run(budget, grid="top"))
    out["qsdrc_full_grid"] = {"seconds": t_full, "evaluated": len(res.evaluated),
                              "d_pm_x1e4": res.d_pm_x1e4}
    out["qsdrc_top_grid"] = {"seconds": t_top, "evaluated": len(res2.evaluated),
                             "d_pm_x1e4": res2.d_pm_x1e4}
    out["qslim_one_child_all_targets_s"] = t_dec
    _, t_each = _timed(lambda: [decimate(search.mesh, t) for t in search.targets
                                if t < search.mesh.n_faces])
    out["qslim_one_child_per_target_s"] = t_each
    src = mesh_path(mesh)
    py = [sys.executable, "-m", "nmc", "compress", str(src), "--force", "-q"]
    kb = [8, 16, 32]
    with tempfile.TemporaryDirectory() as tmp:
        _, t_multi, peak, _ = run_child([*py, "--size", ",".join(f"{k}KB" for k in kb), "-o",
                                         f"{tmp}/m_{{size}}.nmc"], dict(os.environ))
        t_sep = sum(run_child([*py, "--size", f"{k}KB", "-o", f"{tmp}/s{k}.nmc"],
                              dict(os.environ))[1] for k in kb)
    out["sizes_8_16_32_one_run_s"] = t_multi
    out["sizes_8_16_32_one_run_peak_mb"] = peak
    out["sizes_8_16_32_three_runs_s"] = t_sep
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", default="armadillo", help="comma-separated mesh names")
    ap.add_argument("--budgets", default="8,16,32", help="comma-separated budgets in KB")
    ap.add_argument("--variants", default="qsdrc,fast,default,best",
                    help=f"comma-separated, of {', '.join(VARIANTS)} (today needs --today-src)")
    ap.add_argument("--today-src", default=None,
                    help="src/ of a checkout of the release before --effort (adds 'today')")
    ap.add_argument("--samples", type=int, default=1_000_000,
                    help="metric samples per direction of nmc eval (default: 1000000)")
    ap.add_argument("--max-faces", default="default",
                    help="decoded-face cap of the effort variants: 'default' (the encoder's, 2x "
                         "the input's faces), 'none' (the release before --effort had no cap: "
                         "compare searches without it) or N")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--levers", action="store_true",
                    help="measure the levers one by one instead (first mesh, first budget)")
    args = ap.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    if args.today_src and "today" not in variants:
        variants.append("today")
    bad = [v for v in variants if v not in VARIANTS]
    if bad or ("today" in variants and not args.today_src):
        raise SystemExit(f"unknown variants {bad}" if bad else "today needs --today-src DIR")
    doc = ResultsFile.open(args.out, "encode")
    doc.meta.update(samples=args.samples, cpus=os.cpu_count(),
                    command="python benchmarks/bm_encode.py " + " ".join(argv or sys.argv[1:]))
    meshes = [m for m in args.meshes.split(",") if m]
    if args.levers:
        kb = int(args.budgets.split(",")[0])
        doc.meta.setdefault("levers", {})[f"{meshes[0]}_{kb}KB"] = levers(meshes[0], kb * 1000,
                                                                           args.samples)
        doc.save(args.out)
        print(json.dumps(doc.meta["levers"], indent=1))
        return 0
    with tempfile.TemporaryDirectory(prefix="nmc-bm-encode-") as tmp:
        for mesh in meshes:
            for kb in [int(b) for b in args.budgets.split(",") if b]:
                for v in variants:
                    run = measure(mesh, kb * 1000, v, args, Path(tmp))
                    doc.upsert(run, key=identity)
                    doc.meta.setdefault("summary", {})[mesh] = summary(doc, mesh)
                    doc.save(args.out)
                    t = run.timings
                    print(f"{mesh:>12} {kb:>4} KB {v:>8}: {t['encode_s']:7.1f} s "
                          f"{t['peak_mb']:7.0f} MB load {t['load']:4.1f}  "
                          + (f"{run.bytes} B d_pm {run.d_pm:.3f} d_norm {run.d_norm:.2f}"
                             if run.ok else f"error {run.error}"), flush=True)
    print(json.dumps(doc.meta.get("summary", {}), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
