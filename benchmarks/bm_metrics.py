"""Time nmc.metrics.evaluate: armadillo (100k faces) against its 2000-vertex igl.qslim decimation.

Usage: .venv/bin/python benchmarks/bm_metrics.py [--samples 1000000] [--mesh PATH] [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import igl
import numpy as np

from nmc.mesh import Mesh
from nmc.metrics import evaluate

SHARED = Path(__file__).resolve().parents[2] / "shared"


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
    ap.add_argument("--vertices", type=int, default=2000, help="decimation target")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()

    orig = load(args.mesh)
    f32 = np.asfortranarray(orig.faces.astype(np.int32))
    # qslim's target is a face count; 2 * V_target faces gives about V_target vertices
    u, g, _j, _i = igl.qslim(orig.vertices, f32, 2 * args.vertices)
    coarse = Mesh(u, g)
    print(f"original {orig}, decimated {coarse}, samples {args.samples:,} per direction")
    for r in range(args.repeat):
        t = time.perf_counter()
        m = evaluate(orig, coarse, samples=args.samples, seed=0)
        dt = time.perf_counter() - t
        a, b = m.orig_to_recon.mean_dist * 1e4, m.recon_to_orig.mean_dist * 1e4
        print(f"run {r}: {dt:.2f} s {json.dumps(m.to_json_dict())} d_a->b {a:.3f} d_b->a {b:.3f}")
    t = time.perf_counter()
    same = evaluate(orig, orig, samples=args.samples, seed=0)
    print(f"identical meshes: {time.perf_counter() - t:.2f} s  {json.dumps(same.to_json_dict())}")


if __name__ == "__main__":
    main()
