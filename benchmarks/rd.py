"""Rate–distortion benchmark: nmc against the tuned QS-DRC baseline, same metric code.

Each (mesh, codec) runs in its own child process, which goes through the budgets in increasing
order and shares decimations between them (``timings.peak_mb`` is that process's peak so far), and
one JSON per (mesh, codec) collects the runs, ``benchmarks/results/rd/<mesh>__<codec>.json``, in
the schema of ``benchmarks/results_schema.py`` (``benchmark: "rd"``; ``meta``: ``vertices`` and
``faces`` of the original, metric ``samples``; one :class:`Run` per budget, failed budgets with
their ``error``).

The run is resumable: a (mesh, codec, budget) already measured in its JSON with the same
``--max-faces`` (each nmc run's ``config.max_faces``) is skipped; one measured with another cap
is measured again and replaced. Codecs:

* ``nmc``          ``compress(--codec auto)``: rate control over the wavelet coder and Draco
* ``nmc-wavelet``  the explicit wavelet coder alone
* ``nmc-neural``   the neural field alone (rate-controlled, fast schedule; slow on a CPU)
* ``qsdrc``        tuned QSlim + Draco (``nmc.baselines.run_qsdrc``)

Usage::

    python benchmarks/rd.py                       # default meshes x 8,16,32,85,130 KB
    python benchmarks/rd.py --quick               # armadillo at 8 and 16 KB (<= 20 min)
    python benchmarks/rd.py --meshes armadillo,igea --budgets 8,16 --codecs nmc,qsdrc
    python benchmarks/rd.py --max-faces none      # without the encoder's decoded-face cap
    python benchmarks/report.py                   # tables, BD-rate, plots, README section
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "meshes"
RESULTS = REPO / "benchmarks" / "results" / "rd"

#: The ../shared meshes with >= 50k faces (SOURCES.md) plus the built-in example.
DEFAULT_MESHES = ("armadillo", "lucy", "nefertiti", "igea", "horse", "stanford_dragon",
                  "ogre", "koala", "stanford-bunny", "pizza", "example")
DEFAULT_BUDGETS_KB = (8, 16, 32, 85, 130)
CODECS = ("nmc", "nmc-wavelet", "nmc-neural", "qsdrc")
EXTS = (".obj", ".ply", ".drc", ".off", ".stl", ".glb")


def mesh_path(name: str) -> Path | None:
    for ext in EXTS:
        p = SHARED / f"{name}{ext}"
        if p.exists():
            return p
    return None


def load(name: str):
    from nmc.mesh.io import load_mesh

    if name == "example":
        from nmc.example import example_mesh

        return example_mesh("default")
    p = mesh_path(name)
    if p is None:
        raise SystemExit(f"no mesh called {name!r} in {SHARED}")
    return load_mesh(p)


class Runner:
    """One mesh and codec in this process; decimations are shared across its budgets."""

    def __init__(self, name: str, codec: str, samples: int, seed: int,
                 max_faces: int | None = 0) -> None:
        from nmc.metrics import ReferenceEvaluator

        self.name, self.codec, self.seed, self.max_faces = name, codec, seed, max_faces
        self.mesh = load(name)
        self.ev = ReferenceEvaluator(self.mesh, samples=samples, seed=seed)
        self.remesher = None
        self.search = None

    def run(self, budget: int) -> Run:
        """Encode, decode and evaluate at one budget."""
        from nmc.codecs.draco import qsdrc_search
        from nmc.decode import decompress
        from nmc.mesh.io import save_mesh
        from nmc.remesh import Remesher

        mesh = self.mesh
        t0 = time.perf_counter()
        if self.codec in ("qsdrc", "nmc") and self.search is None:
            self.search = qsdrc_search(mesh, seed=self.seed)
        if self.codec == "qsdrc":
            from nmc.baselines import draco_decode

            res = self.search.run(budget)
            enc_s = time.perf_counter() - t0
            data = res.data
            config = {"faces": res.faces, "vertices": res.vertices, "bits": res.bits,
                      "target_fraction": res.target_fraction, "decimator": res.decimator}
            t1 = time.perf_counter()
            recon = draco_decode(data)
        else:
            from nmc.rate import CompressConfig, compress

            if self.remesher is None:
                self.remesher = Remesher(mesh)
            which = {"nmc": "auto", "nmc-wavelet": "wavelet", "nmc-neural": "neural"}[self.codec]
            enc = compress(mesh, CompressConfig(codec=which, size=budget, seed=self.seed,
                                                max_faces=self.max_faces, progress=False),
                           remesher=self.remesher, qsdrc=self.search)
            enc_s = time.perf_counter() - t0
            data = enc.data
            config = {k: v for k, v in enc.params.items() if not k.startswith("_")}
            config["chosen_codec"] = enc.codec
            config["candidates"] = enc.candidates
            config["max_faces"] = "none" if self.max_faces == 0 else (
                "default" if self.max_faces is None else self.max_faces)
            t1 = time.perf_counter()
            recon = decompress(data)
        dec_s = time.perf_counter() - t1
        (RESULTS / "meshes").mkdir(parents=True, exist_ok=True)
        save_mesh(RESULTS / "meshes" / f"{self.name}__{self.codec}__{budget}.ply", recon,
                  overwrite=True)
        m = self.ev.evaluate(recon).to_json_dict()
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        return Run(self.name, self.codec, budget=budget, bytes=len(data),
                   metrics={k: m[k] for k in ("d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4")},
                   timings={"encode_s": enc_s, "decode_s": dec_s, "peak_mb": peak_mb},
                   decoded_faces=recon.n_faces, config=config)


def result_file(name: str, codec: str) -> Path:
    return RESULTS / f"{name}__{codec}.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=",".join(DEFAULT_MESHES))
    ap.add_argument("--budgets", default=",".join(map(str, DEFAULT_BUDGETS_KB)),
                    help="budgets in KB (1 KB = 1000 bytes)")
    ap.add_argument("--codecs", default="nmc,qsdrc")
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="armadillo at 8 and 16 KB")
    ap.add_argument("--max-faces", default="default",
                    help="decoded-face cap of nmc's search: 'default' (the encoder's: 2x the "
                         "input's faces; the stored tables use it), 'none' or N")
    ap.add_argument("--results", default=None,
                    help="results folder (default: benchmarks/results/rd)")
    ap.add_argument("--child", nargs=3, metavar=("MESH", "CODEC", "BUDGETS"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    global RESULTS
    if args.results:
        RESULTS = Path(args.results)
    if args.child:
        name, codec, budgets = args.child
        cap = {"none": 0, "default": None}.get(args.max_faces)
        runner = Runner(name, codec, args.samples, args.seed,
                        int(args.max_faces) if cap is None and args.max_faces != "default"
                        else cap)
        mesh = {"vertices": runner.mesh.n_vertices, "faces": runner.mesh.n_faces}
        for b in budgets.split(","):
            try:
                rec = runner.run(int(b)).to_dict()
            except Exception as e:  # noqa: BLE001 - reported per budget, the others go on
                rec = Run(name, codec, budget=int(b), error=f"{type(e).__name__}: {e}").to_dict()
            sys.stdout.write("RESULT " + json.dumps({"run": rec, "mesh": mesh}) + "\n")
            sys.stdout.flush()
        return 0
    meshes = ["armadillo"] if args.quick else args.meshes.split(",")
    budgets = [8, 16] if args.quick else [int(b) for b in args.budgets.split(",")]
    codecs = args.codecs.split(",")
    for c in codecs:
        if c not in CODECS:
            raise SystemExit(f"unknown codec {c!r}; choose from {', '.join(CODECS)}")
    RESULTS.mkdir(parents=True, exist_ok=True)
    for name in meshes:
        if name != "example" and mesh_path(name) is None:
            print(f"skip {name}: not in {SHARED}")
            continue
        for codec in codecs:
            path = result_file(name, codec)
            doc = ResultsFile.open(path, "rd",
                                   {"mesh": name, "codec": codec, "samples": args.samples})
            done = {r.budget for r in doc.runs if r.ok and (
                codec == "qsdrc" or str(r.config.get("max_faces", "none")) == args.max_faces)}
            todo = [kb * 1000 for kb in budgets if kb * 1000 not in done]
            for kb in budgets:
                if kb * 1000 in done:
                    print(f"{name:>16} {codec:<12} {kb:>4} KB  (done)")
            if not todo:
                continue
            t0 = time.perf_counter()
            proc = subprocess.Popen(
                [sys.executable, __file__, "--child", name, codec, ",".join(map(str, todo)),
                 "--samples", str(args.samples), "--seed", str(args.seed),
                 "--max-faces", args.max_faces,
                 "--results", str(RESULTS)],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )
            for line in proc.stdout:
                if not line.startswith("RESULT "):
                    continue
                msg = json.loads(line[len("RESULT "):])
                rec = Run.from_dict(msg["run"])
                kb = rec.budget // 1000
                doc.meta.update(msg["mesh"])
                doc.upsert(rec)
                doc.runs.sort(key=lambda r: r.budget)
                doc.save(path)
                if rec.error is not None:
                    print(f"{name:>16} {codec:<12} {kb:>4} KB  FAILED: {rec.error}")
                    continue
                print(f"{name:>16} {codec:<12} {kb:>4} KB  {rec.bytes:>7} B  "
                      f"d_pm {rec.d_pm:8.3f}  d_norm {rec.d_norm:6.2f}  "
                      f"enc {rec.timings['encode_s']:6.1f} s  "
                      f"peak {rec.timings['peak_mb']:6.0f} MB  "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
            proc.wait()
            if proc.returncode:
                err = (proc.stderr.read().strip().splitlines() or ["?"])[-1]
                print(f"{name:>16} {codec:<12} child failed: {err}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
