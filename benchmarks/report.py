"""Rate–distortion report: tables, BD-rate, RD plots, runtimes and renders (paper §4, Tables 1–2).

Reads every ``benchmarks/results/rd/<mesh>__<codec>.json`` written by ``benchmarks/rd.py`` and
``benchmarks/ngf_reference.py`` (through ``benchmarks/results_schema.py``, which also reads the
shapes written before it) and writes ``benchmarks/results/REPORT.md`` with

* one table per metric layout of the paper: rows mesh × codec, columns budgets, cells
  ``d_pm ×1e4 / d_norm °`` with the actual size in bytes; the best ``d_pm`` per (mesh, budget)
  in bold; runs at sizes outside the budget grid (the NGF models) in an extra column;
* the Bjøntegaard delta rate (BD-rate) of each nmc codec against QS-DRC per mesh, for d_pm and
  for d_norm separately: log-rate is interpolated as a function of distortion on each curve
  (monotone piecewise-cubic Hermite by default, or the classic cubic polynomial), and the mean
  log-rate difference over the overlapping distortion interval is reported as a percentage
  (negative: nmc needs fewer bytes for the same distortion);
* per (mesh, budget) wins and losses of nmc against QS-DRC on d_pm at the same budget;
* one RD plot per mesh (``rd_<mesh>.png``: x = KB, y = d_pm ×1e4 on a log scale, all codecs);
* after the BD-rate, the ablations when their files exist in
  ``benchmarks/results/ablation`` (``--ablation``): the lever table of ``levers.json``
  (``benchmarks/bm_ablation.py``; one row per lever and variant, one column per mesh@budget,
  the change of d_pm against nmc (auto)), the neural levers of ``neural_levers.json`` (same
  schema, against its ``baseline`` row), the wavelet-coder and weight-bit tables;
* a runtime table (encode s, decode s, peak MB; means over budgets);
* with ``--renders``, one image per mesh ``render_<mesh>.png`` (original | nmc | QS-DRC) from
  decoded meshes saved as ``benchmarks/results/rd/meshes/<mesh>__<codec>__<budget>.ply``.

``--readme README.md`` also replaces the text between ``<!-- results:begin -->`` and
``<!-- results:end -->`` in that file with a compact results section.

Usage::

    python benchmarks/report.py [--results benchmarks/results/rd] [--out benchmarks/results]
                                [--readme README.md] [--renders] [--render-budget KB]
                                [--bd-method pchip|cubic] [--ablation FOLDER]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import NotRunResultsError, ResultsFile, Run  # noqa: E402

from nmc.errors import ConfigError, NMCError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "rd"
OUT = REPO / "benchmarks" / "results"
BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"

#: display order and names of the codecs
CODEC_ORDER = ("nmc", "nmc-wavelet", "nmc-neural", "qsdrc", "ngf")
CODEC_LABEL = {"nmc": "nmc", "nmc-wavelet": "nmc-wavelet", "nmc-neural": "nmc-neural",
               "qsdrc": "QS-DRC", "ngf": "NGF"}
ANCHOR = "qsdrc"
NMC_CODECS = ("nmc", "nmc-wavelet", "nmc-neural")
METRICS = (("d_pm_x1e4", "d_pm"), ("d_norm_deg", "d_norm"))


class ReportError(NMCError):
    """The results or the README cannot be turned into a report as asked."""


class MissingMarkersError(ReportError):
    """The README lacks the results markers."""


# --- loading ----------------------------------------------------------------------------------


@dataclass
class Series:
    """All runs of one codec on one mesh.

    Attributes
    ----------
    mesh, codec : str
    runs : list of Run
        Successful runs sorted by budget (``benchmarks/results_schema.py``).
    failures : list of Run
        Runs that failed (``error`` set).
    faces : int or None
        Face count of the original mesh.
    samples : int or None
        Metric samples per direction.
    """

    mesh: str
    codec: str
    runs: list[Run]
    failures: list[Run] = field(default_factory=list)
    faces: int | None = None
    samples: int | None = None

    def by_budget(self) -> dict[int, Run]:
        return {int(r.budget): r for r in self.runs}


def load_results(folder: Path) -> list[Series]:
    """Read every ``<mesh>__<codec>.json`` in ``folder`` through the results schema.

    Returns
    -------
    list of Series, ordered by mesh name and then ``CODEC_ORDER``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ReportError(f"no results folder {folder}: run benchmarks/rd.py first")
    out = []
    for p in sorted(folder.glob("*__*.json")):
        try:
            doc = ResultsFile.load(p)
        except json.JSONDecodeError as e:
            raise ReportError(f"{p} is not valid JSON ({e}); a run may still be writing it, "
                              "re-run the report when it has finished") from e
        except (ValueError, KeyError, TypeError) as e:
            raise ReportError(f"{p} does not follow benchmarks/results_schema.py ({e})") from e
        groups: dict[tuple[str, str], list[Run]] = {}
        for r in doc.runs:
            groups.setdefault((r.mesh, r.codec), []).append(r)
        for (mesh, codec), runs in groups.items():
            ok = sorted((r for r in runs if r.ok and r.budget is not None),
                        key=lambda r: r.budget)
            failed = [r for r in runs if not r.ok]
            out.append(Series(mesh, codec, ok, failed, doc.meta.get("faces"),
                              doc.meta.get("samples")))
    rank = {c: i for i, c in enumerate(CODEC_ORDER)}
    out.sort(key=lambda s: (s.mesh, rank.get(s.codec, len(rank)), s.codec))
    return out


def _meshes(series: Iterable[Series]) -> list[str]:
    return sorted({s.mesh for s in series})


def _find(series: Sequence[Series], mesh: str, codec: str) -> Series | None:
    for s in series:
        if s.mesh == mesh and s.codec == codec:
            return s
    return None


# --- BD-rate ----------------------------------------------------------------------------------


def _pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Fritsch–Carlson monotone slopes of the piecewise-cubic Hermite interpolant, (n,)."""
    h = np.diff(x)
    delta = np.diff(y) / h
    n = len(x)
    d = np.zeros(n)
    if n == 2:
        d[:] = delta[0]
        return d
    for k in range(1, n - 1):
        if delta[k - 1] * delta[k] > 0:
            w1 = 2 * h[k] + h[k - 1]
            w2 = h[k] + 2 * h[k - 1]
            d[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k])
    # one-sided three-point end slopes, limited to keep the shape
    for end, (h0, h1, d0, d1) in (
        (0, (h[0], h[1], delta[0], delta[1])),
        (n - 1, (h[-1], h[-2], delta[-1], delta[-2])),
    ):
        s = ((2 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        if np.sign(s) != np.sign(d0):
            s = 0.0
        elif np.sign(d0) != np.sign(d1) and abs(s) > abs(3 * d0):
            s = 3 * d0
        d[end] = s
    return d


def _pchip_integral(x: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """Exact integral over [lo, hi] (inside [x0, xn]) of the PCHIP interpolant of (x, y)."""
    d = _pchip_slopes(x, y)

    def primitive(t: float) -> float:
        # integral from x[0] to t
        k = int(np.clip(np.searchsorted(x, t, side="right") - 1, 0, len(x) - 2))
        h = x[k + 1] - x[k]
        full = np.diff(x)[:k] * (y[:k] + y[1:k + 1]) / 2 \
            + np.diff(x)[:k] ** 2 * (d[:k] - d[1:k + 1]) / 12
        s = (t - x[k]) / h
        # integral over [0, s] of the Hermite basis functions, times h
        h00 = s - s ** 3 + s ** 4 / 2
        h10 = s ** 2 / 2 - 2 * s ** 3 / 3 + s ** 4 / 4
        h01 = s ** 3 - s ** 4 / 2
        h11 = -s ** 3 / 3 + s ** 4 / 4
        part = h * (h00 * y[k] + h10 * h * d[k] + h01 * y[k + 1] + h11 * h * d[k + 1])
        return float(full.sum() + part)

    return primitive(hi) - primitive(lo)


def _prepare(rate: Sequence[float], dist: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Distortion (sorted, unique) and mean log-rate at each distortion."""
    r = np.asarray(rate, dtype=np.float64)
    d = np.asarray(dist, dtype=np.float64)
    ok = np.isfinite(r) & np.isfinite(d) & (r > 0)
    r, d = r[ok], d[ok]
    order = np.argsort(d, kind="stable")
    d, lr = d[order], np.log(r[order])
    uniq, inv = np.unique(d, return_inverse=True)
    lr_mean = np.bincount(inv, weights=lr) / np.bincount(inv)
    return uniq, lr_mean


def bd_rate(rate_test: Sequence[float], dist_test: Sequence[float],
            rate_anchor: Sequence[float], dist_anchor: Sequence[float], *,
            method: str = "pchip", min_points: int | None = None) -> float | None:
    """Bjøntegaard delta rate of a test curve against an anchor curve, in percent.

    Log-rate is interpolated as a function of distortion on each curve, both interpolants are
    integrated over the overlap of the two distortion ranges, and the mean difference is turned
    back into a rate ratio: ``100 * (exp(mean(ln R_test - ln R_anchor)) - 1)``. A negative value
    means the test codec needs that many percent fewer bytes for the same distortion. Works for
    any distortion (lower is better or higher is better alike).

    Parameters
    ----------
    rate_test, dist_test : (N,) float
        Sizes (any unit, > 0) and distortions of the test codec's runs.
    rate_anchor, dist_anchor : (M,) float
        The same for the anchor codec.
    method : {"pchip", "cubic"}
        ``"pchip"``: monotone piecewise-cubic Hermite interpolation (Fritsch–Carlson), exact
        integral; ``"cubic"``: the classic least-squares cubic polynomial in distortion.
    min_points : int, optional
        Distinct distortions each curve needs (default 3 for pchip, 4 for cubic).

    Returns
    -------
    float or None
        ``None`` when a curve has fewer than ``min_points`` distinct points or the distortion
        ranges do not overlap.
    """
    if method not in ("pchip", "cubic"):
        raise ConfigError(f"BD-rate method must be 'pchip' or 'cubic', got {method!r}")
    need = min_points if min_points is not None else (3 if method == "pchip" else 4)
    xa, ya = _prepare(rate_test, dist_test)
    xb, yb = _prepare(rate_anchor, dist_anchor)
    if len(xa) < need or len(xb) < need:
        return None
    lo, hi = max(xa[0], xb[0]), min(xa[-1], xb[-1])
    if not hi > lo:
        return None
    if method == "pchip":
        ia = _pchip_integral(xa, ya, lo, hi)
        ib = _pchip_integral(xb, yb, lo, hi)
    else:
        pa = np.polyint(np.polyfit(xa, ya, 3))
        pb = np.polyint(np.polyfit(xb, yb, 3))
        ia = np.polyval(pa, hi) - np.polyval(pa, lo)
        ib = np.polyval(pb, hi) - np.polyval(pb, lo)
    mean_diff = (ia - ib) / (hi - lo)
    return float(100.0 * (math.exp(mean_diff) - 1.0))


@dataclass(frozen=True)
class BDRow:
    """BD-rate of one codec against the anchor on one mesh (percent, or None for n/a)."""

    mesh: str
    codec: str
    d_pm: float | None
    d_norm: float | None
    points: int
    anchor_points: int


def bd_table(series: Sequence[Series], method: str = "pchip",
             max_budget: int | None = None, min_budget: int | None = None) -> list[BDRow]:
    """BD-rate of every nmc codec against QS-DRC, per mesh that has both.

    ``min_budget`` and ``max_budget`` (bytes) keep only the runs whose requested budget is in
    that range, on both curves (the goals are stated over 8–85, 8–32 and 85–260 KB).
    """
    rows = []

    def runs(s: Series) -> list[Run]:
        return [r for r in s.runs if (max_budget is None or r.budget <= max_budget)
                and (min_budget is None or r.budget >= min_budget)]

    for mesh in _meshes(series):
        anchor = _find(series, mesh, ANCHOR)
        if anchor is None:
            continue
        a = runs(anchor)
        for codec in NMC_CODECS:
            test = _find(series, mesh, codec)
            if test is None:
                continue
            t = runs(test)
            vals = []
            for key, _ in METRICS:
                vals.append(bd_rate([r.bytes for r in t], [r.metrics[key] for r in t],
                                    [r.bytes for r in a], [r.metrics[key] for r in a],
                                    method=method))
            rows.append(BDRow(mesh, codec, vals[0], vals[1], len(t), len(a)))
    return rows


# --- comparisons ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """nmc against QS-DRC on d_pm at one (mesh, budget)."""

    mesh: str
    budget: int
    nmc: float
    qsdrc: float

    @property
    def result(self) -> str:
        if self.nmc < self.qsdrc:
            return "win"
        return "loss" if self.nmc > self.qsdrc else "tie"


def outcomes(series: Sequence[Series], codec: str = "nmc") -> list[Outcome]:
    """Per (mesh, budget) where both ``codec`` and QS-DRC have a run, compare their d_pm."""
    out = []
    for mesh in _meshes(series):
        a, b = _find(series, mesh, codec), _find(series, mesh, ANCHOR)
        if a is None or b is None:
            continue
        ra, rb = a.by_budget(), b.by_budget()
        for budget in sorted(set(ra) & set(rb)):
            out.append(Outcome(mesh, budget, ra[budget].d_pm, rb[budget].d_pm))
    return out


def wins_line(series: Sequence[Series], codec: str = "nmc") -> str:
    """One sentence listing where ``codec`` beats and where it loses to QS-DRC on d_pm."""
    res = outcomes(series, codec)
    if not res:
        return f"No (mesh, budget) has both {codec} and QS-DRC results yet."

    def fmt(items: list[Outcome]) -> str:
        return ", ".join(f"{o.mesh} @ {_kb(o.budget)} ({_small(o.nmc, 2)} vs "
                         f"{_small(o.qsdrc, 2)})" for o in items) or "none"

    wins = [o for o in res if o.result == "win"]
    losses = [o for o in res if o.result == "loss"]
    ties = [o for o in res if o.result == "tie"]
    line = (f"On d_pm ×1e4 at the same budget, {codec} beats QS-DRC in {len(wins)} of {len(res)} "
            f"(mesh, budget) pairs: {fmt(wins)}. It loses in {len(losses)}: {fmt(losses)}.")
    if ties:
        line += f" Ties: {fmt(ties)}."
    return line


# --- tables -----------------------------------------------------------------------------------


def _kb(nbytes: float) -> str:
    kb = nbytes / 1000.0
    return f"{kb:.0f} KB" if abs(kb - round(kb)) < 1e-9 else f"{kb:.1f} KB"


def _num(x: float | None, fmt: str = "{:.2f}") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)


def _grid_budgets(series: Sequence[Series], mesh: str | None = None) -> list[int]:
    """Budgets of the grid: those of every codec except NGF, whose sizes are fixed."""
    return sorted({int(r.budget) for s in series if s.codec != "ngf"
                   and (mesh is None or s.mesh == mesh) for r in s.runs}
                  | {int(f.budget) for s in series if s.codec != "ngf"
                     and (mesh is None or s.mesh == mesh) for f in s.failures
                     if f.budget is not None})


def rd_table(series: Sequence[Series], *, with_bytes: bool = True) -> str:
    """Markdown table: rows mesh × codec, columns budgets, cells ``d_pm / d_norm``.

    The best d_pm of each (mesh, budget) column is bold; a run over its budget is marked ``!``;
    runs at sizes outside the grid (NGF) are listed in the last column.
    """
    budgets = _grid_budgets(series)
    has_other = any(int(r.budget) not in budgets for s in series for r in s.runs)
    head = ["mesh (faces)", "codec", *[_kb(b) for b in budgets]]
    if has_other:
        head.append("other sizes")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for mesh in _meshes(series):
        ms = [s for s in series if s.mesh == mesh]
        best = {}
        for b in budgets:
            vals = [s.by_budget()[b].d_pm for s in ms if b in s.by_budget()]
            best[b] = min(vals) if len(vals) > 1 else None
        faces = next((s.faces for s in ms if s.faces), None)
        for i, s in enumerate(ms):
            name = (f"{mesh} ({faces:,})" if faces else mesh) if i == 0 else ""
            cells = [name, CODEC_LABEL.get(s.codec, s.codec)]
            runs = s.by_budget()
            failed = {int(f.budget) for f in s.failures if f.budget is not None}
            for b in budgets:
                if b in runs:
                    cells.append(_cell(runs[b], bold=best[b] is not None
                                       and runs[b].d_pm == best[b], with_bytes=with_bytes))
                else:
                    cells.append("failed" if b in failed else "")
            if has_other:
                other = [r for bud, r in runs.items() if bud not in budgets]
                cells.append("; ".join(_cell(r, with_bytes=True, at=True) for r in other))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _small(x: float, decimals: int) -> str:
    """``x`` with ``decimals`` decimals, or with as many as two significant digits need where
    fewer than two would show (0.0019, not 0.00); always fixed-point."""
    if x == 0 or not math.isfinite(x) or abs(x) >= 10.0 ** (1 - decimals):
        return f"{x:.{decimals}f}"
    return f"{x:.{max(decimals, 1 - math.floor(math.log10(abs(x))))}f}"


def _cell(run: Run, *, bold: bool = False, with_bytes: bool = True, at: bool = False) -> str:
    pm = _small(run.d_pm, 2)
    if bold:
        pm = f"**{pm}**"
    txt = f"{pm} / {_small(run.d_norm, 1)}°"
    if at:
        return f"{txt} @ {run.bytes:,} B"
    if run.over_budget:
        txt += " !"
    if with_bytes:
        txt += f" ({run.bytes:,} B)"
    return txt


def decoded_faces(run: Run) -> int | None:
    """Faces of the run's decoded mesh: ``Run.decoded_faces``, or a QS-DRC run's ``faces``."""
    if run.decoded_faces is not None:
        return run.decoded_faces
    faces = run.config.get("faces") if run.codec == "qsdrc" else None
    return int(faces) if isinstance(faces, (int, float)) else None


def faces_table(series: Sequence[Series]) -> str:
    """Markdown table of decoded faces: rows mesh × codec, columns budgets.

    Cells are the face count and its ratio to the original's; runs without a count are blank,
    and series without any are left out (an empty string when none has one).
    """
    known = [s for s in series if any(decoded_faces(r) is not None for r in s.runs)]
    if not known:
        return ""
    budgets = _grid_budgets(known)
    head = ["mesh (faces)", "codec", *[_kb(b) for b in budgets]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for mesh in _meshes(known):
        ms = [s for s in known if s.mesh == mesh]
        faces = next((s.faces for s in ms if s.faces), None)
        for i, s in enumerate(ms):
            name = (f"{mesh} ({faces:,})" if faces else mesh) if i == 0 else ""
            cells = [name, CODEC_LABEL.get(s.codec, s.codec)]
            runs = s.by_budget()
            for b in budgets:
                n = decoded_faces(runs[b]) if b in runs else None
                if n is None:
                    cells.append("")
                else:
                    cells.append(f"{n:,}" + (f" ({n / faces:.1f}×)" if faces else ""))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bd_markdown(rows: Sequence[BDRow], method: str) -> str:
    """Markdown table of BD-rates."""
    fit = ("monotone piecewise-cubic (PCHIP)" if method == "pchip"
           else "cubic polynomial")
    lines = [f"BD-rate against QS-DRC (log-rate vs distortion, {fit} fit over the overlapping "
             "distortion interval; negative = fewer bytes than QS-DRC at equal distortion; "
             "n/a = fewer common points than the fit needs or no overlap).", "",
             "| mesh | codec | BD-rate (d_pm) | BD-rate (d_norm) | runs (codec / QS-DRC) |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.mesh} | {CODEC_LABEL.get(r.codec, r.codec)} | "
                     f"{_num(r.d_pm, '{:+.1f}%')} | {_num(r.d_norm, '{:+.1f}%')} | "
                     f"{r.points} / {r.anchor_points} |")
    if not rows:
        lines.append("| (no mesh has both an nmc codec and QS-DRC) | | | | |")
    return "\n".join(lines)


def runtime_table(series: Sequence[Series]) -> str:
    """Markdown table of mean encode s, decode s and peak MB per mesh × codec."""
    lines = ["| mesh | codec | runs | encode s | decode s | peak MB |", "|---|---|---|---|---|---|"]

    def mean(vals: list) -> float | None:
        v = [float(x) for x in vals if x is not None]
        return sum(v) / len(v) if v else None

    for s in series:
        lines.append(
            f"| {s.mesh} | {CODEC_LABEL.get(s.codec, s.codec)} | {len(s.runs)} | "
            f"{_num(mean([r.timings.get('encode_s') for r in s.runs]), '{:.1f}')} | "
            f"{_num(mean([r.timings.get('decode_s') for r in s.runs]), '{:.3f}')} | "
            f"{_num(mean([r.timings.get('peak_mb') for r in s.runs]), '{:.0f}')} |")
    return "\n".join(lines)


# --- ablations --------------------------------------------------------------------------------

#: Largest budget of the second BD-rate table (the dense-mesh goal's range, 8–85 KB).
BD_GOAL_BUDGET = 85_000
#: Further budget ranges (bytes) with their own BD-rate table: the low and the high rates.
BD_RANGES = ((8_000, 32_000, "the low rates"), (85_000, 260_000, "the paper's budgets"))
#: Files of ``benchmarks/results/ablation`` rendered by :func:`ablation_section`.
LEVERS_FILE = "levers.json"
NEURAL_LEVERS_FILE = "neural_levers.json"
WEIGHT_BITS_FILE = "weight_bits_armadillo.json"
SUBDIVISION_FILE = "subdivision.json"
#: Variant of the levers table that the change in d_pm is measured against.
LEVERS_REFERENCE = "nmc (auto)"
_REFERENCE_ORDER = ("nmc (auto)", "QS-DRC")


def _read_results(path: Path) -> ResultsFile | None:
    """``path`` through the results schema, or None when it is missing or not (yet) valid."""
    try:
        return ResultsFile.load(path)
    except (FileNotFoundError, json.JSONDecodeError, NotRunResultsError):
        return None


def _lever_rank(lever: str) -> tuple[int, str]:
    head = lever.split(" ", 1)[0]
    return (int(head), lever) if head.isdigit() else (1 << 20, lever)


def lever_table(rows: Sequence[Run], is_reference, *, show_bytes: bool = False) -> str:
    """Markdown table of ablation runs: one row per (lever, variant), one column per mesh@budget.

    Parameters
    ----------
    rows : sequence of Run
        Runs with ``lever``, ``variant``, ``mesh``, ``budget``, ``bytes`` and the two metrics
        (``benchmarks/results_schema.py``; no d_pm = failed).
    is_reference : callable
        ``is_reference(run) -> bool`` picks, per (mesh, budget), the run that the change in
        d_pm is measured against; reference rows are listed first.

    Cells are ``d_pm ×1e4 / d_norm °`` (``show_bytes``: then ``@`` the file size) with the change
    of d_pm against the reference in parentheses (``!`` = over the budget); the last column is the
    mean of those changes.
    """
    cols = sorted({(r.mesh, int(r.budget)) for r in rows})
    ref: dict[tuple[str, int], float] = {}
    for r in rows:
        if is_reference(r) and r.d_pm is not None:
            ref.setdefault((r.mesh, int(r.budget)), float(r.d_pm))
    order: list[tuple[str, str]] = []
    for r in rows:
        if (r.lever, r.variant) not in order:
            order.append((r.lever, r.variant))
    first = {k: i for i, k in enumerate(order)}
    refs = {(r.lever, r.variant) for r in rows if is_reference(r)}

    def rank(k: tuple[str, str]):
        lev, var = k
        if k in refs:
            return (0, 0, first[k])
        if lev == "reference":
            pos = _REFERENCE_ORDER.index(var) if var in _REFERENCE_ORDER else len(_REFERENCE_ORDER)
            return (1, pos, first[k])
        return (2, _lever_rank(lev), first[k])

    order.sort(key=rank)
    cells = {(r.lever, r.variant, r.mesh, int(r.budget)): r for r in rows}
    head = ["lever", "variant", *[f"{m} @ {_kb(b)}" for m, b in cols], "mean Δ d_pm"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for lev, var in order:
        out, deltas = [lev, var], []
        for m, b in cols:
            r = cells.get((lev, var, m, b))
            if r is None:
                out.append("")
                continue
            if r.d_pm is None:
                out.append("failed")
                continue
            pm = float(r.d_pm)
            txt = f"{pm:.2f} / {float(r.d_norm):.1f}°"
            if show_bytes and r.bytes is not None:
                txt += f" @ {r.bytes:,} B"
            if r.over_budget:
                txt += " !"
            base = ref.get((m, b))
            if base and (lev, var) not in refs:
                d = 100.0 * (pm / base - 1.0)
                deltas.append(d)
                txt += f" ({d:+.1f}%)"
            out.append(txt)
        out.append(f"{sum(deltas) / len(deltas):+.1f}%" if deltas else "")
        lines.append("| " + " | ".join(out) + " |")
    return "\n".join(lines)


def _wavelet_ablation_table(doc: ResultsFile) -> str:
    lines = ["| variant | bytes | d_pm ×1e4 | d_norm ° |", "|---|---|---|---|"]
    for r in doc.runs:
        if not r.ok:
            lines.append(f"| {r.variant} | does not fit | | |")
        else:
            lines.append(f"| {r.variant} | {r.bytes:,} | {r.d_pm:.2f} | {r.d_norm:.1f} |")
    return "\n".join(lines)


def _subdivision_table(doc: ResultsFile) -> str:
    """Runs of ``benchmarks/bm_subdivision.py``: one line per (case, variant)."""
    lines = ["| mesh @ budget (V, s) | subdivision | bytes | d_pm ×1e4 | d_norm ° |",
             "|---|---|---|---|---|"]
    for r in doc.runs:
        lines.append(f"| {r.mesh} @ {_kb(r.budget)} ({r.config.get('coarse_vertices')}, "
                     f"{r.config.get('subdivisions')}) | {r.variant} | {r.bytes:,} | "
                     f"{r.d_pm:.2f} | {r.d_norm:.1f} |")
    return "\n".join(lines)


def _weight_bits_table(doc: ResultsFile) -> str:
    lines = ["| weight bits | file bytes | weight bytes | d_pm ×1e4 | d_norm ° |",
             "|---|---|---|---|---|"]
    for r in doc.runs:
        lines.append(f"| {r.config['weight_bits']} | {r.bytes:,} | "
                     f"{r.config['weights_bytes']:,} | {r.d_pm:.2f} | {r.d_norm:.1f} |")
    return "\n".join(lines)


#: The FULLRES benchmark's result file (``benchmarks/bm_fullres.py``), beside ``ablation/``.
FULLRES_RD_FILE = Path("fullres") / "rd.json"

_FULLRES_LEVERS = {"frame-fan": ("frame", "fan frame (normal of the decoded fan)"),
                   "frame-xyz": ("frame", "xyz residuals, one step (no frame)"),
                   "midpoint": ("predictor", "midpoint of the gate edge, not MULTI"),
                   "t1": ("tangent step", "t = 1 (the same step along the surface)"),
                   "no-snap": ("snap", "normal step rounded, not snapped to the input's "
                                       "tangent plane"),
                   "no-deadzone": ("tangent dead zone", "plain tangent rounding (no dead zone), "
                                   "at its own best t")}


def _fullres_lever_table(doc: ResultsFile) -> str:
    """FULLRES's lever rows at the budget they were run at, against the configuration kept.

    The reference of each mesh is the file ``bm_fullres.py`` codes with the kept levers (gate
    frame, MULTI, snapped, the t and tangent dead zone it chose) at that budget.
    """
    abl = [r for r in doc.runs if r.lever == "ablation"]
    if not abl:
        return ""
    cols = sorted({(r.mesh, int(r.budget)) for r in abl})
    ref = {(r.mesh, int(r.budget)): r for r in doc.runs
           if r.lever is None and r.codec == "nmc-fullres"}
    head = ["lever", "variant", *[f"{m} @ {_kb(b)}" for m, b in cols], "mean Δ d_pm / d_norm"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def row(lever: str, variant: str, runs: dict, with_delta: bool) -> str:
        out, dp, dn = [lever, variant], [], []
        for c in cols:
            r, base = runs.get(c), ref.get(c)
            if r is None or r.d_pm is None:
                out.append("")
                continue
            txt = f"{r.d_pm:.4f} / {r.d_norm:.3f}°"
            if with_delta and base is not None:
                dp.append(100 * (r.d_pm / base.d_pm - 1))
                dn.append(100 * (r.d_norm / base.d_norm - 1))
                txt += f" ({dp[-1]:+.1f} % / {dn[-1]:+.1f} %)"
            out.append(txt)
        out.append(f"{sum(dp) / len(dp):+.1f} % / {sum(dn) / len(dn):+.1f} %" if dp else "")
        return "| " + " | ".join(out) + " |"

    lines.append(row("reference", "FULLRES as kept (gate frame, MULTI, snapped, chosen t and "
                     "dead zone)", ref, False))
    for variant, (lever, what) in _FULLRES_LEVERS.items():
        runs = {(r.mesh, int(r.budget)): r for r in abl if r.variant == variant}
        if runs:
            lines.append(row(lever, what, runs, True))
    return "\n".join(lines)


CONTEXT_FILE = "wavelet_context.json"


def _estimate_table(doc: ResultsFile, head: Sequence[str], keys: Sequence[str]) -> str:
    """One row per run of an estimate benchmark: mesh @ budget, file bytes, then the ``keys``
    of its ``config`` (integers with thousands separators, strings as they are) and its file
    change; ``head`` names those middle columns."""
    lines = ["| mesh @ budget | file bytes | " + " | ".join(head) + " | file change |",
             "|---|---:|" + "---:|" * len(head) + "---:|"]
    for r in sorted(doc.runs, key=lambda r: (r.mesh, r.budget)):
        cells = [f"{r.config[k]:,}" if isinstance(r.config[k], int) else str(r.config[k])
                 for k in keys]
        lines.append(f"| {r.mesh} @ {_kb(r.budget)} | {r.bytes:,} | " + " | ".join(cells)
                     + f" | {r.config['file_change_percent']:+.1f} % |")
    return "\n".join(lines)


def _context_table(doc: ResultsFile) -> str:
    """Runs of ``benchmarks/bm_wavelet_context.py``: the coefficient bytes of each model."""
    return _estimate_table(doc, ("coefficients: static (today)", "adaptive",
                                 "adaptive + parent context"),
                           ("static", "adaptive", "adaptive_parents"))


FULLRES_CONTEXT_FILE = "fullres_context.json"


def _fullres_context_table(doc: ResultsFile) -> str:
    """Runs of ``benchmarks/bm_fullres_context.py``: the GEOMETRY bytes under each model."""
    return _estimate_table(doc, ("payload", "static (today)", "adaptive",
                                 "adaptive + neighbours"),
                           ("payload", "static", "adaptive", "adaptive_neighbours"))


CONNECTIVITY_FILE = "connectivity.json"


def _connectivity_table(doc: ResultsFile) -> str:
    """Runs of ``benchmarks/bm_connectivity.py``: valence stream against Draco, faces alone."""
    lines = ["| mesh | faces of | vertices | Euler characteristic | valence stream, bytes (bits "
             "per vertex) | Draco, smaller level | ratio | valence decode |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in doc.runs:
        c = r.config
        draco = min(c["draco8_bytes"], c["draco10_bytes"])
        lines.append(f"| {r.mesh} | {c['what']} | {c['vertices']:,} | {c['euler']} | "
                     f"{c['valence_bytes']:,} ({c['valence_bpv']:.2f}) | {draco:,} "
                     f"({c['draco_bpv']:.2f}) | {c['ratio']:.3f} | "
                     f"{1000 * c['decode_s']:.1f} ms |")
    return "\n".join(lines)


QUANTIZER_FILE = "quantizer.json"
#: The variant of ``quantizer.json`` the others are compared with (the quantizer before RDO).
QUANTIZER_REFERENCE = "dead zone 1/3"
BASE_CODING_FILE = "base_coding.json"
#: The variant of ``base_coding.json`` the others are compared with (the base mesh before the
#: predictive coding).
BASE_CODING_REFERENCE = "Draco 10 bits"
FULLRES_PREDICTOR_FILE = Path("fullres") / "predictor.json"
REFINE_FILE = "refine.json"
#: The variant of ``refine.json`` the others are compared with (what the cap allowed before).
REFINE_REFERENCE = "uniform s - 1"


#: The cell ablations (``benchmarks/cells.py``) of the "Ablations" section: results file, title,
#: script, what the table shows, and the variant the others are compared with.
_CELL_ABLATIONS = (
    (QUANTIZER_FILE, "The wavelet coder's quantizer", "bm_quantizer.py",
     "each cell is the (V, s) the RD table of the dead-zone encoder chose there, the step "
     "bisected to the budget for every variant. Cells: d_pm ×1e4 / d_norm °; last row: mean "
     "change against the dead zone 1/3 (the quantizer before RDO). Kept: RDO with weight 0.1.",
     QUANTIZER_REFERENCE),
    (BASE_CODING_FILE, "The wavelet coder's base mesh", "bm_base_coding.py",
     "each cell is the (V, s) of the RD table, the base mesh coded by each variant and the step "
     "bisected to the budget. Predictive: Draco connectivity and positions predicted by the "
     "mean of the parallelograms, step 2^-b along the normal and a share of the mean edge along "
     "the surface. Cells: d_pm ×1e4 / d_norm °; last row: mean change against "
     f"{BASE_CODING_REFERENCE}. Kept: predictive 9, share 0.2.", BASE_CODING_REFERENCE),
    (REFINE_FILE, "The wavelet coder's adaptive finest level", "bm_refine.py",
     "each cell is a remesh the RD table chose with the adaptive level, most of them one level "
     "deeper than the face cap allows uniformly; the step bisected to the budget for every "
     "variant. `uniform s - 1`: the same base mesh one level shallower, uniform (what the search "
     "could code within the cap before); `non-zero coefficients only`: the default file, its "
     "last level kept where a coefficient is not zero instead of by the chord deviation. Empty: "
     "the level below does not fit that face budget. Cells: d_pm ×1e4 / d_norm °; last row: "
     f"mean change against {REFINE_REFERENCE}. Kept: adaptive to the cap.", REFINE_REFERENCE),
)


def _cell_table(doc: ResultsFile, ref_name: str = QUANTIZER_REFERENCE) -> str:
    """Runs of a cell ablation (``benchmarks/cells.py``: ``bm_quantizer.py``,
    ``bm_base_coding.py``): d_pm / d_norm of each variant per cell, and the mean change of
    d_pm, d_norm and their product against the variant ``ref_name``."""
    variants = list(dict.fromkeys(r.variant for r in doc.runs))
    if ref_name in variants:
        variants = [ref_name] + [v for v in variants if v != ref_name]
    cells = sorted({(r.mesh, r.budget) for r in doc.runs})
    by = {(r.mesh, r.budget, r.variant): r for r in doc.runs if r.ok}
    lines = ["| mesh @ budget (V, s) | " + " | ".join(variants) + " |",
             "|---|" + "---|" * len(variants)]
    change = {v: [] for v in variants}
    for m, b in cells:
        ref = by.get((m, b, ref_name))
        any_run = next((by[(m, b, v)] for v in variants if (m, b, v) in by), None)
        if any_run is None:
            continue
        c = any_run.config
        out = []
        for v in variants:
            r = by.get((m, b, v))
            out.append(f"{r.d_pm:.3f} / {r.d_norm:.2f}°" if r else "")
            if r and ref:
                change[v].append((r.d_pm / ref.d_pm, r.d_norm / ref.d_norm,
                                  r.d_pm * r.d_norm / (ref.d_pm * ref.d_norm)))
        lines.append(f"| {m} @ {_kb(b)} ({c.get('coarse_vertices')}, "
                     f"{c.get('subdivisions')}) | " + " | ".join(out) + " |")

    def mean(v: str, k: int) -> str:
        xs = [x[k] for x in change[v]]
        return f"{100 * (sum(xs) / len(xs) - 1):+.1f} %" if xs else ""

    lines.append("| mean change d_pm / d_norm / product | "
                 + " | ".join(f"{mean(v, 0)} / {mean(v, 1)} / {mean(v, 2)}" for v in variants)
                 + " |")
    return "\n".join(lines)


def fullres_predictor_table(doc: ResultsFile) -> str:
    """Runs of ``bm_fullres.py --parts predictor``: per mesh and step, for each tangent factor,
    MULTI's GEOMETRY bytes over one parallelogram's (d_pm and d_norm ratios in parentheses)."""
    by = {(r.mesh, r.variant, r.codec): r for r in doc.runs if r.ok}
    tangents = sorted({float(r.config["tangent"]) for r in doc.runs if r.ok})
    rows = sorted({(r.mesh, int(r.config["bits"])) for r in doc.runs if r.ok})
    lines = ["| mesh | q | " + " | ".join(f"t = {t:g}" for t in tangents) + " |",
             "|---|---|" + "---|" * len(tangents)]
    for mesh, q in rows:
        cells = []
        for t in tangents:
            one = by.get((mesh, f"q{q} t{t:g}", "fullres-parallelogram"))
            multi = by.get((mesh, f"q{q} t{t:g}", "fullres-multi"))
            if one is None or multi is None:
                cells.append("")
                continue
            g = multi.config["sections"]["GEOMETRY"] / one.config["sections"]["GEOMETRY"]
            cells.append(f"{g:.3f} ({multi.d_pm / one.d_pm:.3f}, "
                         f"{multi.d_norm / one.d_norm:.3f})")
        lines.append(f"| {mesh} | {q} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _block(intro: str, table: str) -> list[str]:
    """An ablation paragraph: its introduction, then its table, each followed by a blank line."""
    return [intro, "", table, ""]


def ablation_section(folder: Path) -> str:
    """The "Ablations" section from the files in ``folder``.

    Reads ``levers.json`` (``benchmarks/bm_ablation.py``), ``neural_levers.json`` (its
    reference = the row whose variant starts with "baseline"),
    ``wavelet_<mesh>_<budget>KB.json`` (``benchmarks/bm_wavelet_ablation.py``),
    ``subdivision.json`` (``benchmarks/bm_subdivision.py``), ``weight_bits_armadillo.json``
    (``benchmarks/bm_weight_bits.py``), ``wavelet_context.json``
    (``benchmarks/bm_wavelet_context.py``), ``quantizer.json`` (``benchmarks/bm_quantizer.py``),
    ``base_coding.json`` (``benchmarks/bm_base_coding.py``), ``refine.json``
    (``benchmarks/bm_refine.py``), ``../fullres/predictor.json`` and
    ``../fullres/rd.json`` (the predictor part and the lever rows of
    ``benchmarks/bm_fullres.py``), all through ``benchmarks/results_schema.py``; missing or
    unreadable files are left out, and with none
    of them the section is empty (``""``).
    """
    folder = Path(folder)
    parts: list[str] = []
    levers = _read_results(folder / LEVERS_FILE)
    if levers and levers.runs:
        n = levers.meta.get("samples")
        parts += _block(
            "Leave-one-out rows from nmc's wavelet configuration (`benchmarks/bm_ablation.py`, "
            f"`{_rel(folder / LEVERS_FILE, REPO)}`): each row changes one lever of the "
            "configuration `--codec auto` chose in the RD runs before the decoded-face cap (the "
            "full search without a cap; its V, s and base bits unless the lever is that choice; "
            "the reference row is that configuration, not today's RD table), refits the "
            "quantization step to the same byte budget, decodes the file and measures it with "
            "the rd metric"
            + (f" ({n:,} samples per direction)" if n else "") + ". Cells: d_pm ×1e4 / "
            f"d_norm °, in parentheses the change of d_pm against {LEVERS_REFERENCE}; last "
            "column: mean of those changes. The control row re-encodes the auto "
            "configuration with the current code.",
            lever_table(levers.runs, lambda r: r.variant == LEVERS_REFERENCE))
    neural = _read_results(folder / NEURAL_LEVERS_FILE)
    if neural and neural.runs:
        parts += _block(
            "Neural-field levers (weight bits / QAT, latents, losses; "
            f"`{_rel(folder / NEURAL_LEVERS_FILE, REPO)}`), at their own operating point: the "
            f"network rate control picks for that budget, {neural.meta.get('epochs', '?')} epochs, "
            "files not trimmed to the budget, so compare at the bytes shown; the change of d_pm "
            "is against the row whose variant starts with \"baseline\".",
            lever_table(neural.runs, lambda r: str(r.variant).startswith("baseline"),
                        show_bytes=True))
    for p in sorted(folder.glob("wavelet_*KB.json")):
        doc = _read_results(p)
        if not doc or not doc.runs:
            continue
        meta = doc.meta
        parts += _block(
            f"Wavelet coder details on {meta.get('mesh', '?')} at {_kb(meta.get('budget', 0))}, "
            f"fixed V = {meta.get('coarse')}, s = {meta.get('levels')} "
            f"(`benchmarks/bm_wavelet_ablation.py`, `{_rel(p, REPO)}`, "
            f"{meta.get('samples', 0):,} samples per direction).",
            _wavelet_ablation_table(doc))
    sd = _read_results(folder / SUBDIVISION_FILE)
    if sd and sd.runs:
        parts += _block(
            "The subdivision under the wavelet coder's displacements "
            f"(`benchmarks/bm_subdivision.py`, `{_rel(folder / SUBDIVISION_FILE, REPO)}`, "
            f"{sd.meta.get('samples', 0):,} samples per direction): one (V, s) per case, the step "
            "bisected to the budget. nmc keeps Loop and tries midpoint; butterfly and creased "
            "Loop are measured here only.",
            _subdivision_table(sd))
    wb = _read_results(folder / WEIGHT_BITS_FILE)
    if wb and wb.runs:
        m = wb.meta
        parts += _block(
            f"Neural weight bit width on {m.get('mesh', '?')} ({m.get('preset', '?')} "
            f"network, {m.get('epochs', '?')} epochs, `benchmarks/bm_weight_bits.py`, "
            f"`{_rel(folder / WEIGHT_BITS_FILE, REPO)}`, {m.get('samples', 0):,} samples per "
            "direction): post-training quantization of one field trained at full precision; "
            "the QAT rows of the neural lever table show what quantization-aware fine-tuning "
            "adds.",
            _weight_bits_table(wb))
    ctx = _read_results(folder / CONTEXT_FILE)
    if ctx and ctx.runs:
        parts += _block(
            "Context-adaptive models for the wavelet coefficients, estimated "
            f"(`benchmarks/bm_wavelet_context.py`, `{_rel(folder / CONTEXT_FILE, REPO)}`): the "
            "quantized coefficients of the file `--codec wavelet --effort fast` writes, their "
            "bytes in today's stream (one static zero-probability + geometric model per level "
            "and component), and their ideal code length under adaptive frequency tables "
            f"(count increment {ctx.meta.get('increment', '?')}) per level, and per level and "
            "parent context (the magnitudes of the two vertices whose edge the vertex splits). "
            "Not built: the gain is too small to pay for a new format version.",
            _context_table(ctx))
    fctx = _read_results(folder / FULLRES_CONTEXT_FILE)
    if fctx and fctx.runs:
        parts += _block(
            "Adaptive and context models for GEOMETRY residuals (FULLRES files, predictive base "
            "meshes), estimated (`benchmarks/bm_fullres_context.py`, "
            f"`{_rel(folder / FULLRES_CONTEXT_FILE, REPO)}`): the residuals of the RD tables' "
            "files (FULLRES re-coded from the table's configuration, byte for byte; base meshes "
            "of the wavelet files decimated again), their bytes in today's payload (one static "
            "class model per group, sent in the payload), and their ideal code length under "
            f"adaptive class tables (count increment {fctx.meta.get('increment', '?')}), per "
            "group and per group and neighbour context (the mean magnitude of that component "
            "over the earlier gate neighbours, five buckets); the file change takes the better. "
            "Not built: only horse, a regular mesh, gains more than 1 % (2.8 % at 85 KB), so a "
            "new format version would not pay.",
            _fullres_context_table(fctx))
    conn = _read_results(folder.parent / CONNECTIVITY_FILE)
    if conn and conn.runs:
        parts += _block(
            "Connectivity streams, faces alone (`benchmarks/bm_connectivity.py`, "
            f"`{_rel(folder.parent / CONNECTIVITY_FILE, REPO)}`): nmc's valence stream "
            "(docs/format.md §12.5, format 1.6) against Draco's edgebreaker at the smaller of "
            "levels 8 and 10, on the base meshes the RD tables chose at 8–32 KB and on the full "
            "meshes (FULLRES files). Kept: the encoder codes both and keeps the smaller stream, "
            "the valence stream on every mesh here.",
            _connectivity_table(conn))
    for name, title, script, body, ref in _CELL_ABLATIONS:
        doc = _read_results(folder / name)
        if doc and doc.runs:
            parts += _block(
                f"{title} (`benchmarks/{script}`, `{_rel(folder / name, REPO)}`, "
                f"{doc.meta.get('samples', 0):,} samples per direction): {body}",
                _cell_table(doc, ref))
    fp = _read_results(folder.parent / FULLRES_PREDICTOR_FILE)
    if fp and fp.runs:
        parts += _block(
            "FULLRES gate prediction (`benchmarks/bm_fullres.py --parts predictor`, "
            f"`{_rel(folder.parent / FULLRES_PREDICTOR_FILE, REPO)}`, "
            f"{fp.meta.get('samples', 0):,} samples per direction): MULTI (the mean of the "
            "parallelograms of a vertex's decoded faces, kept) against one parallelogram at "
            "the same step h = 2^-q and tangent factor t. Cells: GEOMETRY bytes ratio, in "
            "parentheses the d_pm and d_norm ratios.",
            fullres_predictor_table(fp))
    fr = _read_results(folder.parent / FULLRES_RD_FILE)
    table = _fullres_lever_table(fr) if fr else ""
    if table:
        parts += _block(
            "Full-resolution codec (FULLRES) levers (`benchmarks/bm_fullres.py`, "
            f"`{_rel(folder.parent / FULLRES_RD_FILE, REPO)}`, {fr.meta.get('samples', 0):,} "
            "samples per direction): one lever changed at a time, the step refitted to the same "
            "budget. Cells: d_pm ×1e4 / d_norm °, in parentheses the changes against the kept "
            "configuration. The fan frame stays within a few percent of the gate frame: not a "
            "clear win, and its coder walks every decoded fan, so the gate frame was kept. The "
            "no-snap row rounds the normal step at the t chosen with snapping (a larger t than "
            "rounding would choose, since snapping makes a coarse tangent step cheaper in "
            "d_pm); the RD tables before and after snapping compare each at its own best t. "
            "The no-deadzone row rounds the tangent components plainly, at the t that is best "
            "that way (equal to the reference where the dead zone did not win).",
            table)
    if not parts:
        return ""
    return "\n".join(["## Ablations", "", *parts])


# --- plots and renders ------------------------------------------------------------------------


def plot_rd(series: Sequence[Series], out: Path) -> list[Path]:
    """One PNG per mesh: d_pm ×1e4 (log) against KB, every codec. Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    style = {"nmc": ("o-", "C0"), "nmc-wavelet": ("s--", "C2"), "nmc-neural": ("^--", "C4"),
             "qsdrc": ("D-", "C3"), "ngf": ("*", "C1")}
    paths = []
    for mesh in _meshes(series):
        fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
        for s in (s for s in series if s.mesh == mesh and s.runs):
            fmt, color = style.get(s.codec, (".-", "k"))
            kb = [r.bytes / 1000.0 for r in s.runs]
            pm = [r.d_pm for r in s.runs]
            ax.plot(kb, pm, fmt, color=color, label=CODEC_LABEL.get(s.codec, s.codec),
                    markersize=12 if s.codec == "ngf" else 6)
        ax.set_yscale("log")
        ticks = FuncFormatter(lambda y, _pos: f"{y:g}")
        ax.yaxis.set_major_formatter(ticks)
        ax.yaxis.set_minor_formatter(ticks)
        ax.tick_params(axis="y", which="minor", labelsize=7)
        ax.set_xlabel("size (KB, 1 KB = 1000 B)")
        ax.set_ylabel("d_pm ×1e4 (log)")
        ax.set_title(f"{mesh}: rate–distortion")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        p = out / f"rd_{mesh}.png"
        fig.savefig(p)
        plt.close(fig)
        paths.append(p)
    return paths


def _load_original(mesh: str):
    """The original mesh of ``benchmarks/rd.py`` (same lookup)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("rd", Path(__file__).with_name("rd.py"))
    rd = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rd)
    return rd.load(mesh)


def render_meshes(series: Sequence[Series], results: Path, out: Path,
                  budget: int | None = None, size: int = 480) -> tuple[list[Path], list[str]]:
    """Render original | nmc | QS-DRC per mesh from saved decoded meshes.

    Looks for ``<results>/meshes/<mesh>__<codec>__<budget>.ply``. Without ``budget``, the
    smallest budget at which both nmc and QS-DRC meshes exist is used.

    Returns
    -------
    written : list of Path
    notes : list of str
        One line per mesh that could not be rendered, saying which files are missing.
    """
    from nmc.mesh.io import load_mesh
    from nmc.render import render_side_by_side, save_png

    folder = Path(results) / "meshes"
    written, notes = [], []
    for mesh in _meshes(series):
        nmc, qs = _find(series, mesh, "nmc"), _find(series, mesh, ANCHOR)
        if nmc is None or qs is None:
            notes.append(f"{mesh}: no render, it needs both nmc and QS-DRC results")
            continue
        common = sorted(set(nmc.by_budget()) & set(qs.by_budget()))
        if budget is not None:
            common = [b for b in common if b == budget]
        have = [b for b in common if all(
            (folder / f"{mesh}__{c}__{b}.ply").exists() for c in ("nmc", ANCHOR))]
        if not have:
            want = budget if budget is not None else (common[0] if common else None)
            where = f"{_rel(folder, REPO)}/{mesh}__{{nmc,qsdrc}}__{want}.ply"
            notes.append(f"{mesh}: no render, {where} not found "
                         "(benchmarks/rd.py does not save decoded meshes yet)")
            continue
        b = have[0]
        orig = _load_original(mesh)
        meshes, labels = [orig], [f"original ({orig.n_faces:,} faces)"]
        for codec, s in (("nmc", nmc), (ANCHOR, qs)):
            run = s.by_budget()[b]
            meshes.append(load_mesh(folder / f"{mesh}__{codec}__{b}.ply"))
            labels.append(f"{CODEC_LABEL[codec]}  {run.bytes:,} B  d_pm {run.d_pm:.2f}")
        img = render_side_by_side(meshes, labels, size=size, reference=orig)
        p = out / f"render_{mesh}.png"
        save_png(p, img)
        written.append(p)
    return written, notes


# --- documents --------------------------------------------------------------------------------


def build_report(series: Sequence[Series], *, method: str = "pchip",
                 plots: Sequence[Path] = (), renders: Sequence[Path] = (),
                 notes: Sequence[str] = (), out: Path = OUT,
                 ablation: Path | None = None) -> str:
    """The text of REPORT.md (``ablation``: folder of the ablation results, None = none)."""
    samples = sorted(set(_samples(series)))
    abl = ablation_section(ablation) if ablation is not None else ""
    parts = [
        "# Rate–distortion results",
        "",
        "Generated by `benchmarks/report.py` from `benchmarks/results/rd/*.json` "
        f"({len(series)} files). Cells: d_pm ×1e4 / d_norm (degrees) with the actual size; "
        "bold = lowest d_pm at that budget; `!` = over the budget. "
        f"Samples per direction: {', '.join(f'{n:,}' for n in samples) or 'n/a'}. "
        "1 KB = 1000 bytes.",
        "",
        "## d_pm / d_norm by budget",
        "",
        rd_table(series),
        "",
        *(["## Decoded faces (× the original's)", "", faces_table(series), ""]
          if faces_table(series) else []),
        "## BD-rate",
        "",
        bd_markdown(bd_table(series, method), method),
        "",
        f"Over budgets up to {_kb(BD_GOAL_BUDGET)} only (the range of the dense-mesh goal):",
        "",
        bd_markdown(bd_table(series, method, BD_GOAL_BUDGET), method),
        "",
        *(line for lo, hi, what in BD_RANGES for line in (
            f"Over {_kb(lo)}–{_kb(hi)} only ({what}):", "",
            bd_markdown(bd_table(series, method, hi, lo), method), "")),
        *([abl, ""] if abl else []),
        "## nmc against QS-DRC per budget",
        "",
        wins_line(series),
        "",
        "## Runtime (means over budgets)",
        "",
        runtime_table(series),
        "",
    ]
    if any(s.codec == "ngf" for s in series):
        parts += ["NGF: pretrained models decoded on the CPU (`benchmarks/ngf_reference.py`); "
                  "their size is the raw float32 `.bin` file, and they were not encoded here "
                  "(NGF trains with CUDA), so encode time is n/a. NGF uses its own "
                  "normalization, so each decoded surface is placed on the original by bounding "
                  "boxes plus a 4-parameter scale/offset closest-point fit (the other codecs "
                  "need no alignment), and its faces are re-oriented consistently before the "
                  "oriented d_norm; both are recorded in the run's `config`.", ""]
    if plots:
        parts += ["## RD plots", ""]
        parts += [f"![{p.stem}]({_rel(p, out)})" for p in plots]
        parts.append("")
    if renders or notes:
        parts += ["## Renders (original | nmc | QS-DRC)", ""]
        parts += [f"![{p.stem}]({_rel(p, out)})" for p in renders]
        parts += [f"- {n}" for n in notes]
        parts.append("")
    return "\n".join(parts)


def _samples(series: Sequence[Series]) -> list[int]:
    return [int(s.samples) for s in series if s.samples]


def _rel(p: Path, base: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(Path(base).resolve()))
    except ValueError:
        return str(p)


def readme_section(series: Sequence[Series], method: str = "pchip",
                   report_link: str = "benchmarks/results/REPORT.md") -> str:
    """The compact results section placed between the README markers."""
    return "\n".join([
        "",
        "d_pm ×1e4 / d_norm (degrees); bold = lowest d_pm at that budget. Full tables, plots, "
        f"runtimes: [{report_link}]({report_link}).",
        "",
        rd_table(series, with_bytes=False),
        "",
        bd_markdown(bd_table(series, method), method),
        "",
        wins_line(series),
        "",
    ])


def replace_between_markers(text: str, content: str, source: str = "README") -> str:
    """Replace what lies between ``BEGIN`` and ``END`` in ``text`` with ``content``.

    Raises
    ------
    MissingMarkersError
        If either marker is missing, or they are out of order.
    """
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < 0 or j < i:
        raise MissingMarkersError(
            f"{source} has no '{BEGIN}' ... '{END}' pair: add the two markers, each on its own "
            "line, where the results section should go, then re-run with --readme")
    return text[: i + len(BEGIN)] + "\n" + content.strip("\n") + "\n" + text[j:]


def update_readme(path: Path, series: Sequence[Series], method: str = "pchip") -> None:
    """Rewrite the results section of the README at ``path`` in place."""
    path = Path(path)
    text = path.read_text()
    path.write_text(replace_between_markers(text, readme_section(series, method), str(path)))


def write_report(results: Path = RESULTS, out: Path = OUT, *, method: str = "pchip",
                 plots: bool = True, renders: bool = False,
                 render_budget: int | None = None,
                 series: Sequence[Series] | None = None,
                 ablation: Path | None = None) -> Path:
    """Write plots (and renders) and ``REPORT.md`` into ``out``.

    ``series`` defaults to ``load_results(results)``; pass it to write several outputs from one
    snapshot while a benchmark is still adding files. ``ablation`` is the folder of the ablation
    results (default: ``ablation`` beside ``results``).
    """
    series = load_results(results) if series is None else list(series)
    if not series:
        raise ReportError(f"no <mesh>__<codec>.json files in {results}: run benchmarks/rd.py")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot_paths = plot_rd(series, out) if plots else []
    render_paths, notes = (render_meshes(series, results, out, render_budget)
                           if renders else ([], []))
    if not renders:
        render_paths = sorted(p for p in out.glob("render_*.png")
                              if p.stem[len("render_"):] in _meshes(series))
    report = out / "REPORT.md"
    ablation = Path(results).parent / "ablation" if ablation is None else Path(ablation)
    report.write_text(build_report(series, method=method, plots=plot_paths,
                                   renders=render_paths, notes=notes, out=out,
                                   ablation=ablation))
    for n in notes:
        print(n)
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--results", type=Path, default=RESULTS)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--readme", type=Path, help="README to update between the results markers")
    ap.add_argument("--renders", action="store_true",
                    help="render original | nmc | QS-DRC from results/rd/meshes/*.ply")
    ap.add_argument("--render-budget", type=float, help="budget to render, in KB")
    ap.add_argument("--bd-method", choices=("pchip", "cubic"), default="pchip")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--ablation", type=Path,
                    help="folder of the ablation results (default: RESULTS/../ablation)")
    args = ap.parse_args(argv)
    try:
        rb = None if args.render_budget is None else int(round(args.render_budget * 1000))
        series = load_results(args.results)
        report = write_report(args.results, args.out, method=args.bd_method,
                              plots=not args.no_plots, renders=args.renders, render_budget=rb,
                              series=series, ablation=args.ablation)
        print(f"wrote {report}")
        print(wins_line(series))
        if args.readme:
            update_readme(args.readme, series, args.bd_method)
            print(f"updated {args.readme}")
    except NMCError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
