"""The wavelet coder's adaptive finest level (format 1.5, nmc.refine): same remesh, same bytes.

Cells and scoring are those of :mod:`cells`; the cells are pinned (:data:`CELLS`: the remeshes
the RD tables chose with the adaptive finest level, before the search's ascent in V; most are
one level deeper than the face cap allows uniformly). Variants (the step bisected to the budget
for each; a variant that cannot code a cell within its face budget is a failed run):

* ``adaptive to the cap (default)``: the finest level kept where it bends the surface, as many
  faces as the default cap (twice the input's) holds;
* ``adaptive to the input's faces``: the same, to as many faces as the input has;
* ``uniform (no cap)``: every vertex of the finest level kept (3-8 times the input's faces);
* ``non-zero coefficients only``: the finest level kept only at the vertices whose coefficient
  is not zero (the same file as the default, its faces made with that rule instead of the chord
  deviation; measured here only);
* ``uniform s - 1``: the same base mesh one level shallower, uniform: what the search could
  code within the cap without the adaptive level.

Usage::

    python benchmarks/bm_refine.py                     # 6 meshes x 8, 16, 32 KB
    python benchmarks/bm_refine.py --meshes lucy --budgets 8

Writes ``benchmarks/results/ablation/refine.json`` (:mod:`results_schema`, ``benchmark:
"refine"``) and prints the mean change of each variant against ``uniform s - 1``.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cells import HERE, RD_MESHES, arguments, print_summary, run_cells  # noqa: E402

OUT = HERE / "results" / "ablation" / "refine.json"
REFERENCE = "uniform s - 1"
#: MESH:KB:V:S of every cell (see the module docstring).
CELLS = ("armadillo:8:1100:4,armadillo:16:2200:3,armadillo:32:4400:3,horse:8:1400:3,"
         "horse:16:1600:3,horse:32:4400:3,igea:8:1100:4,igea:16:2200:4,igea:32:4400:3,"
         "lucy:8:1400:3,lucy:16:2800:3,lucy:32:4400:3,nefertiti:8:1400:3,nefertiti:16:2800:3,"
         "nefertiti:32:4400:3,stanford_dragon:8:1700:4,stanford_dragon:16:3400:4,"
         "stanford_dragon:32:4400:4")
VARIANTS = (("adaptive to the cap (default)", "cap"), ("adaptive to the input's faces", "input"),
            ("uniform (no cap)", "none"), ("non-zero coefficients only", "nonzero"),
            (REFERENCE, "shallower"))


def _nonzero_mesh(rem, enc):
    """The decoded mesh of ``enc`` with its finest level kept where a coefficient is not 0."""
    import numpy as np

    from nmc.mesh.core import Mesh
    from nmc.refine import refined_faces
    from nmc.wavelet import (
        WaveletConfig,
        forward_coefficients,
        frame_basis,
        quantize_levels,
        reconstruct,
    )

    p = enc.params
    w = WaveletConfig(**{**p["wavelet"]})
    rm = rem.remesh(p["coarse_vertices"], p["subdivisions"], p["base_coding"], p["base_bits"],
                    p["targets"], w.scheme)
    sub = rm.subdivision
    basis = frame_basis(sub, w.frame)
    q = quantize_levels(forward_coefficients(rm.displacements, sub, w, basis), sub, w)
    pts = sub.vertices + reconstruct(q, sub, w, basis)
    keep = np.ones(len(pts), dtype=bool)
    lo = sub.level_sizes[-2]
    keep[lo:] = (q[lo:] != 0).any(axis=1)
    faces = refined_faces(sub.faces, keep)
    index = np.cumsum(keep) - 1
    return Mesh(rem.frame.invert(pts[keep]), index[faces])


def encode(rem, v: int, s: int, budget: int, variant):
    from nmc.codecs.wavelet import WaveletParams
    from nmc.rate import MAX_FACES_RATIO, fit_wavelet_step

    faces = rem.mesh.n_faces
    cap = {"cap": int(MAX_FACES_RATIO * faces), "input": faces, "none": None,
           "nonzero": None, "shallower": None}[variant]
    if variant == "nonzero":
        enc = fit_wavelet_step(rem, WaveletParams(v, s, "predictive", 9), budget)
        return replace(enc, mesh=_nonzero_mesh(rem, enc))
    depth = s - 1 if variant == "shallower" else s
    return fit_wavelet_step(rem, WaveletParams(v, depth, "predictive", 9, max_faces=cap), budget)


def describe(enc, variant) -> dict:
    from nmc.bitstream.container import read_container

    rt = read_container(enc.data).header.extra.get("w.rt")
    return {"depth": enc.params["subdivisions"], "refine": rt,
            "step": enc.params["wavelet"]["step"]}


def main() -> None:
    args = arguments(__doc__, RD_MESHES, OUT, CELLS)
    res = run_cells(args, "bm_refine.py", "refine", "adaptive finest level", VARIANTS, encode,
                    describe)
    print_summary(res, [v[0] for v in VARIANTS], REFERENCE)


if __name__ == "__main__":
    main()
