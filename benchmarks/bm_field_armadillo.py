"""Displacement-field quality and cost: paper vs fast schedule, pruning, one-ring, activation.

Two data sources:

* ``--proxy`` (runs now): a **proxy**, not the paper's pipeline. The "original" is a bumpy
  procedural sphere (icosphere(6) with a radial sum of sines, 82k faces); the coarse mesh is its
  ``igl.qslim`` decimation to ``--coarse`` vertices, subdivided ``--levels`` times with
  :func:`nmc.subdivide.subdivide`; the target of every subdivided vertex is its **closest point**
  on the original (igl), not the SSP image. The "GT" row is that remeshed target.
* default (armadillo): SSP training data from ``nmc.remesh`` (``TrainingData``) for
  ``/work/shared/meshes/armadillo.obj``; see :func:`ssp_training_data`, the one place that touches
  that API.

For each variant the script trains with :func:`nmc.field.fit`, reconstructs the subdivided mesh
(positions + :func:`nmc.field.predict`) and measures d_pm / d_norm against the original with
:func:`nmc.metrics.evaluate`, and reports total training time and s/epoch.

Variants (``--variants``, comma separated; default all):
  paper        paper schedule (3500 epochs, pruned to 0.5 after epochs 200..1000)
  paper-noprune
  fast         the fast preset's schedule (pruning schedule scaled along)
  fast-noprune
  fast-noring  fast schedule, ring_layers = 0
  fast-relu, fast-gelu  fast schedule, another activation
  e350, e1000  other epoch counts (cosine and pruning scaled along)

Usage:
  .venv/bin/python benchmarks/bm_field_armadillo.py --proxy [--coarse 300] [--levels 2]
      [--variants paper,fast,...] [--samples 200000] [--json out.json]
  .venv/bin/python benchmarks/bm_field_armadillo.py [--preset paper-85KB] [--variants ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import igl
import numpy as np

from nmc.field import PRESETS, FieldData, fit, predict
from nmc.mesh import Mesh
from nmc.metrics import evaluate
from nmc.subdivide import edge_lengths, one_ring, subdivide

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from conftest import icosphere  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def bumpy_sphere() -> Mesh:
    """Icosphere(6) displaced radially by two octaves of sines (40,962 V, 81,920 F)."""
    v, f = icosphere(6)
    x, y, z = v.T
    r = 1.0 + 0.10 * np.sin(4 * x + 1) * np.sin(3 * y) * np.sin(5 * z + 2) \
        + 0.04 * np.sin(11 * x) * np.sin(9 * y + 1) * np.sin(10 * z)
    return Mesh(v * r[:, None], f)


def proxy_training_data(orig: Mesh, coarse_vertices: int, levels: int):
    """(FieldData, subdivided faces): qslim coarse mesh, subdivision, closest-point targets."""
    f32 = np.asfortranarray(orig.faces.astype(np.int32))
    out = igl.qslim(np.asfortranarray(orig.vertices), f32, 2 * coarse_vertices - 4)
    cv, cf = np.asarray(out[-4]), np.asarray(out[-3], dtype=np.int64)
    sd = subdivide(cv, cf, levels)
    p = sd.vertices
    _, _, closest = igl.point_mesh_squared_distance(p, orig.vertices, orig.faces)
    ip, ix = one_ring(sd.faces, len(p))
    return FieldData(p, closest - p, ip, ix, edge_lengths(p, ip, ix)), sd.faces


def ssp_training_data(orig: Mesh, coarse_vertices: int, levels: int):
    """(training data, subdivided faces) from the SSP pipeline, ``nmc.remesh``."""
    try:
        from nmc import remesh
    except ImportError:
        sys.exit("nmc.remesh is not available yet: run with --proxy")
    td = remesh.TrainingData.build(orig, coarse_vertices=coarse_vertices, subdivisions=levels) \
        if hasattr(remesh.TrainingData, "build") else remesh.training_data(
            orig, coarse_vertices=coarse_vertices, subdivisions=levels)
    faces = getattr(td, "faces", None)
    if faces is None:
        faces = td.subdivided_faces
    return td, np.asarray(faces)


def variants(preset: str) -> dict[str, tuple]:
    p = PRESETS[preset]
    fast = PRESETS["fast"].train
    f, t = p.field, p.train
    return {
        "paper": (f, t),
        "paper-noprune": (f, replace(t, prune_density=1.0)),
        "fast": (f, fast),
        "fast-noprune": (f, replace(fast, prune_density=1.0)),
        "fast-noring": (replace(f, ring_layers=0), fast),
        "fast-relu": (replace(f, activation="relu"), fast),
        "fast-gelu": (replace(f, activation="gelu"), fast),
        "e350": (f, replace(t, epochs=350)),
        "e1000": (f, replace(t, epochs=1000)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--proxy", action="store_true", help="procedural proxy instead of SSP data")
    ap.add_argument("--mesh", type=Path, default=SHARED / "meshes" / "armadillo.obj")
    ap.add_argument("--preset", default="paper-85KB", help="network (and V_coarse, s unless given)")
    ap.add_argument("--coarse", type=int, default=None, help="V_coarse (proxy default 300)")
    ap.add_argument("--levels", type=int, default=None, help="subdivisions s")
    ap.add_argument("--variants", default=None)
    ap.add_argument("--samples", type=int, default=200_000, help="metric samples per direction")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: cores)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    pre = PRESETS[args.preset]
    levels = args.levels if args.levels is not None else pre.subdivisions
    t0 = time.perf_counter()
    if args.proxy:
        orig = bumpy_sphere()
        vc = args.coarse or 300
        data, faces = proxy_training_data(orig, vc, levels)
        source = f"PROXY bumpy sphere, qslim {vc} V, s={levels}, closest-point targets"
    else:
        v, f = igl.read_triangle_mesh(str(args.mesh))
        orig = Mesh(v, f)
        vc = args.coarse or pre.coarse_vertices
        data, faces = ssp_training_data(orig, vc, levels)
        source = f"SSP {args.mesh.name}, {vc} V, s={levels}"
    fd = FieldData.from_any(data)
    print(f"{source}: N={fd.n} training vertices, data in {time.perf_counter() - t0:.1f} s; "
          f"load average {os.getloadavg()}", flush=True)

    rows = {}
    gt = evaluate(orig, Mesh(fd.positions + fd.displacements, faces), samples=args.samples)
    base = evaluate(orig, Mesh(fd.positions, faces), samples=args.samples)
    rows["GT (remeshed target)"] = {"d_pm_x1e4": gt.d_pm * 1e4, "d_norm": gt.d_norm_deg}
    rows["subdivided coarse (no field)"] = {"d_pm_x1e4": base.d_pm * 1e4,
                                            "d_norm": base.d_norm_deg}
    for k, r in rows.items():
        print(f"{k:30s} d_pm {r['d_pm_x1e4']:8.3f}e-4  d_norm {r['d_norm']:6.2f}", flush=True)

    table = variants(args.preset)
    names = args.variants.split(",") if args.variants else list(table)
    for name in names:
        fcfg, tcfg = table[name]
        if args.threads:
            tcfg = replace(tcfg, num_threads=args.threads)
        res = fit(fd, fcfg, tcfg, device="auto", seed=args.seed, progress=False)
        disp = predict(res.model, fd.positions, fd.indptr, fd.indices, fd.edge_lengths)
        m = evaluate(orig, Mesh(fd.positions + disp, faces), samples=args.samples)
        rows[name] = {"d_pm_x1e4": m.d_pm * 1e4, "d_norm": m.d_norm_deg,
                      "epochs": tcfg.epochs, "train_s": res.seconds,
                      "s_per_epoch": res.seconds_per_epoch, "steps_per_s": res.steps_per_second,
                      "density": res.density, "final_loss": float(res.loss_history[-1]),
                      "device": res.device}
        r = rows[name]
        print(f"{name:30s} d_pm {r['d_pm_x1e4']:8.3f}e-4  d_norm {r['d_norm']:6.2f}  "
              f"{r['epochs']:5d} ep  {r['train_s']:7.1f} s  {r['s_per_epoch']:.3f} s/ep  "
              f"{r['steps_per_s']:5.1f} st/s  density {r['density']:.3f}  "
              f"loss {r['final_loss']:.3e}  (load {os.getloadavg()[0]:.1f})", flush=True)
    if args.json:
        args.json.write_text(json.dumps({"source": source, "N": fd.n, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
