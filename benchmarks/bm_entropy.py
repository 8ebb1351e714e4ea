"""Entropy-coder sizes and speed on synthetic pruned-Laplace weights (nmc.coding.entropy).

Weights: Laplace(0, 0.05) floats, the 50 % smallest magnitudes set to exactly 0 (magnitude
pruning), quantized per tensor with nmc.coding.quantize at 8, 6, 5 and 4 bits; the coded symbols
are the centred integers q - zero_point. Row "int8-A" is the integer test array of
docs/ecosystem.md §6 (round(Laplace(18)) clipped to +-127, 50 % of positions zeroed), for
comparison with the numbers measured there.

Sizes are complete entropy streams (coder id, count, alphabet, table/model, data); "bound" is the
order-0 empirical entropy N*H/8. Times are the best of --repeat runs.

``--real MESH`` instead compares the exactly specified rANS coder of format 1.2 (CoderId.RANGE32,
nmc.coding.rangecoder) with constriction 0.5's range coder of formats 1.0/1.1 on real data:

* the weight symbols of a neural field trained on MESH (the ``fast`` preset's network and
  remeshing, ``--epochs`` epochs of its schedule shape, seed 0, CPU): WEIGHTS streams of both
  coders;
* the quantized wavelet coefficients of MESH's remeshes (V_coarse 1000, s = 3, Loop and midpoint,
  normal frame, steps 2.5e-4 … 2e-3): DISPLACEMENTS streams of both coders.

The symbol arrays are computed once and cached in ``--cache`` (npz), so a rerun only codes them.

Usage: .venv/bin/python benchmarks/bm_entropy.py [--sizes 60000 200000] [--repeat 3] [--json OUT]
       .venv/bin/python benchmarks/bm_entropy.py --real ../shared/meshes/armadillo.obj [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from nmc.coding.entropy import (
    decode_symbols,
    empirical_entropy_bits,
    encode_range_constriction,
    encode_symbols,
    stream_info,
)
from nmc.coding.quantize import quantize_tensor, tensor_symbols


def pruned_laplace_symbols(n: int, bits: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w = rng.laplace(0.0, 0.05, n)
    w[np.argsort(np.abs(w))[: n // 2]] = 0.0
    return tensor_symbols([quantize_tensor(w, bits)])


def ecosystem_a(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.clip(np.rint(rng.laplace(0, 18, n)), -127, 127).astype(np.int64)
    x[rng.random(n) < 0.5] = 0
    return x


def best_time(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def measure(name: str, x: np.ndarray, repeat: int) -> dict:
    bound = empirical_entropy_bits(x) / 8
    row: dict = {
        "data": name, "n": int(x.size), "distinct": int(len(np.unique(x))),
        "H_bits": empirical_entropy_bits(x) / x.size, "bound_B": bound,
    }
    for method in ("huffman", "range"):
        data = encode_symbols(x, method)
        assert np.array_equal(decode_symbols(data), x)
        info = stream_info(data)
        row[method] = {
            "bytes": len(data),
            "vs_bound_pct": 100 * (len(data) / bound - 1),
            "table_B": info.table_bytes,
            "enc_ms": 1e3 * best_time(lambda m=method: encode_symbols(x, m), repeat),
            "dec_ms": 1e3 * best_time(lambda d=data: decode_symbols(d), repeat),
        }
    row["auto"] = len(encode_symbols(x, "auto"))
    return row


# --- real data: RANGE32 vs constriction ---------------------------------------------------------

WAVELET_CASES = [("loop", 2.5e-4), ("loop", 5e-4), ("loop", 1e-3), ("loop", 2e-3),
                 ("midpoint", 5e-4), ("midpoint", 1e-3), ("midpoint", 2e-3)]


def real_symbols(path: Path, epochs: int, cache: Path) -> dict[str, np.ndarray]:
    """Weight symbols and wavelet coefficients of ``path`` (computed once, cached as npz)."""
    if cache.exists():
        with np.load(cache) as z:
            return dict(z)
    from nmc.bitstream.container import read_container
    from nmc.bitstream.ids import SectionId
    from nmc.codecs.neural import NeuralParams, encode_neural
    from nmc.field import get_preset
    from nmc.mesh.io import load_mesh
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig, frame_basis, lifting_forward, quantize, steps

    rem = Remesher(load_mesh(path))
    out: dict[str, np.ndarray] = {}
    for scheme, step in WAVELET_CASES:
        rm = rem.remesh(1000, 3, "draco", 11, "normal", scheme)
        cfg = WaveletConfig(step=step, scheme=scheme)
        sub = rm.subdivision
        comp = np.einsum("ncd,nd->nc", frame_basis(sub, cfg.frame), rm.displacements)
        coeffs = lifting_forward(comp, sub, cfg.predict, cfg.update)
        st = np.repeat(steps(cfg, sub.levels), np.diff((0, *sub.level_sizes)), axis=0)
        # the dead-zone quantizer (the coder's default before RDO), as when the table was made
        out[f"wavelet-{scheme}-{step:g}"] = quantize(coeffs, st, cfg.deadzone)
        out[f"sizes-{scheme}-{step:g}"] = np.asarray(sub.level_sizes)
    p = get_preset("fast", epochs=epochs)
    params = NeuralParams(p.coarse_vertices, p.subdivisions, "draco", 11, 8, p.field,
                          replace(p.train, num_threads=1))
    enc = encode_neural(rem, params, device="cpu", seed=0, progress=False)
    out["weights-8bit"] = decode_symbols(read_container(enc.data).section(SectionId.WEIGHTS))
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(cache, **out)
    return out


def compare_real(sym: dict[str, np.ndarray]) -> list[dict]:
    from nmc.wavelet import (
        decode_coefficients,
        encode_coefficients,
        encode_coefficients_constriction,
    )

    rows = []
    for key, x in sym.items():
        if key.startswith("weights"):
            new, old = encode_symbols(x, "range"), encode_range_constriction(x)
            assert np.array_equal(decode_symbols(new), x)
            rows.append({"data": key, "n": int(x.size),
                         "huffman": len(encode_symbols(x, "huffman")),
                         "constriction": len(old), "range32": len(new)})
        elif key.startswith("wavelet"):
            sizes = tuple(int(v) for v in sym["sizes" + key[len("wavelet"):]])
            new = encode_coefficients(x, sizes)
            old = encode_coefficients_constriction(x, sizes)
            assert np.array_equal(decode_coefficients(new, sizes, x.shape[1]), x)
            rows.append({"data": key, "n": int(x.size), "constriction": len(old),
                         "range32": len(new)})
    for r in rows:
        r["delta_pct"] = 100.0 * (r["range32"] / r["constriction"] - 1.0)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[60_000, 200_000])
    ap.add_argument("--bits", type=int, nargs="+", default=[8, 6, 5, 4])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    ap.add_argument("--real", type=Path, default=None, help="mesh for the RANGE32 comparison")
    ap.add_argument("--epochs", type=int, default=30, help="training epochs for --real")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/nmc_bm_entropy_symbols.npz"))
    args = ap.parse_args()

    if args.real is not None:
        rows = compare_real(real_symbols(args.real, args.epochs, args.cache))
        print(f"{'data':<26}{'n':>9}{'constriction B':>16}{'range32 B':>11}{'delta %':>9}")
        for r in rows:
            print(f"{r['data']:<26}{r['n']:>9}{r['constriction']:>16}{r['range32']:>11}"
                  f"{r['delta_pct']:>+9.3f}")
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1) + "\n")
        return

    # Compile / load the numba kernels outside the timings.
    decode_symbols(encode_symbols(np.arange(100) % 7, "huffman"))
    rows = []
    for n in args.sizes:
        for b in args.bits:
            x = pruned_laplace_symbols(n, b)
            rows.append(measure(f"laplace-pruned-{b}bit", x, args.repeat))
        rows.append(measure("int8-A", ecosystem_a(n), args.repeat))

    hdr = (
        f"{'data':<20}{'n':>8}{'K':>5}{'H bit':>7}{'bound B':>10} | {'huffman B':>10}{'+%':>7}"
        f"{'tbl':>5}{'enc ms':>8}{'dec ms':>8} | {'range B':>10}{'+%':>7}{'tbl':>5}"
        f"{'enc ms':>8}{'dec ms':>8} | {'auto B':>8}"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        h, g = r["huffman"], r["range"]
        print(
            f"{r['data']:<20}{r['n']:>8}{r['distinct']:>5}{r['H_bits']:>7.3f}"
            f"{r['bound_B']:>10.0f} | "
            f"{h['bytes']:>10}{h['vs_bound_pct']:>7.2f}{h['table_B']:>5}{h['enc_ms']:>8.1f}"
            f"{h['dec_ms']:>8.1f} | {g['bytes']:>10}{g['vs_bound_pct']:>7.2f}{g['table_B']:>5}"
            f"{g['enc_ms']:>8.1f}{g['dec_ms']:>8.1f} | {r['auto']:>8}"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
