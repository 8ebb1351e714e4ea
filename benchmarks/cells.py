"""Ablations over fixed wavelet cells: one remesh ``(V, s)`` of one mesh at one budget, coded by
several encoder variants at the same bytes (``bm_quantizer.py``, ``bm_base_coding.py``).

A cell's remesh is the one the stored RD table (``benchmarks/results/rd/<mesh>__nmc.json``) held
for that budget when the cell was first measured (each run records it), or ``--cells`` given by
hand. For every variant the quantization step is bisected for the largest file within the
budget (:func:`nmc.rate.fit_wavelet_step`), the file decoded and scored with 1,000,000 samples
per direction (seed 0, the metric of ``rd.py``). Results are resumable: a (mesh, budget,
variant) already in the results file is kept.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_schema import ResultsFile, Run  # noqa: E402

SHARED = HERE.parent.parent / "shared" / "meshes"
SAMPLES = 1_000_000
#: The six meshes of the RD tables (``benchmarks/rd.py``).
RD_MESHES = ("armadillo", "horse", "igea", "lucy", "nefertiti", "stanford_dragon")


def rd_cell(mesh: str, budget: int) -> tuple[int, int] | None:
    """(V, s) of the wavelet file the stored RD table holds for ``mesh`` at ``budget``."""
    path = HERE / "results" / "rd" / f"{mesh}__nmc.json"
    if not path.exists():
        return None
    for run in ResultsFile.load(path).runs:
        params = run.config.get("params", run.config)
        if run.budget == budget and params.get("codec") == "wavelet":
            return int(params["coarse_vertices"]), int(params["subdivisions"])
    return None


def arguments(doc: str, meshes: Sequence[str], out: Path, cells: str = "") -> argparse.Namespace:
    """The command line every cell ablation takes (``cells``: the default ``--cells``)."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--meshes", default=",".join(meshes))
    ap.add_argument("--budgets", default="8,16,32", help="KB (1 KB = 1000 bytes)")
    ap.add_argument("--cells", default=cells, help="MESH:KB:V:S,... instead of the RD tables' "
                    "choice for those (mesh, budget)")
    ap.add_argument("--samples", type=int, default=SAMPLES)
    ap.add_argument("--out", type=Path, default=out)
    return ap.parse_args()


def run_cells(args: argparse.Namespace, script: str, benchmark: str, lever: str,
              variants: Sequence[tuple[str, object]],
              encode: Callable[[object, int, int, int, object], object],
              describe: Callable[[object, object], dict]) -> ResultsFile:
    """Measure every variant on every cell of ``args`` and save each run as it is made.

    ``encode(remesher, v, s, budget, variant)`` returns the :class:`~nmc.codecs.Encoded` file
    (decoded); ``describe(enc, variant)`` the run's ``config`` entries beyond ``(V, s)``.
    """
    from nmc.mesh.io import load_mesh
    from nmc.metrics import ReferenceEvaluator
    from nmc.remesh import Remesher

    given = {}
    for tok in filter(None, args.cells.split(",")):
        m, kb, v, s = tok.split(":")
        given[(m, int(kb) * 1000)] = (int(v), int(s))
    res = ResultsFile.open(args.out, benchmark, {"samples": args.samples})
    res.meta["command"] = " ".join(["python", f"benchmarks/{script}", *sys.argv[1:]])
    budgets = [int(b) * 1000 for b in args.budgets.split(",")]
    for name in args.meshes.split(","):
        todo = [(b, given.get((name, b)) or rd_cell(name, b)) for b in budgets]
        todo = [(b, c) for b, c in todo if c is not None and not all(
            res.has(mesh=name, budget=b, variant=v[0]) for v in variants)]
        if not todo:
            continue
        mesh = load_mesh(next(iter(sorted(SHARED.glob(f"{name}.*")))))
        ev = ReferenceEvaluator(mesh, samples=args.samples, seed=0)
        rem = Remesher(mesh)
        for budget, (v, s) in todo:
            for label, variant in variants:
                if res.has(mesh=name, budget=budget, variant=label):
                    continue
                t0 = time.perf_counter()
                try:
                    enc = encode(rem, v, s, budget, variant)
                except Exception as e:  # noqa: BLE001 - a variant that cannot code this cell
                    run = Run(mesh=name, codec="nmc-wavelet", budget=budget, lever=lever,
                              variant=label, error=f"{type(e).__name__}: {e}",
                              config={"coarse_vertices": v, "subdivisions": s})
                    print(f"{name} {budget // 1000} KB ({v}, {s}) {label}: {run.error}",
                          flush=True)
                else:
                    m = ev.evaluate(enc.mesh)
                    run = Run(mesh=name, codec="nmc-wavelet", budget=budget, bytes=enc.n_bytes,
                              metrics=m.to_json_dict(), decoded_faces=enc.mesh.n_faces,
                              timings={"seconds": time.perf_counter() - t0,
                                       "load": os.getloadavg()[0]},
                              config={"coarse_vertices": v, "subdivisions": s,
                                      **describe(enc, variant)},
                              lever=lever, variant=label)
                    print(f"{name} {budget // 1000} KB ({v}, {s}) {label}: {enc.n_bytes} B, "
                          f"d_pm {run.d_pm:.4f}, d_norm {run.d_norm:.4f}", flush=True)
                res.upsert(run)
                res.save(args.out)
    return res


def summary(res: ResultsFile, labels: Sequence[str], reference: str) -> dict:
    """Per variant: mean change of d_pm, d_norm and d_pm x d_norm against ``reference`` of the
    same cell (in %), over the cells that have both."""
    ref = {(r.mesh, r.budget): r for r in res.runs if r.variant == reference and r.ok}
    out = {}
    for label in labels:
        if label == reference:
            continue
        rows = [(r, ref[(r.mesh, r.budget)]) for r in res.runs
                if r.variant == label and r.ok and (r.mesh, r.budget) in ref]
        if rows:
            out[label] = {
                "cells": len(rows),
                "d_pm_pct": 100 * sum(r.d_pm / b.d_pm - 1 for r, b in rows) / len(rows),
                "d_norm_pct": 100 * sum(r.d_norm / b.d_norm - 1 for r, b in rows) / len(rows),
                "product_pct": 100 * sum(r.d_pm * r.d_norm / (b.d_pm * b.d_norm) - 1
                                         for r, b in rows) / len(rows)}
    return out


def print_summary(res: ResultsFile, labels: Sequence[str], reference: str) -> None:
    print(json.dumps(summary(res, labels, reference), indent=1))
