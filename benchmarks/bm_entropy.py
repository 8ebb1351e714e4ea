"""Entropy-coder sizes and speed on synthetic pruned-Laplace weights (nmc.coding.entropy).

Weights: Laplace(0, 0.05) floats, the 50 % smallest magnitudes set to exactly 0 (magnitude
pruning), quantized per tensor with nmc.coding.quantize at 8, 6, 5 and 4 bits; the coded symbols
are the centred integers q - zero_point. Row "int8-A" is the integer test array of
docs/ecosystem.md §6 (round(Laplace(18)) clipped to +-127, 50 % of positions zeroed), for
comparison with the numbers measured there.

Sizes are complete entropy streams (coder id, count, alphabet, table/model, data); "bound" is the
order-0 empirical entropy N*H/8. Times are the best of --repeat runs.

Usage: .venv/bin/python benchmarks/bm_entropy.py [--sizes 60000 200000] [--repeat 3] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from nmc.coding.entropy import decode_symbols, empirical_entropy_bits, encode_symbols, stream_info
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[60_000, 200_000])
    ap.add_argument("--bits", type=int, nargs="+", default=[8, 6, 5, 4])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    args = ap.parse_args()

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
