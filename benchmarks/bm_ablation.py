"""Lever ablation of ``nmc --codec auto``: one lever removed at a time, same budget.

The reference is the full nmc run of ``benchmarks/rd.py`` (``--codec auto``: per-mesh search over
coarse size ``V`` and subdivisions ``s``, wavelet coder on the Loop subdivision with normal-ray
targets and the scalar normal frame, then the lowest ``d_pm`` against QS-DRC). Each row below
changes one lever of the configuration that run chose (``V``, ``s`` and the base bits of
``rd/<mesh>__nmc.json``, unless the lever *is* that choice), codes the mesh with the real encoder,
bisects the quantization step for the largest file within the budget
(:func:`nmc.rate.fit_wavelet_step`), decodes the file with :func:`nmc.decode.decompress` and
scores it with the metric of ``rd.py`` (1,000,000 samples per direction, seed 0; a
:class:`nmc.metrics.ReferenceEvaluator`, which is :func:`nmc.metrics.evaluate` with the
original's samples kept across rows).

Rows (``--rows`` keys; lever numbers, displacement frames of paper §3.3 / V-DMC):

=============  ====================  ===========================================================
key            lever                 variant
=============  ====================  ===========================================================
reference      reference             ``nmc (auto)`` and ``QS-DRC``, copied from ``rd/*.json``
control        reference             the auto run's configuration re-encoded with the current
                                     code (separates code drift since the rd run from a lever)
fixed          1 bit allocation      no search: ``V = 0.4 B / 4 B per vertex`` (the centre of
                                     the search grid, :data:`nmc.rate.BASE_BYTES_PER_VERTEX`),
                                     ``s = 3``, 10 base bits, on every mesh
paper-ratio    1 bit allocation      no search: the paper's table density ``V = 2000 B / 85 KB``
                                     (§4), ``s = 3``, 10 base bits
bits12         1 bit allocation      the search's ``V``, ``s`` with 12 base bits
ssp            3 parametrization     SSP targets (the paper's), scalar normal frame
local          3 parametrization     SSP targets, local frame (n, t, b), tangents 4x coarser
xyz            3 parametrization     SSP targets, global xyz frame
local-normal   3 parametrization     normal-ray targets, local frame (the pairing not used)
no-lifting     6 wavelet coder       no transform (predict = update = 0): each level's
                                     displacements quantized and range coded directly
no-update      6 wavelet coder       lifting predict only (update = 0)
midpoint       6 wavelet coder       displacements on the midpoint subdivision (the paper's,
                                     flat inside each coarse face) instead of Loop's
draco          6 wavelet coder       auto without the wavelet coder: QS-DRC inside the ``.nmc``
                                     container (:func:`nmc.codecs.draco.encode_draco`)
wavelet-only   7 codec choice        ``--codec wavelet`` (no choice against QS-DRC); where auto
                                     chose the wavelet file this is that file, taken from
                                     ``rd/<mesh>__nmc.json``, else it is encoded
=============  ====================  ===========================================================

Valid (frame, targets) pairs: the format accepts every frame with either target. Normal-ray
targets sit on the base normal by construction (:mod:`nmc.targets`; only vertices whose ray
misses keep the normal projection of the SSP image), so the 3-component frames are measured with
the SSP targets, whose tangential part they can code; ``local-normal`` measures the remaining
pairing.

Output ``benchmarks/results/ablation/levers.json`` in the schema of
``benchmarks/results_schema.py`` (``benchmark: "ablation"``, ``meta.samples``): one run per
(lever, variant, mesh, budget), its row key in ``config.key``; ``timings.seconds`` is the row's
wall time (fit + decode + metric) on one thread, ``timings.load`` the 1-minute load average when
it finished. The run is resumable: a (key, mesh, budget) already in the file is skipped.

Usage::

    python benchmarks/bm_ablation.py                       # all rows, default meshes x budgets
    python benchmarks/bm_ablation.py --meshes horse --budgets 16 --rows ssp,local
    python benchmarks/report.py                            # renders the ablation table
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RD = REPO / "benchmarks" / "results" / "rd"
OUT = REPO / "benchmarks" / "results" / "ablation" / "levers.json"

#: (mesh, budgets in KB) measured by default.
DEFAULT_GRID = {"armadillo": (16, 32), "horse": (16, 32), "nefertiti": (16, 32),
                "lucy": (16, 32), "igea": (16,)}
SAMPLES = 1_000_000
SEED = 0


@dataclass(frozen=True)
class Row:
    """One ablation row: which lever, how it is labelled, and how it is produced."""

    key: str
    lever: str
    variant: str
    kind: str
    """``"wavelet"`` (WaveletParams from :func:`wavelet_params`), ``"draco"``, ``"wavelet-only"``
    or ``"reference"``."""


ROWS = (
    Row("control", "reference", "nmc (auto) config re-encoded (control)", "wavelet"),
    Row("fixed", "1 bit allocation", "fixed V = B/10, s = 3, 10 bits (no search)", "wavelet"),
    Row("paper-ratio", "1 bit allocation", "fixed V = 2000·B/85 KB (paper), s = 3, 10 bits",
        "wavelet"),
    Row("bits12", "1 bit allocation", "searched V, s; base mesh 12 bits", "wavelet"),
    Row("ssp", "3 displacement parametrization", "SSP targets (paper), normal frame", "wavelet"),
    Row("local", "3 displacement parametrization", "SSP targets, local frame (n, t, b)",
        "wavelet"),
    Row("xyz", "3 displacement parametrization", "SSP targets, xyz frame", "wavelet"),
    Row("local-normal", "3 displacement parametrization",
        "normal-ray targets, local frame (n, t, b)", "wavelet"),
    Row("no-lifting", "6 wavelet coder", "no lifting transform (predict = update = 0)",
        "wavelet"),
    Row("no-update", "6 wavelet coder", "lifting without update step (update = 0)", "wavelet"),
    Row("midpoint", "6 wavelet coder", "midpoint subdivision (paper's) instead of Loop",
        "wavelet"),
    Row("draco", "6 wavelet coder", "no wavelet coder: QS-DRC inside .nmc", "draco"),
    Row("wavelet-only", "7 codec choice", "wavelet only (no choice against QS-DRC)",
        "wavelet-only"),
)
REFERENCE_VARIANTS = {"nmc": "nmc (auto)", "qsdrc": "QS-DRC"}
ROW_KEYS = ("reference", *(r.key for r in ROWS))


def _rd_module():
    spec = importlib.util.spec_from_file_location("rd", Path(__file__).with_name("rd.py"))
    rd = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rd)
    return rd


def rd_run(mesh: str, codec: str, budget: int) -> Run | None:
    """The successful run of ``rd/<mesh>__<codec>.json`` at ``budget`` (None if absent)."""
    p = RD / f"{mesh}__{codec}.json"
    if not p.exists():
        return None
    return next((r for r in ResultsFile.load(p).runs if r.budget == budget and r.ok), None)


def _slim_config(cfg: dict) -> dict:
    """A run's config without the candidate list (kept in rd/*.json)."""
    return {k: v for k, v in cfg.items() if k != "candidates"}


def wavelet_params(row: Row, chosen: dict, budget: int):
    """The :class:`~nmc.codecs.wavelet.WaveletParams` of ``row`` given the auto run's ``chosen``
    config.

    ``chosen`` is the ``config`` of the rd nmc run (a wavelet configuration): its ``V``, ``s``,
    base coding and bits and its wavelet parameters (except the step, which is refitted) are
    kept, and only the row's lever is changed.
    """
    from nmc.codecs.wavelet import WaveletParams
    from nmc.rate import BASE_BYTES_PER_VERTEX
    from nmc.wavelet import WaveletConfig

    w = WaveletConfig(**chosen["wavelet"])
    base = WaveletParams(int(chosen["coarse_vertices"]), int(chosen["subdivisions"]),
                         chosen.get("base_coding", "draco"), int(chosen["base_bits"]), w,
                         chosen.get("targets", "normal"))
    if row.key == "control":
        return base
    if row.key == "fixed":
        return replace(base, coarse_vertices=int(round(0.4 * budget / BASE_BYTES_PER_VERTEX)),
                       subdivisions=3, base_bits=10)
    if row.key == "paper-ratio":
        return replace(base, coarse_vertices=int(round(2000 * budget / 85_000)),
                       subdivisions=3, base_bits=10)
    if row.key == "bits12":
        return replace(base, base_bits=12)
    if row.key == "ssp":
        return replace(base, targets="ssp", wavelet=replace(w, frame="normal"))
    if row.key in ("local", "xyz"):
        return replace(base, targets="ssp", wavelet=replace(w, frame=row.key))
    if row.key == "local-normal":
        return replace(base, targets="normal", wavelet=replace(w, frame="local"))
    if row.key == "no-lifting":
        return replace(base, wavelet=replace(w, predict=0.0, update=0.0))
    if row.key == "no-update":
        return replace(base, wavelet=replace(w, update=0.0))
    if row.key == "midpoint":
        return replace(base, wavelet=replace(w, scheme="midpoint"))
    raise KeyError(row.key)


class MeshJob:
    """One mesh: its remesher, QS-DRC search and metric, shared by every row and budget."""

    def __init__(self, name: str, samples: int) -> None:
        from nmc.metrics import ReferenceEvaluator
        from nmc.remesh import Remesher

        self.name = name
        self.mesh = _rd_module().load(name)
        self.ev = ReferenceEvaluator(self.mesh, samples=samples, seed=SEED)
        self.remesher = Remesher(self.mesh)
        self._search = None

    def score(self, data: bytes) -> dict:
        from nmc.decode import decompress

        return self.ev.evaluate(decompress(data)).to_json_dict()

    def run(self, row: Row, budget: int, auto: Run) -> dict:
        """Encode, decode and score ``row`` at ``budget``; ``auto`` is the rd nmc run there.

        Returns a flat record (``bytes``, metric keys, ``config``) for :meth:`Run.from_flat`.
        """
        from nmc.codecs.draco import encode_draco, qsdrc_search
        from nmc.rate import CompressConfig, compress, fit_wavelet_step

        chosen = auto.config
        if row.kind == "wavelet-only":
            if chosen.get("chosen_codec", chosen.get("codec")) == "wavelet":
                cfg = {**_slim_config(chosen), "source": "rd nmc run (auto chose wavelet)"}
                return {"bytes": auto.bytes, **auto.metrics, "config": cfg}
            enc = compress(self.mesh, CompressConfig(codec="wavelet", size=budget, seed=SEED,
                                                     progress=False), remesher=self.remesher)
            return {"bytes": enc.n_bytes, **self.score(enc.data),
                    "config": {**enc.params, "source": "encoded"}}
        if row.kind == "draco":
            if self._search is None:
                self._search = qsdrc_search(self.mesh, seed=SEED)
            enc = encode_draco(self.mesh, budget, seed=SEED, search=self._search)
            return {"bytes": enc.n_bytes, **self.score(enc.data), "config": enc.params}
        if chosen.get("codec") != "wavelet":
            raise ValueError(f"{self.name} @ {budget}: the auto run chose {chosen.get('codec')}, "
                             "not the wavelet coder; this row changes a wavelet lever")
        params = wavelet_params(row, chosen, budget)
        enc = fit_wavelet_step(self.remesher, params, budget)
        if enc is None:
            return {"bytes": None, "d_pm_x1e4": None, "d_norm_deg": None,
                    "config": {"error": "nothing fits the budget"}}
        return {"bytes": enc.n_bytes, **self.score(enc.data),
                "config": {k: v for k, v in enc.params.items() if k != "decimate_seconds"}}


def reference_rows(mesh: str, budget: int) -> list[Run]:
    """``nmc (auto)`` and ``QS-DRC`` runs copied from the rd results."""
    out = []
    for codec, variant in REFERENCE_VARIANTS.items():
        r = rd_run(mesh, codec, budget)
        if r is None:
            continue
        out.append(Run(mesh, codec, budget=budget, bytes=r.bytes, metrics=dict(r.metrics),
                       timings={"seconds": r.timings.get("encode_s"), "load": None},
                       decoded_faces=r.decoded_faces, lever="reference", variant=variant,
                       config={**_slim_config(r.config), "key": f"reference-{codec}",
                               "source": f"benchmarks/results/rd/{mesh}__{codec}.json"}))
    return out


def _save(doc: ResultsFile, path: Path) -> None:
    order = {k: i for i, k in enumerate(("reference-nmc", "reference-qsdrc",
                                         *(r.key for r in ROWS)))}
    doc.runs.sort(key=lambda r: (r.mesh, r.budget, order.get(r.config.get("key"), 99)))
    doc.save(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=",".join(DEFAULT_GRID))
    ap.add_argument("--budgets", default=None,
                    help="budgets in KB for every mesh (default: 16,32; igea 16)")
    ap.add_argument("--rows", default=",".join(ROW_KEYS), help=f"of {', '.join(ROW_KEYS)}")
    ap.add_argument("--samples", type=int, default=SAMPLES)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from tqdm.auto import tqdm

    keys = args.rows.split(",")
    bad = [k for k in keys if k not in ROW_KEYS]
    if bad:
        raise SystemExit(f"unknown rows {bad}; choose from {', '.join(ROW_KEYS)}")
    rows = [r for r in ROWS if r.key in keys]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = (ResultsFile.load(out) if out.exists()
           else ResultsFile("ablation", [], {"samples": args.samples}))
    if doc.meta.get("samples") != args.samples:
        raise SystemExit(f"{out} holds {doc.meta.get('samples')} samples, not {args.samples}; "
                         "give another --out")
    done = {(r.config.get("key"), r.mesh, r.budget) for r in doc.runs}
    for mesh in args.meshes.split(","):
        budgets = ([int(b) * 1000 for b in args.budgets.split(",")] if args.budgets
                   else [kb * 1000 for kb in DEFAULT_GRID.get(mesh, (16, 32))])
        budgets = [b for b in budgets if rd_run(mesh, "nmc", b) is not None]
        if not budgets:
            print(f"skip {mesh}: no rd/{mesh}__nmc.json run at these budgets")
            continue
        if "reference" in keys:
            for b in budgets:
                for r in reference_rows(mesh, b):
                    if (r.config["key"], mesh, b) not in done:
                        doc.runs.append(r)
                        done.add((r.config["key"], mesh, b))
            _save(doc, out)
        todo = [(row, b) for b in budgets for row in rows if (row.key, mesh, b) not in done]
        if not todo:
            continue
        t0 = time.perf_counter()
        job = MeshJob(mesh, args.samples)
        print(f"{mesh}: loaded, metric reference ready ({time.perf_counter() - t0:.1f} s, "
              f"load {os.getloadavg()[0]:.2f})", flush=True)
        bar = tqdm(todo, desc=mesh, unit="row")
        current = None
        for row, b in bar:
            if b != current:  # remeshes of one budget are shared by its rows
                job.remesher.clear_remeshes()
                current = b
            auto = rd_run(mesh, "nmc", b)
            t1 = time.perf_counter()
            try:
                res = job.run(row, b, auto)
            except Exception as e:  # noqa: BLE001 - recorded per row, the others go on
                res = {"bytes": None, "error": f"{type(e).__name__}: {e}"}
            res["config"] = {**res.get("config", {}), "key": row.key}
            rec = Run.from_flat({**res, "seconds": time.perf_counter() - t1,
                                 "load": os.getloadavg()[0]}, mesh=mesh, codec="nmc",
                                budget=b, lever=row.lever, variant=row.variant)
            doc.runs.append(rec)
            _save(doc, out)
            txt = (f"{rec.bytes:>6} B  d_pm {rec.d_pm:6.3f} (auto {auto.d_pm:6.3f})  "
                   f"d_norm {rec.d_norm:5.2f}" if rec.ok else f"failed: {rec.error}")
            bar.write(f"{mesh:>10} {b // 1000:>3} KB  {row.key:<12} {txt}  "
                      f"{rec.timings['seconds']:6.1f} s  load {rec.timings['load']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
