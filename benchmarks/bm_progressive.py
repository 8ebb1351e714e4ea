"""Progressive wavelet files: the RD curve of one file's level prefixes against single-rate files.

A format-1.2 wavelet file decodes from any prefix that ends at a level boundary
(docs/format.md §3.5, §6.5). This benchmark codes one mesh at one size with
``nmc compress --codec wavelet --size``, cuts the file after each level (``nmc.decode.
level_prefixes``), decodes each prefix (``decompress(..., partial=True)``) and measures it; then it
codes single-rate files at the prefix sizes (``--size <prefix bytes>``) and reports the BD-rate of
the prefix curve against the single-rate curve (``benchmarks/report.py``'s ``bd_rate``, pchip;
positive = the prefixes need that many percent more bytes for the same distortion). Two prefix
curves: each prefix at its own level (``nmc decompress --partial``; codec
``nmc-wavelet-prefix``), and each prefix decoded at the finest level with the missing details 0
(``decompress_partial(..., fill=True)``; ``nmc-wavelet-prefix-filled``).

It also measures the rate cost of the progressive layout: each file's DISPLACEMENTS payload
against the same coefficients in one rANS stream with all context headers first (the layout
before levels were separately terminated), i.e. the level table (8 bytes per level) and the
per-level rANS terminations.

Usage: python benchmarks/bm_progressive.py [--mesh ../shared/meshes/armadillo.obj] [--size 32KB]
       [--samples 300000] [--json benchmarks/results/progressive.json] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from nmc.bitstream.container import read_container
from nmc.bitstream.ids import SectionId
from nmc.coding.rangecoder import RansEncoder
from nmc.decode import decompress, decompress_partial, level_prefixes
from nmc.metrics import ReferenceEvaluator
from nmc.units import parse_size
from nmc.wavelet import code_contexts, decode_coefficients

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from report import bd_rate  # noqa: E402
from results_schema import ResultsFile, Run  # noqa: E402

SHARED = HERE.parents[1] / "shared"
REPO = HERE.parent


def single_stream_bytes(q: np.ndarray, level_sizes: tuple[int, ...]) -> int:
    """Bytes of the coefficients ``q`` (N, C) as one stream: every context header, then one rANS
    stream over all contexts (the non-progressive layout), for the rate comparison."""
    enc, head = RansEncoder(), 0
    bounds = (0, *level_sizes)
    for lev in range(len(level_sizes)):
        head += len(code_contexts(enc, q[bounds[lev]:bounds[lev + 1]]))
    return head + len(enc.finish())


def layout_cost(data: bytes) -> dict:
    """DISPLACEMENTS bytes of a wavelet file, progressive vs single-stream."""
    from nmc.codecs.registry import by_kind
    from nmc.codecs.surface import decode_base
    from nmc.subdivide import subdivide

    c = read_container(data)
    codec = by_kind(c.header.codec)
    fields = codec.header_fields(c.header)
    v, f = decode_base(c, c.header)
    sizes = subdivide(v, f, c.header.subdivisions, codec.scheme(fields)).level_sizes
    payload = c.section(SectionId.DISPLACEMENTS)
    q = decode_coefficients(payload, sizes, fields.config().components)
    single = single_stream_bytes(q, sizes)
    return {"file_bytes": len(data), "displacement_bytes": len(payload),
            "single_stream_bytes": single, "extra_bytes": len(payload) - single,
            "extra_percent_of_file": 100.0 * (len(payload) - single) / len(data)}


def compress_cli(mesh: Path, size: int, out: Path) -> tuple[bytes, float, dict]:
    """``python -m nmc compress MESH -o OUT --codec wavelet --size SIZE --json``.

    A file already at ``out`` (``--work`` of an earlier run) is reused: its params are then the
    ``nmc info`` of it and the seconds 0.
    """
    if out.exists():
        from nmc.decode import info

        data = out.read_bytes()
        return data, 0.0, {"reused": str(out), **info(data)}
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + env.get("PYTHONPATH", "")
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "nmc", "compress", str(mesh), "-o", str(out),
                        "--codec", "wavelet", "--size", str(size), "--json", "--force"],
                       env=env, capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise RuntimeError(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "failed")
    return out.read_bytes(), time.perf_counter() - t0, json.loads(r.stdout)["params"]


def metrics(ev: ReferenceEvaluator, mesh) -> dict:
    m = ev.evaluate(mesh).to_json_dict()
    return {k: m[k] for k in ("d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mesh", type=Path, default=SHARED / "meshes" / "armadillo.obj")
    ap.add_argument("--size", default="32KB")
    ap.add_argument("--samples", type=int, default=300_000)
    ap.add_argument("--json", type=Path, default=HERE / "results" / "progressive.json")
    ap.add_argument("--work", type=Path, default=None,
                    help="folder for the coded files; files already there are reused")
    args = ap.parse_args(argv)
    from nmc.mesh.io import load_mesh

    if not args.mesh.exists():
        print(f"{args.mesh} is absent; nothing to measure", file=sys.stderr)
        return 0
    name = args.mesh.stem
    original = load_mesh(args.mesh)
    ev = ReferenceEvaluator(original, samples=args.samples, seed=0)
    budget = parse_size(args.size)
    runs: list[Run] = []
    tmp = args.work or Path(tempfile.mkdtemp(prefix="bm_progressive_"))
    tmp.mkdir(parents=True, exist_ok=True)
    data, secs, full_params = compress_cli(args.mesh, budget, tmp / "full.nmc")
    prefixes = level_prefixes(data)
    print(f"{name}: {len(data)} bytes at --size {args.size} ({secs:.0f} s); level prefixes "
          f"{prefixes}", flush=True)
    layout = {"progressive_file": layout_cost(data)}
    for lev, n in enumerate(prefixes):
        t0 = time.perf_counter()
        mesh = decompress(data[:n], partial=True)
        dec_s = time.perf_counter() - t0
        m = metrics(ev, mesh)
        m_full = metrics(ev, decompress(data, level=lev))  # the level of the whole file
        config = {"level": lev, "source_bytes": len(data), "source_budget": budget,
                  "full_file_level_metrics": m_full, "source_params": full_params}
        runs.append(Run(mesh=name, codec="nmc-wavelet-prefix", budget=n, bytes=n, metrics=m,
                        timings={"decode_s": dec_s}, decoded_faces=mesh.n_faces, config=config,
                        variant=f"level {lev}"))
        # the same prefix decoded at the finest level, the missing details 0 (fill=True)
        filled = decompress_partial(data[:n], fill=True).mesh
        m_fill = metrics(ev, filled)
        runs.append(Run(mesh=name, codec="nmc-wavelet-prefix-filled", budget=n, bytes=n,
                        metrics=m_fill, decoded_faces=filled.n_faces, config=config,
                        variant=f"level {lev} filled to {len(prefixes) - 1}"))
        print(f"  prefix level {lev}: {n} bytes, {mesh.n_faces} faces, d_pm {m['d_pm_x1e4']:.3f}"
              f" d_norm {m['d_norm_deg']:.2f} (whole file at level {lev}: d_pm "
              f"{m_full['d_pm_x1e4']:.3f} d_norm {m_full['d_norm_deg']:.2f}; filled to the "
              f"finest level: {filled.n_faces} faces, d_pm {m_fill['d_pm_x1e4']:.3f} d_norm "
              f"{m_fill['d_norm_deg']:.2f})", flush=True)
    for n in prefixes:
        if n == len(data):  # the whole file is the single-rate file of its own size
            single, secs, params = data, 0.0, full_params
        else:
            try:
                single, secs, params = compress_cli(args.mesh, n, tmp / f"single_{n}.nmc")
            except RuntimeError as e:
                runs.append(Run(mesh=name, codec="nmc-wavelet", budget=n, error=str(e)))
                print(f"  single-rate {n}: {e}", flush=True)
                continue
        mesh = decompress(single)
        m = metrics(ev, mesh)
        layout[f"single_rate_{n}"] = layout_cost(single)
        runs.append(Run(mesh=name, codec="nmc-wavelet", budget=n, bytes=len(single), metrics=m,
                        timings={"encode_s": secs}, decoded_faces=mesh.n_faces,
                        config={"params": params}))
        print(f"  single-rate --size {n}: {len(single)} bytes, {mesh.n_faces} faces, d_pm "
              f"{m['d_pm_x1e4']:.3f} d_norm {m['d_norm_deg']:.2f} ({secs:.0f} s)", flush=True)
    one = [r for r in runs if r.codec == "nmc-wavelet" and r.ok]
    bd = {}
    for codec in ("nmc-wavelet-prefix", "nmc-wavelet-prefix-filled"):
        pre = [r for r in runs if r.codec == codec]
        bd[codec] = {key: bd_rate([r.bytes for r in pre], [r.metrics[key] for r in pre],
                                  [r.bytes for r in one], [r.metrics[key] for r in one])
                     for key in ("d_pm_x1e4", "d_norm_deg")}
        print(f"BD-rate of {codec} vs single-rate: d_pm {bd[codec]['d_pm_x1e4']:+.1f} %, "
              f"d_norm {bd[codec]['d_norm_deg']:+.1f} % (goal <= 10 %)")
    print("layout cost (DISPLACEMENTS bytes, progressive - single stream): "
          + ", ".join(f"{k} {v['extra_bytes']:+d} B ({v['extra_percent_of_file']:.2f} %)"
                      for k, v in layout.items()))
    meta = {"mesh": name, "faces": original.n_faces, "samples": args.samples,
            "size": args.size, "level_prefixes": prefixes, "bd_rate_percent": bd,
            "layout_cost": layout, "load": os.getloadavg()[0],
            "command": " ".join(["benchmarks/bm_progressive.py", *(argv or sys.argv[1:])])}
    ResultsFile("progressive", runs, meta).save(args.json)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
