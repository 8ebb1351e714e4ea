"""Scale: the encoder's front end on a synthetic 2M-face mesh, and the dragon end to end.

1. The built-in example at its ``huge`` resolution (2,096,704 faces): SSP decimation to 4000
   vertices, subdivision s = 3 and the SSP targets of every subdivided vertex (the training data
   of the field and the input of the wavelet coder), with times and peak memory.
2. ``../shared/meshes/stanford_dragon.drc`` (871k faces) through ``nmc.rate.compress`` at 32 KB
   (``--codec auto``) and ``decompress``, with times and peak memory (limit: 8 GB).

Each part runs in its own child process so that its peak memory (ru_maxrss) is its own.
Usage: python benchmarks/bm_scale.py [--parts huge,dragon]
Writes benchmarks/results/scale.json.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DRAGON = REPO.parent / "shared" / "meshes" / "stanford_dragon.drc"
OUT = REPO / "benchmarks" / "results" / "scale.json"


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def part_huge() -> dict:
    from nmc.example import example_mesh
    from nmc.remesh import Remesher

    t0 = time.perf_counter()
    mesh = example_mesh("huge")
    t1 = time.perf_counter()
    rem = Remesher(mesh, progress=True)
    t2 = time.perf_counter()
    dec, dec_s = rem.decimation(4000)
    t3 = time.perf_counter()
    rm = rem.remesh(4000, 3, "draco", 11, "ssp")
    t4 = time.perf_counter()
    return {"part": "huge", "faces": mesh.n_faces, "vertices": mesh.n_vertices,
            "generate_s": t1 - t0, "manifold_check_s": t2 - t1, "decimate_s": dec_s,
            "coarse_vertices": len(dec.vertices), "remesh_targets_s": t4 - t3,
            "subdivided_vertices": len(rm.positions), "worst_target_offset":
            float(abs(rm.displacements).max()), "total_s": t4 - t0, "peak_mb": _peak_mb()}


def part_dragon() -> dict:
    from nmc.decode import decompress
    from nmc.mesh.io import load_mesh
    from nmc.metrics import evaluate
    from nmc.rate import CompressConfig, compress

    t0 = time.perf_counter()
    mesh = load_mesh(DRAGON)
    t1 = time.perf_counter()
    enc = compress(mesh, CompressConfig(size=32_000, progress=False))
    t2 = time.perf_counter()
    out = decompress(enc.data)
    t3 = time.perf_counter()
    m = evaluate(mesh, out, samples=1_000_000).to_json_dict()
    return {"part": "dragon", "faces": mesh.n_faces, "load_s": t1 - t0, "encode_s": t2 - t1,
            "decode_s": t3 - t2, "bytes": enc.n_bytes, "codec": enc.codec, **m,
            "peak_mb": _peak_mb()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", default="huge,dragon")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        rec = {"huge": part_huge, "dragon": part_dragon}[args.child]()
        sys.stdout.write("RESULT " + json.dumps(rec) + "\n")
        return
    rows = []
    for part in args.parts.split(","):
        if part == "dragon" and not DRAGON.exists():
            print(f"skip dragon: {DRAGON} is absent")
            continue
        proc = subprocess.run([sys.executable, __file__, "--child", part], capture_output=True,
                              text=True)
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if proc.returncode or not lines:
            print(f"{part}: failed: {proc.stderr.strip().splitlines()[-1:]}")
            continue
        rows.append(json.loads(lines[-1][7:]))
        print(json.dumps(rows[-1]))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
