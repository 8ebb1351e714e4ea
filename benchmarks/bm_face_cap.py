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
    python benchmarks/bm_face_cap.py --meshes lucy,horse,igea,nefertiti,stanford_dragon
    python benchmarks/bm_face_cap.py --meshes stanford-bunny --budgets 8,16
    python benchmarks/bm_face_cap.py --variants cap      # remeasure one variant, keep the other

Writes ``benchmarks/results/face_cap.json`` (:mod:`results_schema`: one run per mesh, budget and
variant, ``variant`` ``"cap"`` or ``"no cap"``; runs are upserted, so runs of other meshes stay;
``meta.meshes`` has each mesh's counts and BD-rates) and prints a Markdown table per mesh. Each
encode takes 10-100 s on a 2-core machine (the 871k-face dragon the most).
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


def changes(runs) -> tuple[list[str], dict[str, float | None]]:
    """Per-budget relative changes (cap against no cap) and the BD-rates of the cap on d_pm and
    d_norm (None: fewer than three budgets, or curves that do not overlap)."""
    from report import bd_rate

    by = {(r.budget, r.variant): r for r in runs}
    budgets = sorted({r.budget for r in runs})
    lines = []
    for b in budgets:
        c, n = by[(b, "cap")], by[(b, "no cap")]
        lines.append(f"{b // 1000} KB: d_pm {100 * (c.d_pm / n.d_pm - 1):+.1f} %, d_norm "
                     f"{100 * (c.d_norm / n.d_norm - 1):+.1f} %, faces {n.decoded_faces:,} -> "
                     f"{c.decoded_faces:,}")
    bd: dict[str, float | None] = {"d_pm": None, "d_norm": None}
    if len(budgets) >= 3:
        cap = [by[(b, "cap")] for b in budgets]
        free = [by[(b, "no cap")] for b in budgets]
        for metric in bd:
            bd[metric] = bd_rate([r.bytes for r in cap], [getattr(r, metric) for r in cap],
                                 [r.bytes for r in free], [getattr(r, metric) for r in free])
    return lines, bd


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", "--mesh", default="armadillo",
                    help="comma-separated names in ../shared/meshes (default: armadillo)")
    ap.add_argument("--budgets", default="8,16,32", help="comma-separated budgets in KB")
    ap.add_argument("--samples", type=int, default=200_000,
                    help="metric samples per direction (default: 200000)")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--variants", default="cap,no cap", help="which of cap, no cap to measure "
                    "(the other's stored runs are kept)")
    args = ap.parse_args()
    sys.path[:0] = [str(REPO / "src"), str(HERE)]
    from bm_decode import mesh_path
    from results_schema import ResultsFile

    out = Path(args.out)
    doc = ResultsFile.open(out, "face_cap")
    if "mesh" in doc.meta:  # the one-mesh layout of earlier runs
        name = doc.meta.pop("mesh")
        doc.meta["meshes"] = {name: {k: doc.meta.pop(k) for k in ("vertices", "faces")
                                     if k in doc.meta}}
    doc.meta.update(samples=args.samples, cpus=os.cpu_count())
    for name in [m for m in args.meshes.split(",") if m]:
        measure_mesh(name, mesh_path(name), args, doc, out)


def measure_mesh(name: str, path: Path, args, doc, out: Path) -> None:
    """Compress ``name`` with and without the cap at every budget; upsert the runs into ``doc``."""
    from results_schema import Run

    from nmc.codecs.draco import qsdrc_search
    from nmc.mesh.io import load_mesh
    from nmc.metrics import evaluate
    from nmc.rate import CompressConfig, compress
    from nmc.remesh import Remesher

    mesh = load_mesh(path)
    info = doc.meta.setdefault("meshes", {}).setdefault(name, {})
    info.update(vertices=mesh.n_vertices, faces=mesh.n_faces)
    remesher, search = Remesher(mesh), qsdrc_search(mesh)
    for kb in [int(b) for b in args.budgets.split(",") if b]:
        for variant, cap in VARIANTS.items():
            if variant not in args.variants.split(","):
                continue  # the stored run stays
            t0 = time.perf_counter()
            enc = compress(mesh, CompressConfig(size=kb * 1000, max_faces=cap, progress=False),
                           remesher=remesher, qsdrc=search)
            encode_s = time.perf_counter() - t0
            m = evaluate(mesh, enc.mesh, samples=args.samples, seed=0)
            run = Run(name, "nmc", budget=kb * 1000, bytes=enc.n_bytes,
                      metrics=m.to_json_dict(),
                      timings={"encode_s": encode_s, "load": os.getloadavg()[0]},
                      decoded_faces=enc.mesh.n_faces, config=chosen(enc), variant=variant)
            doc.upsert(run)
            print(f"{name} {kb} KB {variant}: {enc.n_bytes} bytes, {enc.mesh.n_faces} faces, "
                  f"d_pm {run.d_pm:.3f}, d_norm {run.d_norm:.3f} ({encode_s:.0f} s)", flush=True)
            doc.save(out)
    runs = sorted((r for r in doc.runs if r.mesh == name), key=lambda r: (r.budget, r.variant))
    print(table(runs))
    lines, bd = changes(runs)
    info["bd_rate_cap_percent"] = bd
    info["cap_faces"] = 2 * mesh.n_faces
    doc.save(out)
    print("\n".join(lines))
    for metric, v in bd.items():
        print(f"BD-rate ({metric}) of the cap against no cap: "
              + ("the curves do not overlap enough" if v is None else f"{v:+.1f} %"))


if __name__ == "__main__":
    main()
