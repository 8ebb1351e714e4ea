"""Fuzz test of the full decoder: >= 1,000 mutated real ``.nmc`` files raise only NMCError.

Unlike tests/test_fuzz_container.py, which stops before the network runs, this decodes all the
way with :func:`nmc.decode.decompress` (Draco, subdivision, the field or the inverse wavelet) on
files the encoder really wrote, one per codec. Mutations reuse that file's generator. The child
process runs with its address space limited to its start-up size plus 1 GiB.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

N_CASES = 1050
MAX_CASE_SECONDS = 3.0
CHILD_TIMEOUT = 240


def _base_files() -> list[bytes]:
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
    mesh = Mesh(v, f)
    r = Remesher(mesh)
    p = PRESETS["smoke"]
    train = TrainConfig(epochs=2, batch_size=128, prune_epochs=(1,), schedule_epochs=2)
    files = [
        encode_wavelet(r, WaveletParams(40, 1, wavelet=WaveletConfig(step=1e-3))).data,
        encode_wavelet(r, WaveletParams(40, 2, wavelet=WaveletConfig(step=1e-3, frame="local"),
                                        base_coding="raw")).data,
        encode_neural(r, NeuralParams(40, 1, field=p.field, train=train), progress=False).data,
        encode_draco(mesh, 1500, search_samples=2000).data,
    ]
    return files


def run_cases(n_cases: int, seed: int) -> dict:
    from test_fuzz_container import _mutate

    from nmc.decode import decompress
    from nmc.errors import NMCError

    rng = np.random.default_rng(seed)
    bases = _base_files()
    for b in bases:
        decompress(b)
    failures: list[str] = []
    counts: dict[str, int] = {}
    worst = 0.0
    for i in range(n_cases):
        base = bases[i % len(bases)]
        data = _mutate(rng, base, int(rng.integers(8)))
        t0 = time.perf_counter()
        try:
            decompress(data)
            outcome = "decoded"
        except NMCError as e:
            outcome = type(e).__name__
        except BaseException as e:  # anything else is a bug, MemoryError included
            outcome = "BUG"
            failures.append(f"case {i}: {type(e).__name__}: {e}")
        worst = max(worst, time.perf_counter() - t0)
        counts[outcome] = counts.get(outcome, 0) + 1
    return {"n": n_cases, "failures": failures[:20], "counts": counts, "worst_s": worst}


def _child(n_cases: int, seed: int) -> None:
    import resource

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import torch  # noqa: F401  (start-up imports count toward the baseline)

    import nmc.decode  # noqa: F401

    with open("/proc/self/statm") as f:
        vm = int(f.read().split()[0]) * resource.getpagesize()
    limit = vm + (1 << 30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    out = run_cases(n_cases, seed)
    sys.stdout.write(json.dumps(out) + "\n")


def test_fuzz_full_decoder_raises_only_nmc_errors():
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), str(N_CASES), "1"],
        capture_output=True, text=True, timeout=CHILD_TIMEOUT,
    )
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["n"] >= 1000
    assert res["failures"] == [], res["failures"]
    assert res["worst_s"] < MAX_CASE_SECONDS, res
    assert res["counts"].get("CorruptFileError", 0) > 0, res["counts"]
    assert elapsed < CHILD_TIMEOUT


if __name__ == "__main__":
    _child(int(sys.argv[1]), int(sys.argv[2]))
