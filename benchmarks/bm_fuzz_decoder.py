"""Fuzz of the full decoder (docs/format.md, paper §3.5): mutated real files raise only NMCError.

Base files are real encoder outputs of a small bumpy sphere: two wavelet files (Draco and raw
base mesh), a neural file (``smoke`` network, two epochs) and a Draco-codec file. Each case
mutates one of them with ``_mutate`` from tests/test_fuzz_container.py (kinds 0-7: bit flips,
truncation, random bytes, preamble fields, section framing, payload edits with valid CRCs, huge
varints, header-block bytes with a valid CRC) or with kind 8 here: one typed header field
(codec, subdivisions, network shape, activation, base-mesh coding and bits, frame, an ``extra``
entry) set to a legal-to-write but wrong or extreme value, CRCs valid. Then
:func:`nmc.decode.decompress` runs. Outcomes: ``decoded`` (no error), the NMCError subclass name,
or ``BUG`` (any other exception, MemoryError included; also a case over the per-case time
limit). The address space is limited to the start-up size plus 1 GiB, as in the tests.

Usage::

    .venv/bin/python benchmarks/bm_fuzz_decoder.py [--cases 10000] [--seed 0]

Writes benchmarks/results/fuzz_decoder.json and prints the counts.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

RESULTS = ROOT / "benchmarks" / "results" / "fuzz_decoder.json"
N_KINDS = 9
CASE_LIMIT_S = 20


def base_files() -> dict[str, bytes]:
    """Real encoder outputs, by name."""
    from conftest import icosphere

    from nmc.codecs.draco import encode_draco
    from nmc.codecs.neural import NeuralParams, encode_neural
    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.field import PRESETS, TrainConfig
    from nmc.mesh.core import Mesh
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    v, f = icosphere(2)
    v = v * (1 + 0.1 * np.sin(4 * v[:, :1]))
    mesh = Mesh(v * 3.0 + [1.0, 2.0, -1.0], f)
    r = Remesher(mesh)
    smoke = PRESETS["smoke"]
    train = TrainConfig(epochs=2, batch_size=128, prune_epochs=(1,), schedule_epochs=2)
    return {
        "wavelet": encode_wavelet(r, WaveletParams(40, 2, wavelet=WaveletConfig(step=1e-3))).data,
        "wavelet-raw": encode_wavelet(r, WaveletParams(
            40, 1, base_coding="raw", wavelet=WaveletConfig(step=1e-3, frame="local"))).data,
        "neural": encode_neural(r, NeuralParams(40, 1, field=smoke.field, train=train),
                                progress=False, seed=0).data,
        "draco": encode_draco(mesh, 1500, search_samples=2000).data,
    }


def _header_edit(rng: np.random.Generator, base: bytes) -> bytes | None:
    """One typed header field set to a wrong or extreme value (None if it cannot be written)."""
    from nmc.bitstream import (
        ActivationId,
        BaseMeshCoding,
        CodecKind,
        read_container,
        write_container,
    )
    from nmc.errors import ConfigError

    c = read_container(base)
    h = c.header
    field = ["codec", "subdivisions", "pe_frequencies", "layers", "width", "ring_layers",
             "activation", "weight_bits", "base_mesh_coding", "base_mesh_bits", "scale",
             "center", "extra"][int(rng.integers(13))]
    pick = lambda vals: vals[int(rng.integers(len(vals)))]  # noqa: E731
    if field == "codec":
        new = {"codec": pick(list(CodecKind))}
    elif field == "activation":
        new = {"activation": pick(list(ActivationId))}
    elif field == "base_mesh_coding":
        new = {"base_mesh_coding": pick(list(BaseMeshCoding))}
    elif field in ("subdivisions", "pe_frequencies", "weight_bits", "base_mesh_bits"):
        new = {field: pick([0, 1, 2, 3, 5, 6, 7, 8, 9, 31, 255])}
    elif field in ("layers", "width", "ring_layers"):
        new = {field: pick([0, 1, 2, 3, 64, 257, 4097, 65535])}
    elif field == "scale":
        new = {"scale": pick([1e-300, 1e-12, 1e12, 1e300, float(rng.random())])}
    elif field == "center":
        new = {"center": tuple(pick([0.0, -1e300, 1e300, 1e-300]) for _ in range(3))}
    else:
        extra = dict(h.extra)
        keys = sorted(extra)
        op = int(rng.integers(4))
        if op == 0 and keys:
            del extra[pick(keys)]
        elif op == 1 and keys:
            extra[pick(keys)] = pick([float("nan"), float("inf"), 1e308, -1e308, 0.0, -1.0,
                                      "text", b"\x00", 1 << 62, -(1 << 62), 0, 7])
        elif op == 2:
            extra["seams"] = pick([0, 1, 2, -1])
        else:
            extra[pick(["f.s", "w.step", "zz", "w.frame"])] = pick([0, 1e-300, 3, 99])
        new = {"extra": extra}
    try:
        h2 = replace(h, **new)
    except ConfigError:
        return None
    return write_container(h2, [(s.id, s.payload) for s in c.sections])


class CaseTimeout(Exception):
    """A single decode ran past CASE_LIMIT_S."""


def _alarm(signum, frame):  # noqa: ARG001 - signal handler signature
    raise CaseTimeout()


def run(n_cases: int, seed: int) -> dict:
    from test_fuzz_container import _mutate

    from nmc.decode import decompress
    from nmc.errors import NMCError

    t_build = time.perf_counter()
    bases = base_files()
    build_s = time.perf_counter() - t_build
    for b in bases.values():
        decompress(b)  # originals decode; numba kernels compiled before timing

    with open("/proc/self/statm") as fh:
        vm = int(fh.read().split()[0]) * resource.getpagesize()
    limit = vm + (1 << 30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    signal.signal(signal.SIGALRM, _alarm)

    rng = np.random.default_rng(seed)
    names = list(bases)
    counts: dict[str, int] = {}
    by_codec: dict[str, dict[str, int]] = {n: {} for n in names}
    by_kind: dict[str, dict[str, int]] = {str(k): {} for k in range(N_KINDS)}
    failures: list[dict] = []
    times = np.zeros(n_cases)
    t0 = time.perf_counter()
    for i in range(n_cases):
        name = names[i % len(names)]
        base = bases[name]
        kind = int(rng.integers(N_KINDS))
        data = _header_edit(rng, base) if kind == 8 else None
        if data is None:
            kind = 7 if kind == 8 else kind
            data = _mutate(rng, base, kind)
        ts = time.perf_counter()
        signal.alarm(CASE_LIMIT_S)
        try:
            decompress(data)
            outcome = "decoded"
        except NMCError as e:
            outcome = type(e).__name__
        except BaseException as e:  # noqa: BLE001 - anything else is a decoder bug
            outcome = "BUG"
            failures.append({"case": i, "base": name, "kind": kind,
                             "error": f"{type(e).__name__}: {e}"[:400],
                             "data_hex": data.hex() if len(data) < 8192 else data[:256].hex()})
        finally:
            signal.alarm(0)
        times[i] = time.perf_counter() - ts
        counts[outcome] = counts.get(outcome, 0) + 1
        by_codec[name][outcome] = by_codec[name].get(outcome, 0) + 1
        by_kind[str(kind)][outcome] = by_kind[str(kind)].get(outcome, 0) + 1
    total = time.perf_counter() - t0
    return {
        "cases": n_cases,
        "seed": seed,
        "base_bytes": {k: len(v) for k, v in bases.items()},
        "build_seconds": build_s,
        "fuzz_seconds": total,
        "case_seconds": {"mean": float(times.mean()), "p99": float(np.quantile(times, 0.99)),
                         "max": float(times.max())},
        "counts": dict(sorted(counts.items())),
        "by_codec": by_codec,
        "by_kind": by_kind,
        "bugs": counts.get("BUG", 0),
        "failures": failures[:50],
        "vm_baseline_bytes": vm,
        "load_avg": os.getloadavg(),
        "torch_threads": _torch_threads(),
    }


def _torch_threads() -> int:
    import torch

    return int(torch.get_num_threads())


def _table(res: dict) -> str:
    outcomes = sorted({o for d in res["by_codec"].values() for o in d})
    names = list(res["by_codec"])
    w = max(len(o) for o in outcomes + ["outcome"])
    lines = [f"{'outcome':<{w}}  " + "  ".join(f"{n:>11}" for n in names) + f"  {'total':>7}"]
    for o in outcomes:
        row = [res["by_codec"][n].get(o, 0) for n in names]
        lines.append(f"{o:<{w}}  " + "  ".join(f"{x:>11}" for x in row) + f"  {sum(row):>7}")
    lines.append("")
    lines.append("kind  " + "  ".join(f"{o[:10]:>10}" for o in outcomes))
    for k, d in res["by_kind"].items():
        lines.append(f"{k:>4}  " + "  ".join(f"{d.get(o, 0):>10}" for o in outcomes))
    cs = res["case_seconds"]
    lines.append("")
    lines.append(f"{res['cases']} cases in {res['fuzz_seconds']:.1f} s (mean {cs['mean'] * 1e3:.1f}"
                 f" ms, p99 {cs['p99'] * 1e3:.1f} ms, max {cs['max']:.2f} s); "
                 f"non-NMCError outcomes: {res['bugs']}; load {res['load_avg'][0]:.1f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    res = run(args.cases, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(_table(res))
    for f in res["failures"][:10]:
        print(f"BUG case {f['case']} ({f['base']}, kind {f['kind']}): {f['error']}")
    print(f"wrote {args.out}")
    return 1 if res["bugs"] else 0


if __name__ == "__main__":
    sys.exit(main())
