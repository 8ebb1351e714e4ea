"""Split non-manifold test meshes with nmc.mesh.manifold and decimate the result (paper Sec. 5).

Cases (from ../shared/meshes): ``beast.obj`` and ``happy_buddha.obj`` as loaded and after merging
duplicate positions (which exposes the Happy Buddha's non-manifold edges), and
``stanford_dragon.drc`` merged (about 100k non-manifold edges after Draco's quantization; pass
``--no-dragon`` to skip it). For each: the counts before and after :func:`make_manifold`, its
time, the check with :func:`nmc.mesh.inspect.inspect_mesh`, and the time of
``nmc.decimate.decimate(..., target_vertices=2000)`` on the result (numba compile excluded by a
warm-up).

The ``crack`` case runs the decoder-side seam closing on a synthetic sheet with a fin (3 faces on
each seam edge): split, SSP remesh to ``--crack-coarse`` vertices, subdivide twice, map onto the
original, give each piece its own error of size ``eps`` (smooth plane waves, or per-vertex
random), then :func:`close_cracks` with ``tol = 3 eps``; the crack width before and after is in
units of eps.

Usage: .venv/bin/python benchmarks/bm_manifold.py [--vertices 2000] [--no-dragon]
       [--json benchmarks/results/bm_manifold.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nmc.decimate import decimate, warmup
from nmc.errors import NMCError
from nmc.mesh.core import Mesh
from nmc.mesh.inspect import clean_mesh, inspect_mesh
from nmc.mesh.io import load_mesh
from nmc.mesh.manifold import close_cracks, crack_width, make_manifold

SHARED = Path(__file__).resolve().parents[2] / "shared"
RESULTS = Path(__file__).resolve().parent / "results"


def run_case(path: Path, merge: bool, target: int) -> dict:
    mesh = load_mesh(path)
    if merge:
        mesh, _ = clean_mesh(mesh, merge_duplicate_vertices=True, remove_degenerate=False,
                             remove_duplicate_faces=False)
    before = inspect_mesh(mesh)
    load0 = os.getloadavg()[0]
    t = time.perf_counter()
    out, info = make_manifold(mesh)
    t_split = time.perf_counter() - t
    after = inspect_mesh(out)
    row = {
        "mesh": path.name, "merged": merge, "V": mesh.n_vertices, "F": mesh.n_faces,
        "nm_edges_before": before.n_nonmanifold_edges,
        "nm_vertices_before": before.n_nonmanifold_vertices,
        "inconsistent_before": before.n_inconsistent_edges,
        "split_s": t_split, "load1_split": load0, **info.to_dict(),
        "V_out": out.n_vertices, "F_out": out.n_faces,
        "nm_edges_after": after.n_nonmanifold_edges,
        "nm_vertices_after": after.n_nonmanifold_vertices,
        "inconsistent_after": after.n_inconsistent_edges,
        "boundary_edges_after": after.n_boundary_edges,
    }
    load0 = os.getloadavg()[0]
    t = time.perf_counter()
    try:
        dec = decimate(out.vertices, out.faces, target_vertices=target)
        row.update(decimate_s=time.perf_counter() - t, decimate_ok=True,
                   coarse_vertices=len(dec.vertices), reached=dec.reached)
    except NMCError as e:
        row.update(decimate_s=time.perf_counter() - t, decimate_ok=False, error=str(e))
    row["load1_decimate"] = load0
    return row


def _grid(nx: int, ny: int) -> np.ndarray:
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])


def fin_on_plane(n: int, m: int) -> Mesh:
    """A curved sheet with a curved fin on its y = 0 line; the fin shares the seam vertices."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(-0.5, 0.5, n), indexing="ij")
    sheet = np.c_[x.ravel(), y.ravel(), 0.1 * np.sin(3 * x.ravel()) * np.cos(2 * y.ravel())]
    xs, zs = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 0.4, m), indexing="ij")
    fin = np.c_[xs.ravel(), 0.05 * np.sin(4 * xs.ravel()) * zs.ravel(),
                zs.ravel() + 0.1 * np.sin(3 * xs.ravel())].reshape(n, m, 3)
    ids = np.empty((n, m), dtype=np.int64)
    ids[:, 0] = np.arange(n) * n + n // 2
    ids[:, 1:] = (len(sheet) + np.arange(n * (m - 1))).reshape(n, m - 1)
    v = np.vstack([sheet, fin[:, 1:].reshape(-1, 3)])
    return Mesh(v, np.vstack([_grid(n, n), ids.ravel()[_grid(n, m)]]))


def crack_case(coarse: int, eps: float) -> list[dict]:
    from nmc.remesh import ssp_remesh

    out, _ = make_manifold(fin_on_plane(121, 48))
    rec = ssp_remesh(out, coarse, 2, progress=False).level(2)
    a, b = rec.faces.ravel(), rec.faces[:, [1, 2, 0]].ravel()
    lab = connected_components(coo_matrix((np.ones(len(a)), (a, b)),
                                          shape=(rec.n_vertices,) * 2), directed=False)[1]
    rows = []
    for kind in ("smooth", "rough"):
        rng = np.random.default_rng(0)
        x = rec.vertices.copy()
        if kind == "smooth":
            for c in range(int(lab.max()) + 1):
                s = lab == c
                k = rng.normal(size=(3, 4, 3)) * 6.0
                ph = rng.uniform(0, 2 * np.pi, (3, 4))
                x[s] += eps * np.stack([np.sin(rec.vertices[s] @ k[i].T + ph[i]).mean(axis=1)
                                        for i in range(3)], axis=1)
        else:
            d = rng.normal(size=x.shape)
            x += eps * rng.uniform(-1, 1, (len(x), 1)) * d / np.linalg.norm(d, axis=1)[:, None]
        err = np.linalg.norm(x - rec.vertices, axis=1)
        before = crack_width(x, rec.faces, 3 * eps)
        load0 = os.getloadavg()[0]
        t = time.perf_counter()
        cx, cf, rep = close_cracks(x, rec.faces, 3 * eps)
        dt = time.perf_counter() - t
        rows.append({"error": kind, "eps": eps, "V": rec.n_vertices, "F": len(rec.faces),
                     "err_max": float(err.max()), "err_rms": float(np.sqrt(np.mean(err ** 2))),
                     "crack_before": before, "crack_after": crack_width(cx, cf, 3 * eps),
                     "close_s": dt, "load1": load0, "n_snapped": rep.n_snapped,
                     "n_inserted": rep.n_inserted})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--vertices", type=int, default=2000)
    ap.add_argument("--no-dragon", action="store_true")
    ap.add_argument("--crack-coarse", type=int, default=1500)
    ap.add_argument("--eps", type=float, default=1e-3)
    ap.add_argument("--json", type=Path, default=RESULTS / "bm_manifold.json")
    args = ap.parse_args()
    meshes = SHARED / "meshes"
    if not meshes.exists():
        raise SystemExit(f"needs {meshes}, which is absent")
    cases = [("beast.obj", False), ("beast.obj", True), ("happy_buddha.obj", False),
             ("happy_buddha.obj", True)]
    if not args.no_dragon:
        cases.append(("stanford_dragon.drc", True))
    t = time.perf_counter()
    small, _ = make_manifold(fin_on_plane(5, 3))
    close_cracks(small.vertices, small.faces, 0.05)
    crack_width(small.vertices, small.faces, 0.05)
    print(f"warm-up (numba compile or cache load): {warmup():.1f} s decimation, "
          f"{time.perf_counter() - t:.1f} s in all")
    rows = []
    hdr = (f"{'mesh':>20} {'mrg':>3} {'nmE':>6} {'nmV':>5} {'split_s':>7} {'+V':>6} {'flip':>5} "
           f"{'unpr':>5} {'drop':>6} {'after nmE/nmV/inc':>17} {'dec_s':>6} "
           f"{'ok':>3} {'load1':>5}")
    print(hdr)
    for name, merge in cases:
        r = run_case(meshes / name, merge, args.vertices)
        rows.append(r)
        print(f"{name:>20} {'y' if merge else 'n':>3} {r['nm_edges_before']:>6} "
              f"{r['nm_vertices_before']:>5} {r['split_s']:>7.2f} {r['n_added_vertices']:>6} "
              f"{r['n_flipped_faces']:>5} {r['n_unpaired_faces']:>5} {r['n_dropped_faces']:>6} "
              f"{r['nm_edges_after']:>7}/{r['nm_vertices_after']}/{r['inconsistent_after']:<5} "
              f"{r['decimate_s']:>6.2f} "
              f"{'y' if r['decimate_ok'] else 'n':>3} {r['load1_split']:>5.2f}")
    crack = crack_case(args.crack_coarse, args.eps)
    print(f"\ncrack closing (sheet + fin, SSP remesh to {args.crack_coarse} vertices, level 2)")
    print(f"{'error':>7} {'V':>6} {'err_rms/eps':>11} {'before/eps':>10} {'after/eps':>9} "
          f"{'inserted':>8} {'s':>5} {'load1':>5}")
    for r in crack:
        e = r["eps"]
        print(f"{r['error']:>7} {r['V']:>6} {r['err_rms'] / e:>11.3f} "
              f"{r['crack_before'] / e:>10.3f} {r['crack_after'] / e:>9.4f} "
              f"{r['n_inserted']:>8} {r['close_s']:>5.2f} {r['load1']:>5.2f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"target_vertices": args.vertices, "rows": rows,
                                     "crack": crack}, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
