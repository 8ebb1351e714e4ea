"""The wavelet coder's base mesh: Draco against the predictive coding, same remesh, same bytes.

Cells and scoring are those of :mod:`cells`; the cells are pinned (:data:`CELLS`: the remeshes
of the RD tables of the predictive encoder). Variants (the remesh is coded again for each):

* ``Draco 10 bits`` (the coding before the predictive one) and ``Draco 9 bits``;
* ``predictive b, share k``: :func:`nmc.basemesh.encode_predictive` with normal step ``2^-b`` and
  the step along the surface ``k`` times the base mesh's mean edge
  (:data:`nmc.basemesh.TANGENT_EDGE_SHARE`; ``share 0``: tangent factor 1, one step on all
  axes), the tangent factor at most :data:`nmc.basemesh.TANGENT_MAX` (4) unless the variant
  says ``t up to 255``; ``snapped``: normal steps snapped to the base mesh's tangent planes
  (:data:`nmc.basemesh.SNAP`, as FULLRES does). ``predictive 9, share 0.2`` is the encoder's
  default.

Each run records the bytes of its base mesh (``base_bytes``) and its tangent factor.

Usage::

    python benchmarks/bm_base_coding.py                     # 6 meshes x 8, 16, 32 KB
    python benchmarks/bm_base_coding.py --meshes lucy --budgets 8

Writes ``benchmarks/results/ablation/base_coding.json`` (:mod:`results_schema`, ``benchmark:
"base_coding"``) and prints the mean change of each variant against ``Draco 10 bits``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cells import HERE, RD_MESHES, arguments, print_summary, run_cells  # noqa: E402

OUT = HERE / "results" / "ablation" / "base_coding.json"
REFERENCE = "Draco 10 bits"
#: MESH:KB:V:S of every cell: the (V, s) the RD tables of the predictive encoder chose there.
CELLS = ("armadillo:8:1100:3,armadillo:16:3400:2,armadillo:32:5600:2,horse:8:1400:3,"
         "horse:16:3400:2,horse:32:4400:2,igea:8:800:4,igea:16:2800:3,igea:32:3200:3,"
         "lucy:8:1400:3,lucy:16:3400:2,lucy:32:5600:2,nefertiti:8:1400:3,"
         "nefertiti:16:2800:2,nefertiti:32:4400:2,stanford_dragon:8:1700:4,"
         "stanford_dragon:16:2800:4,stanford_dragon:32:6800:3")
#: (name, (coding, bits, tangent edge share or None, largest tangent factor or None, snapped))
VARIANTS = ((REFERENCE, ("draco", 10, None, None, False)),
            ("Draco 9 bits", ("draco", 9, None, None, False)),
            ("predictive 9, share 0 (t = 1)", ("predictive", 9, 0.0, None, False)),
            ("predictive 9, share 0.1", ("predictive", 9, 0.1, None, False)),
            ("predictive 9, share 0.2 (default)", ("predictive", 9, 0.2, None, False)),
            ("predictive 9, share 0.2, t up to 255", ("predictive", 9, 0.2, 255, False)),
            ("predictive 9, share 0.4", ("predictive", 9, 0.4, None, False)),
            ("predictive 10, share 0.2", ("predictive", 10, 0.2, None, False)),
            ("predictive 8, share 0.2", ("predictive", 8, 0.2, None, False)),
            ("predictive 9, share 0.2, snapped", ("predictive", 9, 0.2, None, True)))


def encode(rem, v: int, s: int, budget: int, variant):
    import nmc.basemesh as basemesh
    from nmc.codecs.wavelet import WaveletParams
    from nmc.rate import fit_wavelet_step
    from nmc.wavelet import WaveletConfig

    coding, bits, share, tmax, snap = variant
    rem.clear_remeshes()  # the cache key holds no share
    defaults = basemesh.TANGENT_EDGE_SHARE, basemesh.TANGENT_MAX, basemesh.SNAP
    basemesh.TANGENT_EDGE_SHARE = defaults[0] if share is None else share
    basemesh.TANGENT_MAX = defaults[1] if tmax is None else tmax
    basemesh.SNAP = snap
    try:
        return fit_wavelet_step(rem, WaveletParams(v, s, coding, bits, WaveletConfig(),
                                                   "normal"), budget)
    finally:
        basemesh.TANGENT_EDGE_SHARE, basemesh.TANGENT_MAX, basemesh.SNAP = defaults


def describe(enc, variant) -> dict:
    from nmc.bitstream.container import read_container
    from nmc.bitstream.ids import SectionId

    coding, bits, share, tmax, snap = variant
    out = {"base_coding": coding, "base_bits": bits, "base_bytes": enc.sections["BASE_MESH"],
           "step": enc.params["wavelet"]["step"]}
    if coding == "predictive":  # the tangent factor is the payload's first byte
        out.update(share=share, snapped=snap,
                   tangent=read_container(enc.data).section(SectionId.BASE_MESH)[0])
    return out


def main() -> int:
    args = arguments(__doc__, RD_MESHES, OUT, CELLS)
    res = run_cells(args, "bm_base_coding.py", "base_coding", "base coding", VARIANTS, encode,
                    describe)
    print_summary(res, [label for label, _ in VARIANTS], REFERENCE)
    return 0


if __name__ == "__main__":
    sys.exit(main())
