"""What the default decoded-face cap costs: ``compress`` with and without ``max_faces``.

Per budget, the mesh is compressed twice by rate control (``--codec auto`` on this machine:
wavelet candidates and QS-DRC), once with the default cap (``max_faces=None``: twice the input's
faces) and once without (``max_faces=0``), sharing one :class:`~nmc.remesh.Remesher` and one
QS-DRC search so both see the same decimations. Each file is decoded and scored with
:func:`nmc.metrics.evaluate` (``--samples`` per direction, 200k by default). The BD-rate of the
capped curve against the uncapped one (d_pm, PCHIP, :func:`report.bd_rate`) needs three budgets
or more.

Usage::

    python benchmarks/bm_face_cap.py                       # armadillo at 8, 16, 32 KB
    python benchmarks/bm_face_cap.py --mesh stanford-bunny --budgets 8,16

Writes ``benchmarks/results/face_cap.json`` (:mod:`results_schema`: one run per budget and
variant, ``variant`` ``"cap"`` or ``"no cap"``) and prints a Markdown table. Each encode takes
1-3 minutes on a busy 2-core machine.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SHARED = REPO.parent / "shared" / "meshes"
OUT = HERE / "results" / "face_cap.json"
VARIANTS = {"cap": None, "no cap": 0}  # CompressConfig.max_faces of each


def chosen(enc) -> dict:
    """The chosen candidate row without its list-valued entries."""
    row = next((r for r in enc.candidates if r.get("chosen")), enc.candidates[0])
    return {k: v for k, v in row.items() if not isinstance(v, (list, dict))}


def table(runs) -> str:
    lines = ["| KB | variant | bytes | decoded faces | d_pm x1e4 | d_norm deg | codec (V, s) |",
             "|---:|---|---:|---:|---:|---:|---|"]
    for r in runs:
        c = r.config
        vs = f"({c.get('coarse_vertices')}, {c.get('subdivisions')})" if "subdivisions" in c \
            else ""
        lines.append(f"| {r.budget // 1000} | {r.variant} | {r.bytes} | {r.decoded_faces:,} | "
                     f"{r.d_pm:.3f} | {r.d_norm:.3f} | {c.get('codec')} {vs} |")
    return "\n".join(lines)


def changes(runs) -> tuple[list[str], float | None]:
    """Per-budget relative changes (cap against no cap) and the d_pm BD-rate (None: < 3)."""
    from report import bd_rate

    by = {(r.budget, r.variant): r for r in runs}
    budgets = sorted({r.budget for r in runs})
    lines = []
    for b in budgets:
        c, n = by[(b, "cap")], by[(b, "no cap")]
        lines.append(f"{b // 1000} KB: d_pm {100 * (c.d_pm / n.d_pm - 1):+.1f} %, d_norm "
                     f"{100 * (c.d_norm / n.d_norm - 1):+.1f} %, faces {n.decoded_faces:,} -> "
                     f"{c.decoded_faces:,}")
    if len(budgets) < 3:
        return lines, None
    cap = [by[(b, "cap")] for b in budgets]
    free = [by[(b, "no cap")] for b in budgets]
    bd = bd_rate([r.bytes for r in cap], [r.d_pm for r in cap],
                 [r.bytes for r in free], [r.d_pm for r in free])
    return lines, bd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mesh", default="armadillo", help="name in ../shared/meshes (.obj/.ply)")
    ap.add_argument("--budgets", default="8,16,32", help="comma-separated budgets in KB")
    ap.add_argument("--samples", type=int, default=200_000,
                    help="metric samples per direction (default: 200000)")
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args()
    sys.path[:0] = [str(REPO / "src"), str(HERE)]
    from results_schema import ResultsFile, Run

    from nmc.codecs.draco import qsdrc_search
    from nmc.mesh.io import load_mesh
    from nmc.metrics import evaluate
    from nmc.rate import CompressConfig, compress
    from nmc.remesh import Remesher

    path = next((SHARED / f"{args.mesh}{e}" for e in (".obj", ".ply", ".drc")
                 if (SHARED / f"{args.mesh}{e}").exists()), None)
    if path is None:
        raise SystemExit(f"no mesh called {args.mesh!r} in {SHARED}")
    mesh = load_mesh(path)
    remesher, search = Remesher(mesh), qsdrc_search(mesh)
    runs = []
    for kb in [int(b) for b in args.budgets.split(",") if b]:
        for variant, cap in VARIANTS.items():
            t0 = time.perf_counter()
            enc = compress(mesh, CompressConfig(size=kb * 1000, max_faces=cap, progress=False),
                           remesher=remesher, qsdrc=search)
            encode_s = time.perf_counter() - t0
            m = evaluate(mesh, enc.mesh, samples=args.samples, seed=0)
            run = Run(args.mesh, "nmc", budget=kb * 1000, bytes=enc.n_bytes,
                      metrics=m.to_json_dict(),
                      timings={"encode_s": encode_s, "load": os.getloadavg()[0]},
                      decoded_faces=enc.mesh.n_faces, config=chosen(enc), variant=variant)
            runs.append(run)
            print(f"{kb} KB {variant}: {enc.n_bytes} bytes, {enc.mesh.n_faces} faces, d_pm "
                  f"{run.d_pm:.3f}, d_norm {run.d_norm:.3f} ({encode_s:.0f} s)", flush=True)
            ResultsFile("face_cap", runs, {
                "mesh": args.mesh, "vertices": mesh.n_vertices, "faces": mesh.n_faces,
                "samples": args.samples, "cpus": os.cpu_count()}).save(Path(args.out))
    print(table(runs))
    lines, bd = changes(runs)
    print("\n".join(lines))
    if bd is not None:
        print(f"BD-rate (d_pm) of the cap against no cap: {bd:+.1f} %")
    elif len({r.budget for r in runs}) >= 3:
        print("BD-rate (d_pm): the two curves' d_pm ranges do not overlap enough")


if __name__ == "__main__":
    main()
