"""Fit the RD model of ``nmc compress --effort`` (the constants of :mod:`nmc.effort`).

Input: candidate tables of the whole wavelet search without a face cap, one JSON per mesh and
budget, as written by::

    nmc compress MESH --size 8KB,16KB,32KB --codec wavelet --effort best --max-faces none \
        --json -o OUT_{size}.nmc > TABLES.json

``--make DIR`` runs that for the six RD meshes (armadillo, horse, lucy, nefertiti, igea, the
dragon; about 40 minutes here), one table per mesh and budget in ``DIR`` (existing ones are
kept), and fits on them; the stored tables are ``benchmarks/results/effort_tables``. For every
Loop candidate
the score is ``search_d_pm_x1e4 * search_d_norm_deg``; its regret is ``log(score / best score of
its budget)``. The four constants (best base share, its weight, the density threshold and its
weight) are chosen on a grid to minimise the mean regret of the model's first candidate (what
``fast`` codes) plus the mean regret of the best of its first three (what ``default`` codes);
ties go to the smaller least-squares error of the predicted regrets.

Usage::

    python benchmarks/fit_effort.py TABLE.json [...]          # prints the constants and regrets
    python benchmarks/fit_effort.py --make benchmarks/results/effort_tables
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "meshes"
MESHES = ("armadillo", "horse", "lucy", "nefertiti", "igea", "stanford_dragon")
BUDGETS_KB = (8, 16, 32)


def make_tables(folder: Path) -> list[str]:
    """Write ``MESH_BKB.json`` tables into ``folder`` (one ``nmc compress`` run per mesh, every
    budget at once); return every table path of the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    for m in MESHES:
        if all((folder / f"{m}_{b}KB.json").exists() for b in BUDGETS_KB):
            continue
        src = next(iter(sorted(SHARED.glob(f"{m}.*"))), None)
        if src is None:
            raise SystemExit(f"{SHARED / m}.* is missing: --make needs ../shared/meshes")
        sizes = ",".join(f"{b}KB" for b in BUDGETS_KB)
        print(f"{m}: nmc compress --size {sizes} --effort best --max-faces none", flush=True)
        with tempfile.TemporaryDirectory() as tmp:
            proc = subprocess.run(
                [sys.executable, "-m", "nmc", "compress", str(src), "--size", sizes,
                 "--codec", "wavelet", "--effort", "best", "--max-faces", "none", "--json",
                 "-o", str(Path(tmp) / "out_{size}.nmc")], capture_output=True, text=True)
        if proc.returncode != 0:
            raise SystemExit(f"{m}: nmc compress failed:\n{proc.stderr.strip()}")
        out = proc.stdout
        for row in json.loads(out):
            row.pop("output", None)
            (folder / f"{m}_{row['budget'] // 1000}KB.json").write_text(
                json.dumps(row, indent=1) + "\n")
    return sorted(str(p) for p in folder.glob("*_*KB.json"))


def load(paths: list[str]) -> list[dict]:
    """One entry per table: budget, input faces, and (V, decoded faces, regret) per candidate."""
    runs = []
    for p in paths:
        d = json.loads(Path(p).read_text())
        cands = [c for c in d["candidates"] if "error" not in c and c.get("scheme") == "loop"]
        if not cands:
            continue
        best = min(c["search_d_pm_x1e4"] * c["search_d_norm_deg"] for c in cands)
        budget = int(d.get("budget") or round(max(c["bytes"] for c in cands), -3))
        faces = int(d["input_faces"]) if "input_faces" in d else None
        runs.append({"name": Path(p).stem, "budget": budget, "input_faces": faces,
                     "cands": [(c["coarse_vertices"], c["decoded_faces"],
                                math.log(c["search_d_pm_x1e4"] * c["search_d_norm_deg"] / best))
                               for c in cands]})
    return runs


def penalty(v, faces, budget, input_faces, k):
    frac, wf, dens, wd = k
    f = 4.0 * v / budget
    return wf * math.log(f / frac) ** 2 + wd * max(0.0, math.log(dens * input_faces / faces))


def evaluate(runs: list[dict], k) -> tuple[float, float, float]:
    """(mean regret of the first candidate, of the best of the first three, mean squared error
    of the predicted regrets)."""
    r1 = r3 = sq = 0.0
    for r in runs:
        ranked = sorted(r["cands"], key=lambda c: penalty(c[0], c[1], r["budget"],
                                                          r["input_faces"], k))
        r1 += ranked[0][2]
        r3 += min(c[2] for c in ranked[:3])
        sq += sum((penalty(c[0], c[1], r["budget"], r["input_faces"], k) - c[2]) ** 2
                  for c in r["cands"])
    n = max(1, len(runs))
    return r1 / n, r3 / n, sq / n


#: The grid of (best base share, its weight, density threshold, its weight) searched.
GRID = list(itertools.product((0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7),
                              (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.8),
                              (0.6, 0.8, 1.0, 1.2, 1.4, 1.6),
                              (0.0, 0.1, 0.2, 0.35, 0.5, 0.8, 1.2)))


def fit(runs: list[dict]) -> tuple[tuple[float, float, float], tuple]:
    """((mean regret first, of the best of three, squared error), constants) of the grid point
    with the least regret first + best of three (ties: squared error, then the smaller
    constants)."""
    scored = [(evaluate(runs, k), k) for k in GRID]
    return min(scored, key=lambda s: (s[0][0] + s[0][1], s[0][2], s[1]))


def main(argv: list[str]) -> int:
    if argv[:1] == ["--make"]:
        if len(argv) != 2:
            raise SystemExit("usage: fit_effort.py --make DIR")
        argv = make_tables(Path(argv[1]))
    runs = load(argv)
    for r in runs:
        if r["input_faces"] is None:
            raise SystemExit(f"{r['name']}: the table lacks input_faces; add it (the input's "
                             "face count) to the JSON")
    (r1, r3, sq), k = fit(runs)
    # leave one mesh out: fit on the others, regret on the one left out
    meshes = sorted({r["name"].rsplit("_", 1)[0] for r in runs})
    held = []
    for m in meshes:
        train = [r for r in runs if r["name"].rsplit("_", 1)[0] != m]
        test = [r for r in runs if r["name"].rsplit("_", 1)[0] == m]
        if train and test:
            held.append(evaluate(test, fit(train)[1])[:2])
    print(json.dumps({"RD_BEST_FRACTION": k[0], "RD_FRACTION_WEIGHT": k[1], "RD_DENSITY": k[2],
                      "RD_DENSITY_WEIGHT": k[3], "mean_regret_first": r1,
                      "mean_regret_best_of_3": r3, "runs": len(runs),
                      "held_out_mean_regret_first": sum(h[0] for h in held) / max(1, len(held)),
                      "held_out_mean_regret_best_of_3": sum(h[1] for h in held)
                      / max(1, len(held))}, indent=1))
    for r in runs:
        ranked = sorted(r["cands"], key=lambda c: penalty(c[0], c[1], r["budget"],
                                                          r["input_faces"], k))
        print(f"{r['name']:>22}: first V={ranked[0][0]} regret {ranked[0][2]:.3f}, best of 3 "
              f"{min(c[2] for c in ranked[:3]):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
