"""Time nmc.metrics.evaluate on armadillo (100k faces), 1M samples per direction by default.

Cases:

* ``draco10``: armadillo against its Draco 10-bit round trip (100k faces each way, the acceptance
  case: must take at most 30 s on the 2-core development machine);
* ``qslim2000``: armadillo against its igl.qslim decimation to about 2000 vertices;
* ``identical``: armadillo against itself (d_pm must be ~0).

Usage: .venv/bin/python benchmarks/bm_metrics.py [--samples 1000000] [--mesh PATH] [--repeat 1]
       [--json benchmarks/results/metrics_armadillo.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import igl
import numpy as np

from nmc.baselines.draco import draco_decode, draco_encode
from nmc.mesh import Mesh
from nmc.mesh.io import load_mesh
from nmc.metrics import evaluate

SHARED = Path(__file__).resolve().parents[2] / "shared"
RESULTS = Path(__file__).resolve().parent / "results"
LIMIT_S = 30.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mesh", type=Path, default=SHARED / "meshes" / "armadillo.obj")
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--vertices", type=int, default=2000, help="qslim2000 decimation target")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", type=Path, default=RESULTS / "metrics_armadillo.json")
    args = ap.parse_args()

    orig = load_mesh(args.mesh)
    f32 = np.asfortranarray(orig.faces.astype(np.int32))
    # qslim's target is a face count; 2 * V_target faces gives about V_target vertices
    u, g, _j, _i = igl.qslim(orig.vertices, f32, 2 * args.vertices)
    cases = {
        "draco10": draco_decode(draco_encode(orig, 10, 10)),
        "qslim2000": Mesh(u, g),
        "identical": orig,
    }
    print(f"{args.mesh.name}: {orig}; {args.samples:,} samples per direction")
    print(f"{'case':>10} {'recon':>26} {'run':>3} {'s':>6} {'load1':>5} "
          f"{'d_pm':>8} {'d_norm':>7} {'haus':>8}")
    rows = []
    for name, recon in cases.items():
        for r in range(args.repeat):
            load0 = os.getloadavg()[0]
            t = time.perf_counter()
            m = evaluate(orig, recon, samples=args.samples, seed=0)
            dt = time.perf_counter() - t
            load1 = os.getloadavg()[0]
            js = m.to_json_dict()
            print(f"{name:>10} {str(recon):>26} {r:>3} {dt:>6.2f} {load1:>5.2f} "
                  f"{js['d_pm_x1e4']:>8.3f} {js['d_norm_deg']:>7.2f} {js['hausdorff_x1e4']:>8.2f}",
                  flush=True)
            rows.append({
                "case": name, "run": r, "seconds": dt, "samples": args.samples,
                "orig_faces": orig.n_faces, "recon_faces": recon.n_faces,
                "load1_before": load0, "load1_after": load1, **js,
                "d_a_to_b_x1e4": m.orig_to_recon.mean_dist * 1e4,
                "d_b_to_a_x1e4": m.recon_to_orig.mean_dist * 1e4,
            })
    worst = max(r["seconds"] for r in rows if r["case"] == "draco10")
    verdict = "PASS" if worst <= LIMIT_S else "FAIL"
    print(f"draco10 (100k vs 100k faces): {worst:.2f} s, limit {LIMIT_S:.0f} s: {verdict}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(
            {"mesh": args.mesh.name, "limit_s": LIMIT_S, "cpus": os.cpu_count(), "rows": rows},
            indent=1,
        ))


if __name__ == "__main__":
    main()
