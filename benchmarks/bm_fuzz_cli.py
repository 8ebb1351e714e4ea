"""Fuzz of the command line: corrupted ``.nmc`` files through ``nmc decompress`` and ``nmc info``.

Base files are the small real encoder outputs of bm_fuzz_decoder.py (two wavelet files, a neural
file, a Draco-codec file). Each case corrupts one of them with a fixed seed: bit flips, a
truncation, an insertion or a deletion of random bytes (kinds 0-3), or one of the container-aware
mutations of tests/test_fuzz_container.py that keep the CRCs valid so the inner parsers are
reached (kinds 4-6 = its kinds 5-7). The file is written to a temporary folder and both commands
run in-process through :func:`nmc.cli.main` with argv, stdout and stderr captured, SystemExit
caught. Outcomes per command:

* ``ok`` — exit status 0 (the corruption did not matter, or hit nothing decoded);
* ``error`` — exit status 2 and one ``nmc: error: <the file's path>: ...`` line, nothing else;
* ``error (decoder exception)`` — the same clean line, but for an exception of the decoder that
  is not an NMCError (the CLI names it; the decoder should raise an NMCError instead);
* ``BUG`` — anything else: a traceback, an internal error (exit 1), a message not naming the
  file, more than one line, a case over the time limit or out of memory.

The address space is limited to the start-up size plus 1 GiB, as in the decoder fuzz.

Usage::

    .venv/bin/python benchmarks/bm_fuzz_cli.py [--cases 10000] [--seed 0] [--out FILE]

Writes benchmarks/results/fuzz_cli.json and prints the counts; exit status 1 if any BUG.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import resource
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))

RESULTS = ROOT / "benchmarks" / "results" / "fuzz_cli.json"
N_KINDS = 7
CASE_LIMIT_S = 30
COMMANDS = ("info", "decompress")


class CaseTimeout(BaseException):
    """A case ran past :data:`CASE_LIMIT_S` (a BaseException, so the CLI does not catch it)."""


def _alarm(signum, frame):  # noqa: ARG001 - signal handler signature
    raise CaseTimeout()


def corrupt(rng: np.random.Generator, base: bytes, kind: int) -> bytes:
    """One corrupted copy of ``base``; kinds 0-3 here, 4-6 the CRC-keeping container edits."""
    buf = bytearray(base)
    if kind == 0:  # bit flips
        for _ in range(int(rng.integers(1, 6))):
            j = int(rng.integers(len(buf)))
            buf[j] ^= 1 << int(rng.integers(8))
        return bytes(buf)
    if kind == 1:  # truncation
        return bytes(buf[: int(rng.integers(len(buf)))])
    if kind == 2:  # insertion of 1-64 random bytes
        j = int(rng.integers(len(buf) + 1))
        return bytes(buf[:j]) + rng.integers(0, 256, int(rng.integers(1, 65)),
                                             dtype=np.uint8).tobytes() + bytes(buf[j:])
    if kind == 3:  # deletion of 1-64 bytes
        j = int(rng.integers(len(buf)))
        return bytes(buf[:j] + buf[j + int(rng.integers(1, 65)):])
    from test_fuzz_container import _mutate

    return _mutate(rng, base, kind + 1)


def run_command(argv: list[str]) -> tuple[int, str, str]:
    """``nmc ARGV`` in-process: (exit status, stdout, stderr)."""
    from nmc.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
    return int(code), out.getvalue(), err.getvalue()


def classify(code: int, err: str, path: str) -> str:
    """The outcome name of one command on one file (see the module docstring)."""
    if code == 0:
        return "ok"
    lines = err.splitlines()
    clean = (code == 2 and len(lines) == 1 and "Traceback" not in err
             and lines[0].startswith(f"nmc: error: {path}: "))
    if not clean:
        return "BUG"
    return ("error (decoder exception)" if "cannot be decoded, the file is corrupt (" in err
            else "error")


def run(n_cases: int, seed: int, limit_memory: bool = True) -> dict:
    """Fuzz ``n_cases`` corrupted files through every command of :data:`COMMANDS`."""
    from bm_fuzz_decoder import base_files

    t_build = time.perf_counter()
    bases = base_files()
    build_s = time.perf_counter() - t_build
    names = list(bases)
    rng = np.random.default_rng(seed)
    counts = {c: {} for c in COMMANDS}
    by_kind = {str(k): {} for k in range(N_KINDS)}
    failures: list[dict] = []
    times = np.zeros(n_cases)
    with tempfile.TemporaryDirectory(prefix="nmc-fuzz-cli-") as d:
        folder = Path(d)
        for name, b in bases.items():  # the originals pass, and the kernels are compiled
            p = folder / f"{name}.nmc"
            p.write_bytes(b)
            for cmd in COMMANDS:
                argv = [cmd, str(p)] + (["-o", str(folder / "x.ply"), "--force"]
                                        if cmd == "decompress" else [])
                code, _, err = run_command(argv)
                if code != 0:
                    raise RuntimeError(f"the valid {name} file fails nmc {cmd}: {err}")
        if limit_memory:
            with open("/proc/self/statm") as fh:
                vm = int(fh.read().split()[0]) * resource.getpagesize()
            resource.setrlimit(resource.RLIMIT_AS, (vm + (1 << 30), vm + (1 << 30)))
        signal.signal(signal.SIGALRM, _alarm)
        t0 = time.perf_counter()
        for i in range(n_cases):
            name = names[i % len(names)]
            kind = int(rng.integers(N_KINDS))
            data = corrupt(rng, bases[name], kind)
            path = folder / f"case{i}.nmc"
            path.write_bytes(data)
            ts = time.perf_counter()
            for cmd in COMMANDS:
                argv = [cmd, str(path)] + (["-o", str(folder / "out.ply"), "--force"]
                                           if cmd == "decompress" else [])
                signal.alarm(CASE_LIMIT_S)
                try:
                    code, _, err = run_command(argv)
                    outcome = classify(code, err, str(path))
                except BaseException as e:  # noqa: BLE001 - timeout, or what escaped main
                    code, err, outcome = -1, f"{type(e).__name__}: {e}", "BUG"
                finally:
                    signal.alarm(0)
                counts[cmd][outcome] = counts[cmd].get(outcome, 0) + 1
                by_kind[str(kind)][outcome] = by_kind[str(kind)].get(outcome, 0) + 1
                if outcome != "ok" and outcome != "error":
                    failures.append({"case": i, "command": cmd, "base": name, "kind": kind,
                                     "outcome": outcome, "exit": code, "stderr": err[-600:]})
            times[i] = time.perf_counter() - ts
            path.unlink()
        total = time.perf_counter() - t0
    bugs = sum(c.get("BUG", 0) for c in counts.values())
    return {
        "cases": n_cases,
        "seed": seed,
        "commands": list(COMMANDS),
        "base_bytes": {k: len(v) for k, v in bases.items()},
        "build_seconds": build_s,
        "fuzz_seconds": total,
        "case_seconds": {"mean": float(times.mean()), "max": float(times.max())},
        "counts": counts,
        "by_kind": by_kind,
        "bugs": bugs,
        "failures": failures[:50],
    }


def table(res: dict) -> str:
    """Counts per command and per corruption kind."""
    outcomes = sorted({o for d in res["counts"].values() for o in d})
    w = max(len(o) for o in outcomes + ["outcome"])
    lines = [f"{'outcome':<{w}}  " + "  ".join(f"{c:>10}" for c in res["commands"])]
    for o in outcomes:
        lines.append(f"{o:<{w}}  " + "  ".join(f"{res['counts'][c].get(o, 0):>10}"
                                                for c in res["commands"]))
    lines.append("")
    lines.append(f"{'kind':<{w}}  " + "  ".join(f"{o[:12]:>12}" for o in outcomes))
    for k, d in res["by_kind"].items():
        lines.append(f"{k:<{w}}  " + "  ".join(f"{d.get(o, 0):>12}" for o in outcomes))
    cs = res["case_seconds"]
    lines.append("")
    lines.append(f"{res['cases']} files x {len(res['commands'])} commands in "
                 f"{res['fuzz_seconds']:.1f} s (mean {cs['mean'] * 1e3:.1f} ms per file, max "
                 f"{cs['max']:.2f} s); BUG outcomes: {res['bugs']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    res = run(args.cases, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(table(res))
    for f in res["failures"][:10]:
        print(f"{f['outcome']}: case {f['case']} nmc {f['command']} ({f['base']}, kind "
              f"{f['kind']}), exit {f['exit']}: {f['stderr'].strip()[-300:]}")
    print(f"wrote {args.out}")
    return 1 if res["bugs"] else 0


if __name__ == "__main__":
    sys.exit(main())
