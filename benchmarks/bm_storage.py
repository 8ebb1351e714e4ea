"""Storage of the displacement field: the paper's storage table, for the four paper presets.

For each preset (paper §4: V_coarse, s, l, k) on armadillo: SSP remesh, Draco base mesh, a short
training with the progressive pruning schedule scaled to ``--epochs`` (sizes depend on the count
and spread of the weights, which a short run already fixes; the error numbers do not come from
this script), then the MLP's bytes:

* float32, unpruned (the parameter count x 4)
* 8-bit quantized, no entropy coding (1 byte per parameter)
* 8-bit, entropy coded, unpruned (the model before its pruning steps)
* 8-bit, pruned to density 0.5, Huffman / range coder / the empirical entropy of the symbols
* pruned float32 stored sparsely (non-zeros x 4 bytes + a 1-bit mask), for reference

and the base mesh raw (the paper's float32 layout) against Draco at 11 bits. Also the effect of
the paper's dynamic 8-bit activation quantization at decode on d_pm (200k samples).

Usage: python benchmarks/bm_storage.py [--epochs 3] [--presets paper-85KB,...]
Writes benchmarks/results/storage.json (schema of ``benchmarks/results_schema.py``, benchmark
``storage``: one run per preset, the sizes above in its ``config``) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MESH = REPO.parent / "shared" / "meshes" / "armadillo.obj"
OUT = REPO / "benchmarks" / "results" / "storage.json"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--presets", default="paper-85KB,paper-130KB,paper-187KB,paper-260KB")
    ap.add_argument("--samples", type=int, default=200_000)
    args = ap.parse_args()

    from nmc.basemesh import encode_raw
    from nmc.codecs.neural import NeuralParams, encode_neural, quantize_model
    from nmc.coding.entropy import empirical_entropy_bits, encode_symbols
    from nmc.coding.quantize import tensor_symbols
    from nmc.decode import decompress
    from nmc.field import get_preset
    from nmc.mesh.io import load_mesh
    from nmc.metrics import ReferenceEvaluator
    from nmc.remesh import Remesher

    mesh = load_mesh(MESH)
    rem = Remesher(mesh, progress=True)
    ev = ReferenceEvaluator(mesh, samples=args.samples)
    rows = []
    for name in args.presets.split(","):
        p = get_preset(name)
        # pruning steps scale along; one thread (fastest on this shared 2-core machine)
        train = replace(p.train, epochs=args.epochs, num_threads=1)
        t0 = time.perf_counter()
        enc = encode_neural(rem, NeuralParams(p.coarse_vertices, p.subdivisions, field=p.field,
                                              train=train), progress=True)
        fit_s = time.perf_counter() - t0
        model = enc.fitted.model
        n_params = sum(int(x.numel()) for x in model.parameters())
        tensors = quantize_model(model, 8)
        sym = tensor_symbols(tensors)
        pruned_nonzero = int(sum(int((x != 0).sum()) for _, x in model.named_parameters()))
        huff = len(encode_symbols(sym, "huffman"))
        rng = len(encode_symbols(sym, "range"))
        ent = empirical_entropy_bits(sym) / 8
        # The unpruned reference: the same architecture's weights with the pruned ones restored
        # is not available after training, so the unpruned size is measured on a model trained
        # with pruning disabled for the same epochs.
        enc_dense = encode_neural(rem, NeuralParams(p.coarse_vertices, p.subdivisions,
                                                    field=p.field,
                                                    train=replace(train, prune_density=1.0)),
                                  progress=True)
        sym_dense = tensor_symbols(quantize_model(enc_dense.fitted.model, 8))
        rm = rem.remesh(p.coarse_vertices, p.subdivisions)
        raw_base = len(encode_raw(rm.coded.vertices, rm.coded.faces))
        d_float = ev.evaluate(decompress(enc.data)).d_pm * 1e4
        d_act8 = ev.evaluate(decompress(enc.data, activation_bits=8)).d_pm * 1e4
        row = {
            "preset": name, "V": p.coarse_vertices, "s": p.subdivisions,
            "l": p.field.hidden_layers, "k": p.field.width, "parameters": n_params,
            "float32_bytes": 4 * n_params,
            "q8_raw_bytes": n_params,
            "q8_entropy_unpruned_bytes": len(encode_symbols(sym_dense, "auto")),
            "q8_pruned_huffman_bytes": huff,
            "q8_pruned_range_bytes": rng,
            "q8_pruned_entropy_bytes": ent,
            "pruned_float32_sparse_bytes": 4 * pruned_nonzero + n_params // 8,
            "density": enc.params["density"],
            "base_raw_bytes": raw_base,
            "base_draco11_bytes": len(rm.coded.data),
            "file_bytes": enc.n_bytes,
            "d_pm_x1e4_float_act": d_float,
            "d_pm_x1e4_act8": d_act8,
            "epochs": args.epochs,
            "train_seconds": fit_s,
        }
        rows.append(row)
        print(json.dumps(row))
    ResultsFile.from_dict({"mesh": "armadillo", "rows": rows}, OUT.name).save(OUT)
    keys = ["preset", "parameters", "float32_bytes", "q8_raw_bytes", "q8_entropy_unpruned_bytes",
            "q8_pruned_huffman_bytes", "q8_pruned_range_bytes", "q8_pruned_entropy_bytes",
            "base_raw_bytes", "base_draco11_bytes", "d_pm_x1e4_float_act", "d_pm_x1e4_act8"]
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.1f}" if isinstance(r[k], float) else str(r[k])
                                for k in keys) + " |")


if __name__ == "__main__":
    main()
