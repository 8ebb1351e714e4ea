"""Decode speed: nmc's decoder against DracoPy on the QS-DRC file of the same byte budget.

Per mesh and budget, the ``.nmc`` file comes from ``python -m nmc compress MESH -o F --size B``
and the ``.drc`` file from ``python -m nmc baseline qsdrc MESH --size B -o X.drc``; both are made
once and kept under ``benchmarks/results/rd/meshes/`` (not versioned), so a rerun only measures.
Then, in this process:

* nmc: ``nmc.decode.decompress`` on the file's bytes, best of ``--repeats`` (after one warm-up
  call that loads the compiled kernels), output triangles and triangles per second;
* DracoPy: ``DracoPy.decode`` on the ``.drc`` bytes, best of ``--repeats``, its triangles per
  second, and nmc's throughput over DracoPy's (``ratio`` >= 1: nmc decodes more triangles per
  second);
* nmc on the numpy kernels (``nmc.kernels``), which ``nmc decompress`` uses for small files;
* the CLI: wall and CPU time of ``python -m nmc decompress F -o out.ply``, interpreter start and
  PLY writing included, best of 3.

Each time is reported as wall clock (``*_s``) and as this process's CPU time (``*_cpu_s``), the
latter being steadier on a busy machine.

Usage::

    python benchmarks/bm_decode.py                                  # 6 meshes x 8, 16, 32 KB
    python benchmarks/bm_decode.py --meshes armadillo --budgets 16
    python benchmarks/bm_decode.py --cached-only      # only what is made already, no encoding

Writes ``benchmarks/results/decode.json`` and prints a Markdown table. Making a missing file costs
1-5 minutes per (mesh, budget) and codec.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "meshes"
CACHE = REPO / "benchmarks" / "results" / "rd" / "meshes"
OUT = REPO / "benchmarks" / "results" / "decode.json"
DEFAULT_MESHES = ("armadillo", "lucy", "horse", "nefertiti", "igea", "stanford_dragon")
DEFAULT_BUDGETS_KB = (8, 16, 32)
EXTS = (".obj", ".ply", ".drc", ".off", ".stl", ".glb")


def mesh_path(name: str) -> Path:
    for ext in EXTS:
        p = SHARED / f"{name}{ext}"
        if p.exists():
            return p
    raise SystemExit(f"no mesh called {name!r} in {SHARED}")


def _env() -> dict:
    env = dict(os.environ)
    src = str(REPO / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _nmc(*args: str) -> tuple[float, float]:
    """Run ``python -m nmc ARGS``; its wall and CPU (user + system) seconds (it must succeed)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "nmc", *args], env=_env(), capture_output=True,
                         text=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        raise SystemExit(f"python -m nmc {' '.join(args)} failed:\n{res.stderr[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def ensure_files(name: str, kb: int) -> tuple[Path, Path]:
    """The cached ``.nmc`` and QS-DRC ``.drc`` files of ``name`` at ``kb`` KB (made if absent)."""
    CACHE.mkdir(parents=True, exist_ok=True)
    src = mesh_path(name)
    nmc_file, drc_file = CACHE / f"{name}_{kb}KB.nmc", CACHE / f"{name}_{kb}KB.drc"
    if not nmc_file.exists():
        print(f"  encoding {name} at {kb} KB ...", flush=True)
        _nmc("compress", str(src), "-o", str(nmc_file), "--size", f"{kb}KB", "--force")
    if not drc_file.exists():
        print(f"  QS-DRC {name} at {kb} KB ...", flush=True)
        _nmc("baseline", "qsdrc", str(src), "--size", f"{kb}KB", "-o", str(drc_file), "--force")
    return nmc_file, drc_file


def best_of(fn, repeats: int) -> tuple[float, float, object]:
    """Best wall and best CPU seconds of ``repeats`` calls, and the last result."""
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        c, w = time.process_time(), time.perf_counter()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return min(walls), min(cpus), out


def measure(name: str, kb: int, repeats: int, cli_repeats: int) -> dict:
    import DracoPy
    import numpy as np

    from nmc import kernels
    from nmc.decode import decompress

    nmc_file, drc_file = ensure_files(name, kb)
    data, drc = nmc_file.read_bytes(), drc_file.read_bytes()
    decompress(data)  # warm-up: imports and compiled kernels
    nmc_s, nmc_cpu, mesh = best_of(lambda: decompress(data), repeats)
    tri = len(mesh.faces)
    with kernels.backend("numpy"):  # what a one-file process (nmc decompress) runs on
        numpy_s, numpy_cpu, _ = best_of(lambda: decompress(data), repeats)
    DracoPy.decode(drc)
    drc_s, drc_cpu, dm = best_of(lambda: DracoPy.decode(drc), repeats)
    drc_tri = len(np.asarray(dm.faces))
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "out.ply")
        cli = [_nmc("decompress", str(nmc_file), "-o", out, "--force")
               for _ in range(cli_repeats)]
    row = {
        "mesh": name, "budget_kb": kb, "nmc_bytes": len(data), "drc_bytes": len(drc),
        "nmc_triangles": tri, "nmc_decode_s": nmc_s, "nmc_decode_cpu_s": nmc_cpu,
        "nmc_tri_per_s": tri / nmc_s, "nmc_tri_per_cpu_s": tri / nmc_cpu,
        "drc_triangles": drc_tri, "drc_decode_s": drc_s, "drc_decode_cpu_s": drc_cpu,
        "drc_tri_per_s": drc_tri / drc_s, "drc_tri_per_cpu_s": drc_tri / drc_cpu,
        "ratio": (tri / nmc_s) / (drc_tri / drc_s),
        "ratio_cpu": (tri / nmc_cpu) / (drc_tri / drc_cpu),
        "nmc_numpy_decode_s": numpy_s, "nmc_numpy_decode_cpu_s": numpy_cpu,
        "cli_decompress_s": min(w for w, _ in cli),
        "cli_decompress_cpu_s": min(c for _, c in cli),
    }
    return row


def table(rows: list[dict]) -> str:
    lines = ["| mesh | KB | nmc tris | nmc ms (cpu) | nmc Mtri/s | drc tris | drc ms (cpu) | "
             "drc Mtri/s | ratio (cpu) | numpy ms | CLI s (cpu) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['mesh']} | {r['budget_kb']} | {r['nmc_triangles']:,} | "
            f"{r['nmc_decode_s'] * 1e3:.1f} ({r['nmc_decode_cpu_s'] * 1e3:.1f}) | "
            f"{r['nmc_tri_per_s'] / 1e6:.2f} | {r['drc_triangles']:,} | "
            f"{r['drc_decode_s'] * 1e3:.2f} ({r['drc_decode_cpu_s'] * 1e3:.2f}) | "
            f"{r['drc_tri_per_s'] / 1e6:.2f} | {r['ratio']:.2f} ({r['ratio_cpu']:.2f}) | "
            f"{r['nmc_numpy_decode_s'] * 1e3:.1f} | "
            f"{r['cli_decompress_s']:.2f} ({r['cli_decompress_cpu_s']:.2f}) |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=",".join(DEFAULT_MESHES),
                    help="comma-separated names in ../shared/meshes")
    ap.add_argument("--budgets", default=",".join(map(str, DEFAULT_BUDGETS_KB)),
                    help="comma-separated budgets in KB (1 KB = 1000 bytes)")
    ap.add_argument("--repeats", type=int, default=5, help="in-process decodes per codec (5)")
    ap.add_argument("--cli-repeats", type=int, default=3, help="CLI decompress runs (3)")
    ap.add_argument("--out", default=str(OUT), help="JSON output path")
    ap.add_argument("--cached-only", action="store_true",
                    help="measure only the (mesh, budget) pairs whose files are already made; "
                         "the others are listed as skipped")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO / "src"))
    try:
        budgets = [int(b) for b in args.budgets.split(",") if b]
    except ValueError:
        raise SystemExit(f"--budgets must be integers in KB, got {args.budgets!r}") from None
    if args.repeats < 1 or args.cli_repeats < 1:
        raise SystemExit("--repeats and --cli-repeats must be >= 1")
    rows, skipped = [], []
    for name in [m for m in args.meshes.split(",") if m]:
        for kb in budgets:
            if args.cached_only and not all((CACHE / f"{name}_{kb}KB{e}").exists()
                                            for e in (".nmc", ".drc")):
                print(f"{name} {kb} KB: no cached files, skipped", flush=True)
                skipped.append(f"{name} {kb} KB")
                continue
            print(f"{name} {kb} KB", flush=True)
            rows.append(measure(name, kb, args.repeats, args.cli_repeats))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": sys.version.split()[0], "cpus": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0],  # wall times suffer on a busy machine
            **({"skipped": skipped} if skipped else {})}
    Path(args.out).write_text(json.dumps({**meta, "rows": rows}, indent=2) + "\n")
    print(table(rows))


if __name__ == "__main__":
    main()
