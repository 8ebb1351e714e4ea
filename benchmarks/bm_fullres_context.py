"""How many bytes adaptive and context models would save on GEOMETRY residuals (an estimate).

A GEOMETRY payload (docs/format.md §12.4: FULLRES files and predictive base meshes) codes each
residual group with one static model of magnitude classes, sent in the payload, then the bits
below each class and the signs as equiprobable bits. This benchmark takes the residuals of a
real payload and computes their code length under adaptive models, with and without a context
from the residuals already decoded (the file change takes the better of the two):

* ``static``: the bytes of today's payload (:func:`nmc.meshcoder.pack_residuals`), models
  included;
* ``adaptive``: one adaptive frequency table per group over the classes (counts start at 1 for
  every class up to the group's largest and grow by ``--increment``; an ideal arithmetic coder,
  :func:`bm_wavelet_context.adaptive_bits`), extra bits and signs at one bit each;
* ``adaptive + neighbours``: the same with one table per group and context; the context of a
  gate step is 0 when none of its edge neighbours is an earlier gate step, else ``1 + min(3,
  floor(log2(1 + m)))`` with ``m`` the mean magnitude of that component over those neighbours
  (the residual's scale follows the local curvature and spacing). Free steps: one context.

Payloads: the FULLRES files of the RD tables (``benchmarks/results/rd/<mesh>__nmc.json``, the
chosen step, tangent factor, dead zone and face fraction re-coded; the bytes must match the
table's file) at 85–260 KB, and the predictive base meshes of the RD tables' wavelet files at
8–32 KB (their coarse size decimated again, 9 bits). A real coder adds a few bytes per context
and loses well under 1 % to its integer arithmetic.

Usage::

    python benchmarks/bm_fullres_context.py   # the six meshes of the RD tables

Writes ``benchmarks/results/ablation/fullres_context.json`` (:mod:`results_schema`; the
estimates in ``config``) and prints a line per file; ``benchmarks/report.py`` renders the
table in REPORT.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from cells import RD_MESHES

HERE = Path(__file__).resolve().parent
OUT, RD = HERE / "results" / "ablation" / "fullres_context.json", HERE / "results" / "rd"


def neighbour_context(trav, faces: np.ndarray, q: np.ndarray, comp: int) -> np.ndarray:
    """(n_gate,) context of each gate step from its earlier gate neighbours' ``|q[:, comp]|``."""
    import scipy.sparse as sp

    from nmc.meshcoder import KIND_GATE

    nv = len(trav.order)
    gate = trav.kind == KIND_GATE
    mag = np.zeros(nv)
    mag[trav.order] = np.abs(q[:, comp])
    is_gate = np.zeros(nv, bool)
    is_gate[trav.order] = gate
    e = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]],
                                          faces[:, [2, 0]]]), axis=1), axis=0)
    i, j = np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]]
    ok = (trav.step_of[j] < trav.step_of[i]) & is_gate[j] & (i != j)
    a = sp.csr_matrix((np.ones(int(ok.sum())), (i[ok], j[ok])), shape=(nv, nv))
    cnt = np.asarray(a.sum(axis=1)).ravel()
    v = trav.order[gate]
    mean = (a @ mag)[v] / np.maximum(cnt[v], 1)
    return np.where(cnt[v] > 0, 1 + np.minimum(3, np.floor(np.log2(1 + mean))), 0).astype(int)


def estimate(trav, faces: np.ndarray, q: np.ndarray, increment: int) -> dict:
    """Bytes of the three models for the residuals ``q`` (V, 3) along ``trav``."""
    from bm_wavelet_context import adaptive_bits

    from nmc.meshcoder import _classes, _groups, pack_residuals

    raw = plain = ctx = 0.0
    for g, values in enumerate(_groups(trav, q)):
        if not values.size:
            continue
        sym, nb = _classes(np.abs(values))
        raw += float(nb.sum()) + np.count_nonzero(values)
        plain += adaptive_bits(sym, np.zeros_like(sym), increment)
        c = neighbour_context(trav, faces, q, g) if g < 3 else np.zeros_like(sym)
        ctx += adaptive_bits(sym, c, increment)
    return {"static": len(pack_residuals(trav, q)),
            "adaptive": int(math.ceil((plain + raw) / 8)),
            "adaptive_neighbours": int(math.ceil((ctx + raw) / 8))}


def fullres_payload(mesh, cfg: dict):
    """(traversal, faces, residuals, file bytes) of the FULLRES file of an RD run's ``cfg``."""
    from nmc.codecs.fullres import FullresCoder, FullresParams

    m = mesh
    if cfg["face_fraction"] < 1.0:
        from nmc.baselines.qsdrc import decimate

        m = decimate(mesh, max(4, int(round(cfg["face_fraction"] * mesh.n_faces)))).mesh
    coder = FullresCoder(m)
    p = FullresParams(cfg["step"], cfg["tangent"], cfg["predictor"], cfg["frame"], cfg["snap"],
                      cfg.get("deadzone", 0.0))
    _, q = coder.residuals(p)
    return coder.traversal, coder.traversal.faces, q, coder.encode(p, decode=False).n_bytes


def base_payload(remesher, coarse_vertices: int):
    """(traversal, faces, residuals) of the predictive base mesh of ``coarse_vertices``."""
    from nmc.basemesh import encode_connectivity, predictive_tangent
    from nmc.meshcoder import code_positions, traverse

    dec, _ = remesher.decimation(coarse_vertices)
    _, faces, source = encode_connectivity(dec.faces, len(dec.vertices))
    target = dec.vertices[source]
    trav = traverse(faces, len(source))
    _, q = code_positions(trav, 2.0 ** -9, float(predictive_tangent(target, faces, 9)),
                          target=target, frame="gate", predictor="multi")
    return trav, faces, q


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=",".join(RD_MESHES))
    ap.add_argument("--increment", type=int, default=24,
                    help="count added per coded symbol (default: 24)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args()
    sys.path[:0] = [str(HERE.parent / "src"), str(HERE)]
    from rd import load
    from results_schema import ResultsFile, Run

    from nmc.remesh import Remesher

    out = Path(args.out)
    doc = ResultsFile.open(out, "fullres_context")
    doc.meta.update(increment=args.increment)
    for name in [m for m in args.meshes.split(",") if m]:
        mesh = load(name)
        remesher = None
        for run in json.loads((RD / f"{name}__nmc.json").read_text())["runs"]:
            cfg = run.get("config") or {}
            if cfg.get("chosen_codec") == "fullres":
                trav, faces, q, n_bytes = fullres_payload(mesh, cfg)
                if n_bytes != run["bytes"]:
                    raise SystemExit(f"{name} @ {run['budget']}: re-coded {n_bytes} bytes, the "
                                     f"RD file {run['bytes']}: not the table's file")
                what = "FULLRES GEOMETRY"
            elif cfg.get("chosen_codec") == "wavelet" and cfg.get("base_coding") == "predictive":
                remesher = remesher or Remesher(mesh)
                trav, faces, q = base_payload(remesher, int(cfg["coarse_vertices"]))
                what = f"base mesh V = {cfg['coarse_vertices']}"
            else:
                continue
            est = estimate(trav, faces, q, args.increment)
            saved = est["static"] - min(est["adaptive"], est["adaptive_neighbours"])
            est.update(payload=what, file_bytes=run["bytes"],
                       file_change_percent=-100.0 * saved / run["bytes"])
            doc.upsert(Run(name, "nmc", budget=run["budget"], bytes=run["bytes"], config=est,
                           lever="entropy model", variant="geometry context estimate"))
            doc.save(out)
            print(f"{name} @ {run['budget'] // 1000} KB, {what}: {est['static']:,} B static, "
                  f"{est['adaptive']:,} adaptive, {est['adaptive_neighbours']:,} with "
                  f"neighbours ({est['file_change_percent']:+.1f} % of the file)", flush=True)

if __name__ == "__main__":
    main()
