"""Which subdivision the explicit coder's displacements should sit on (lever 6).

The wavelet coder adds quantized normal offsets to a subdivided base mesh. Where the offsets
quantize to zero the decoded surface *is* that subdivided base, so its smoothness decides much of
the normal error at low rates. Compared at one (V, s) per mesh and budget, every variant with its
quantization step bisected to the same byte budget and scored with the rd metric:

* ``midpoint`` — the paper's subdivision (flat inside each coarse face), through the real codec;
* ``loop`` — Loop's rules (:mod:`nmc.subdivide`, nmc's default), through the real codec;
* ``butterfly w`` — the interpolating butterfly rule ``1/2 (a + b) + 2w (c + d) - w (wings)``
  (w = 1/16 is the classic scheme; the midpoint fallback where a wing is missing);
* ``loop, creases 60°`` — Loop, with edges whose faces meet at more than 60° kept as creases
  (midpoint rule, endpoints fixed).

The last two are not in nmc (they lost); they are computed here on the same remesh: the same
decoded base mesh, normal-ray targets from the variant's own positions (:mod:`nmc.targets`),
the same wavelet coder, and a file size of base payload + coefficient stream + the container
overhead of the real Loop file.

Usage::

    python benchmarks/bm_subdivision.py                 # armadillo, lucy, fandisk, dragon
    python benchmarks/bm_subdivision.py --cases lucy:2200:3:16

Writes ``benchmarks/results/ablation/subdivision.json`` (schema of ``benchmarks/results_schema.py``,
``benchmark: "subdivision"``; ``config.coarse_vertices`` / ``config.subdivisions`` per run) and
prints a Markdown table.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "benchmarks" / "results" / "ablation" / "subdivision.json"
#: mesh:V:s:budget_KB, the (V, s) nmc's search picks there or next to it.
DEFAULT_CASES = ("armadillo:2200:3:16", "lucy:2200:3:16", "fandisk:300:2:8",
                 "stanford_dragon:2200:4:16")
SAMPLES = 1_000_000


def _rd():
    spec = importlib.util.spec_from_file_location("rd", Path(__file__).with_name("rd.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _edge_slots(f: np.ndarray, n: int):
    """Per level edge: the edges, their two (face, corner) slots (-1: none) and interiority."""
    from nmc.subdivide import edge_slots, unique_edges

    edges, face_edge = unique_edges(f, n)
    return (edges, *edge_slots(face_edge, len(edges)))


def butterfly_positions(sub, coarse: np.ndarray, w: float) -> np.ndarray:
    """(N, 3) butterfly positions on ``sub``'s hierarchy (midpoint where a wing is missing)."""
    from nmc.subdivide import level_faces

    v = np.array(coarse, dtype=np.float64)
    for f in level_faces(sub)[:-1]:
        edges, s1, s2, inter = _edge_slots(f, len(v))
        other = np.full(3 * len(f), -1)
        other[s1[inter]] = s2[inter]
        other[s2[inter]] = s1[inter]
        corners = f.ravel()
        t2 = np.maximum(s2, 0)
        # the corner across each of the two other edges of both faces (-1: none)
        turned = np.stack([(s // 3) * 3 + (s % 3 + k) % 3
                           for s in (s1, t2) for k in (1, 2)], axis=1)
        o = other[turned]
        wings = np.where(o >= 0, corners[np.maximum(o, 0)], -1)
        ok = inter & (wings >= 0).all(axis=1)
        a, b = edges[:, 0], edges[:, 1]
        new = 0.5 * (v[a] + v[b])
        c, d = corners[s1[ok]], corners[s2[ok]]
        new[ok] += 2 * w * (v[c] + v[d]) - w * v[wings[ok]].sum(axis=1)
        v = np.vstack([v, new])
    return v


def creased_loop_positions(sub, coarse: np.ndarray, crease_deg: float) -> np.ndarray:
    """(N, 3) Loop positions with creases (faces meeting at more than ``crease_deg``)."""
    from nmc.subdivide import level_faces

    v = np.array(coarse, dtype=np.float64)
    for f in level_faces(sub)[:-1]:
        n = len(v)
        edges, s1, s2, inter = _edge_slots(f, n)
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n1, n2 = fn[s1 // 3], fn[np.maximum(s2, 0) // 3]
        norms = np.linalg.norm(n1, axis=1) * np.linalg.norm(n2, axis=1)
        smooth = np.einsum("ij,ij->i", n1, n2) > np.cos(np.radians(crease_deg)) * norms
        inter = inter & smooth & (norms > 0)
        a, b = edges[:, 0], edges[:, 1]
        fixed = np.zeros(n, dtype=bool)
        fixed[a[~inter]] = fixed[b[~inter]] = True
        val = np.bincount(np.r_[a, b], minlength=n)
        beta = np.where(val == 3, 3 / 16, 3 / (8 * np.maximum(val, 1)))
        beta[fixed | (val == 0)] = 0.0
        adj = sp.csr_matrix((np.r_[beta[a], beta[b]], (np.r_[a, b], np.r_[b, a])), shape=(n, n))
        even = (1 - val * beta)[:, None] * v + adj @ v
        new = 0.5 * (v[a] + v[b])
        corners = f.ravel()
        c, d = corners[s1[inter]], corners[s2[inter]]
        new[inter] = 0.375 * (v[a[inter]] + v[b[inter]]) + 0.125 * (v[c] + v[d])
        v = np.vstack([even, new])
    return v


def _local_variant(remesher, V, s, budget, overhead, positions_fn, ev):
    """Code the remesh on ``positions_fn``'s surface; bisect the step to ``budget`` bytes."""
    from nmc.mesh.core import Mesh
    from nmc.targets import normal_targets
    from nmc.wavelet import WaveletConfig, encode_displacements

    rm = remesher.remesh(V, s, "draco", 10, "ssp", "midpoint")
    sub = replace(rm.subdivision, vertices=positions_fn(rm.subdivision, rm.coded.vertices))
    targets, _ = normal_targets(sub, rm.targets, remesher.unit)
    disp = targets - sub.vertices
    base = len(rm.coded.data) + overhead
    lo, hi, best = -20.0, -2.0, None
    for _ in range(13):
        mid = 0.5 * (lo + hi)
        data, dec = encode_displacements(disp, sub, WaveletConfig(step=2.0**mid,
                                                                  scheme="midpoint"))
        if base + len(data) <= budget:
            hi, best = mid, (len(data), dec)
        else:
            lo = mid
    if best is None:
        return None
    pts = remesher.frame.invert(sub.vertices + best[1])
    return base + best[0], ev.evaluate(Mesh(pts, sub.faces))


def run_case(case: str, samples: int) -> list[Run]:
    from nmc.codecs.wavelet import WaveletParams
    from nmc.metrics import ReferenceEvaluator
    from nmc.rate import fit_wavelet_step
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    name, V, s, kb = case.split(":")
    V, s, budget = int(V), int(s), int(kb) * 1000
    mesh = _rd().load(name)
    ev = ReferenceEvaluator(mesh, samples=samples, seed=0)
    remesher = Remesher(mesh)
    rows = []

    def add(variant, n_bytes, m, t0):
        rows.append(Run(name, "nmc-wavelet", budget=budget, bytes=n_bytes,
                        metrics=m.to_json_dict(), timings={"seconds": time.perf_counter() - t0},
                        config={"coarse_vertices": V, "subdivisions": s}, variant=variant))
        print(f"{name:>16} {kb:>4} KB V{V} s{s}  {variant:<22} {n_bytes:>7} B  "
              f"d_pm {rows[-1].d_pm:7.3f}  d_norm {rows[-1].d_norm:5.2f}", flush=True)

    overhead = 0
    for scheme in ("midpoint", "loop"):
        t0 = time.perf_counter()
        enc = fit_wavelet_step(remesher, WaveletParams(V, s, "draco", 10,
                                                        WaveletConfig(scheme=scheme)), budget)
        if scheme == "loop":
            from nmc.bitstream import SectionId, read_container

            c = read_container(enc.data)
            payload = sum(len(x.payload) for x in c.sections
                          if x.id in (SectionId.BASE_MESH, SectionId.DISPLACEMENTS))
            overhead = enc.n_bytes - payload
        add(scheme, enc.n_bytes, ev.evaluate(enc.mesh), t0)
    variants = {
        "butterfly w = 1/16": lambda sub, cv: butterfly_positions(sub, cv, 1 / 16),
        "butterfly w = 1/32": lambda sub, cv: butterfly_positions(sub, cv, 1 / 32),
        "loop, creases 60°": lambda sub, cv: creased_loop_positions(sub, cv, 60.0),
    }
    for variant, fn in variants.items():
        t0 = time.perf_counter()
        res = _local_variant(remesher, V, s, budget, overhead, fn, ev)
        if res is not None:
            add(variant, res[0], res[1], t0)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES), help="mesh:V:s:KB,...")
    ap.add_argument("--samples", type=int, default=SAMPLES)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    rows = []
    for case in args.cases.split(","):
        rows += run_case(case, args.samples)
    ResultsFile("subdivision", rows, {"samples": args.samples}).save(args.out)
    print("\n| mesh @ budget (V, s) | variant | bytes | d_pm ×1e4 | d_norm ° |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.mesh} @ {r.budget // 1000} KB ({r.config['coarse_vertices']}, "
              f"{r.config['subdivisions']}) | {r.variant} | {r.bytes:,} | {r.d_pm:.2f} | "
              f"{r.d_norm:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
