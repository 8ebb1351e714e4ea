"""How many bytes context-adaptive coefficient models would save (an estimate, not a codec).

The wavelet coder's DISPLACEMENTS stream codes each (level, component) with one static model:
a zero probability and a geometric tail, sent in the header (docs/format.md §6). This benchmark
takes the quantized coefficients of a real file and computes the code length they would have
under adaptive models, with and without a context from the coefficients already decoded:

* ``static``: the bytes of today's stream (``nmc.wavelet.encode_coefficients``), level table and
  context headers included;
* ``adaptive``: one adaptive frequency table per (level, component) over the magnitudes (counts
  start at 1 and grow by ``--increment``; an ideal arithmetic coder: ``-log2 p`` per symbol),
  signs at one bit each;
* ``adaptive + parents``: the same, with one table per (level, component, parent context); the
  context of a vertex of level ``l >= 1`` is the sum of the magnitudes of the two endpoints of
  the edge it splits (:attr:`nmc.subdivide.Subdivision.parents`, vertices of coarser levels,
  so a decoder knows them), clipped to 0, 1, 2+; level 0 has one context.

The file is what ``compress --codec wavelet --effort fast`` makes at the budget. A real coder
adds a few bytes per context (termination) and loses well under 1 % to its integer arithmetic.

Usage::

    python benchmarks/bm_wavelet_context.py --meshes armadillo,lucy,horse --budgets 16

Writes ``benchmarks/results/ablation/wavelet_context.json`` (:mod:`results_schema`; the
estimates in ``config``) and prints a table.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
OUT = HERE / "results" / "ablation" / "wavelet_context.json"


def adaptive_bits(symbols: np.ndarray, contexts: np.ndarray, increment: int) -> float:
    """Code length in bits of ``symbols`` (n,) >= 0 under one adaptive table per context.

    Each table starts with a count of 1 for every magnitude 0..max (the alphabet is known from
    a header field) and adds ``increment`` to the symbol's count after coding it.
    """
    if len(symbols) == 0:
        return 0.0
    k = int(symbols.max()) + 1
    bits = 0.0
    for c in np.unique(contexts):
        s = symbols[contexts == c]
        # Before coding the i-th symbol x of this context, x has been seen r_i times (its rank
        # among the earlier equal symbols) and i symbols in all.
        order = np.argsort(s, kind="stable")
        start = np.searchsorted(s[order], s[order], side="left")
        rank = np.empty(len(s), dtype=np.float64)
        rank[order] = np.arange(len(s)) - start
        i = np.arange(len(s), dtype=np.float64)
        bits -= float(np.sum(np.log2((1.0 + increment * rank) / (k + increment * i))))
    return bits


def parent_context(q: np.ndarray, sub, comp: int) -> np.ndarray:
    """(N,) context of every vertex: 0, 1 or 2 from its parents' magnitudes (level 0: 0)."""
    nc = sub.level_sizes[0]
    ctx = np.zeros(len(q), dtype=np.int64)
    mag = np.abs(q[:, comp])
    par = np.asarray(sub.parents, dtype=np.int64)
    ctx[nc:] = np.minimum(2, mag[par[:, 0]] + mag[par[:, 1]])
    return ctx


def estimate(q: np.ndarray, sub, increment: int) -> dict:
    """Bytes of the three models for quantized coefficients ``q`` (N, C) on ``sub``."""
    from nmc.wavelet import encode_coefficients

    bounds = (0, *sub.level_sizes)
    level = np.zeros(len(q), dtype=np.int64)
    for lev in range(len(sub.level_sizes)):
        level[bounds[lev]:bounds[lev + 1]] = lev
    plain = ctx = 0.0
    signs = int(np.count_nonzero(q))
    for c in range(q.shape[1]):
        mag = np.abs(q[:, c])
        plain += adaptive_bits(mag, level, increment)
        ctx += adaptive_bits(mag, level * 3 + parent_context(q, sub, c), increment)
    return {"static": len(encode_coefficients(q, sub.level_sizes)),
            "adaptive": int(np.ceil((plain + signs) / 8)),
            "adaptive_parents": int(np.ceil((ctx + signs) / 8)),
            "nonzero": signs, "coefficients": int(q.size)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default="armadillo,lucy,horse")
    ap.add_argument("--budgets", default="16", help="comma-separated budgets in KB")
    ap.add_argument("--increment", type=int, default=24,
                    help="count added per coded symbol (default: 24)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args()
    sys.path[:0] = [str(REPO / "src"), str(HERE)]
    from bm_decode import mesh_path
    from results_schema import ResultsFile, Run

    from nmc.bitstream.container import read_container
    from nmc.bitstream.ids import SectionId
    from nmc.mesh.io import load_mesh
    from nmc.rate import CompressConfig, compress
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig, forward_coefficients, quantize_levels

    out = Path(args.out)
    doc = ResultsFile.open(out, "wavelet_context")
    doc.meta.update(increment=args.increment)
    lines = ["| mesh @ budget | file B | coefficients B: static | adaptive | adaptive + parents "
             "| file change |", "|---|---:|---:|---:|---:|---:|"]
    for name in [m for m in args.meshes.split(",") if m]:
        mesh = load_mesh(mesh_path(name))
        remesher = Remesher(mesh)
        for kb in [int(b) for b in args.budgets.split(",") if b]:
            enc = compress(mesh, CompressConfig(size=kb * 1000, codec="wavelet", effort="fast",
                                                progress=False), remesher=remesher)
            p = enc.params
            w = WaveletConfig(**p["wavelet"])
            v, levels = int(p["coarse_vertices"]), int(p["subdivisions"])
            rm = remesher.remesh(v, levels, p["base_coding"], p["base_bits"], p["targets"],
                                 w.scheme)
            sub = rm.subdivision
            q = quantize_levels(forward_coefficients(rm.displacements, sub, w), sub, w)
            est = estimate(q, sub, args.increment)
            stored = len(read_container(enc.data).section(SectionId.DISPLACEMENTS))
            if stored != est["static"]:
                raise SystemExit(f"{name}: the coefficients re-coded take {est['static']} bytes, "
                                 f"the file's DISPLACEMENTS {stored}: not the file's "
                                 "coefficients")
            saved = est["static"] - est["adaptive_parents"]
            est.update(file_bytes=enc.n_bytes, file_change_percent=-100.0 * saved / enc.n_bytes,
                       coarse_vertices=v, subdivisions=levels)
            doc.upsert(Run(name, "nmc-wavelet", budget=kb * 1000, bytes=enc.n_bytes,
                           config=est, lever="entropy model", variant="context estimate"))
            doc.save(out)
            lines.append(f"| {name} @ {kb} KB | {enc.n_bytes:,} | {est['static']:,} | "
                         f"{est['adaptive']:,} | {est['adaptive_parents']:,} | "
                         f"{est['file_change_percent']:+.1f} % |")
            print(lines[-1], flush=True)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
