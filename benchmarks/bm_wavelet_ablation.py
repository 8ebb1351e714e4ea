"""Ablation of the explicit displacement coder's levers at a fixed budget (one row per lever).

Fixed remesh (default armadillo, V_coarse = 1000, s = 3, predictive base mesh at 9 bits); for every
variant the quantization step is bisected so the file is the largest within the budget
(:func:`nmc.rate.fit_wavelet_step`), then decoded and scored with the full metric.

Variants: the subdivision the displacements add to (Loop, the default, or the paper's midpoint),
the displacement parametrization (frame ``normal`` / ``local`` / ``xyz``, targets
``ssp`` / ``normal``), the lifting update step on/off, the quantizer (the RD-optimized default
against the dead zone 1/3 and plain rounding; more cells in ``bm_quantizer.py``), the per-level
step growth, and the base-mesh bits.

Usage: python benchmarks/bm_wavelet_ablation.py [--mesh armadillo] [--budget 16] [--coarse 1000]
       [--levels 3] [--samples 1000000]
Writes benchmarks/results/ablation/wavelet_<mesh>_<budget>KB.json (schema of
``benchmarks/results_schema.py``, ``benchmark: "wavelet_ablation"``; a variant whose file does
not fit the budget is a run with an ``error``) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="armadillo")
    ap.add_argument("--budget", type=int, default=16, help="KB")
    ap.add_argument("--coarse", type=int, default=1000)
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--samples", type=int, default=1_000_000)
    args = ap.parse_args()

    from nmc.codecs.wavelet import WaveletParams
    from nmc.mesh.io import load_mesh
    from nmc.metrics import ReferenceEvaluator
    from nmc.rate import fit_wavelet_step
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    path = next(p for p in SHARED.glob(f"{args.mesh}.*"))
    mesh = load_mesh(path)
    ev = ReferenceEvaluator(mesh, samples=args.samples)
    rem = Remesher(mesh)
    budget = args.budget * 1000
    base = WaveletParams(args.coarse, args.levels, "predictive", 9,
                         WaveletConfig(frame="normal"), "normal")
    w = base.wavelet
    variants = {
        "nmc default (Loop subdivision, normal frame, normal targets, predictive base)": base,
        "midpoint subdivision (paper's)": replace(base, wavelet=replace(w, scheme="midpoint")),
        "paper targets (SSP), normal frame": replace(base, targets="ssp"),
        "SSP targets, local frame (n, t, b)": replace(base, targets="ssp",
                                                      wavelet=replace(w, frame="local")),
        "SSP targets, xyz frame": replace(base, targets="ssp", wavelet=replace(w, frame="xyz")),
        "no lifting update": replace(base, wavelet=replace(w, update=0.0)),
        "dead-zone quantizer 1/3 instead of RDO": replace(
            base, wavelet=replace(w, rdo=0.0, deadzone=1.0 / 3.0)),
        "plain rounding instead of RDO": replace(base, wavelet=replace(w, rdo=0.0, deadzone=0.5)),
        "level factor 1.5": replace(base, wavelet=replace(w, level_factor=1.5)),
        "level factor 3": replace(base, wavelet=replace(w, level_factor=3.0)),
        "Draco base mesh, 10 bits, instead of predictive": replace(base, base_coding="draco",
                                                                   base_bits=10),
        "Draco base mesh, 12 bits": replace(base, base_coding="draco", base_bits=12),
    }
    runs = []
    cfg = {"coarse_vertices": args.coarse, "subdivisions": args.levels}
    for name, params in variants.items():
        t0 = time.perf_counter()
        enc = fit_wavelet_step(rem, params, budget)
        run = Run(args.mesh, "nmc-wavelet", budget=budget, variant=name, config=dict(cfg))
        if enc is None:
            run.error = "does not fit the budget"
        else:
            run.bytes, run.decoded_faces = enc.n_bytes, enc.mesh.n_faces
            run.metrics = ev.evaluate(enc.mesh).to_json_dict()
            run.config["step"] = enc.params["wavelet"]["step"]
            run.timings = {"seconds": time.perf_counter() - t0}
        runs.append(run)
        print(run.to_dict(), flush=True)
    out = REPO / "benchmarks" / "results" / "ablation" / f"wavelet_{args.mesh}_{args.budget}KB.json"
    ResultsFile("wavelet_ablation", runs,
                {"mesh": args.mesh, "budget": budget, "coarse": args.coarse,
                 "levels": args.levels, "samples": args.samples}).save(out)
    print(f"\n| variant ({args.mesh}, {args.budget} KB, V={args.coarse}, s={args.levels}) "
          "| bytes | d_pm x1e4 | d_norm ° |")
    print("|---|---|---|---|")
    for r in runs:
        if not r.ok:
            print(f"| {r.variant} | does not fit | | |")
        else:
            print(f"| {r.variant} | {r.bytes} | {r.d_pm:.3f} | {r.d_norm:.2f} |")


if __name__ == "__main__":
    main()
