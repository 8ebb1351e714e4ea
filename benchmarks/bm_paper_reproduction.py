"""The paper's operating points through the full codec: preset -> .nmc file -> decode -> metric.

Equivalent to::

    nmc compress MESH -o OUT.nmc --codec neural --preset paper-85KB [--epochs N]
    nmc decompress OUT.nmc -o OUT.ply
    nmc eval MESH OUT.ply --json

for each requested preset (paper §4 hyper-parameter table, 3500 epochs by default; the base mesh
is Draco-coded, so files are smaller than the paper's raw-float ones).

Usage: python benchmarks/bm_paper_reproduction.py [--mesh armadillo] [--presets paper-85KB]
       [--epochs 3500] [--samples 1000000]
Writes benchmarks/results/paper_<mesh>.json (schema of ``benchmarks/results_schema.py``,
``benchmark: "paper_reproduction"``, one run per preset and epoch count, merged with earlier
ones).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="armadillo")
    ap.add_argument("--presets", default="paper-85KB")
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: cores)")
    args = ap.parse_args()

    from nmc.decode import decompress
    from nmc.mesh.io import load_mesh
    from nmc.metrics import evaluate
    from nmc.rate import CompressConfig, compress

    mesh = load_mesh(next(SHARED.glob(f"{args.mesh}.*")))
    out = REPO / "benchmarks" / "results" / f"paper_{args.mesh}.json"
    doc = (ResultsFile.load(out) if out.exists()
           else ResultsFile("paper_reproduction", [], {"mesh": args.mesh}))
    for name in args.presets.split(","):
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        enc = compress(mesh, CompressConfig(codec="neural", preset=name, epochs=args.epochs,
                                            threads=args.threads))
        enc_s = time.perf_counter() - t0
        rec = decompress(enc.data)
        m = evaluate(mesh, rec, samples=args.samples).to_json_dict()
        run = Run(args.mesh, "nmc-neural", bytes=enc.n_bytes, metrics=m,
                  timings={"encode_s": enc_s, "train_s": enc.params["fit_seconds"]},
                  decoded_faces=rec.n_faces, variant=name,
                  config={"preset": name, "epochs": enc.params["train"]["epochs"],
                          "sections": enc.sections, "density": enc.params["density"],
                          "threads": enc.params["train"]["num_threads"] or os.cpu_count(),
                          "load": f"{load0:.1f}-{os.getloadavg()[0]:.1f} (1-min average at "
                                  "start-end)", "train": enc.params["train"]})
        doc.upsert(run, key=lambda r: (r.variant, r.config.get("epochs")))
        doc.save(out)
        print(run.to_dict(), flush=True)


if __name__ == "__main__":
    main()
