"""QS-DRC on armadillo at the budgets of ../shared/docs/baselines.md, against its reference row.

Usage: .venv/bin/python benchmarks/bm_baseline_armadillo.py [--samples 1000000]
       [--search-samples 100000] [--budgets 8KB,16KB,...]
       [--json benchmarks/results/baseline_armadillo.json]

A row passes when its d_pm is within 10% of the reference (and d_norm, where given, too).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import igl

from nmc.baselines.qsdrc import QSDRCConfig, QSDRCSearch
from nmc.mesh import Mesh
from nmc.units import parse_size

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"
RESULTS = Path(__file__).resolve().parent / "results"
TOLERANCE = 0.10

# ../shared/docs/baselines.md, "armadillo (100k), measured": d_pm x1e4 and d_norm (degrees)
REFERENCE = {
    "8KB": (12.90, 12.4),
    "16KB": (6.74, 9.7),
    "32KB": (3.56, 7.4),
    "85KB": (1.17, 3.3),
    "130KB": (0.77, 2.8),
    "187KB": (0.10, None),
    "260KB": (0.05, None),
}


def load(path: Path) -> Mesh:
    try:
        from nmc.mesh.io import load_mesh
    except ImportError:
        v, f = igl.read_triangle_mesh(str(path))
        return Mesh(v, f)
    return load_mesh(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mesh", type=Path, default=SHARED / "meshes" / "armadillo.obj")
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--search-samples", type=int, default=100_000)
    ap.add_argument("--budgets", default=",".join(REFERENCE))
    ap.add_argument("--unoriented", action="store_true", help="unoriented normal angles")
    ap.add_argument("--json", type=Path, default=RESULTS / "baseline_armadillo.json",
                    help="write the rows here")
    args = ap.parse_args()

    mesh = load(args.mesh)
    cfg = QSDRCConfig(
        samples=args.samples, search_samples=args.search_samples, oriented=not args.unoriented
    )
    search = QSDRCSearch(mesh, cfg, progress=True)
    print(f"{args.mesh.name}: {mesh}; samples {args.samples:,}, search {args.search_samples:,}")
    hdr = (f"{'budget':>7} {'bytes':>7} {'faces':>6} {'bits':>4} {'dec':>5} "
           f"{'d_pm':>7} {'ref':>6} {'diff':>7} {'d_norm':>6} {'ref':>5} {'haus':>7} {'s':>6} ok")
    print(hdr)
    rows = []
    t_all = time.perf_counter()
    for name in args.budgets.split(","):
        r = search.run(parse_size(name))
        ref, ref_n = REFERENCE.get(name, (None, None))
        dev = None if ref is None else r.d_pm_x1e4 / ref - 1
        dev_n = None if ref_n is None else r.d_norm_deg / ref_n - 1
        ok = all(abs(d) <= TOLERANCE for d in (dev, dev_n) if d is not None)
        diff = "" if dev is None else f"{dev * 100:+.1f}%"
        print(f"{name:>7} {r.bytes:>7} {r.faces:>6} {r.bits:>4} {r.decimator[:5]:>5} "
              f"{r.d_pm_x1e4:>7.2f} {ref if ref is not None else '':>6} {diff:>7} "
              f"{r.d_norm_deg:>6.2f} {ref_n if ref_n is not None else '':>5} "
              f"{r.hausdorff_x1e4:>7.2f} {r.seconds:>6.1f} {'ok' if ok else 'OFF'}", flush=True)
        rows.append({"budget": name, **r.to_json_dict(), "ref_d_pm_x1e4": ref,
                     "ref_d_norm_deg": ref_n, "dev_d_pm": dev, "dev_d_norm": dev_n,
                     "within_tolerance": ok})
    total = time.perf_counter() - t_all
    n_ok = sum(r["within_tolerance"] for r in rows)
    print(f"total {total:.1f} s, load {os.getloadavg()[0]:.2f}; "
          f"{n_ok}/{len(rows)} rows within {TOLERANCE:.0%}")
    if args.json:  # the QS-DRC rows as runs of the results schema (benchmark "baseline")
        ResultsFile.from_dict({
            "mesh": args.mesh.name, "faces": mesh.n_faces, "samples": args.samples,
            "search_samples": args.search_samples, "oriented": not args.unoriented,
            "tolerance": TOLERANCE, "total_s": total, "rows": rows,
        }, args.json.name).save(args.json)


if __name__ == "__main__":
    main()
