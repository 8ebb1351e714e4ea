"""Fuzz test of the whole decode path: >= 1,000 mutated ``.nmc`` files raise only NMCError.

The cases run in a child process whose address space is limited (RLIMIT_AS) to what it uses
after start-up plus 1 GiB, so an allocation driven by a corrupt length field shows up as a
MemoryError, i.e. a failure. Every case is timed; the child as a whole has a wall-clock limit.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

N_CASES = 1200
MAX_CASE_SECONDS = 2.0
CHILD_TIMEOUT = 120


def _base_files() -> list[bytes]:
    from nmc.bitstream import (
        ActivationId,
        BaseMeshCoding,
        Header,
        SectionId,
        metadata_to_bytes,
        pack_raw_mesh,
        write_container,
    )
    from nmc.coding.quantize import encode_tensors, quantize_tensor

    rng = np.random.default_rng(1)
    files = []
    for method, coding in (("huffman", BaseMeshCoding.RAW_F32), ("range", BaseMeshCoding.RAW_F64)):
        tensors = []
        for shape, bits in (((24, 30), 8), ((24,), 8), ((3, 24), 6)):
            w = rng.laplace(0, 0.05, shape)
            w[np.abs(w) < np.quantile(np.abs(w), 0.5)] = 0
            tensors.append(quantize_tensor(w, bits))
        params, weights = encode_tensors(tensors, method=method)
        verts = rng.normal(size=(12, 3))
        faces = rng.integers(0, 12, size=(20, 3))
        header = Header(
            subdivisions=2, pe_frequencies=6, layers=2, width=24, ring_layers=1,
            activation=ActivationId.RELU, weight_bits=8, center=(0.1, 0.2, 0.3), scale=1.5,
            base_mesh_coding=coding, extra={"seed": 3, "name": "fuzz"},
        )
        files.append(
            write_container(
                header,
                [
                    (SectionId.BASE_MESH, pack_raw_mesh(verts, faces, coding)),
                    (SectionId.QUANT_PARAMS, params),
                    (SectionId.WEIGHTS, weights),
                    (SectionId.METADATA, metadata_to_bytes({"seed": 3, "cfg": {"a": [1, 2]}})),
                ],
            )
        )
    return files


def _full_decode(data: bytes) -> None:
    """Everything a decoder does with the bytes before running the network."""
    from nmc.bitstream import (
        BaseMeshCoding,
        SectionId,
        metadata_from_bytes,
        read_container,
        read_header,
        unpack_raw_mesh,
    )
    from nmc.coding.quantize import decode_tensors, dequantize

    read_header(data)
    c = read_container(data)
    for t in decode_tensors(c.section(SectionId.QUANT_PARAMS), c.section(SectionId.WEIGHTS)):
        dequantize(t)
    if c.header.base_mesh_coding in (BaseMeshCoding.RAW_F32, BaseMeshCoding.RAW_F64):
        unpack_raw_mesh(c.section(SectionId.BASE_MESH), c.header.base_mesh_coding)
    meta = c.get(SectionId.METADATA)
    if meta is not None:
        metadata_from_bytes(meta)


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b, v = v & 0x7F, v >> 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


def _mutate(rng: np.random.Generator, base: bytes, kind: int) -> bytes:
    """One mutated file. Kinds 0-4 break the container itself, 5-7 keep the CRCs valid so the
    inner parsers (entropy stream, tensor parameters, raw mesh, JSON, header fields) are reached."""
    from nmc.bitstream import read_container, read_header, write_container
    from nmc.bitstream.container import PREAMBLE_SIZE

    buf = bytearray(base)
    if kind == 0:  # bit flips anywhere
        for _ in range(int(rng.integers(1, 5))):
            j = int(rng.integers(len(buf)))
            buf[j] ^= 1 << int(rng.integers(8))
        return bytes(buf)
    if kind == 1:  # truncation
        return bytes(buf[: int(rng.integers(len(buf)))])
    if kind == 2:  # random bytes, half of them behind a valid magic and version
        junk = rng.integers(0, 256, int(rng.integers(0, 400)), dtype=np.uint8).tobytes()
        return (b"NMC\x00\x01\x00" + junk) if rng.random() < 0.5 else junk
    if kind == 3:  # preamble fields set to random or extreme values
        field = [(4, 1), (5, 1), (6, 2), (8, 4), (12, 2), (14, 4)][int(rng.integers(6))]
        off, size = field
        val = int(rng.choice([0, 1, (1 << (8 * size)) - 1, int(rng.integers(1 << (8 * size)))]))
        buf[off : off + size] = val.to_bytes(size, "little")
        return bytes(buf)
    if kind == 4:  # section framing: id or length set to random or huge values
        info = read_header(base)
        s = info.sections[int(rng.integers(len(info.sections)))]
        off = s.offset - 10
        if rng.random() < 0.5:
            size = int(rng.choice([0xFFFFFFFF, 1 << 31, int(rng.integers(1 << 32))]))
            buf[off + 2 : off + 6] = size.to_bytes(4, "little")
        else:
            buf[off : off + 2] = int(rng.integers(1 << 16)).to_bytes(2, "little")
        return bytes(buf)
    c = read_container(base)
    secs = [(s.id, bytearray(s.payload)) for s in c.sections]
    if kind == 7:  # header block bytes edited, header CRC recomputed
        import struct
        import zlib

        hsize = c.info.header_size
        for _ in range(int(rng.integers(1, 4))):
            j = PREAMBLE_SIZE + int(rng.integers(hsize))
            buf[j] = int(rng.integers(256))
        block = bytes(buf[PREAMBLE_SIZE : PREAMBLE_SIZE + hsize])
        crc = zlib.crc32(block, zlib.crc32(bytes(buf[:14])))
        struct.pack_into("<I", buf, 14, crc)
        return bytes(buf)
    i = int(rng.integers(len(secs)))
    p = secs[i][1]
    if kind == 5 and len(p):  # payload bit flips / byte edits / truncation with valid CRCs
        op = int(rng.integers(3))
        if op == 0:
            for _ in range(int(rng.integers(1, 4))):
                j = int(rng.integers(len(p)))
                p[j] ^= 1 << int(rng.integers(8))
        elif op == 1:
            j = int(rng.integers(len(p)))
            p[j : j + 3] = rng.integers(0, 256, 3, dtype=np.uint8).tobytes()
        else:
            del p[int(rng.integers(len(p))) :]
    else:  # kind 6: a varint inside a payload replaced by a huge one (counts, lengths, dims)
        # Offsets 0 and 1 are the leading counts (tensor count, vertex count, symbol count).
        j = int(rng.choice([0, 1, int(rng.integers(min(len(p), 12) or 1))]))
        big = int(rng.choice([1 << 24, 1 << 31, (1 << 63) - 1, int(rng.integers(1 << 40))]))
        p[j : j + 1] = _varint(big)
    return write_container(c.header, [(sid, bytes(pl)) for sid, pl in secs])


def run_cases(n_cases: int, seed: int) -> dict:
    from nmc.errors import NMCError

    rng = np.random.default_rng(seed)
    bases = _base_files()
    for b in bases:
        _full_decode(b)  # the originals decode, and numba kernels are compiled before timing
    failures: list[str] = []
    counts: dict[str, int] = {}
    decoded_by_kind: dict[int, int] = {}
    worst = 0.0
    for i in range(n_cases):
        kind = i % 8
        data = _mutate(rng, bases[i % len(bases)], kind)
        t0 = time.perf_counter()
        try:
            _full_decode(data)
            outcome = "decoded"
        except NMCError as e:
            outcome = type(e).__name__
        except BaseException as e:  # anything else is a bug, MemoryError included
            outcome = "BUG"
            failures.append(f"case {i} kind {kind}: {type(e).__name__}: {e} | {data[:64].hex()}")
        worst = max(worst, time.perf_counter() - t0)
        counts[outcome] = counts.get(outcome, 0) + 1
        if outcome == "decoded":
            decoded_by_kind[kind] = decoded_by_kind.get(kind, 0) + 1
    return {"n": n_cases, "failures": failures[:20], "counts": counts, "worst_s": worst,
            "decoded_by_kind": decoded_by_kind}


def _child(n_cases: int, seed: int) -> None:
    import resource

    import nmc.bitstream  # noqa: F401  (start-up imports count toward the baseline)
    import nmc.coding  # noqa: F401

    with open("/proc/self/statm") as f:
        vm = int(f.read().split()[0]) * resource.getpagesize()
    limit = vm + (1 << 30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    out = run_cases(n_cases, seed)
    out["vm_baseline"] = vm
    sys.stdout.write(json.dumps(out) + "\n")


def test_fuzz_decoder_raises_only_nmc_errors():
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), str(N_CASES), "0"],
        capture_output=True, text=True, timeout=CHILD_TIMEOUT,
    )
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["n"] >= 1000
    assert res["failures"] == [], res["failures"]
    assert res["worst_s"] < MAX_CASE_SECONDS, res
    # Every error class is reached; most mutations are detected rather than silently decoded.
    for name in ("ChecksumError", "TruncatedFileError", "CorruptFileError", "NotAnNMCFileError",
                 "UnsupportedVersionError"):
        assert res["counts"].get(name, 0) > 0, res["counts"]
    # Damage to the container itself (bit flips, truncation, junk, framing) is always detected;
    # only CRC-consistent edits of values that stay legal (a header float, a mesh coordinate,
    # a newer minor version) may decode.
    assert set(res["decoded_by_kind"]) <= {"3", "5", "6", "7"}, res["decoded_by_kind"]
    assert res["counts"].get("decoded", 0) < 0.15 * res["n"], res["counts"]
    assert elapsed < 30, f"fuzz run took {elapsed:.1f} s"


if __name__ == "__main__":
    _child(int(sys.argv[1]), int(sys.argv[2]))
