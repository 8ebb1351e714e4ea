"""Displacement-field quality and cost (paper §3.4, §3.5, §4): schedule, pruning, ring, activation.

Two data sources:

* default (armadillo): SSP training data, :func:`nmc.remesh.ssp_remesh` +
  :func:`nmc.remesh.training_data`, for ``/work/shared/meshes/armadillo.obj`` at the preset's
  ``V_coarse`` and ``s`` (85KB: 2000 vertices, s = 2, 31,970 training vertices). The remesh is
  cached in ``--cache`` (an ``.npz`` outside the repository) so that several runs share it.
* ``--proxy``: a **proxy**, not the paper's pipeline: a bumpy procedural sphere decimated with
  ``igl.qslim``, subdivided, with closest-point targets.

For every variant the script trains with :func:`nmc.field.fit`, then follows the decoder's path:
the subdivided coarse mesh is rebuilt from the coarse mesh alone (:func:`nmc.subdivide.subdivide`,
one-ring, edge lengths), the model is round-tripped through its ``state_dict``, the field is
evaluated with :func:`nmc.field.predict`, added to the positions, and the result is scored against
the original with :func:`nmc.metrics.evaluate` (d_pm, d_norm). The rows ``GT`` (the SSP targets
themselves) and ``subdivided coarse`` (no field) bound what the field can reach.

Variants (``--variants``, comma separated): ``e<E>`` trains E epochs with the paper's shape
(cosine over all steps, pruning to 0.5 after epochs 200..1000 scaled by E / 3500); suffixes,
joined with ``-``: ``noprune``, ``noring``, ``relu``, ``gelu``, ``silu``, ``b<B>`` (batch size),
``lr<x>`` (initial lr, e.g. ``lr0.002``), ``patches`` (Morton-patch batching), ``layerprune``
(per-matrix instead of global magnitude percentile), ``pw<a>x<b>`` (the 5 pruning steps evenly
from a % to b % of the epochs), ``plane<w>`` (point-to-plane loss term with weight w).
Learning rates are written as decimals (``lr0.002``). ``paper`` = ``e3500``, ``fast`` = the fast
preset.

Usage:
  .venv/bin/python benchmarks/bm_field_armadillo.py --variants e1000,e200,e200-noprune \
      --threads 1 --json benchmarks/results/field_armadillo.json
  .venv/bin/python benchmarks/bm_field_armadillo.py --proxy --variants e100
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import igl
import numpy as np

from nmc.field import PRESETS, DisplacementField, FieldData, fit, predict, target_normals
from nmc.mesh import Mesh
from nmc.metrics import evaluate
from nmc.subdivide import edge_lengths, one_ring, subdivide

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import icosphere  # noqa: E402
from results_schema import ResultsFile, Run  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def save_rows(path: Path, meta: dict, rows: dict[str, dict], mesh: str) -> None:
    """Merge ``{variant: record}`` into ``path`` as runs of the results schema (codec ``field``:
    a trained field measured without coding), re-reading the file first so that parallel
    invocations writing it do not drop each other's rows."""
    cur = (ResultsFile.load(path) if path.exists()
           else ResultsFile("field", [], dict(meta)))
    for name, rec in rows.items():
        rec = dict(rec)
        rec["d_norm_deg"] = rec.pop("d_norm")
        cur.upsert(Run.from_flat(rec, mesh=mesh, codec="field", variant=name),
                   key=lambda r: r.variant)
    cur.save(path)


def bumpy_sphere() -> Mesh:
    """Icosphere(6) displaced radially by two octaves of sines (40,962 V, 81,920 F)."""
    v, f = icosphere(6)
    x, y, z = v.T
    r = 1.0 + 0.10 * np.sin(4 * x + 1) * np.sin(3 * y) * np.sin(5 * z + 2) \
        + 0.04 * np.sin(11 * x) * np.sin(9 * y + 1) * np.sin(10 * z)
    return Mesh(v * r[:, None], f)


def proxy_data(coarse_vertices: int, levels: int) -> dict:
    """Arrays of the proxy: qslim coarse mesh, subdivision, closest-point targets."""
    orig = bumpy_sphere()
    f32 = np.asfortranarray(orig.faces.astype(np.int32))
    out = igl.qslim(np.asfortranarray(orig.vertices), f32, 2 * coarse_vertices - 4)
    cv, cf = np.asarray(out[-4]), np.asarray(out[-3], dtype=np.int64)
    sd = subdivide(cv, cf, levels)
    _, _, closest = igl.point_mesh_squared_distance(sd.vertices, orig.vertices, orig.faces)
    return {"orig_v": orig.vertices, "orig_f": orig.faces, "coarse_v": cv, "coarse_f": cf,
            "positions": sd.vertices, "targets": closest, "seconds": 0.0}


def ssp_data(mesh_path: Path, coarse_vertices: int, levels: int, cache: Path | None) -> dict:
    """Arrays of the SSP remesh (cached in ``cache`` when given)."""
    if cache is not None and cache.exists():
        z = np.load(cache)
        return {k: z[k] for k in z.files}
    from nmc import remesh
    from nmc.mesh.io import load_mesh

    t0 = time.perf_counter()
    orig = load_mesh(mesh_path)
    res = remesh.ssp_remesh(orig, coarse_vertices, levels, progress=False)
    td = remesh.training_data(res)
    out = {"orig_v": orig.vertices, "orig_f": orig.faces, "coarse_v": res.coarse.vertices,
           "coarse_f": res.coarse.faces, "positions": td.positions, "targets": td.targets,
           "seconds": time.perf_counter() - t0}
    if cache is not None:
        np.savez(cache, **out)
    return out


def decoder_graph(coarse_v: np.ndarray, coarse_f: np.ndarray, levels: int):
    """What the decoder rebuilds from the coarse mesh: positions, faces, one-ring, lengths."""
    sd = subdivide(coarse_v, coarse_f, levels)
    ip, ix = one_ring(sd.faces, len(sd.vertices))
    return sd.vertices, sd.faces, ip, ix, edge_lengths(sd.vertices, ip, ix)


def variant(name: str, preset: str):
    """(FieldConfig, TrainConfig) of a variant name (see the module docstring)."""
    p = PRESETS[preset]
    f, t = p.field, p.train
    parts = name.split("-")
    head, mods = parts[0], parts[1:]
    if head == "paper":
        pass
    elif head == "fast":
        t = PRESETS["fast"].train
    elif head.startswith("e") and head[1:].isdigit():
        t = replace(t, epochs=int(head[1:]))
    else:
        raise SystemExit(f"unknown variant {name!r}")
    for m in mods:
        if m == "noprune":
            t = replace(t, prune_density=1.0)
        elif m == "noring":
            f = replace(f, ring_layers=0)
        elif m in ("relu", "gelu", "silu"):
            f = replace(f, activation=m)
        elif m == "patches":
            t = replace(t, batching="patches")
        elif m.startswith("b") and m[1:].isdigit():
            t = replace(t, batch_size=int(m[1:]))
        elif m == "layerprune":
            t = replace(t, prune_scope="layer")
        elif m.startswith("pw") and "x" in m:
            # prune window: 5 steps evenly from a % to b % of the epochs
            a, b = (float(x) for x in m[2:].split("x"))
            e = t.epochs
            t = replace(t, schedule_epochs=e, prune_epochs=tuple(
                max(1, round(e * (a + (b - a) * i / 4) / 100)) for i in range(5)))
        elif m.startswith("plane"):
            t = replace(t, plane_weight=float(m[5:]))
        elif m.startswith("lr"):
            t = replace(t, lr=float(m[2:]))
        else:
            raise SystemExit(f"unknown variant modifier {m!r} in {name!r}")
    return f, t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--proxy", action="store_true", help="procedural proxy instead of SSP data")
    ap.add_argument("--mesh", type=Path, default=SHARED / "meshes" / "armadillo.obj")
    ap.add_argument("--preset", default="paper-85KB", help="network (and V_coarse, s unless given)")
    ap.add_argument("--coarse", type=int, default=None, help="V_coarse")
    ap.add_argument("--levels", type=int, default=None, help="subdivisions s")
    ap.add_argument("--cache", type=Path, default=None, help=".npz cache of the SSP remesh")
    ap.add_argument("--variants", default="fast")
    ap.add_argument("--samples", type=int, default=200_000, help="metric samples per direction")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: cores)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-baselines", action="store_true", help="skip the GT / no-field rows")
    ap.add_argument("--json", type=Path, default=None, help="results are merged into this file")
    ap.add_argument("--progress", action="store_true", help="tqdm bar of every fit (stderr)")
    args = ap.parse_args()

    pre = PRESETS[args.preset]
    levels = args.levels if args.levels is not None else pre.subdivisions
    vc = args.coarse or (300 if args.proxy else pre.coarse_vertices)
    t0 = time.perf_counter()
    if args.proxy:
        a = proxy_data(vc, levels)
        source = f"PROXY bumpy sphere, qslim {vc} V, s={levels}, closest-point targets"
    else:
        a = ssp_data(args.mesh, vc, levels, args.cache)
        source = f"SSP {args.mesh.name}, {len(a['coarse_v'])} coarse V, s={levels}"
    orig = Mesh(a["orig_v"], a["orig_f"])
    pos, faces, ip, ix, el = decoder_graph(a["coarse_v"], a["coarse_f"], levels)
    if not np.array_equal(pos, a["positions"]):
        raise SystemExit("the decoder's subdivided positions differ from the training positions")
    normals = target_normals(a["targets"], a["orig_v"], a["orig_f"])
    fd = FieldData(pos, a["targets"] - pos, ip, ix, el, normals)
    print(f"{source}: N={fd.n} training vertices, data in {time.perf_counter() - t0:.1f} s; "
          f"load average {os.getloadavg()}", flush=True)

    doc = {"source": source, "N": fd.n, "samples": args.samples}
    rows: dict[str, dict] = {}
    if not args.no_baselines:
        gt = evaluate(orig, Mesh(a["targets"], faces), samples=args.samples)
        base = evaluate(orig, Mesh(pos, faces), samples=args.samples)
        rows["GT (SSP targets)"] = {"d_pm_x1e4": gt.d_pm * 1e4, "d_norm": gt.d_norm_deg}
        rows["subdivided coarse (no field)"] = {"d_pm_x1e4": base.d_pm * 1e4,
                                                "d_norm": base.d_norm_deg}
        for k in ("GT (SSP targets)", "subdivided coarse (no field)"):
            r = rows[k]
            print(f"{k:30s} d_pm {r['d_pm_x1e4']:8.3f}e-4  d_norm {r['d_norm']:6.2f}", flush=True)

    for name in args.variants.split(","):
        fcfg, tcfg = variant(name, args.preset)
        if args.threads:
            tcfg = replace(tcfg, num_threads=args.threads)
        load0 = os.getloadavg()[0]
        res = fit(fd, fcfg, tcfg, device="cpu", seed=args.seed,
                  progress=args.progress)
        # decoder path: fresh model from the state dict, field on the rebuilt subdivided mesh
        dec = DisplacementField(fcfg, res.model.normalization)
        dec.load_state_dict(res.model.state_dict())
        disp = predict(dec, pos, ip, ix, el)
        m = evaluate(orig, Mesh(pos + disp, faces), samples=args.samples)
        hist = res.loss_history
        rows[name] = {
            "d_pm_x1e4": m.d_pm * 1e4, "d_norm": m.d_norm_deg,
            "epochs_run": int(len(hist)), "epochs_cfg": tcfg.epochs,
            "batch_size": tcfg.batch_size, "lr": tcfg.lr, "activation": fcfg.activation,
            "ring_layers": fcfg.ring_layers, "prune_density_cfg": tcfg.prune_density,
            "prune_epochs": list(res.prune_epochs), "density": res.density,
            "threads": tcfg.num_threads or os.cpu_count(),
            "train_s": res.seconds, "s_per_epoch": res.seconds_per_epoch,
            "steps_per_s": res.steps_per_second, "final_loss": float(hist[-1]),
            "loss_every_10": [float(x) for x in hist[::10]],
            "load_start": load0, "load_end": os.getloadavg()[0],
        }
        r = rows[name]
        print(f"{name:22s} d_pm {r['d_pm_x1e4']:8.3f}e-4  d_norm {r['d_norm']:6.2f}  "
              f"{r['epochs_run']:5d} ep  {r['train_s']:7.1f} s  {r['s_per_epoch']:.3f} s/ep  "
              f"{r['steps_per_s']:5.1f} st/s  density {r['density']:.3f}  "
              f"loss {r['final_loss']:.3e}  (load {load0:.1f} -> {r['load_end']:.1f})",
              flush=True)
        if args.json:
            save_rows(args.json, doc, rows,
                      "bumpy_sphere" if args.proxy else args.mesh.stem)


if __name__ == "__main__":
    main()
