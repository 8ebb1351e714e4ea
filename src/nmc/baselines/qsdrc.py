"""QS-DRC: QSlim decimation followed by Draco, tuned by a grid search (paper §4, "Baselines").

The paper compares against "QS-DRC": simplify with QSlim, then code the simplified mesh with
Draco, with a grid search over the decimation target and the quantization bits "that minimize the
compression error". The search used here::

    target faces  100%, 70%, 50%, 35%, 25%, 18%, 12%, 9%, 6%, 4.5%, 3%, 2%, 1.4%, 1% of the input
    bits          8 .. 16                   Draco compression level 10
    keep          the lowest d_pm whose Draco bytes fit the budget

    mesh --QSlim(target)--> coarse --Draco(bits, cl=10)--> bytes --decode--> mesh' --metric--> d_pm

Decimation is ``igl.qslim`` (100% means the input itself), run in one child process per search
(every target of the grid in one call, each from the input) whose address space is capped
(``resource.RLIMIT_AS``): on some meshes with open boundaries and inconsistent winding
``igl.qslim`` allocates without bound. When igl.qslim fails on an input (out of memory, error,
timeout) it is not called again for that input: that target and every later one fall back to
``fast_simplification.simplify``; an output that misses its target falls back for that target
only. ``QSDRCConfig.qslim_in_process`` runs igl.qslim in this process instead (no cap, no
timeout: small inputs).

Pruning. For one decimated mesh Draco bytes grow with the bits, so each target's row of bits is
walked from the fewest up and stops at the first configuration that does not fit; only fitting
configurations are evaluated. Bytes do *not* always grow with the face count (Draco codes the
regular connectivity of an undecimated or subdivided mesh in fewer bytes than the irregular one
QSlim leaves, so 100% at 8 bits can be smaller than 50% at 8 bits), so every target's row is
sized, none is skipped. Decimations,
Draco bytes and search metrics are cached per (target, bits) in a :class:`QSDRCSearch`, so several
budgets on one mesh share the work. The search metric uses ``search_samples`` samples per
direction; the chosen configuration is then measured with the full ``samples``.

Reduced grid (``QSDRCSearch.run(..., grid="top")``): every target is still sized, but only the
most bits that fit of each target are evaluated (one decimated mesh loses less to quantization at
more bits), about one evaluation per target instead of one per fitting configuration.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nmc.baselines.base import Codec, MeasuredMesh
from nmc.baselines.draco import draco_decode, draco_encode
from nmc.errors import BudgetError, ConfigError, EmptyMeshError
from nmc.mesh.core import Mesh
from nmc.metrics import Metrics, ReferenceEvaluator
from nmc.progress import progress_bar as tqdm
from nmc.units import format_size, parse_size

__all__ = [
    "BITS",
    "FACE_FRACTIONS",
    "Decimation",
    "GridPoint",
    "QSDRCCodec",
    "QSDRCConfig",
    "QSDRCResult",
    "QSDRCSearch",
    "decimate",
    "decimate_targets",
    "run_qsdrc",
]

log = logging.getLogger(__name__)

FACE_FRACTIONS: tuple[float, ...] = (
    1.0, 0.70, 0.50, 0.35, 0.25, 0.18, 0.12, 0.09, 0.06, 0.045, 0.03, 0.02, 0.014, 0.01,
)
"""Decimation targets of the grid, as fractions of the input's face count."""

BITS: tuple[int, ...] = tuple(range(8, 17))
"""Draco quantization bits of the grid."""


@dataclass(frozen=True)
class QSDRCConfig:
    """Settings of the QS-DRC grid search."""

    face_fractions: tuple[float, ...] = FACE_FRACTIONS
    """Decimation targets, fractions of the input's faces in (0, 1]; 1 means no decimation."""
    bits: tuple[int, ...] = BITS
    """Draco quantization bits to try, each in [1, 30]."""
    compression_level: int = 10
    """Draco compression level, 0-10."""
    search_samples: int = 100_000
    """Samples per direction of the metric that ranks configurations."""
    samples: int = 1_000_000
    """Samples per direction of the metric reported for the chosen configuration."""
    seed: int = 0
    """Seed of the metric's samples."""
    oriented: bool = True
    """Oriented normal angles in d_norm (see :mod:`nmc.metrics`)."""
    min_faces: int = 4
    """Smallest decimation target in faces (tiny inputs)."""
    memory_limit_bytes: int = 8 * 1024**3
    """Address-space cap of the igl.qslim child process (0: no cap)."""
    qslim_timeout_s: float = 900.0
    """Wall-clock limit of one igl.qslim call before falling back."""
    qslim_in_process: bool = False
    """Run igl.qslim in this process (no memory cap, no timeout, no child start-up)."""
    fallback_agg: int = 2
    """``agg`` (aggressiveness, 0-10) of fast_simplification when igl.qslim fails; 2 is closest
    to QSlim in d_pm on the bunny (docs/ecosystem.md §4). Raised step by step when it stops short
    of the target."""

    def __post_init__(self) -> None:
        fr = tuple(float(x) for x in self.face_fractions)
        if not fr or any(not (0.0 < x <= 1.0) for x in fr):
            raise ConfigError(f"face_fractions must be non-empty and in (0, 1], got {fr}")
        bits = tuple(sorted(set(int(b) for b in self.bits)))
        if not bits or bits[0] < 1 or bits[-1] > 30:
            raise ConfigError(f"bits must be non-empty and within [1, 30], got {self.bits}")
        if not 0 <= self.compression_level <= 10:
            raise ConfigError(f"compression_level must be in [0, 10], got {self.compression_level}")
        for name in ("search_samples", "samples", "min_faces"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.memory_limit_bytes < 0 or self.qslim_timeout_s <= 0:
            raise ConfigError("memory_limit_bytes must be >= 0 and qslim_timeout_s > 0")
        object.__setattr__(self, "face_fractions", fr)
        object.__setattr__(self, "bits", bits)


# --- decimation -------------------------------------------------------------------------------

_QSLIM_CHILD = r"""
import sys
limit = int(sys.argv[3])
if limit > 0:
    import resource
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = limit if hard == resource.RLIM_INFINITY else min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
import numpy as np
import igl
d = np.load(sys.argv[1])
V = np.asfortranarray(d["vertices"], dtype=np.float64)
F = np.asfortranarray(d["faces"].astype(np.int32))
for i, t in enumerate(d["targets"]):
    out = igl.qslim(V, F, int(t))
    np.savez(f"{sys.argv[2]}{i}.npz", vertices=np.ascontiguousarray(out[0], dtype=np.float64),
             faces=np.ascontiguousarray(out[1], dtype=np.int64))
"""


@dataclass(frozen=True)
class Decimation:
    """A decimated mesh and how it was made.

    Attributes
    ----------
    target_faces : int
    mesh : Mesh
    decimator : str
        ``"none"`` (the input), ``"qslim"`` or ``"fast_simplification"``.
    seconds : float
    note : str
        Why the fallback was used, if it was.
    """

    target_faces: int
    mesh: Mesh = field(repr=False)
    decimator: str
    seconds: float
    note: str = ""


def qslim_obstacle(mesh: Mesh) -> str:
    """Why igl.qslim cannot take ``mesh``, or ``""``.

    igl.qslim needs every directed edge used by one face at most (consistent winding, no edge in
    more than two faces); otherwise it grows until its memory cap or returns no faces, for every
    target, so such meshes go straight to the fallback.
    """
    f = np.asarray(mesh.faces, dtype=np.int64)
    key = np.concatenate([f[:, 0] * mesh.n_vertices + f[:, 1], f[:, 1] * mesh.n_vertices + f[:, 2],
                          f[:, 2] * mesh.n_vertices + f[:, 0]])
    repeated = len(key) - len(np.unique(key))
    if repeated:
        return (f"{repeated} directed edges are used by more than one face (inconsistent winding "
                "or edges in more than two faces), which igl.qslim cannot decimate")
    return ""


def _missed(out: Mesh, target_faces: int) -> str:
    """Why an igl.qslim output misses its target, or ``""``."""
    if out.n_faces == 0 or out.n_faces > 1.05 * target_faces + 4:
        return f"igl.qslim returned {out.n_faces} faces for a target of {target_faces}"
    return ""


def _qslim_child(
    mesh: Mesh, target_faces: int | list[int], memory_limit_bytes: int, timeout_s: float
) -> tuple[list[Mesh | None], str]:
    """igl.qslim to each target in one capped child process.

    Returns ``(outputs, failure)``: one entry per target, in order (None for a target the child
    did not reach, or whose output misses the target), and why the child failed (``""`` when it
    ran through). A single ``int`` target gives ``(mesh or None, reason)`` as before.
    """
    single = isinstance(target_faces, (int, np.integer))
    targets = [int(target_faces)] if single else [int(t) for t in target_faces]
    outs: list[Mesh | None] = [None] * len(targets)
    failure = ""
    with tempfile.TemporaryDirectory(prefix="nmc-qslim-") as tmp:
        src, dst = Path(tmp) / "in.npz", Path(tmp) / "out"
        np.savez(src, vertices=mesh.vertices, faces=mesh.faces,
                 targets=np.asarray(targets, dtype=np.int64))
        env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        limit = timeout_s * len(targets)
        try:
            proc = subprocess.run(
                [sys.executable, "-c", _QSLIM_CHILD, str(src), str(dst), str(memory_limit_bytes)],
                capture_output=True,
                text=True,
                timeout=limit,
                env=env,
            )
            if proc.returncode != 0:
                tail = (proc.stderr or "").strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
                failure = f"igl.qslim failed ({tail[0]})"
        except subprocess.TimeoutExpired:
            failure = f"igl.qslim took longer than {limit:.0f} s"
        missed = ""
        for i, t in enumerate(targets):
            path = Path(f"{dst}{i}.npz")
            if path.exists():
                with np.load(path) as d:
                    out = Mesh(d["vertices"], d["faces"])
                missed = _missed(out, t)
                outs[i] = None if missed else out
    if single:
        return outs[0], failure or missed
    return outs, failure


def _qslim_here(mesh: Mesh, targets: list[int]) -> tuple[list[Mesh | None], str]:
    """igl.qslim to each target in this process; stops at the first failure (then its reason)."""
    import igl

    v = np.asfortranarray(mesh.vertices, dtype=np.float64)
    f = np.asfortranarray(np.asarray(mesh.faces).astype(np.int32))
    outs: list[Mesh | None] = [None] * len(targets)
    for i, t in enumerate(targets):
        try:
            res = igl.qslim(v, f, int(t))
        except (MemoryError, RuntimeError, ValueError) as e:
            return outs, f"igl.qslim failed ({type(e).__name__}: {e})"
        out = Mesh(np.asarray(res[0], dtype=np.float64), np.asarray(res[1], dtype=np.int64))
        outs[i] = None if _missed(out, int(t)) else out
    return outs, ""


def _fallback(mesh: Mesh, target_faces: int, fallback_agg: int, why: str,
              t0: float) -> Decimation:
    """fast_simplification to ``target_faces`` (aggressiveness raised until it gets there)."""
    import fast_simplification

    # a low aggressiveness can stop short of the target: raise it until the target is reached
    for agg in range(int(fallback_agg), 11):
        pts, tri = fast_simplification.simplify(
            mesh.vertices,
            mesh.faces,
            target_reduction=1.0 - target_faces / mesh.n_faces,
            agg=agg,
        )
        if len(tri) <= 1.05 * target_faces + 4:
            break
    if agg != fallback_agg:
        why += f"; fast_simplification needed agg={agg} to reach the target"
    return Decimation(
        target_faces, Mesh(pts, tri), "fast_simplification", time.perf_counter() - t0, why
    )


def decimate_targets(
    mesh: Mesh,
    targets: list[int],
    *,
    memory_limit_bytes: int = 8 * 1024**3,
    timeout_s: float = 900.0,
    fallback_agg: int = 2,
    in_process: bool = False,
) -> tuple[dict[int, Decimation], str]:
    """:func:`decimate` to every target, igl.qslim called once for all of them.

    Returns ``({target: Decimation}, failure)``. When igl.qslim fails on ``mesh`` (``failure``
    says why), the target it failed on and every later one use the fallback without calling
    igl.qslim again; targets it finished keep their QSlim meshes.
    """
    t0 = time.perf_counter()
    out: dict[int, Decimation] = {}
    todo = sorted({int(t) for t in targets if int(t) < mesh.n_faces}, reverse=True)
    for t in targets:
        if int(t) >= mesh.n_faces:
            out[int(t)] = Decimation(mesh.n_faces, mesh, "none", 0.0)
    if any(t < 1 for t in todo):
        raise ConfigError(f"target_faces must be >= 1, got {min(todo)}")
    failure = qslim_obstacle(mesh) if todo else ""
    if failure:
        log.info("%s; fast_simplification decimates to every target", failure)
        meshes: list[Mesh | None] = [None] * len(todo)
    elif todo and in_process:
        meshes, failure = _qslim_here(mesh, todo)
    elif todo:
        meshes, failure = _qslim_child(mesh, todo, memory_limit_bytes, timeout_s)
    if failure and not qslim_obstacle_known(failure):
        log.warning("%s; fast_simplification decimates the targets igl.qslim did not reach",
                    failure)
    per = (time.perf_counter() - t0) / max(1, len(todo))
    for t, m in zip(todo, meshes if todo else []):
        if m is not None:
            out[t] = Decimation(t, m, "qslim", per)
        else:
            why = failure or f"igl.qslim missed the target of {t} faces"
            out[t] = _fallback(mesh, t, fallback_agg, why, time.perf_counter())
    return out, failure


def qslim_obstacle_known(why: str) -> bool:
    """Whether ``why`` is a reason :func:`qslim_obstacle` gives (logged once, at INFO)."""
    return why.endswith("which igl.qslim cannot decimate")


def decimate(
    mesh: Mesh,
    target_faces: int,
    *,
    memory_limit_bytes: int = 8 * 1024**3,
    timeout_s: float = 900.0,
    fallback_agg: int = 2,
) -> Decimation:
    """QSlim ``mesh`` to at most ``target_faces`` faces, falling back to fast_simplification.

    Parameters
    ----------
    mesh : Mesh
    target_faces : int
        ``>= mesh.n_faces`` returns the input unchanged.
    memory_limit_bytes : int
        Address-space cap of the igl.qslim child (0: none).
    timeout_s : float
        Wall-clock limit of the igl.qslim child.
    fallback_agg : int
        Aggressiveness of fast_simplification.

    Returns
    -------
    Decimation
    """
    t0 = time.perf_counter()
    target_faces = int(target_faces)
    if target_faces >= mesh.n_faces:
        return Decimation(mesh.n_faces, mesh, "none", 0.0)
    if target_faces < 1:
        raise ConfigError(f"target_faces must be >= 1, got {target_faces}")
    why = qslim_obstacle(mesh)
    if why:
        log.info("%s; fast_simplification decimates to %d faces", why, target_faces)
    else:
        out, why = _qslim_child(mesh, target_faces, memory_limit_bytes, timeout_s)
        if out is not None:
            return Decimation(target_faces, out, "qslim", time.perf_counter() - t0)
        log.warning("%s; falling back to fast_simplification for %d faces", why, target_faces)
    return _fallback(mesh, target_faces, fallback_agg, why, t0)


# --- search -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class GridPoint:
    """One (decimation target, bits) configuration that was sized, and maybe evaluated.

    Attributes
    ----------
    fraction : float
        Target as a fraction of the input's faces (the first grid fraction giving this target).
    target_faces, faces, vertices : int
        Requested and obtained face count; vertex count of the decimated mesh.
    bits : int
    n_bytes : int
        Draco bytes.
    decimator : str
    d_pm, d_norm_deg : float or None
        Search metric (``search_samples``), ``None`` if not evaluated.
    """

    fraction: float
    target_faces: int
    faces: int
    vertices: int
    bits: int
    n_bytes: int
    decimator: str
    d_pm: float | None = None
    d_norm_deg: float | None = None


@dataclass(frozen=True, kw_only=True)
class QSDRCResult(MeasuredMesh):
    """The configuration QS-DRC picks for a budget, measured with the full metric.

    The shared fields are those of :class:`~nmc.baselines.base.MeasuredMesh` (``bytes`` at most
    ``budget_bytes``; the full metric with ``samples`` per direction; ``seconds`` of the search
    call, work cached by earlier calls not included). Beyond them:

    Attributes
    ----------
    target_fraction : float
    decimator : str
    search_d_pm_x1e4 : float
        The search metric that ranked this configuration.
    evaluated : tuple of GridPoint
        Every configuration that fitted the budget, with its search metric.
    """

    target_fraction: float
    decimator: str
    search_d_pm_x1e4: float
    evaluated: tuple[GridPoint, ...] = field(repr=False, default=())

    def to_json_dict(self) -> dict[str, Any]:
        """The shared scalars, ``target_fraction``, ``decimator`` and ``search_d_pm_x1e4``."""
        return {**super().to_json_dict(), "target_fraction": self.target_fraction,
                "decimator": self.decimator, "search_d_pm_x1e4": self.search_d_pm_x1e4}


class QSDRCSearch:
    """The QS-DRC grid on one mesh, with every decimation, size and metric cached.

    Parameters
    ----------
    mesh : Mesh
        The input (also the metric's original).
    config : QSDRCConfig
    progress : bool
        Show a tqdm bar during :meth:`run`.
    """

    def __init__(
        self, mesh: Mesh, config: QSDRCConfig | None = None, *, progress: bool = True
    ) -> None:
        if mesh.n_faces == 0 or mesh.n_vertices == 0:
            raise EmptyMeshError("QS-DRC needs a mesh with faces")
        used = np.unique(mesh.faces)
        if len(used) < mesh.n_vertices:  # Draco would quantize over their box as well
            remap = np.full(mesh.n_vertices, -1, dtype=np.int64)
            remap[used] = np.arange(len(used))
            mesh = Mesh(mesh.vertices[used], remap[mesh.faces])
        self.mesh = mesh
        self.config = config or QSDRCConfig()
        self.progress = progress
        c = self.config
        by_target: dict[int, float] = {}
        for fr in sorted(c.face_fractions, reverse=True):
            t = min(mesh.n_faces, max(c.min_faces, int(round(fr * mesh.n_faces))))
            by_target.setdefault(t, fr)
        self.targets: tuple[int, ...] = tuple(sorted(by_target))
        self.fraction_of: dict[int, float] = by_target
        self._decimations: dict[int, Decimation] = {}
        self.qslim_failure = ""
        """Why igl.qslim failed on this mesh (``""``: it did not); then it is not called again."""
        self._data: dict[tuple[int, int], bytes] = {}
        self._search: dict[tuple[int, int], Metrics] = {}
        self._search_eval: ReferenceEvaluator | None = None
        self._full_eval: ReferenceEvaluator | None = None

    # cached pieces

    def decimation(self, target_faces: int) -> Decimation:
        """The decimated mesh for one target (computed once)."""
        if target_faces not in self._decimations:
            c = self.config
            todo = [t for t in self.targets if t not in self._decimations]
            if target_faces not in todo:
                todo.append(target_faces)
            if self.qslim_failure:  # igl.qslim failed on this mesh once: never again
                for t in todo:
                    self._decimations[t] = _fallback(self.mesh, t, c.fallback_agg,
                                                     self.qslim_failure, time.perf_counter())
            else:
                decs, failure = decimate_targets(
                    self.mesh, todo, memory_limit_bytes=c.memory_limit_bytes,
                    timeout_s=c.qslim_timeout_s, fallback_agg=c.fallback_agg,
                    in_process=c.qslim_in_process)
                self.qslim_failure = failure
                self._decimations.update(decs)
        return self._decimations[target_faces]

    def data(self, target_faces: int, bits: int) -> bytes:
        """Draco bytes of one configuration (computed once)."""
        key = (target_faces, bits)
        if key not in self._data:
            dec = self.decimation(target_faces)
            self._data[key] = draco_encode(dec.mesh, bits, self.config.compression_level)
        return self._data[key]

    def search_metrics(self, target_faces: int, bits: int) -> Metrics:
        """Search metric of one configuration's decoded mesh (computed once)."""
        key = (target_faces, bits)
        if key not in self._search:
            if self._search_eval is None:
                c = self.config
                self._search_eval = ReferenceEvaluator(
                    self.mesh, samples=c.search_samples, seed=c.seed, oriented=c.oriented
                )
            self._search[key] = self._search_eval.evaluate(draco_decode(self.data(*key)))
        return self._search[key]

    def full_evaluator(self) -> ReferenceEvaluator:
        """The evaluator with ``samples`` per direction (built once)."""
        if self._full_eval is None:
            c = self.config
            if c.samples == c.search_samples and self._search_eval is not None:
                self._full_eval = self._search_eval
            else:
                self._full_eval = ReferenceEvaluator(
                    self.mesh, samples=c.samples, seed=c.seed, oriented=c.oriented
                )
        return self._full_eval

    def grid_point(self, target_faces: int, bits: int, evaluate: bool = False) -> GridPoint:
        """Size (and, with ``evaluate``, search metric) of one configuration."""
        dec = self.decimation(target_faces)
        n = len(self.data(target_faces, bits))
        m = self.search_metrics(target_faces, bits) if evaluate else None
        return GridPoint(
            fraction=self.fraction_of[target_faces],
            target_faces=target_faces,
            faces=dec.mesh.n_faces,
            vertices=dec.mesh.n_vertices,
            bits=bits,
            n_bytes=n,
            decimator=dec.decimator,
            d_pm=None if m is None else m.d_pm,
            d_norm_deg=None if m is None else m.d_norm_deg,
        )

    # the search

    def fitting(self, budget_bytes: int, bar: Any = None) -> list[tuple[int, int]]:
        """Configurations whose Draco bytes fit: every target, bits pruned per target.

        Each target's row stops at its first bits that do not fit (bytes grow with the bits of
        one mesh); no target is skipped, since bytes need not grow with the face count.
        """
        bits = self.config.bits
        fits: list[tuple[int, int]] = []
        for t in self.targets:
            if bar is not None:
                bar.set_postfix_str(f"faces {t}")
            row_fits = 0
            for b in bits:
                if len(self.data(t, b)) > budget_bytes:
                    break
                fits.append((t, b))
                row_fits += 1
            if bar is not None:
                bar.update(len(bits) - row_fits)  # pruned (or the one that did not fit)
        return fits

    def smallest(self) -> GridPoint:
        """The configuration of the grid with the fewest Draco bytes (always at the fewest bits)."""
        b = self.config.bits[0]
        t = min(self.targets, key=lambda t: (len(self.data(t, b)), t))
        return self.grid_point(t, b)

    def run(self, budget_bytes: int | str, grid: str = "full") -> QSDRCResult:
        """The lowest-d_pm configuration that fits ``budget_bytes``.

        ``grid="full"`` evaluates every fitting configuration, ``"top"`` only the most bits
        that fit of each target (the reduced grid of the module docstring).

        Raises
        ------
        BudgetError
            When even the smallest configuration does not fit.
        """
        t0 = time.perf_counter()
        budget = parse_size(budget_bytes)
        if grid not in ("full", "top"):
            raise ConfigError(f"grid must be 'full' or 'top', got {grid!r}")
        c = self.config
        total = len(self.targets) * len(c.bits)
        with tqdm(
            total=total, desc=f"QS-DRC {format_size(budget)}", unit="cfg",
            disable=not self.progress, leave=False,
        ) as bar:
            fits = self.fitting(budget, bar)
            if not fits:
                s = self.smallest()
                raise BudgetError(
                    f"no QS-DRC configuration fits {format_size(budget)} ({budget} bytes): the "
                    f"smallest, {s.faces} faces at {s.bits} bits, takes {s.n_bytes} bytes; "
                    f"give a budget of at least {s.n_bytes} bytes"
                )
            if grid == "top":
                most = {t: b for t, b in fits}  # fits are in increasing bits per target
                fits = sorted(most.items())
            points = []
            for key in fits:
                points.append(self.grid_point(*key, evaluate=True))
                bar.update(1)
        best = min(points, key=lambda p: (p.d_pm, p.n_bytes))
        data = self.data(best.target_faces, best.bits)
        recon = draco_decode(data)
        m = self.full_evaluator().evaluate(recon)
        return QSDRCResult(
            **MeasuredMesh.measured(data, recon, m, faces=best.faces, vertices=best.vertices,
                                    bits=best.bits, budget_bytes=budget,
                                    seconds=time.perf_counter() - t0),
            target_fraction=best.fraction,
            decimator=best.decimator,
            search_d_pm_x1e4=float(best.d_pm) * 1e4,
            evaluated=tuple(points),
        )


def run_qsdrc(
    mesh: Mesh,
    budget_bytes: int | str,
    *,
    seed: int = 0,
    search_samples: int = 100_000,
    samples: int = 1_000_000,
    progress: bool = True,
    config: QSDRCConfig | None = None,
) -> QSDRCResult:
    """Tuned QS-DRC for one budget (what ``nmc baseline qsdrc MESH --size 85KB`` runs).

    Parameters
    ----------
    mesh : Mesh
    budget_bytes : int or str
        Bytes, or a size string for :func:`nmc.units.parse_size` ("85KB").
    seed : int
        Seed of the metric's samples.
    search_samples, samples : int
        Samples per direction for ranking configurations, and for the reported metric.
    progress : bool
        tqdm progress bar.
    config : QSDRCConfig, optional
        Other settings; ``seed``, ``search_samples`` and ``samples`` override its fields.

    Returns
    -------
    QSDRCResult

    Raises
    ------
    BudgetError
        When nothing in the grid fits the budget.
    """
    base = config or QSDRCConfig()
    cfg = QSDRCConfig(
        **{
            **{f: getattr(base, f) for f in base.__dataclass_fields__},
            "seed": seed,
            "search_samples": search_samples,
            "samples": samples,
        }
    )
    return QSDRCSearch(mesh, cfg, progress=progress).run(budget_bytes)


class QSDRCCodec(Codec):
    """QS-DRC as a codec.

    ``encode(mesh, budget_bytes=...)`` runs the grid search; ``encode(mesh, target_faces=...,
    bits=...)`` codes one configuration. The bytes are plain Draco, so ``decode`` is Draco's.
    """

    name = "qs-drc"

    def __init__(self, config: QSDRCConfig | None = None) -> None:
        self.config = config or QSDRCConfig()

    @property
    def description(self) -> str:
        c = self.config
        return (
            f"igl.qslim + Draco cl={c.compression_level}, grid of {len(c.face_fractions)} face "
            f"targets x bits {c.bits[0]}-{c.bits[-1]}, lowest d_pm within the budget"
        )

    def encode(
        self,
        mesh: Mesh,
        *,
        budget_bytes: int | str | None = None,
        target_faces: int | None = None,
        bits: int | None = None,
    ) -> bytes:
        if budget_bytes is not None:
            if target_faces is not None or bits is not None:
                raise ConfigError("give either budget_bytes or target_faces and bits, not both")
            return QSDRCSearch(mesh, self.config, progress=False).run(budget_bytes).data
        if target_faces is None or bits is None:
            raise ConfigError("QS-DRC needs budget_bytes, or both target_faces and bits")
        c = self.config
        dec = decimate(
            mesh, target_faces, memory_limit_bytes=c.memory_limit_bytes,
            timeout_s=c.qslim_timeout_s, fallback_agg=c.fallback_agg,
        )
        return draco_encode(dec.mesh, bits, c.compression_level)

    def decode(self, data: bytes) -> Mesh:
        return draco_decode(data)
