"""The wavelet coder's quantizer: dead zone against rate-distortion optimized (RDO), same bytes.

Each cell is one remesh ``(V, s)`` of one mesh at one budget: the configuration the stored RD
table (``benchmarks/results/rd/<mesh>__nmc.json``) held there when the cell was first measured
(each run records it; the stored cells are those of the dead-zone encoder's table), or
``--cells`` given by hand.
For every variant the quantization step is bisected for the largest file within the budget
(:func:`nmc.rate.fit_wavelet_step`), the file decoded and scored with 1,000,000 samples per
direction (seed 0, the metric of ``rd.py``). Variants:

* ``dead zone 1/3`` and ``0.5`` (plain rounding): :func:`nmc.wavelet.quantize` with that
  rounding offset (``WaveletConfig(rdo=0, deadzone=...)``; 1/3 was the default before RDO);
* ``RDO w``: :func:`nmc.wavelet.quantize_rdo` with rate weight ``w``
  (:data:`nmc.wavelet.RDO_WEIGHT` is the default).

The decoder is the same for all: only the integers the encoder picks differ.

Usage::

    python benchmarks/bm_quantizer.py                      # 5 meshes x 8, 16, 32 KB
    python benchmarks/bm_quantizer.py --meshes lucy --budgets 16 --cells lucy:16:2200:3

Writes ``benchmarks/results/ablation/quantizer.json`` (:mod:`results_schema`, ``benchmark:
"quantizer"``; resumable: a (mesh, budget, variant) already there is kept) and prints a table.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = HERE.parent
SHARED = REPO.parent / "shared" / "meshes"
OUT = HERE / "results" / "ablation" / "quantizer.json"
MESHES = ("armadillo", "horse", "igea", "lucy", "nefertiti")
SAMPLES = 1_000_000
#: (name, rdo weight, dead-zone offset)
VARIANTS = (("dead zone 1/3", 0.0, 1.0 / 3.0), ("dead zone 0.5 (plain rounding)", 0.0, 0.5),
            ("RDO 0.05", 0.05, 1.0 / 3.0), ("RDO 0.1", 0.1, 1.0 / 3.0),
            ("RDO 0.15", 0.15, 1.0 / 3.0))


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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--meshes", default=",".join(MESHES))
    ap.add_argument("--budgets", default="8,16,32", help="KB (1 KB = 1000 bytes)")
    ap.add_argument("--cells", default="", help="MESH:KB:V:S,... instead of the RD tables' "
                    "choice for those (mesh, budget)")
    ap.add_argument("--samples", type=int, default=SAMPLES)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    from dataclasses import replace

    from nmc.codecs.wavelet import WaveletParams
    from nmc.mesh.io import load_mesh
    from nmc.metrics import ReferenceEvaluator
    from nmc.rate import fit_wavelet_step
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    given = {}
    for tok in filter(None, args.cells.split(",")):
        m, kb, v, s = tok.split(":")
        given[(m, int(kb) * 1000)] = (int(v), int(s))
    res = ResultsFile.open(args.out, "quantizer", {"samples": args.samples})
    res.meta["command"] = " ".join(["python", "benchmarks/bm_quantizer.py", *sys.argv[1:]])
    budgets = [int(b) * 1000 for b in args.budgets.split(",")]
    for name in args.meshes.split(","):
        todo = [(b, given.get((name, b)) or rd_cell(name, b)) for b in budgets]
        todo = [(b, c) for b, c in todo if c is not None and not all(
            res.has(mesh=name, budget=b, variant=v[0]) for v in VARIANTS)]
        if not todo:
            continue
        mesh = load_mesh(next(iter(sorted(SHARED.glob(f"{name}.*")))))
        ev = ReferenceEvaluator(mesh, samples=args.samples, seed=0)
        rem = Remesher(mesh)
        for budget, (v, s) in todo:
            base = WaveletParams(v, s, "draco", 10, WaveletConfig(), "normal")
            for label, rdo, dz in VARIANTS:
                if res.has(mesh=name, budget=budget, variant=label):
                    continue
                t0 = time.perf_counter()
                p = replace(base, wavelet=replace(base.wavelet, rdo=rdo, deadzone=dz))
                enc = fit_wavelet_step(rem, p, budget)
                m = ev.evaluate(enc.mesh)
                run = Run(mesh=name, codec="nmc-wavelet", budget=budget, bytes=enc.n_bytes,
                          metrics=m.to_json_dict(), decoded_faces=enc.mesh.n_faces,
                          timings={"seconds": time.perf_counter() - t0,
                                   "load": os.getloadavg()[0]},
                          config={"coarse_vertices": v, "subdivisions": s, "rdo": rdo,
                                  "deadzone": dz, "step": enc.params["wavelet"]["step"]},
                          lever="quantizer", variant=label)
                res.upsert(run)
                res.save(args.out)
                print(f"{name} {budget // 1000} KB ({v}, {s}) {label}: {enc.n_bytes} B, d_pm "
                      f"{run.d_pm:.4f}, d_norm {run.d_norm:.4f}", flush=True)
    print(json.dumps(summary(res), indent=1))
    return 0


def summary(res: ResultsFile) -> dict:
    """Per variant: mean change of d_pm, d_norm and d_pm x d_norm against ``dead zone 1/3`` of
    the same cell (in %), over the cells that have both."""
    ref = {(r.mesh, r.budget): r for r in res.runs if r.variant == VARIANTS[0][0] and r.ok}
    out = {}
    for label, _, _ in VARIANTS[1:]:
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


if __name__ == "__main__":
    sys.exit(main())
