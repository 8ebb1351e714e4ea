"""The results schema of nmc's codec benchmarks: one :class:`Run` per coded mesh, one
:class:`ResultsFile` per JSON file (documented in ``benchmarks/README.md``).

A run is one mesh coded by one codec (or one variant of it) at one budget, decoded and measured::

    {"schema": 1, "benchmark": "rd", "meta": {...},
     "runs": [{"mesh": "armadillo", "codec": "nmc", "budget": 16000, "bytes": 15979,
               "metrics": {"d_pm_x1e4": 4.31, "d_norm_deg": 7.55, "hausdorff_x1e4": 33.4},
               "timings": {"encode_s": 40.2, "decode_s": 0.3, "peak_mb": 900.0},
               "decoded_faces": 140800, "config": {...},
               "lever": null, "variant": null, "error": null}, ...]}

:meth:`ResultsFile.load` also reads the shapes the benchmarks wrote before this schema (rd,
ablation levers, neural levers, wavelet ablation, subdivision, weight bits, paper reproduction,
QS-DRC baseline, storage, field training variants) and upgrades them in memory, so old files keep
working without being rewritten. Files that are not codec runs (timings, fuzzing, remeshing
quality) are listed in :data:`NOT_RUN_FILES` (whole folders in :data:`NOT_RUN_FOLDERS`); loading
one raises :class:`NotRunResultsError`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

SCHEMA_VERSION = 1

#: Metric keys of a run (``nmc.metrics`` names): the first two are the paper's.
METRIC_KEYS = ("d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4")
#: Keys of old flat records that are timings (seconds) or resources of the measurement.
TIMING_KEYS = ("encode_s", "decode_s", "eval_s", "eval_seconds", "seconds", "train_s",
               "fit_seconds", "peak_mb", "load")

#: Result files (relative to ``benchmarks/results``) that are not codec runs, with what they hold.
NOT_RUN_FILES = {
    "bm_manifold.json": "mesh repair counts and times (benchmarks/bm_manifold.py)",
    "decode.json": "decode throughput against DracoPy (benchmarks/bm_decode.py)",
    "entropy_real_armadillo.json": "entropy coder sizes on real symbols (benchmarks/bm_entropy.py)",
    "fuzz_cli.json": "command-line fuzzing counts (benchmarks/bm_fuzz_cli.py)",
    "field_speed.json": "training throughput in steps/s (benchmarks/bm_field_speed.py)",
    "fuzz_decoder.json": "decoder fuzzing counts (benchmarks/bm_fuzz_decoder.py)",
    "metrics_armadillo.json": "metric evaluation times (benchmarks/bm_metrics.py)",
    "scale.json": "pipeline stage times on a large mesh (benchmarks/bm_scale.py)",
    "ssp_golden_bunny.json": "SSP remesh checks (benchmarks/bm_golden_bunny.py)",
    "ssp_quality.json": "SSP remesh quality and times (benchmarks/bm_ssp_quality.py)",
    "ssp_speed.json": "SSP remesh times (benchmarks/bm_ssp_speed.py)",
    "web_conformance.json": "JavaScript decoder against the Python one on a corpus "
                            "(benchmarks/bm_web_conformance.py)",
    "web_decode.json": "JavaScript decode throughput against draco3d "
                       "(benchmarks/bm_web_decode.mjs)",
    "web_fuzz.json": "JavaScript decoder fuzzing counts (benchmarks/bm_web_fuzz.py)",
}

#: Folders of ``benchmarks/results`` whose files are not codec runs, with what they hold.
NOT_RUN_FOLDERS = {
    "effort_tables": "whole-search candidate tables of nmc compress --json, the input of "
                     "benchmarks/fit_effort.py",
}


class NotRunResultsError(ValueError):
    """The JSON file holds measurements that are not codec runs (see :data:`NOT_RUN_FILES`)."""


def _num(x) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass
class Run:
    """One mesh coded, decoded and measured.

    Attributes
    ----------
    mesh : str
        Name of the original (file stem in ``../shared/meshes``, or ``example``).
    codec : str
        ``nmc`` (rate control over every coder), ``nmc-wavelet``, ``nmc-neural``, ``qsdrc``,
        ``ngf``, or the coder an ablation variant runs.
    budget : int or None
        Requested size in bytes; None for runs at a fixed configuration without a budget.
    bytes : int or None
        Size of the coded file; None when nothing was written (failed run).
    metrics : dict of str to float or None
        At least ``d_pm_x1e4`` and ``d_norm_deg`` for a successful run (:data:`METRIC_KEYS`);
        a benchmark may add its own (e.g. ``d_pm_x1e4_float_act``).
    timings : dict of str to float or None
        Seconds (keys ending in ``_s``: ``encode_s``, ``decode_s``, ``eval_s``, ``train_s``,
        ``seconds`` for a whole row), ``peak_mb`` (peak resident memory) and ``load`` (1-minute
        load average while measuring).
    decoded_faces : int or None
        Faces of the decoded mesh.
    config : dict
        Everything needed to reproduce or explain the run (codec parameters, chosen
        configuration, candidates, training settings, sizes of the file's sections).
    lever, variant : str or None
        Ablation rows: the lever changed and the variant's name (None in rate–distortion runs).
    error : str or None
        Why the run failed (``"TypeName: message"``); then ``bytes`` and ``metrics`` may be empty.
    """

    mesh: str
    codec: str
    budget: int | None = None
    bytes: int | None = None
    metrics: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    decoded_faces: int | None = None
    config: dict = field(default_factory=dict)
    lever: str | None = None
    variant: str | None = None
    error: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.mesh, str) or not isinstance(self.codec, str):
            raise ValueError(f"a run needs string mesh and codec, got {self.mesh!r}, "
                             f"{self.codec!r}")
        self.budget = None if self.budget is None else int(self.budget)
        self.bytes = None if self.bytes is None else int(self.bytes)
        self.decoded_faces = None if self.decoded_faces is None else int(self.decoded_faces)
        self.metrics = {k: _num(v) for k, v in self.metrics.items()}
        self.timings = {k: _num(v) for k, v in self.timings.items()}

    @property
    def d_pm(self) -> float | None:
        """``metrics["d_pm_x1e4"]``: d_pm ×1e4 (None = not measured or failed)."""
        return self.metrics.get("d_pm_x1e4")

    @property
    def d_norm(self) -> float | None:
        """``metrics["d_norm_deg"]``: d_norm in degrees."""
        return self.metrics.get("d_norm_deg")

    @property
    def ok(self) -> bool:
        """No error and a measured d_pm."""
        return self.error is None and self.d_pm is not None

    @property
    def over_budget(self) -> bool:
        return self.budget is not None and self.bytes is not None and self.bytes > self.budget

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Run:
        names = set(cls.__dataclass_fields__)
        extra = sorted(set(d) - names)
        if extra:
            raise ValueError(f"unknown run fields {extra}; schema {SCHEMA_VERSION} has "
                             f"{sorted(names)}")
        return cls(**d)

    @classmethod
    def from_flat(cls, rec: dict, **defaults) -> Run:
        """A run from a flat record of the older shapes: metric and timing keys are sorted out of
        it, known identity keys become fields, the rest goes to ``config``.

        ``defaults`` give fields the record lacks (e.g. ``mesh`` and ``codec`` of its file).
        """
        rec = dict(rec)
        config = dict(rec.pop("config", None) or {})
        metrics = {k: rec.pop(k) for k in list(rec)
                   if k in METRIC_KEYS and (rec[k] is None or isinstance(rec[k], (int, float)))}
        for k in METRIC_KEYS:  # some writers kept a metric inside the config
            if k not in metrics and isinstance(config.get(k), (int, float)):
                metrics[k] = config.pop(k)
        timings = {k: rec.pop(k) for k in list(rec)
                   if k in TIMING_KEYS and (rec[k] is None or isinstance(rec[k], (int, float)))}
        fields = {k: rec.pop(k) for k in ("mesh", "codec", "budget", "bytes", "lever",
                                          "variant", "error", "decoded_faces") if k in rec}
        if rec.pop("fits", True) is False and "error" not in fields:
            fields["error"] = "does not fit the budget"
        if "error" not in fields and isinstance(config.get("error"), str):
            fields["error"] = config.pop("error")  # older ablation rows kept it in the config
        config.update(rec)
        args = {**defaults, **fields}
        return cls(metrics=metrics, timings=timings, config=config, **args)


@dataclass
class ResultsFile:
    """A JSON file of runs.

    Attributes
    ----------
    benchmark : str
        What wrote it (``rd``, ``ablation``, ``neural_levers``, ``wavelet_ablation``,
        ``subdivision``, ``weight_bits``, ``paper_reproduction``, ``baseline``, ``storage``,
        ``field``, ``ngf``).
    runs : list of Run
    meta : dict
        Context shared by every run: ``samples`` (metric samples per direction), ``vertices`` /
        ``faces`` of the original when the file holds one mesh, epochs, command line, ...
    schema : int
    """

    benchmark: str
    runs: list[Run] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    schema: int = SCHEMA_VERSION

    def to_dict(self) -> dict:
        return {"schema": self.schema, "benchmark": self.benchmark, "meta": self.meta,
                "runs": [r.to_dict() for r in self.runs]}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    def save(self, path: Path) -> Path:
        """Write the file atomically (a reader never sees half of it)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(self.to_json())
        tmp.replace(path)
        return path

    def upsert(self, run: Run, *, key=None) -> None:
        """Add ``run``, replacing a run with the same ``key(run)`` (default: lever, variant,
        mesh, codec, budget)."""
        key = key or _identity
        k = key(run)
        self.runs = [r for r in self.runs if key(r) != k] + [run]

    def has(self, **fields) -> bool:
        """Whether a run matches every ``field=value`` given."""
        return any(all(getattr(r, k) == v for k, v in fields.items()) for r in self.runs)

    @classmethod
    def from_dict(cls, doc: dict, name: str = "") -> ResultsFile:
        """Parse a document of this schema, or upgrade an older shape (``name``: its file name,
        which some old shapes need)."""
        if not isinstance(doc, dict):
            raise ValueError(f"{name or 'results'}: expected a JSON object, got "
                             f"{type(doc).__name__}")
        if "schema" in doc:
            if doc["schema"] != SCHEMA_VERSION:
                raise ValueError(f"{name}: schema {doc['schema']} is not {SCHEMA_VERSION}; "
                                 "update benchmarks/results_schema.py")
            return cls(doc["benchmark"], [Run.from_dict(r) for r in doc.get("runs", [])],
                       dict(doc.get("meta", {})))
        return _upgrade(doc, name)

    @classmethod
    def open(cls, path: Path, benchmark: str, meta: dict | None = None) -> ResultsFile:
        """The runs stored at ``path`` (to add to), or a new empty file of ``benchmark``."""
        path = Path(path)
        return cls.load(path) if path.exists() else cls(benchmark, [], dict(meta or {}))

    @classmethod
    def load(cls, path: Path) -> ResultsFile:
        """Read ``path`` (any shape :meth:`from_dict` knows)."""
        path = Path(path)
        if path.name in NOT_RUN_FILES and path.parent.name == "results":
            raise NotRunResultsError(f"{path} holds {NOT_RUN_FILES[path.name]}, not codec runs")
        if path.parent.name in NOT_RUN_FOLDERS and path.parent.parent.name == "results":
            raise NotRunResultsError(f"{path} holds {NOT_RUN_FOLDERS[path.parent.name]}, not "
                                     "codec runs")
        return cls.from_dict(json.loads(path.read_text()), path.name)


def _lever_codec(row: dict, default: str) -> str:
    """The codec of an old ablation row: reference rows name it in their key."""
    key = str(row.get("key", ""))
    return key[len("reference-"):] if key.startswith("reference-") else default


def _identity(r: Run) -> tuple:
    return (r.lever, r.variant, r.mesh, r.codec, r.budget)


# --- the shapes written before schema 1 ---------------------------------------------------------


def _upgrade(doc: dict, name: str) -> ResultsFile:
    meta = {k: v for k, v in doc.items() if k not in ("runs", "rows", "failures")}
    if "runs" in doc:  # rd/<mesh>__<codec>.json (benchmarks/rd.py, ngf_reference.py)
        base = {"mesh": doc["mesh"], "codec": doc["codec"]}
        runs = [Run.from_flat(r, **base) for r in doc["runs"]]
        runs += [Run.from_flat(f, **base) for f in doc.get("failures", [])]
        return ResultsFile("ngf" if doc["codec"] == "ngf" else "rd", runs, meta)
    rows = doc.get("rows")
    if rows is None:
        raise ValueError(f"{name}: neither 'runs' nor 'rows'; not a results file of the "
                         "codec benchmarks")
    if isinstance(rows, dict):  # field_armadillo.json: {variant: record}
        runs = []
        for variant, r in rows.items():
            r = dict(r)
            if "d_norm" in r:
                r["d_norm_deg"] = r.pop("d_norm")
            runs.append(Run.from_flat(r, mesh="armadillo", codec="field", variant=variant))
        return ResultsFile("field", runs, meta)
    mesh = str(doc.get("mesh", "")).rsplit(".", 1)[0] if "mesh" in doc else None
    first = rows[0] if rows else {}
    if name.startswith("weight_bits") or "weight_bits" in first and "lever" not in first:
        runs = [Run.from_flat(r, mesh=mesh, codec="nmc-neural", variant=f"{r['weight_bits']} bits")
                for r in rows]
        return ResultsFile("weight_bits", runs, meta)
    if name.startswith("wavelet_"):
        cfg = {"coarse_vertices": doc.get("coarse"), "subdivisions": doc.get("levels")}
        runs = []
        for r in rows:
            run = Run.from_flat(r, mesh=mesh, codec="nmc-wavelet", budget=doc.get("budget"))
            run.config = {**cfg, **run.config}
            runs.append(run)
        return ResultsFile("wavelet_ablation", runs, meta)
    if "preset" in first and "sections" in first:  # paper_armadillo.json
        runs = [Run.from_flat(r, mesh=mesh, codec="nmc-neural", variant=r["preset"])
                for r in rows]
        return ResultsFile("paper_reproduction", runs, meta)
    if "file_bytes" in first:  # storage.json
        runs = []
        for r in rows:
            r = dict(r)
            r["bytes"] = r.pop("file_bytes")
            r["d_pm_x1e4"] = r.get("d_pm_x1e4_act8")
            runs.append(Run.from_flat(r, mesh=mesh, codec="nmc-neural", variant=r["preset"]))
        return ResultsFile("storage", runs, meta)
    if "decimator" in first:  # baseline_armadillo.json (QS-DRC search)
        runs = []
        for r in rows:
            r = dict(r)
            r["decoded_faces"] = r.pop("faces", None)
            r["budget_label"], r["budget"] = r.get("budget"), r.pop("budget_bytes")
            runs.append(Run.from_flat(r, mesh=mesh, codec="qsdrc"))
        return ResultsFile("baseline", runs, meta)
    if name.startswith("subdivision") or "subdivisions" in first and "lever" not in first:
        return ResultsFile("subdivision",
                           [Run.from_flat(r, codec="nmc-wavelet") for r in rows], meta)
    if "lever" in first or not rows:  # levers.json / neural_levers.json
        neural = name.startswith("neural")
        runs = [Run.from_flat(r, mesh=r.get("mesh", mesh), codec=r.get("codec") or _lever_codec(
            r, "nmc-neural" if neural else "nmc")) for r in rows]
        return ResultsFile("neural_levers" if neural else "ablation", runs, meta)
    raise ValueError(f"{name}: rows of an unknown shape (keys {sorted(first)}); add a reader to "
                     "benchmarks/results_schema.py")
