"""SSP ground-truth quality and geometric acceptance on armadillo (paper §3.1, §3.3, §4).

Two parts, both written to ``benchmarks/results/ssp_quality.json``:

* **Acceptance** at ``--accept-vertices`` (2000) coarse vertices and ``--accept-levels`` (3)
  subdivisions: the largest distance of any SSP-GT vertex from the original surface (exact
  point-to-mesh distance, relative to the bbox diagonal), the fine -> coarse -> fine round trip of
  every original vertex (relative to the diagonal), and the smallest signed UV area of every pre
  and post face of every collapse record (negative = inverted).
* **Quality table**: d_pm and d_norm (:func:`nmc.metrics.evaluate`) of the mapped level-s mesh
  against the original, for every V_coarse x s. One decimation per V_coarse serves every s.

Usage: ``.venv/bin/python benchmarks/bm_ssp_quality.py [--samples 1000000] [--mesh PATH]
[--vertices 500 1000 2000 4000] [--levels 2 3 4] [--skip-table]``
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import igl
import numpy as np

from nmc.decimate import (
    coarse_to_fine,
    decimate,
    fine_points,
    fine_to_coarse,
    vertex_queries,
    warmup,
)
from nmc.decimate.ssp import record_uv_areas
from nmc.mesh.io import load_mesh
from nmc.metrics import ReferenceEvaluator
from nmc.remesh import remesh_from_decimation

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
OUT = ROOT / "benchmarks" / "results" / "ssp_quality.json"


def diagonal(v: np.ndarray) -> float:
    return float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))


def acceptance(mesh, n_vertices: int, levels: int) -> dict:
    """Surface distance, round trip and UV orientation of one SSP remesh."""
    v, f = mesh.vertices, mesh.faces
    diag = diagonal(v[np.unique(f)])
    t0 = time.perf_counter()
    dec = decimate(v, f, target_vertices=n_vertices)
    t_dec = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = remesh_from_decimation(dec, levels)
    t_map = time.perf_counter() - t0
    sq, _, _ = igl.point_mesh_squared_distance(res.targets, v, f)
    on_surface = float(np.sqrt(sq.max())) / diag
    # fine -> coarse -> fine of every (cleaned) original vertex
    fq, bq = vertex_queries(dec.fine_faces, len(dec.fine_vertices))
    c = fine_to_coarse(dec, fq, bq)
    back = coarse_to_fine(dec, c.face, c.barycentric)
    rt = np.abs(fine_points(dec, back.face, back.barycentric) - dec.fine_vertices).max() / diag
    pre, post = record_uv_areas(dec)
    return {
        "coarse_V": len(dec.vertices), "coarse_F": len(dec.faces), "levels": levels,
        "targets": len(res.targets), "reached": dec.reached,
        "rejections": {k: n for k, n in dec.rejections.items() if n},
        "decimate_s": t_dec, "subdivide_and_map_s": t_map,
        "max_target_to_surface_rel": on_surface,
        "round_trip_max_rel": float(rt),
        "round_trip_max_abs": float(rt * diag), "bbox_diag": diag,
        "records": dec.n_records,
        "uv_pre_faces": len(pre), "uv_post_faces": len(post),
        "uv_min_cross_pre": float(pre.min()), "uv_min_cross_post": float(post.min()),
        "uv_inverted": int((pre <= 0).sum() + (post <= 0).sum()),
        "worst_clamp_c2f": res.worst_clamp,
        "worst_clamp_round_trip": max(c.worst_clamp, back.worst_clamp),
        "pass": bool(on_surface <= 1e-9 and rt <= 1e-12 and pre.min() > 0 and post.min() > 0),
    }


def quality_table(mesh, vertex_counts, level_list, samples: int) -> list[dict]:
    ev = ReferenceEvaluator(mesh, samples=samples, seed=0)
    rows = []
    for nv in vertex_counts:
        t0 = time.perf_counter()
        dec = decimate(mesh.vertices, mesh.faces, target_vertices=nv)
        t_dec = time.perf_counter() - t0
        for s in level_list:
            t0 = time.perf_counter()
            res = remesh_from_decimation(dec, s)
            recon = res.level(s)
            t_map = time.perf_counter() - t0
            t0 = time.perf_counter()
            m = ev.evaluate(recon)
            t_ev = time.perf_counter() - t0
            row = {"V_coarse": len(dec.vertices), "F_coarse": len(dec.faces), "s": s,
                   "V": recon.n_vertices, "F": recon.n_faces, **m.to_json_dict(),
                   "decimate_s": t_dec, "map_s": t_map, "eval_s": t_ev}
            rows.append(row)
            print(f"V_c {row['V_coarse']:5d} s {s}  V {row['V']:8d}  d_pm x1e4 "
                  f"{row['d_pm_x1e4']:8.3f}  d_norm {row['d_norm_deg']:6.3f} deg  "
                  f"hausdorff x1e4 {row['hausdorff_x1e4']:8.2f}  (eval {t_ev:.1f} s)", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mesh", type=Path, default=SHARED / "meshes" / "armadillo.obj")
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--vertices", type=int, nargs="+", default=[500, 1000, 2000, 4000])
    ap.add_argument("--levels", type=int, nargs="+", default=[2, 3, 4])
    ap.add_argument("--accept-vertices", type=int, default=2000)
    ap.add_argument("--accept-levels", type=int, default=3)
    ap.add_argument("--skip-table", action="store_true")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    out = {"mesh": str(args.mesh.name), "load_before": os.getloadavg()}
    out["numba_warmup_s"] = warmup()
    mesh = load_mesh(args.mesh)
    acc = acceptance(mesh, args.accept_vertices, args.accept_levels)
    out["acceptance"] = acc
    print(json.dumps(acc, indent=2), flush=True)
    if not args.skip_table:
        out["samples"] = args.samples
        out["table"] = quality_table(mesh, args.vertices, args.levels, args.samples)
    out["load_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
