"""The wavelet coder's quantizer: dead zone against rate-distortion optimized (RDO), same bytes.

Cells and scoring are those of :mod:`cells`; the cells are pinned (:data:`CELLS`: the remeshes
of the dead-zone encoder's RD table), coded with a Draco base mesh at 10 bits. Variants:

* ``dead zone 1/3`` and ``0.5`` (plain rounding): :func:`nmc.wavelet.quantize` with that
  rounding offset (``WaveletConfig(rdo=0, deadzone=...)``; 1/3 was the default before RDO);
* ``RDO w``: :func:`nmc.wavelet.quantize_rdo` with rate weight ``w``
  (:data:`nmc.wavelet.RDO_WEIGHT` is the default).

The decoder is the same for all: only the integers the encoder picks differ.

Usage::

    python benchmarks/bm_quantizer.py                      # 5 meshes x 8, 16, 32 KB
    python benchmarks/bm_quantizer.py --meshes lucy --budgets 16 --cells lucy:16:2200:3

Writes ``benchmarks/results/ablation/quantizer.json`` (:mod:`results_schema`, ``benchmark:
"quantizer"``; resumable: a (mesh, budget, variant) already there is kept) and prints the mean
change of each variant against the dead zone 1/3.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cells import HERE, arguments, print_summary, run_cells  # noqa: E402

OUT = HERE / "results" / "ablation" / "quantizer.json"
MESHES = ("armadillo", "horse", "igea", "lucy", "nefertiti")
#: MESH:KB:V:S of every cell: the (V, s) the dead-zone encoder's RD table chose there.
CELLS = ("armadillo:8:1100:3,armadillo:16:1000:3,armadillo:32:5600:2,horse:8:1100:3,"
         "horse:16:1000:3,horse:32:5600:2,igea:8:800:4,igea:16:2200:3,igea:32:3200:3,"
         "lucy:8:1400:3,lucy:16:3400:2,lucy:32:5600:2,nefertiti:8:1100:3,nefertiti:16:1000:3,"
         "nefertiti:32:4400:2")
#: (name, (rdo weight, dead-zone offset))
VARIANTS = (("dead zone 1/3", (0.0, 1.0 / 3.0)), ("dead zone 0.5 (plain rounding)", (0.0, 0.5)),
            ("RDO 0.05", (0.05, 1.0 / 3.0)), ("RDO 0.1", (0.1, 1.0 / 3.0)),
            ("RDO 0.15", (0.15, 1.0 / 3.0)))


def encode(rem, v: int, s: int, budget: int, variant):
    from nmc.codecs.wavelet import WaveletParams
    from nmc.rate import fit_wavelet_step
    from nmc.wavelet import WaveletConfig

    rdo, dz = variant
    base = WaveletParams(v, s, "draco", 10, WaveletConfig(), "normal")
    return fit_wavelet_step(rem, replace(base, wavelet=replace(base.wavelet, rdo=rdo,
                                                               deadzone=dz)), budget)


def describe(enc, variant) -> dict:
    rdo, dz = variant
    return {"rdo": rdo, "deadzone": dz, "step": enc.params["wavelet"]["step"]}


def main() -> int:
    args = arguments(__doc__, MESHES, OUT, CELLS)
    res = run_cells(args, "bm_quantizer.py", "quantizer", "quantizer", VARIANTS, encode,
                    describe)
    print_summary(res, [label for label, _ in VARIANTS], VARIANTS[0][0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
