"""Corrupted ``.nmc`` files through ``nmc info`` and ``nmc decompress``: one clean line each.

The loop is benchmarks/bm_fuzz_cli.py (10,000 files there); here 200 files, in a child process
whose address space is limited, as the decoder fuzz does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import REPO

BENCH = REPO / "benchmarks" / "bm_fuzz_cli.py"


def test_corrupted_files_give_clean_one_line_errors(tmp_path):
    out = tmp_path / "fuzz.json"
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), OMP_NUM_THREADS="1",
               NUMBA_NUM_THREADS="1")
    p = subprocess.run([sys.executable, str(BENCH), "--cases", "200", "--seed", "1",
                        "--out", str(out)], capture_output=True, text=True, env=env,
                       timeout=1200)
    assert p.returncode in (0, 1), p.stderr[-3000:]
    res = json.loads(out.read_text())
    assert res["bugs"] == 0, res["failures"][:5]
    for cmd in ("info", "decompress"):
        counts = res["counts"][cmd]
        assert sum(counts.values()) == 200
        assert counts.get("error", 0) + counts.get("error (decoder exception)", 0) >= 100, counts
    assert p.returncode == 0


def test_classify_rejects_unclean_output():
    sys.path.insert(0, str(REPO / "benchmarks"))
    from bm_fuzz_cli import classify

    path = "/tmp/x.nmc"
    assert classify(2, f"nmc: error: {path}: not an .nmc file\n", path) == "error"
    assert classify(0, "", path) == "ok"
    assert classify(2, "nmc: error: not an .nmc file\n", path) == "BUG"  # file not named
    assert classify(1, f"nmc: internal error: {path}: x\n", path) == "BUG"
    assert classify(2, f"Traceback (most recent call last):\nnmc: error: {path}: x\n",
                    path) == "BUG"
    assert classify(2, f"nmc: error: {path}: cannot be decoded, the file is corrupt "
                       "(ValueError: bad)\n", path) == "error (decoder exception)"
