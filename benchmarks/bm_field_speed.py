"""Training throughput of the displacement field on this machine (paper §3.4, §4; batch 2048).

Measures :func:`nmc.field.fit` itself (learning-rate schedule, batching, mask re-application and
the one-ring sparse products included), stopped after ``--steps`` optimizer steps, for the
``paper-85KB`` and ``paper-260KB`` networks on procedural graphs of the right size (an icosphere
with 2,562 vertices subdivided s = 2 (40,962 vertices) and s = 3 (163,842 vertices)). Variants:
one-ring on / off, ReLU / GELU instead of SiLU, Morton-patch batching, 1 thread vs all cores.
Configurations run interleaved for ``--rounds`` rounds and the best round is reported, because
other jobs on a shared machine only ever slow a run down.

It also reports, per graph, how many rows the auxiliary branch evaluates per step (the distinct
neighbours of the batch) against the one-ring slots (``nnz``), and, with ``--compile``, the
time of one training step with the 16 plain layers after the ring layers under
``torch.compile`` against eager mode (same process, interleaved).

Usage: .venv/bin/python benchmarks/bm_field_speed.py [--rounds 2] [--steps 12] [--quick]
       [--compile] [--json benchmarks/results/field_speed.json]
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

from nmc.field import PRESETS, DisplacementField, FieldData, Normalization, fit
from nmc.field.model import ring_sum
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


def configs(quick: bool, threads: int) -> list[tuple[str, str, object, object]]:
    """(label, graph key, FieldConfig, TrainConfig) of every measured variant."""
    out = []
    for name, key in (("paper-85KB", "s2"), ("paper-260KB", "s3")):
        p = PRESETS[name]
        f, t = p.field, replace(p.train, prune_density=1.0, num_threads=threads)
        one = replace(t, num_threads=1)
        out.append((f"{name} ring silu {threads}thr", key, f, t))
        out.append((f"{name} no-ring silu {threads}thr", key, replace(f, ring_layers=0), t))
        if threads != 1:
            out.append((f"{name} ring silu 1thr", key, f, one))
            out.append((f"{name} no-ring silu 1thr", key, replace(f, ring_layers=0), one))
        if quick and name != "paper-85KB":
            continue
        out.append((f"{name} ring silu patches16 1thr", key, f, replace(one, batching="patches")))
        if quick:
            continue
        out.append((f"{name} ring relu 1thr", key, replace(f, activation="relu"), one))
        out.append((f"{name} ring gelu 1thr", key, replace(f, activation="gelu"), one))
    return out


def aux_rows(d: FieldData, batch: int, reps: int = 5) -> dict:
    """Mean rows through the auxiliary branch (distinct neighbours) vs one-ring slots per step."""
    m = DisplacementField(PRESETS["paper-85KB"].field,
                          Normalization.from_data(d.positions, d.edge_lengths, d.displacements))
    g = m.graph(d.indptr, d.indices, d.edge_lengths)
    rng = np.random.default_rng(0)
    u, nnz = [], []
    for _ in range(reps):
        mat, union = g.batch(torch.from_numpy(rng.permutation(d.n)[:batch]))
        u.append(union.numel())
        nnz.append(mat._nnz())
    return {"batch": batch, "aux_rows": float(np.mean(u)), "ring_slots": float(np.mean(nnz)),
            "aux_rows_per_batch_vertex": float(np.mean(u)) / batch}


def compile_check(d: FieldData, steps: int, rounds: int) -> dict:
    """Eager vs ``torch.compile`` of the plain layers after the ring: one fwd+bwd step, 1 thread."""
    torch.set_num_threads(1)
    f = PRESETS["paper-85KB"].field
    torch.manual_seed(0)
    m = DisplacementField(f, Normalization.from_data(d.positions, d.edge_lengths,
                                                     d.displacements))
    gamma = m.encode(d.positions)
    g = m.graph(d.indptr, d.indices, d.edge_lengths)
    tgt = torch.from_numpy(d.displacements.astype(np.float32))
    n_ring = f.ring_layers

    def tail(h):
        for i in range(n_ring, f.hidden_layers):
            h = m.act(m.norms[i](m.main[i](h)))
        return m.head(h)

    def step(rows, tail_fn):
        mat, union = g.batch(rows)
        h, xa = gamma.index_select(0, rows), gamma.index_select(0, union)
        for i in range(n_ring):
            a = m.aux[i](xa)
            z = (m.main[i](h) + ring_sum(mat, a)) * 0.5
            if i + 1 < n_ring:
                xa = m.act(m.aux_norms[i](a))
            h = m.act(m.norms[i](z))
        loss = torch.mean((tail_fn(h) - tgt.index_select(0, rows)) ** 2)
        m.zero_grad(set_to_none=True)
        loss.backward()

    rng = np.random.default_rng(0)
    batch = 2048
    t0 = time.perf_counter()
    compiled = torch.compile(tail, dynamic=False)
    step(torch.from_numpy(rng.permutation(d.n)[:batch]), compiled)
    compile_s = time.perf_counter() - t0
    best = {"eager": float("inf"), "compiled": float("inf")}
    for _ in range(rounds):
        for name, fn in (("eager", tail), ("compiled", compiled)):
            ts = []
            for _ in range(steps):
                rows = torch.from_numpy(rng.permutation(d.n)[:batch])
                t = time.perf_counter()
                step(rows, fn)
                ts.append(time.perf_counter() - t)
            best[name] = min(best[name], float(np.median(ts)))
            print(f"  compile check: {name:8s} median fwd+bwd {np.median(ts):.4f} s "
                  f"(load {os.getloadavg()[0]:.1f})", flush=True)
    return {"compile_seconds": compile_s, "eager_step_s": best["eager"],
            "compiled_step_s": best["compiled"],
            "speedup": best["eager"] / best["compiled"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=12, help="optimizer steps per measurement")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="'all cores' run")
    ap.add_argument("--quick", action="store_true",
                    help="ring on/off at 1 thread and all cores, patches for 85KB only")
    ap.add_argument("--compile", action="store_true", help="also measure torch.compile")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    t0 = time.perf_counter()
    graphs = {"s2": procedural_data(4, 2), "s3": procedural_data(4, 3)}
    print(f"graphs built in {time.perf_counter() - t0:.1f} s: "
          + ", ".join(f"{k}: N={d.n}" for k, d in graphs.items()))
    env = {"torch": torch.__version__, "cpu_count": os.cpu_count(),
           "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY"),
           "load_start": os.getloadavg()}
    print(env, flush=True)
    rows_info = {k: aux_rows(d, 2048) for k, d in graphs.items()}
    for k, r in rows_info.items():
        print(f"aux branch rows per step on {k}: {r['aux_rows']:.0f} distinct neighbours for "
              f"{r['ring_slots']:.0f} one-ring slots (batch 2048)", flush=True)
    cfgs = configs(args.quick, args.threads)
    best: dict[str, dict] = {}
    for r in range(args.rounds):
        for label, key, f, t in cfgs:
            d = graphs[key]
            load = os.getloadavg()[0]
            res = fit(d, f, t, device="cpu", progress=False, max_steps=args.steps)
            row = {"steps_per_s": res.steps_per_second, "s_per_epoch": res.seconds_per_epoch,
                   "N": d.n, "steps": res.steps, "threads": t.num_threads, "load": load,
                   "params": sum(p.numel() for p in res.model.parameters())}
            if label not in best or row["steps_per_s"] > best[label]["steps_per_s"]:
                best[label] = row
            print(f"round {r}: {label:36s} {row['steps_per_s']:6.2f} steps/s "
                  f"{row['s_per_epoch']:7.2f} s/epoch (N={d.n}, load {load:.1f})", flush=True)
    print("\nbest of rounds (shared machine: see the load column):")
    for label, row in best.items():
        full = row["s_per_epoch"] * 3500 / 3600
        print(f"  {label:36s} {row['steps_per_s']:6.2f} steps/s  {row['s_per_epoch']:7.2f} "
              f"s/epoch  -> 3500 epochs {full:6.1f} h  ({row['params']} params, "
              f"load {row['load']:.1f})")
    out = {"env": env, "aux_rows": rows_info, "fit": best}
    if args.compile:
        out["compile"] = compile_check(graphs["s2"], args.steps, args.rounds)
        print(f"torch.compile: {out['compile']}")
    out["load_end"] = os.getloadavg()
    print(f"load average at the end {out['load_end']}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
