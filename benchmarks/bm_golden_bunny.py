"""Golden check: midpoint-SSP on the reference bunny reproduces the reference remesh (spec §8.4.8).

Runs shortest-edge + midpoint SSP decimation of
``../shared/golden/ssp-midpoint-bunny/input_bunny.obj``
to 500 faces, subdivides twice, maps every vertex onto the input, and compares levels 0..2 with
``output_s{0,1,2}.obj`` as point sets (nearest-neighbour distance both ways), relative to the bbox
diagonal of the input. It also matches each vertex to its nearest reference vertex and counts the
faces (as oriented triangles) that the two meshes do not share. Writes
``benchmarks/results/ssp_golden_bunny.json``. Usage: ``python benchmarks/bm_golden_bunny.py``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from nmc.decimate import warmup
from nmc.decimate.query import coarse_to_fine, fine_points
from nmc.decimate.ssp import decimate
from nmc.mesh.io import load_mesh
from nmc.subdivide import subdivide

GOLDEN = Path(__file__).resolve().parents[2] / "shared" / "golden" / "ssp-midpoint-bunny"
OUT = Path(__file__).resolve().parent / "results" / "ssp_golden_bunny.json"


def point_set_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest nearest-neighbour distance between two point sets, both ways."""
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(max(da.max(), db.max()))


def _canonical(faces: np.ndarray) -> set:
    """Oriented triangles as rotation-invariant tuples (smallest index first)."""
    r = np.argmin(faces, axis=1)
    rows = np.stack([faces[np.arange(len(faces)), (r + k) % 3] for k in range(3)], axis=1)
    return set(map(tuple, rows.tolist()))


def face_mismatch(pts: np.ndarray, faces: np.ndarray, ref_pts: np.ndarray,
                  ref_faces: np.ndarray) -> int:
    """Faces of one mesh missing from the other once vertices are matched by nearest neighbour."""
    _, idx = cKDTree(ref_pts).query(pts)
    return len(_canonical(idx[faces]) ^ _canonical(ref_faces))


def run(golden: Path = GOLDEN) -> dict:
    mesh = load_mesh(golden / "input_bunny.obj")
    diag = float(np.linalg.norm(mesh.vertices.max(0) - mesh.vertices.min(0)))
    t0 = time.perf_counter()
    dec = decimate(mesh.vertices, mesh.faces, target_faces=500, cost="midpoint")
    t_dec = time.perf_counter() - t0
    sub = subdivide(dec.vertices, dec.faces, 2)
    m = coarse_to_fine(dec, sub.coarse_face, sub.barycentric)
    pts = fine_points(dec, m.face, m.barycentric)
    out = {"decimate_s": t_dec, "coarse_V": len(dec.vertices), "coarse_F": len(dec.faces),
           "reached": dec.reached, "rejections": {k: v for k, v in dec.rejections.items() if v},
           "worst_clamp": m.worst_clamp, "levels": {}}
    for level in range(3):
        ref = load_mesh(golden / f"output_s{level}.obj")
        n = sub.level_sizes[level]
        nf = len(dec.faces) * 4**level
        err = point_set_distance(pts[:n], ref.vertices) / diag
        faces = subdivide(dec.vertices, dec.faces, level).faces
        out["levels"][f"s{level}"] = {"V": n, "F": nf, "ref_V": ref.n_vertices,
                                      "ref_F": ref.n_faces, "max_rel_dist": err,
                                      "faces_not_shared": face_mismatch(pts[:n], faces,
                                                                        ref.vertices, ref.faces)}
    out["pass"] = all(v["max_rel_dist"] <= 1e-6 and v["V"] == v["ref_V"]
                      for v in out["levels"].values())
    return out


if __name__ == "__main__":
    if not GOLDEN.exists():
        sys.exit(f"needs {GOLDEN}")
    t_warm = warmup()
    print(f"numba warmup/compile: {t_warm:.2f} s")
    res = {"numba_warmup_s": t_warm, **run()}
    print(json.dumps(res, indent=2))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {OUT}")
