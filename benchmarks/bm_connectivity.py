"""Connectivity streams: nmc's valence coder against Draco's edgebreaker, faces alone.

For each RD mesh: the base meshes of the RD tables' wavelet files (their coarse size decimated
again, as the encoder does) and the full mesh (a FULLRES file's faces). Each is coded

* by :func:`nmc.coding.valence.encode` (docs/format.md §12.5), decoded (numba, best of three
  after a warm-up), and the decoded faces checked against the input's through ``source``;
* by Draco at compression levels 8 and 10, positions on one grid point as
  :func:`nmc.basemesh.encode_connectivity` codes them (the smaller level is reported).

Usage::

    python benchmarks/bm_connectivity.py   # the six meshes of the RD tables

Writes ``benchmarks/results/connectivity.json`` (:mod:`results_schema`) and prints a line per
mesh; ``benchmarks/report.py`` renders the table in REPORT.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from cells import RD_MESHES

HERE = Path(__file__).resolve().parent
OUT, RD = HERE / "results" / "connectivity.json", HERE / "results" / "rd"


def _canon(faces: np.ndarray) -> np.ndarray:
    f = np.asarray(faces, dtype=np.int64)
    r = np.argmin(f, axis=1)
    rows = np.arange(len(f))
    out = np.stack([f[rows, r], f[rows, (r + 1) % 3], f[rows, (r + 2) % 3]], axis=1)
    return out[np.lexsort(out.T[::-1])]


def measure(faces: np.ndarray, n_vertices: int) -> dict:
    """Bytes of each stream of ``faces`` and the valence coder's times."""
    from nmc.basemesh import _COLLAPSE_RANGE, CONNECTIVITY_BITS, _index_coords, encode_draco
    from nmc.coding import valence

    valence.decode(valence.encode(faces[:1], n_vertices)[0])  # compile the kernels first
    t0 = time.perf_counter()
    data, df, source = valence.encode(faces, n_vertices)
    t1 = time.perf_counter()
    times = []
    for _ in range(3):
        s = time.perf_counter()
        dec, _ = valence.decode(data)
        times.append(time.perf_counter() - s)
    if not (np.array_equal(dec, df) and np.array_equal(_canon(source[df]), _canon(faces))):
        raise SystemExit("the valence stream does not decode to the input's faces")
    pts = _index_coords(n_vertices)
    draco = {lv: len(encode_draco(pts, faces, CONNECTIVITY_BITS, _COLLAPSE_RANGE, lv))
             for lv in (8, 10)}
    f = np.asarray(faces)
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1),
                      axis=0)
    used = len(np.unique(f))
    return {"vertices": used, "faces": len(f), "euler": used - len(edges) + len(f),
            "valence_bytes": len(data), "draco8_bytes": draco[8], "draco10_bytes": draco[10],
            "valence_bpv": 8 * len(data) / used,
            "draco_bpv": 8 * min(draco.values()) / used,
            "ratio": len(data) / min(draco.values()),
            "encode_s": t1 - t0, "decode_s": min(times)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=",".join(RD_MESHES))
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args()
    sys.path[:0] = [str(HERE.parent / "src"), str(HERE)]
    from rd import load
    from results_schema import ResultsFile, Run

    from nmc.remesh import Remesher

    out = Path(args.out)
    doc = ResultsFile.open(out, "connectivity")
    for name in [m for m in args.meshes.split(",") if m]:
        mesh = load(name)
        runs = json.loads((RD / f"{name}__nmc.json").read_text())["runs"]
        sizes = sorted({int(r["config"]["coarse_vertices"]) for r in runs
                        if (r.get("config") or {}).get("chosen_codec") == "wavelet"
                        and r["budget"] <= 32000})
        remesher = Remesher(mesh)
        remesher.prefetch(sizes)
        cases = [(f"base mesh V = {v}", *(lambda d: (d.faces, len(d.vertices)))(
            remesher.decimation(v)[0])) for v in sizes]
        cases.append(("full mesh", mesh.faces, mesh.n_vertices))
        for what, faces, nv in cases:
            m = measure(faces, nv)
            m["what"] = what
            doc.upsert(Run(name, "valence", budget=m["vertices"], bytes=m["valence_bytes"],
                           config=m, lever="connectivity", variant=what))
            doc.save(out)
            print(f"{name}, {what}: {m['vertices']:,} V, Euler {m['euler']}, valence "
                  f"{m['valence_bytes']:,} B ({m['valence_bpv']:.2f} bpv), Draco "
                  f"{min(m['draco8_bytes'], m['draco10_bytes']):,} B ({m['draco_bpv']:.2f} bpv),"
                  f" ratio {m['ratio']:.3f}; encode {m['encode_s']:.2f} s, decode "
                  f"{1000 * m['decode_s']:.1f} ms", flush=True)


if __name__ == "__main__":
    main()
