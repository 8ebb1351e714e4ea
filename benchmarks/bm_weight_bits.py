"""Weight bit width of the neural field: file bytes against d_pm for 8 down to 4 bits.

One field (the ``paper-85KB`` network on armadillo, ``--epochs`` epochs of the paper-shaped
schedule, one torch thread) is trained once and then quantized per tensor at each bit width and
entropy coded exactly as ``nmc compress`` does (:func:`nmc.codecs.neural.encode_neural` with the
trained field); every file is decoded and scored against the original. This is post-training
quantization: ``nmc compress --weight-bits`` below 8 also fine-tunes the field quantization-aware,
which ``benchmarks/bm_neural_levers.py`` measures.

Usage: python benchmarks/bm_weight_bits.py [--epochs 100] [--samples 300000]
Writes benchmarks/results/ablation/weight_bits_armadillo.json (schema of
``benchmarks/results_schema.py``, ``benchmark: "weight_bits"``; ``config.weight_bits`` and
``config.weights_bytes`` per run) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MESH = REPO.parent / "shared" / "meshes" / "armadillo.obj"
OUT = REPO / "benchmarks" / "results" / "ablation" / "weight_bits_armadillo.json"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--samples", type=int, default=300_000)
    args = ap.parse_args()

    from nmc.codecs.neural import NeuralParams, encode_neural
    from nmc.field import get_preset
    from nmc.mesh.io import load_mesh
    from nmc.metrics import ReferenceEvaluator
    from nmc.remesh import Remesher

    mesh = load_mesh(MESH)
    ev = ReferenceEvaluator(mesh, samples=args.samples)
    rem = Remesher(mesh, progress=True)
    p = get_preset("paper-85KB")
    params = NeuralParams(p.coarse_vertices, p.subdivisions, field=p.field,
                          train=replace(p.train, epochs=args.epochs, num_threads=1))
    first = encode_neural(rem, params, progress=True)
    runs = []
    for bits in (8, 7, 6, 5, 4):
        enc = encode_neural(rem, replace(params, weight_bits=bits), fitted=first.fitted,
                            progress=False)
        runs.append(Run("armadillo", "nmc-neural", bytes=enc.n_bytes,
                        metrics=ev.evaluate(enc.mesh).to_json_dict(),
                        decoded_faces=enc.mesh.n_faces, variant=f"{bits} bits",
                        config={"weight_bits": bits, "weights_bytes":
                                enc.sections["WEIGHTS"] + enc.sections["QUANT_PARAMS"]}))
        print(runs[-1].to_dict(), flush=True)
    ResultsFile("weight_bits", runs, {"mesh": "armadillo", "preset": "paper-85KB",
                                      "epochs": args.epochs, "samples": args.samples,
                                      "fit_seconds": first.params["fit_seconds"]}).save(OUT)
    print(f"\n| weight bits (paper-85KB, {args.epochs} epochs) | file bytes | weight bytes | "
          "d_pm x1e4 | d_norm ° |")
    print("|---|---|---|---|---|")
    for r in runs:
        print(f"| {r.config['weight_bits']} | {r.bytes} | {r.config['weights_bytes']} | "
              f"{r.d_pm:.3f} | {r.d_norm:.2f} |")


if __name__ == "__main__":
    main()
