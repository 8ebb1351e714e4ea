"""Fuzz of the JavaScript decoder (web/): mutated real files give a clean NmcError or the
reference decoder's mesh.

Base files: the real encoder outputs of benchmarks/bm_fuzz_decoder.py (wavelet with a Draco and
with a raw base mesh, a neural file, a Draco-codec file) and a FULLRES file (format 1.3: a torus
and an open patch, fan frame). Each case mutates one of them with
``_mutate`` of tests/test_fuzz_container.py (kinds 0-7: bit flips, truncation, random bytes,
preamble fields, section framing, payload edits with valid CRCs, huge varints, header bytes with
a valid CRC) or bm_fuzz_decoder's kind 8 (one typed header field set to a wrong or extreme
value), or kind 9 here: bytes of one wavelet level segment (its context headers or rANS data)
edited with the segment's and the section's CRCs recomputed, so the coefficient decoder itself is
reached; for the FULLRES file kind 9 edits its GEOMETRY payload instead (mostly the vertex count
and class models at its start) with the section's CRC recomputed. One node process decodes every
case (``web/bin/nmc-batch.mjs``, a worker stopped after ``--case-ms``). Outcomes per case:

* ``js_error``: the JavaScript decoder raised an NmcError (whatever the reference does);
* ``same_mesh``: it decoded, and :func:`nmc.decode.decompress` decodes the file to the same mesh
  (faces equal; vertices bit-identical, within 1e-6 of the bounding box for neural files);
* (``js_error`` cases that the reference decodes are counted apart: the JavaScript decoder is
  stricter there, e.g. it refuses the constriction streams of formats 1.0/1.1);
* ``BUG``: it raised anything else, ran past the time limit, or decoded a mesh the reference
  does not give (a different mesh, or the reference rejects the file).

Usage::

    .venv/bin/python benchmarks/bm_web_fuzz.py [--cases 1200] [--seed 0] [--case-ms 20000]

Writes benchmarks/results/web_fuzz.json and prints the counts.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))

WORK = ROOT / "benchmarks" / "results" / "web_corpus" / "fuzz"
RESULTS = ROOT / "benchmarks" / "results" / "web_fuzz.json"
N_KINDS = 10
PY_LIMIT_S = 60


class _Timeout(Exception):
    pass


def _alarm(signum, frame):  # noqa: ARG001
    raise _Timeout()


def _segment_edit(rng: np.random.Generator, base: bytes) -> bytes | None:
    """Kind 9: edit one DISPLACEMENTS level segment, with valid segment and section CRCs."""
    import struct
    import zlib

    from nmc.bitstream import SectionId, read_container, write_container
    from nmc.wavelet import level_table

    c = read_container(base)
    disp = c.get(SectionId.DISPLACEMENTS)
    if disp is None:
        return None
    buf = bytearray(disp)
    table = level_table(buf, c.header.subdivisions + 1)
    lev = int(rng.integers(len(table)))
    pos, size, _ = table[lev]
    if size == 0:
        return None
    for _ in range(int(rng.integers(1, 4))):
        j = pos + int(rng.integers(min(size, 24) if rng.random() < 0.5 else size))
        if rng.random() < 0.5:
            buf[j] ^= 1 << int(rng.integers(8))
        else:
            buf[j] = int(rng.integers(256))
    struct.pack_into("<I", buf, 8 * lev + 4, zlib.crc32(bytes(buf[pos:pos + size])) & 0xFFFFFFFF)
    secs = [(s.id, bytes(buf) if s.id == SectionId.DISPLACEMENTS else s.payload)
            for s in c.sections]
    return write_container(c.header, secs)


def _geometry_edit(rng: np.random.Generator, base: bytes) -> bytes | None:
    """Kind 9 of a FULLRES file: edit bytes of GEOMETRY (half the time in its first 16), with a
    valid CRC."""
    from nmc.bitstream import SectionId, read_container, write_container

    c = read_container(base)
    geo = c.get(SectionId.GEOMETRY)
    if not geo:
        return None
    buf = bytearray(geo)
    for _ in range(int(rng.integers(1, 4))):
        j = int(rng.integers(min(len(buf), 16) if rng.random() < 0.5 else len(buf)))
        if rng.random() < 0.5:
            buf[j] ^= 1 << int(rng.integers(8))
        else:
            buf[j] = int(rng.integers(256))
    secs = [(s.id, bytes(buf) if s.id == SectionId.GEOMETRY else s.payload) for s in c.sections]
    return write_container(c.header, secs)


def fullres_base() -> bytes:
    """The FULLRES base file: tests/test_fullres.py's two-component mesh, fan frame, t = 2."""
    from test_fullres import meshes

    from nmc.codecs.fullres import FullresCoder, FullresParams

    coder = FullresCoder(meshes()["two-components"])
    return coder.encode(FullresParams(2.0 ** -11, 2.0, frame="fan"), decode=False).data


def run(n_cases: int, seed: int, case_ms: int) -> dict:
    from bm_fuzz_decoder import _header_edit, base_files
    from test_fuzz_container import _mutate
    from test_web_decoder import js_decode_batch, node_available, relative_error

    from nmc.decode import decompress
    from nmc.errors import NMCError

    why = node_available()
    if why:
        raise SystemExit(f"cannot run: {why}")
    WORK.mkdir(parents=True, exist_ok=True)
    cache = WORK / "bases"
    cache.mkdir(exist_ok=True)
    names = ["wavelet", "wavelet-raw", "neural", "draco", "fullres"]
    if not all((cache / f"{n}.nmc").exists() for n in names[:4]):
        for n, b in base_files().items():
            (cache / f"{n}.nmc").write_bytes(b)
    if not (cache / "fullres.nmc").exists():
        (cache / "fullres.nmc").write_bytes(fullres_base())
    bases = {n: (cache / f"{n}.nmc").read_bytes() for n in names}
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n_cases):
        name = names[i % len(names)]
        kind = int(rng.integers(N_KINDS))
        data = None
        if kind == 8:
            data = _header_edit(rng, bases[name])
        elif kind == 9:
            data = (_geometry_edit if name == "fullres" else _segment_edit)(rng, bases[name])
        if data is None:
            kind = {8: 7, 9: 5}.get(kind, kind)
            data = _mutate(rng, bases[name], kind)
        path = WORK / f"case{i}.nmc"
        path.write_bytes(data)
        cases.append({"case": i, "base": name, "kind": kind, "path": path, "bytes": len(data)})
    t0 = time.perf_counter()
    got = js_decode_batch([{"path": c["path"]} for c in cases], WORK / "js", timeout_ms=case_ms,
                          total_timeout=120 + n_cases * case_ms / 1000)
    js_s = time.perf_counter() - t0
    counts: dict[str, int] = {}
    by_kind: dict[str, dict[str, int]] = {str(k): {} for k in range(N_KINDS)}
    by_base: dict[str, dict[str, int]] = {n: {} for n in names}
    js_errors: dict[str, int] = {}
    bugs = []
    stricter: dict[str, int] = {}
    stricter_examples: list[dict] = []
    signal.signal(signal.SIGALRM, _alarm)
    t1 = time.perf_counter()
    for c, r in zip(cases, got, strict=True):
        data = c["path"].read_bytes()
        detail = None
        if not r["ok"]:
            if r.get("nmc"):
                outcome = "js_error"
                js_errors[r["error"]] = js_errors.get(r["error"], 0) + 1
                signal.alarm(PY_LIMIT_S)
                try:  # stricter than the reference? (allowed, but worth knowing)
                    decompress(data)
                    key = f"{r['error']} ({c['base']})"
                    stricter[key] = stricter.get(key, 0) + 1
                    if sum(e["key"] == key for e in stricter_examples) < 3:
                        stricter_examples.append({"key": key, "case": c["case"], "base": c["base"],
                                                  "kind": c["kind"], "js": r["message"][:300]})
                except (NMCError, _Timeout):
                    pass
                finally:
                    signal.alarm(0)
            else:
                outcome = "BUG"
                detail = f"JS {r['error']}: {r['message']} {r.get('stack', '')}"[:600]
        else:
            signal.alarm(PY_LIMIT_S)
            try:
                ref = decompress(data)
                tol = 1e-6 if c["base"] == "neural" else 0.0
                same = (ref.faces.shape == r["faces"].shape
                        and np.array_equal(ref.faces, r["faces"])
                        and relative_error(r["vertices"], ref.vertices) <= tol)
                if tol == 0.0 and same:
                    same = r["vertices"].tobytes() == np.ascontiguousarray(ref.vertices).tobytes()
                outcome = "same_mesh" if same else "BUG"
                if not same:
                    detail = (f"wrong mesh: JS {r['vertices'].shape}/{r['faces'].shape}, reference "
                              f"{ref.vertices.shape}/{ref.faces.shape}")
            except NMCError as e:
                outcome = "BUG"
                detail = f"JS decodes a file the reference rejects ({type(e).__name__}: {e})"[:600]
            except _Timeout:
                outcome = "BUG"
                detail = "JS decodes a file the reference does not finish in time"
            finally:
                signal.alarm(0)
        counts[outcome] = counts.get(outcome, 0) + 1
        by_kind[str(c["kind"])][outcome] = by_kind[str(c["kind"])].get(outcome, 0) + 1
        by_base[c["base"]][outcome] = by_base[c["base"]].get(outcome, 0) + 1
        if outcome == "BUG":
            bugs.append({"case": c["case"], "base": c["base"], "kind": c["kind"], "detail": detail,
                         "data_hex": data.hex() if len(data) < 4096 else data[:256].hex()})
    py_s = time.perf_counter() - t1
    ms = np.array([r.get("ms", 0.0) for r in got])
    return {
        "cases": n_cases, "seed": seed, "case_ms_limit": case_ms,
        "base_bytes": {k: len(v) for k, v in bases.items()},
        "counts": dict(sorted(counts.items())), "bugs": counts.get("BUG", 0),
        "js_errors": dict(sorted(js_errors.items())), "by_kind": by_kind, "by_base": by_base,
        "js_error_reference_decodes": dict(sorted(stricter.items())),
        "js_error_reference_decodes_examples": stricter_examples,
        "js_case_ms": {"mean": float(ms.mean()), "p99": float(np.quantile(ms, 0.99)),
                       "max": float(ms.max())},
        "js_seconds": js_s, "python_seconds": py_s, "failures": bugs[:50],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--case-ms", type=int, default=20_000)
    args = ap.parse_args(argv)
    res = run(args.cases, args.seed, args.case_ms)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items()
                      if k not in ("failures", "by_kind", "js_error_reference_decodes_examples")},
                     indent=1))
    for b in res["failures"][:10]:
        print(f"  BUG case {b['case']} ({b['base']}, kind {b['kind']}): {b['detail'][:300]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
