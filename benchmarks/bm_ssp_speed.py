"""Speed and memory of SSP decimation and of the point maps (paper §3.1; spec docs/ssp.md §8.3).

Cases, each in its own process so that ``ru_maxrss`` is that case's peak:

* ``compile``: :func:`nmc.decimate.warmup` with an empty numba cache (cold compile) and again
  with the cache just written (cache load), in two fresh processes.
* ``igea``: igea.ply (268k faces) to 2000 vertices.
* ``dragon``: the 871k-face Stanford dragon (Draco, quantized: coincident vertices and zero-area
  faces) to 2000 vertices.
* ``bunny`` (holes, unreferenced vertices) and ``ogre`` (44 components, holes, degenerate faces):
  the same measurements, no time limit.

For every mesh case: load, decimate (warm kernels), then coarse -> fine throughput on 1,000,000
random coarse points and fine -> coarse on every original vertex, and the geometric acceptance
checks (targets of an s=2 remesh on the original surface, round trip, UV orientation).
Results go to ``benchmarks/results/ssp_speed.json``.

Usage: ``.venv/bin/python benchmarks/bm_ssp_speed.py [--cases compile igea dragon]
[--vertices 2000] [--queries 1000000]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
OUT = ROOT / "benchmarks" / "results" / "ssp_speed.json"
MESHES = {"igea": SHARED / "meshes" / "igea.ply",
          "dragon": SHARED / "meshes" / "stanford_dragon.drc",
          "bunny": SHARED / "meshes" / "stanford-bunny.obj",
          "ogre": SHARED / "meshes" / "ogre.obj"}
LIMITS = {"igea": 8.0, "dragon": 40.0}


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def run_compile() -> dict:
    from nmc.decimate import warmup

    t0 = time.perf_counter()
    import nmc.decimate.query  # noqa: F401  (imports numba and the kernels' modules)

    t_import = time.perf_counter() - t0
    return {"import_s": t_import, "warmup_s": warmup(), "maxrss_mb": _maxrss_mb(),
            "numba_cache_dir": os.environ.get("NUMBA_CACHE_DIR", "(default: __pycache__)")}


def run_mesh(name: str, n_vertices: int, n_queries: int) -> dict:
    import igl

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
    from nmc.remesh import remesh_from_decimation

    out: dict = {"mesh": MESHES[name].name, "warmup_s": warmup()}
    t0 = time.perf_counter()
    mesh = load_mesh(MESHES[name])
    out["load_s"] = time.perf_counter() - t0
    out["input_V"], out["input_F"] = mesh.n_vertices, mesh.n_faces
    rss_loaded = _maxrss_mb()
    t0 = time.perf_counter()
    dec = decimate(mesh.vertices, mesh.faces, target_vertices=n_vertices)
    out["decimate_s"] = time.perf_counter() - t0
    out["decimate_limit_s"] = LIMITS.get(name)
    out["decimate_pass"] = LIMITS.get(name) is None or out["decimate_s"] <= LIMITS[name]
    out["timings"] = dec.timings
    out["maxrss_after_load_mb"] = rss_loaded
    out["maxrss_after_decimate_mb"] = _maxrss_mb()
    out.update({"input_components": _components(mesh.faces, mesh.n_vertices),
                "input_boundary_edges": _boundary_edges(mesh.faces),
                "coarse_V": len(dec.vertices), "coarse_F": len(dec.faces),
                "reached": dec.reached, "welded": dec.welded, "split_vertices": dec.split,
                "records": dec.n_records,
                "record_mb": dec.record_bytes / 2**20,
                "rejections": {k: v for k, v in dec.rejections.items() if v}})
    rng = np.random.default_rng(0)
    g = rng.integers(0, len(dec.faces), n_queries)
    b = rng.dirichlet([1.0, 1.0, 1.0], n_queries)
    t0 = time.perf_counter()
    m = coarse_to_fine(dec, g, b)
    dt = time.perf_counter() - t0
    out["c2f_points"] = n_queries
    out["c2f_points_per_s"] = n_queries / dt
    out["c2f_steps_mean"] = float(m.steps.mean())
    fq, bq = vertex_queries(dec.fine_faces, len(dec.fine_vertices))
    t0 = time.perf_counter()
    c = fine_to_coarse(dec, fq, bq)
    dt = time.perf_counter() - t0
    out["f2c_points"] = len(fq)
    out["f2c_points_per_s"] = len(fq) / dt
    # Geometric acceptance on this mesh.
    v, f = mesh.vertices, mesh.faces
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    back = coarse_to_fine(dec, c.face, c.barycentric)
    rt = np.abs(fine_points(dec, back.face, back.barycentric) - dec.fine_vertices).max()
    res = remesh_from_decimation(dec, 2)
    sq, _, _ = igl.point_mesh_squared_distance(res.targets, v, f)
    # Targets through the reported input face and barycentric (the codec's view).
    via_input = np.einsum("ni,nij->nj", res.target_barycentric, v[f[res.target_face]])
    pre, post = record_uv_areas(dec)
    beta = res.target_barycentric
    out.update({
        "s2_targets": len(res.targets),
        # A target is sum_i beta_i X[F[face, i]] on an input face with beta >= 0, sum 1: on the
        # surface by construction; the AABB distance below is limited by its own conditioning
        # on sliver triangles.
        "target_beta_min": float(beta.min()),
        "target_beta_sum_err": float(np.abs(beta.sum(1) - 1.0).max()),
        "max_target_to_surface_rel": float(np.sqrt(sq.max())) / diag,
        "target_via_input_face_rel": float(np.abs(via_input - res.targets).max()) / diag,
        "round_trip_max_rel": float(rt) / diag,
        "round_trip_max_abs": float(rt), "bbox_diag": diag,
        "uv_inverted": int((pre <= 0).sum() + (post <= 0).sum()),
        "uv_min_cross": float(min(pre.min(), post.min())),
        "worst_clamp": max(m.worst_clamp, c.worst_clamp, back.worst_clamp, res.worst_clamp),
    })
    out["maxrss_mb"] = _maxrss_mb()
    return out


def _components(faces: np.ndarray, n: int) -> int:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    used = np.zeros(n, bool)
    used[faces.ravel()] = True
    _, lab = connected_components(a, directed=False)
    return int(len(np.unique(lab[used])))


def _boundary_edges(faces: np.ndarray) -> int:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, c = np.unique(e, axis=0, return_counts=True)
    return int((c == 1).sum())


def _child(case: str, args, env=None) -> dict:
    cmd = [sys.executable, __file__, "--child", case, "--vertices", str(args.vertices),
           "--queries", str(args.queries)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if p.returncode != 0:
        return {"error": p.stderr.strip().splitlines()[-1] if p.stderr else f"rc {p.returncode}",
                "stderr_tail": p.stderr[-2000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", nargs="+", default=["compile", "igea", "dragon", "bunny", "ogre"])
    ap.add_argument("--vertices", type=int, default=2000)
    ap.add_argument("--queries", type=int, default=1_000_000)
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    if args.child:
        res = run_compile() if args.child == "compile" else run_mesh(args.child, args.vertices,
                                                                       args.queries)
        print(json.dumps(res))
        return
    results: dict = {"cpu_count": os.cpu_count(), "load_before": os.getloadavg()}
    for case in args.cases:
        if case == "compile":
            with tempfile.TemporaryDirectory() as tmp:
                env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
                cold = _child("compile", args, env)
                cached = _child("compile", args, env)
            results["compile"] = {"cold_cache": cold, "warm_cache": cached}
        else:
            if not MESHES[case].exists():
                results[case] = {"skipped": f"needs {MESHES[case]}"}
                continue
            results[case] = _child(case, args)
        results[f"load_after_{case}"] = os.getloadavg()
        print(case, json.dumps(results[case], indent=2), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print("\ncase      decimate_s  limit  maxrss_MB  c2f_pts/s  f2c_pts/s  on_surface  round_trip")
    for case in args.cases:
        r = results.get(case, {})
        if "decimate_s" in r:
            print(f"{case:8s} {r['decimate_s']:10.2f} {r['decimate_limit_s']!s:>6} "
                  f"{r['maxrss_mb']:10.0f} {r['c2f_points_per_s']:10.0f} "
                  f"{r['f2c_points_per_s']:10.0f} {r['max_target_to_surface_rel']:11.2e} "
                  f"{r['round_trip_max_rel']:11.2e}")
    if "compile" in results:
        c = results["compile"]
        print(f"numba warmup: cold cache {c['cold_cache'].get('warmup_s', float('nan')):.1f} s, "
              f"warm cache {c['warm_cache'].get('warmup_s', float('nan')):.2f} s")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
