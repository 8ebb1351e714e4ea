"""Training throughput of the displacement field on this machine (steps/s at batch 2048).

Measures :func:`nmc.field.fit` itself (learning-rate schedule, batching, mask re-application and
the one-ring sparse products included) for the ``paper-85KB`` and ``paper-260KB`` networks on a
procedural graph of the right size (an icosphere with about V_coarse vertices, subdivided s times),
and variants: one-ring off, ReLU / GELU instead of SiLU, Morton-patch batching, 1 thread.
Configurations run interleaved for ``--rounds`` rounds; the best round is reported, because other
jobs on a shared machine only ever slow a run down.

Usage: .venv/bin/python benchmarks/bm_field_speed.py [--rounds 2] [--epochs 2] [--quick]
       [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from nmc.field import PRESETS, FieldData, fit
from nmc.subdivide import edge_lengths, one_ring, subdivide

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from conftest import icosphere  # noqa: E402


def procedural_data(ico: int, levels: int) -> FieldData:
    """Subdivided icosphere with a smooth bumpy displacement (targets are irrelevant to speed)."""
    v, f = icosphere(ico)
    sd = subdivide(v, f, levels)
    p = sd.vertices
    ip, ix = one_ring(sd.faces, len(p))
    disp = 0.05 * np.sin(7 * p[:, :1]) * np.sin(5 * p[:, 1:2]) * p
    return FieldData(p, disp, ip, ix, edge_lengths(p, ip, ix))


def configs(quick: bool) -> list[tuple[str, str, object, object]]:
    """(label, graph key, FieldConfig, TrainConfig) of every measured variant."""
    out = []
    for name, key in (("paper-85KB", "s2"), ("paper-260KB", "s3")):
        p = PRESETS[name]
        f, t = p.field, replace(p.train, prune_density=1.0)
        out.append((f"{name} ring silu random", key, f, t))
        out.append((f"{name} no-ring silu random", key, replace(f, ring_layers=0), t))
        if quick and name == "paper-260KB":
            continue
        out.append((f"{name} ring relu random", key, replace(f, activation="relu"), t))
        out.append((f"{name} ring gelu random", key, replace(f, activation="gelu"), t))
        out.append((f"{name} ring silu patches16", key, f, replace(t, batching="patches")))
        out.append((f"{name} ring silu random 1-thread", key, f, replace(t, num_threads=1)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=2, help="epochs per measurement")
    ap.add_argument("--quick", action="store_true", help="fewer variants")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    t0 = time.perf_counter()
    # icosphere(4) has 2562 vertices (about V_coarse of 85KB/130KB), icosphere(5) 10242; s=2 gives
    # 41k training vertices, icosphere(4) with s=3 gives 164k (the 260KB regime, V_coarse 3500).
    graphs = {"s2": procedural_data(4, 2), "s3": procedural_data(4, 3)}
    print(f"graphs built in {time.perf_counter() - t0:.1f} s: "
          + ", ".join(f"{k}: N={d.n}" for k, d in graphs.items()))
    print(f"torch {torch.__version__}, os.cpu_count()={os.cpu_count()}, "
          f"load average {os.getloadavg()}")
    cfgs = configs(args.quick)
    best: dict[str, dict] = {}
    for r in range(args.rounds):
        for label, key, f, t in cfgs:
            d = graphs[key]
            res = fit(d, f, replace(t, epochs=args.epochs), device="cpu", progress=False)
            row = {"steps_per_s": res.steps_per_second, "s_per_epoch": res.seconds_per_epoch,
                   "N": d.n, "steps": res.steps,
                   "params": sum(p.numel() for p in res.model.parameters())}
            if label not in best or row["steps_per_s"] > best[label]["steps_per_s"]:
                best[label] = row
            print(f"round {r}: {label:42s} {row['steps_per_s']:6.1f} steps/s "
                  f"{row['s_per_epoch']:6.2f} s/epoch (N={d.n})", flush=True)
    print("\nbest of rounds (contended machine unless stated otherwise):")
    for label, row in best.items():
        full = row["s_per_epoch"] * 3500 / 3600
        print(f"  {label:42s} {row['steps_per_s']:6.1f} steps/s  {row['s_per_epoch']:6.2f} "
              f"s/epoch  -> 3500 epochs {full:5.1f} h  ({row['params']} params)")
    print(f"load average at the end {os.getloadavg()}")
    if args.json:
        args.json.write_text(json.dumps(best, indent=2))


if __name__ == "__main__":
    main()
