"""Rate control and codec choice: hit a byte budget with the lowest error (beyond the paper).

The paper fixes one configuration per compressed size (§4, hyper-parameter table). nmc instead
searches, per mesh, for the configuration that fits a requested budget ``B``:

* **wavelet** — for a few coarse sizes ``V`` (the base mesh taking a quarter to 85 % of ``B``),
  the subdivision depth ``s`` that brings the remesh to about the input's resolution and one
  level deeper, with a 10-bit base mesh and the Loop subdivision, the quantization step is
  bisected so that the file is the largest that fits ``B``; each candidate is decoded and scored
  with the search metric (fewer samples than the reported one). The best of them is tried once
  more on the midpoint subdivision.
* **neural** — ``V`` and ``s`` from the paper's table scaled to ``B``; the network size (``l``,
  ``k`` at the paper's depth/width ratio) from a size model of the coded weights; after training,
  a last magnitude pruning is bisected so that the file lands in ``[0.95 B, B]``.
* **draco** — the tuned QS-DRC grid (:mod:`nmc.baselines.qsdrc`) inside an ``.nmc`` file.
* **auto** — the candidates above (neural only when asked for, or when CUDA is present: on this
  project's CPUs a training run costs minutes), scored with one shared
  :class:`~nmc.metrics.ReferenceEvaluator`; its codec is recorded in the file.

Every searched candidate decodes to at most ``max_faces`` faces (default twice the input's,
:data:`MAX_FACES_RATIO`): the face count of a uniform remesh is the base mesh's faces times
``4**s``; a wavelet remesh one level deeper than that allows keeps its finest level only where it
bends the surface, as many faces as the cap holds (:mod:`nmc.refine`), and a decimated base mesh
whose level ``s - 1`` would exceed the cap is not coded. Without the cap the finer remeshes decode
to 3-8 times the input's faces.

How much of this search runs is the ``effort`` (:mod:`nmc.effort`): ``best`` is the search above
as it stands, ``default`` tries the candidates an RD model ranks first with the step from a rate
model and QS-DRC only where it can win, ``fast`` the two the model ranks first.
:func:`compress_sizes` codes several budgets of one input, sharing its preparation,
decimations, search metric and QS-DRC search.

Across all candidates the lowest product ``d_pm * d_norm`` wins: both errors count, each by its
relative change (a candidate 10 % lower in d_pm and more than 10 % higher in d_norm loses).

Every try is a row of :attr:`nmc.codecs.Encoded.candidates`: a file (size, search error, its
configuration) or a failure (``error``: a budget that nothing fits, ``fits: False``; a base mesh
whose vertices collide on the Draco grid, tried again with more bits, :data:`RETRY_BASE_BITS`; any
other geometry failure). A failed candidate does not stop ``auto``. The chosen row is marked by
its position in the table, never by matching values.

Layering: this module drives the codecs through :mod:`nmc.codecs.registry` and their parameter
dataclasses only; it reads no header and no bitstream. The codecs call the stages below them
(:mod:`nmc.remesh`, :mod:`nmc.wavelet`, :mod:`nmc.field`, :mod:`nmc.basemesh`), never this module.
"""

from __future__ import annotations

import contextvars
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, replace

import numpy as np

from nmc.basemesh import BaseMeshBitsError
from nmc.codecs.base import Encoded
from nmc.codecs.draco import DracoParams
from nmc.codecs.fullres import MIN_BPV as FULLRES_MIN_BPV
from nmc.codecs.fullres import fullres_candidates, fullres_retry
from nmc.codecs.neural import NeuralParams, bits_per_parameter, field_parameters
from nmc.codecs.registry import by_name, names
from nmc.codecs.wavelet import WaveletParams
from nmc.effort import EFFORTS, EffortPlan, fit_step, plan_for, qsdrc_can_win, rank_candidates
from nmc.errors import BudgetError, ConfigError, GeometryError, NMCError
from nmc.mesh.core import Mesh
from nmc.remesh import Remesher
from nmc.wavelet import WaveletConfig

log = logging.getLogger(__name__)

__all__ = [
    "CODECS",
    "CompressConfig",
    "compress",
    "compress_sizes",
    "field_parameters",
    "fit_wavelet_step",
    "neural_params_for",
]

#: Codec names accepted by ``nmc compress --codec``.
CODECS = ("auto", *names())


@dataclass(frozen=True)
class CompressConfig:
    """What ``nmc compress`` asks for.

    Give ``size`` (rate control) or ``preset`` (a fixed neural configuration), or both (the
    preset's network, fitted to the budget by pruning).
    """

    codec: str = "auto"
    """``"auto"``, ``"neural"``, ``"wavelet"`` or ``"draco"``."""
    size: int | None = None
    """Byte budget of the whole file."""
    preset: str | None = None
    """Neural preset name (:data:`nmc.field.PRESETS`)."""
    epochs: int | None = None
    """Override of the neural training epochs."""
    device: str = "auto"
    """Training device for the neural field."""
    seed: int = 0
    """Seeds training and the search metric's samples."""
    search_samples: int = 100_000
    """Samples per direction of the metric that ranks candidates."""
    neural_in_auto: bool | None = None
    """Include the neural field in ``auto`` (None: only when CUDA is available)."""
    base_coding: str | None = None
    """Base-mesh coding, ``"predictive"``, ``"draco"`` or ``"raw"`` (the paper's); None:
    ``"predictive"`` for the wavelet search, ``"draco"`` for the neural field."""
    base_bits: int | None = None
    """Base-mesh position bits (None: the search's own: :data:`SEARCH_BASE_BITS` for the wavelet
    search's predictive base mesh, :data:`DRACO_SEARCH_BASE_BITS` for a Draco one with retries
    at 12 and 14 bits where vertices collide on the grid, 11 for the neural field)."""
    weight_bits: int = 8
    """Neural weight bit width (4–8)."""
    threads: int | None = None
    """torch CPU threads for training (None: the free cores, :func:`nmc.field.train.free_cores`)."""
    max_faces: int | None = None
    """Most faces the file may decode to (None: :data:`MAX_FACES_RATIO` times the input's face
    count; 0: no cap). The search tries no configuration that decodes to more; a ``preset``
    (its own V and s) is held to an explicit cap only."""
    progress: bool = True
    effort: str = "default"
    """How much of the search runs: ``"fast"``, ``"default"`` or ``"best"`` (:mod:`nmc.effort`)."""

    def __post_init__(self) -> None:
        if self.effort not in EFFORTS:
            raise ConfigError(f"effort must be one of {', '.join(EFFORTS)}, got {self.effort!r}")
        if self.codec not in CODECS:
            raise ConfigError(f"codec must be one of {', '.join(CODECS)}, got {self.codec!r}")
        if self.size is None and self.preset is None:
            raise ConfigError("give a byte budget (--size, e.g. 32KB) or a --preset")
        if self.size is not None and self.size < 256:
            raise ConfigError(f"a budget of {self.size} bytes is too small; give at least 256")
        if self.preset is not None and self.codec not in ("auto", "neural"):
            raise ConfigError("--preset selects a neural configuration; use --codec neural")
        if self.epochs is not None and self.epochs < 1:
            raise ConfigError(f"epochs must be >= 1, got {self.epochs}")
        if not 4 <= self.weight_bits <= 8:
            raise ConfigError(f"weight_bits must be in 4..8, got {self.weight_bits}")
        if self.threads is not None and self.threads < 1:
            raise ConfigError(f"threads must be >= 1 or None, got {self.threads}")
        if self.base_bits is not None and not 1 <= self.base_bits <= 30:
            raise ConfigError(f"base_bits must be in 1..30 or None, got {self.base_bits}")
        if self.base_coding not in (None, "draco", "raw", "predictive"):
            raise ConfigError("base_coding must be 'draco', 'raw' or 'predictive', got "
                              f"{self.base_coding!r}")
        if self.max_faces is not None and self.max_faces < 0:
            raise ConfigError(f"max_faces must be >= 1, 0 (no cap) or None (twice the input's "
                              f"faces), got {self.max_faces}")

    def face_cap(self, n_faces: int) -> int | None:
        """The decoded-face cap for an input of ``n_faces`` faces (None: no cap)."""
        if self.max_faces is None:
            return max(1, int(MAX_FACES_RATIO * n_faces))
        return self.max_faces or None


#: Default decoded-face cap, relative to the input's face count (``CompressConfig.max_faces``).
MAX_FACES_RATIO = 2.0


# --- search metric ----------------------------------------------------------------------------


class _Scorer:
    """The search metric of one input, at ``samples`` per direction (evaluator built once).

    ``screen`` (fewer samples, or None) is the metric candidates are first ranked by; the best
    of them are scored again with ``samples`` (:meth:`_Candidates.rescore`). One scorer serves
    every budget of :func:`compress_sizes`.
    """

    def __init__(self, mesh: Mesh, samples: int, seed: int, screen: int | None = None) -> None:
        self.mesh, self.samples, self.seed = mesh, samples, seed
        self.screen = screen if screen is not None and screen < samples else None
        self._ev: dict[int, object] = {}

    def evaluator(self, samples: int):
        if samples not in self._ev:
            from nmc.metrics import ReferenceEvaluator

            self._ev[samples] = ReferenceEvaluator(self.mesh, samples=samples, seed=self.seed)
        return self._ev[samples]

    def with_screen(self, screen: int | None) -> _Scorer:
        """This scorer (its evaluators shared) screening with ``screen`` samples."""
        other = _Scorer(self.mesh, self.samples, self.seed, screen)
        other._ev = self._ev
        return other

    def full(self, enc: Encoded) -> tuple[float, float]:
        """(d_pm x 1e4, d_norm in degrees) of a candidate's reconstruction, ``samples``."""
        m = self.evaluator(self.samples).evaluate(enc.mesh)
        return float(m.d_pm * 1e4), float(m.d_norm_deg)

    def __call__(self, enc: Encoded) -> tuple[float, float]:
        """The screening score (the full one when there is no screen)."""
        if self.screen is None:
            return self.full(enc)
        m = self.evaluator(self.screen).evaluate(enc.mesh)
        return float(m.d_pm * 1e4), float(m.d_norm_deg)


def _row(enc: Encoded, score: tuple[float, float], **kw) -> dict:
    extra = {"scheme": enc.params["wavelet"]["scheme"]} if "wavelet" in enc.params else {}
    return {"codec": enc.codec, "bytes": enc.n_bytes, "search_d_pm_x1e4": score[0],
            "search_d_norm_deg": score[1], "decoded_faces": enc.mesh.n_faces, **extra,
            **{k: v for k, v in enc.params.items() if not isinstance(v, dict)}, **kw}


def _pick(found: list[tuple]) -> tuple:
    """The lowest ``d_pm * d_norm`` (ties: the lower d_pm, then the first found).

    ``found`` holds ``(candidate, (d_pm, d_norm), ...)`` tuples; the whole tuple is returned.
    One error alone can hide the other: armadillo at 85 KB, the wavelet file is 11 % lower in
    d_pm than QS-DRC (1.04 against 1.17) but 35 % higher in d_norm (4.4° against 3.3°).
    """
    return min(found, key=lambda f: (f[1][0] * f[1][1], f[1][0]))


def _add_fullres(mesh: Mesh, budget: int, cap: int | None, table: _Candidates) -> None:
    """Add the FULLRES files of :func:`fullres_candidates` to ``table``, then the best of them
    fitted again with a tangent dead zone (:func:`fullres_retry`)."""
    coders: dict = {}
    added = [table.add(enc) for enc in fullres_candidates(mesh, budget, cap, coders=coders)]
    if added:
        retry = fullres_retry(_pick(added)[0], budget, coders)
        if retry is not None:
            table.add(retry)


class _Candidates:
    """The candidate table of one ``compress`` call: a row per try, fitting files scored.

    Every try adds one row: a file (its size, search error and configuration), or a failure
    (``"error"``: why it did not give a file). ``found`` holds ``(Encoded, score, row index)``
    of the files, so the chosen row is marked by identity, never by matching values.
    """

    def __init__(self, score: _Scorer | None, keep: int | None = None) -> None:
        self.score = score
        self.keep = keep
        self.rows: list[dict] = []
        self.found: list[tuple[Encoded, tuple[float, float], int]] = []
        self.finalists: list[int] | None = None

    def add(self, enc: Encoded) -> tuple[Encoded, tuple[float, float], int]:
        e = self.score(enc) if self.score is not None else (float("nan"), float("nan"))
        entry = (enc, e, len(self.rows))
        self.rows.append(_row(enc, e))
        self.found.append(entry)
        if self.keep is not None:
            self._free()
        return entry

    def _free(self) -> None:
        """Drop the reconstructions of the candidates out of the best ``keep`` (memory)."""
        ranked = sorted(self.found, key=lambda f: (f[1][0] * f[1][1], f[1][0]))
        for enc, _, _ in ranked[self.keep:]:
            if enc.mesh.n_faces:
                enc.mesh = Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))

    def rescore(self, n: int) -> None:
        """Score the best ``n`` screened files again with the full metric; choose among them."""
        if not self.found or n <= 0 or self.score is None or self.score.screen is None:
            return
        ranked = sorted(self.found, key=lambda f: (f[1][0] * f[1][1], f[1][0]))[:n]
        self.finalists = []
        for k, (enc, screen, index) in enumerate(self.found):
            if all(index != r[2] for r in ranked):
                continue
            full = self.score.full(enc)
            self.found[k] = (enc, full, index)
            self.rows[index].update(screen_d_pm_x1e4=screen[0], screen_d_norm_deg=screen[1],
                                    search_d_pm_x1e4=full[0], search_d_norm_deg=full[1])
            self.finalists.append(index)

    def fail(self, codec: str, error: Exception | str, **desc) -> None:
        self.rows.append({"codec": codec, **desc, "error": str(error)})

    def choose(self) -> Encoded:
        """The best file, with every row marked ``chosen`` (True for its row only).

        After :meth:`rescore`, the best of the rescored files.
        """
        pool = self.found if self.finalists is None else [
            f for f in self.found if f[2] in self.finalists]
        enc, _, index = _pick(pool)
        for i, r in enumerate(self.rows):
            r["chosen"] = i == index
        enc.candidates = self.rows
        return enc


# --- wavelet ----------------------------------------------------------------------------------

#: Base-mesh bytes per coarse vertex (Draco, 11 bits), measured on the project's meshes; only
#: used to place the candidate coarse sizes. Kept for the predictive base mesh (about 2 bytes
#: per vertex): the RD model of :mod:`nmc.effort` was fitted on these candidates, and larger
#: coarse meshes would mostly exceed the default face cap.
BASE_BYTES_PER_VERTEX = 4.0


#: Shares of the budget the wavelet search gives the base mesh (one coarse size each).
BASE_FRACTIONS = (0.25, 0.4, 0.55, 0.7, 0.85)

#: Largest remesh the wavelet search tries for the deeper candidate: relative to the input's
#: vertex count, and in vertices.
MAX_REMESH_RATIO = 8.0
MAX_REMESH_VERTICES = 2**20
#: Base-mesh coding of every wavelet candidate (:mod:`nmc.basemesh`; against Draco,
#: ``benchmarks/bm_base_coding.py``).
SEARCH_BASE_CODING = "predictive"
#: ``-log2`` of the normal step of the wavelet candidates' predictive base mesh
#: (``benchmarks/bm_base_coding.py``).
SEARCH_BASE_BITS = 9
#: Draco bits of a wavelet candidate's base mesh with ``base_coding="draco"`` (12 bits never
#: won: +12 % d_pm on average, ``benchmarks/bm_ablation.py``).
DRACO_SEARCH_BASE_BITS = 10


def _wavelet_candidates(n_vertices: int, budget: int, n_faces: int | None = None,
                        max_faces: int | None = None) -> list[tuple[int, int]]:
    """(V_coarse, s) pairs the wavelet search tries for a budget of ``budget`` bytes.

    Five coarse sizes (the base mesh taking about a quarter, 40, 55, 70 and 85 % of the budget,
    :data:`BASE_FRACTIONS`: detailed meshes want large bases; the dragon at 8 KB reaches d_pm 14.2
    at 55 %, 12.0 at 70 % and 11.5 at 85 %); for each, the depth ``s0`` that brings the remesh
    nearest to 1.5 times the input's vertex count and ``s0 + 1`` when that remesh stays within
    :data:`MAX_REMESH_RATIO` times the input (a finer remesh costs few bytes: its finest wavelet
    level is mostly quantized to zero, and it often wins at 32 KB; ``benchmarks/bm_ablation.py``).

    With a cap of ``max_faces`` decoded faces, ``s`` goes at most one level deeper than the
    deepest whose expected face count :func:`expected_faces` (``n_faces`` the input's) is within
    it: that file's finest level is refined adaptively to the cap (:mod:`nmc.refine`; armadillo
    at 16 KB: d_pm 3.65 on V = 2200, s = 3 refined, against 4.22 on the best uniform remesh,
    ``benchmarks/bm_refine.py``). ``V`` is lowered to the cap itself where even ``s = 0`` is
    above it.
    """
    ratio = (n_faces / n_vertices) if n_faces else 2.0
    out = []
    for frac in BASE_FRACTIONS:
        v = int(frac * budget / BASE_BYTES_PER_VERTEX)
        v = max(min(64, n_vertices), min(v, max(4, n_vertices // 4)))
        s_cap = 4
        if max_faces is not None:
            v = max(4, min(v, int(max_faces / ratio)))
            s_cap = 0
            while s_cap < 4 and expected_faces(v, s_cap, ratio) <= max_faces:
                s_cap += 1  # one level past the cap: refined (s_cap - 1 is uniform)
        s0 = int(np.clip(round(math.log(max(1.0, 1.5 * n_vertices / v), 4)), 1, 4))
        for s in dict.fromkeys((min(s0, s_cap), s0 + 1)):
            if s > s_cap or (s > s0 and v * 4.0**s > min(MAX_REMESH_RATIO * n_vertices,
                                                          MAX_REMESH_VERTICES)):
                continue
            if (v, s) not in out:
                out.append((v, s))
    return out


def expected_faces(coarse_vertices: int, subdivisions: int, faces_per_vertex: float = 2.0) -> int:
    """Faces of a remesh before decimation: ``4**s`` times the base mesh's expected faces.

    The base mesh keeps the input's faces per vertex (2 for a closed mesh of genus 0); the
    search checks the decimated base mesh's real count (:func:`decoded_faces`) before coding.
    """
    return int(round(coarse_vertices * faces_per_vertex)) * 4**subdivisions


def decoded_faces(base_faces: int, subdivisions: int) -> int:
    """Faces of a base mesh of ``base_faces`` faces subdivided ``subdivisions`` times."""
    return int(base_faces) * 4**int(subdivisions)


#: Base-mesh bits a wavelet candidate is tried with again, in turn, when its base mesh's
#: vertices collide on the Draco grid at fewer bits (:class:`nmc.basemesh.BaseMeshBitsError`).
RETRY_BASE_BITS = (12, 14)


@dataclass
class _StepModel:
    """How :func:`fit_wavelet_step` finds the step inside one ``compress`` call (its effort).

    ``plan`` None bisects; otherwise the rate model :func:`nmc.effort.fit_step` runs at the
    plan's tolerance, starting from the step and slope of the previous candidate.
    """

    plan: EffortPlan | None = None
    step: float | None = None
    slope: float | None = None
    sizings: int = 0


_STEP_MODEL: contextvars.ContextVar[_StepModel] = contextvars.ContextVar("nmc_step_model")


def fit_wavelet_step(remesher: Remesher, params: WaveletParams, budget: int) -> Encoded | None:
    """The step of the largest file within ``budget``, that file decoded (None if none fits).

    Outside :func:`compress` (and with ``effort="best"``) the step is bisected in log2 between
    2^-20 and 2^-2 (13 sizings); with ``effort`` ``default`` or ``fast`` it comes from the rate
    model of :mod:`nmc.effort` (a few sizings). Sizes come from a
    :class:`~nmc.codecs.wavelet.StepSizer` (the transform is computed once per candidate).
    """
    codec = by_name("wavelet")
    model = _STEP_MODEL.get(_StepModel())
    sizer = codec.sizer(remesher, params)  # remeshing errors are real errors

    def size_at(step: float) -> int | None:
        try:
            return sizer(step)
        except ConfigError:  # a step so fine that a coefficient overflows the coder
            return None

    if model.plan is not None and model.plan.rate_model:
        kw = {} if model.step is None else {"first_step": model.step, "slope": model.slope}
        res = fit_step(size_at, budget, sizer.fixed_bytes, tol=model.plan.step_tol,
                       max_sizings=model.plan.max_sizings, **kw)
        model.sizings += res.sizings
        if res.step is None:
            return None
        model.step, model.slope = res.step, res.slope
        step = res.step
    else:
        lo, hi = -20.0, -2.0  # log2 of the step, in the unit frame
        s_hi = size_at(2.0**hi)
        if s_hi is None or s_hi > budget:
            return None
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            s = size_at(2.0**mid)
            if s is not None and s <= budget:
                hi = mid
            else:
                lo = mid
        model.sizings += sizer.calls
        step = 2.0**hi
    sizer = None  # the coefficients: not needed for the file itself
    return codec.encode(remesher, replace(params, wavelet=replace(params.wavelet, step=step)))


def _search_wavelet(remesher: Remesher, budget: int, cfg: CompressConfig,
                    table: _Candidates, cap: int | None = None,
                    plan: EffortPlan | None = None) -> list[GeometryError]:
    """Add every wavelet candidate to ``table``; return the errors of those that failed.

    Each (V, s) of :func:`_wavelet_candidates` on the Loop subdivision; then, while the best has
    the largest base mesh tried at its depth, one :data:`ASCENT_FACTOR` times larger (at most
    ``plan.ascent`` times); then the best once more on the midpoint subdivision: Loop wins on
    smooth and organic shapes, the midpoint rule on meshes of flat faces and sharp edges (fandisk
    at 8 KB: d_pm 2.45 against 11.59, ``benchmarks/bm_subdivision.py``). A candidate whose
    base-mesh vertices collide on the Draco grid is tried again with :data:`RETRY_BASE_BITS`.
    With a face cap ``cap``, a candidate whose decimated base mesh subdivided ``s - 1`` times
    has more faces is not coded (a row with that count as ``decoded_faces`` and the reason);
    one whose level ``s`` exceeds the cap gets an adaptive finest level (:mod:`nmc.refine`).

    ``plan`` (:func:`nmc.effort.plan_for`; None: ``best``) keeps the ``top_k`` candidates the RD
    model ranks first, and makes the midpoint retry optional.
    """
    from nmc.progress import stage

    plan = plan or plan_for("best")
    errors: list[GeometryError] = []
    params_of: dict[int, WaveletParams] = {}
    coding = cfg.base_coding or SEARCH_BASE_CODING
    bits = cfg.base_bits if cfg.base_bits is not None else (
        SEARCH_BASE_BITS if coding == "predictive" else DRACO_SEARCH_BASE_BITS)

    def attempt(params: WaveletParams) -> None:
        ladder = [params.base_bits, *(b for b in RETRY_BASE_BITS if b > params.base_bits)]
        for b in ladder if params.base_coding == "draco" else ladder[:1]:
            p = replace(params, base_bits=b)
            desc = {"coarse_vertices": p.coarse_vertices, "subdivisions": p.subdivisions,
                    "base_bits": b, "scheme": p.wavelet.scheme}
            try:
                if _over_cap(remesher, p, cap, table, desc):
                    return
                enc = fit_wavelet_step(remesher, p, budget)
            except GeometryError as e:  # this base mesh cannot be coded: try the others
                table.fail("wavelet", e, **desc)
                errors.append(e)
                if isinstance(e, BaseMeshBitsError):
                    continue
                return
            if enc is None:
                table.fail("wavelet", f"no quantization step fits {budget} bytes", **desc)
            elif cap is not None and enc.mesh.n_faces > cap:
                table.fail("wavelet", _cap_message(enc.mesh.n_faces, cap), **desc,
                           decoded_faces=enc.mesh.n_faces)
            else:
                params_of[table.add(enc)[2]] = p
            return

    pairs = _wavelet_pairs(remesher.mesh, budget, cap, plan)
    remesher.prefetch(_ladder(pairs, remesher.mesh.n_vertices, plan))  # one decimation run
    total = len(pairs) + int(plan.midpoint)
    with stage(f"wavelet {_kb(budget)}", total, disable=not cfg.progress) as bar:
        for v, s in pairs:
            bar.step(f"V={v} s={s} loop")
            attempt(WaveletParams(v, s, coding, bits, max_faces=cap))
            done = [f for f in table.found if f[2] in params_of]
            if done:  # only the best remesh is needed again (its midpoint twin)
                lead = params_of[_pick(done)[2]]
                remesher.keep_only(lead.coarse_vertices, lead.subdivisions)
        tried = list(pairs)
        wavelet = [f for f in table.found if f[2] in params_of]
        for _ in range(plan.ascent if wavelet else 0):  # a larger base while the largest wins
            best = params_of[_pick(wavelet)[2]]
            v, s = best.coarse_vertices, best.subdivisions
            up = _ascend(v, remesher.mesh.n_vertices)
            if v < max(w for w, t in tried if t == s) or up is None:
                break
            bar.grow()
            bar.step(f"V={up} s={s} loop (larger base)")
            attempt(replace(best, coarse_vertices=up))  # if it loses, the next turn stops
            tried.append((up, s))
            wavelet = [f for f in table.found if f[2] in params_of]
            lead = params_of[_pick(wavelet)[2]]
            remesher.keep_only(lead.coarse_vertices, lead.subdivisions)
        if wavelet and plan.midpoint:
            best = params_of[_pick(wavelet)[2]]
            bar.step(f"V={best.coarse_vertices} s={best.subdivisions} midpoint")
            attempt(replace(best, wavelet=WaveletConfig(scheme="midpoint")))
    return errors


#: Growth of the base mesh per step of the search's ascent in ``V`` (:attr:`EffortPlan.ascent`).
ASCENT_FACTOR = 1.2


def _ascend(v: int, n_vertices: int) -> int | None:
    """The next coarse size of the ascent from ``v`` (None past the candidates' bound)."""
    up = int(round(v * ASCENT_FACTOR))
    return up if up <= max(4, n_vertices // 4) else None


def _ladder(pairs: list[tuple[int, int]], n_vertices: int, plan: EffortPlan) -> set[int]:
    """Coarse sizes to decimate to: the pairs' and, from each depth's largest, the ascent's."""
    out = {v for v, _ in pairs}
    for s in {s for _, s in pairs}:
        v = max(w for w, t in pairs if t == s)
        for _ in range(plan.ascent):
            v = _ascend(v, n_vertices)
            if v is None:
                break
            out.add(v)
    return out


def _wavelet_pairs(m: Mesh, budget: int, cap: int | None, plan: EffortPlan
                   ) -> list[tuple[int, int]]:
    """The (V, s) pairs the wavelet search codes for ``m`` at ``budget``: every candidate of
    :func:`_wavelet_candidates`, or the plan's ``top_k`` the RD model ranks first."""
    pairs = _wavelet_candidates(m.n_vertices, budget, m.n_faces, cap)
    if plan.top_k is not None:
        ratio = m.n_faces / max(1, m.n_vertices)
        pairs = rank_candidates(pairs, budget, m.n_faces,
                                lambda v, s: expected_faces(v, s, ratio),
                                BASE_BYTES_PER_VERTEX)[:plan.top_k]
    return pairs


def _kb(n: int) -> str:
    from nmc.units import format_size

    return format_size(n)


def _cap_message(faces: int, cap: int) -> str:
    return f"decodes to {faces} faces, more than max_faces {cap}"


def _over_cap(remesher: Remesher, params, cap: int | None, table: _Candidates,
              desc: dict) -> bool:
    """Whether ``params`` decodes to more than ``cap`` faces (then a failed row is added).

    The count is the decimated base mesh's faces times ``4**(s - 1)``, known before any coding:
    the least an adaptive finest level (:mod:`nmc.refine`) can keep.
    """
    if cap is None:
        return False
    dec, _ = remesher.decimation(params.coarse_vertices)
    faces = decoded_faces(len(dec.faces), max(0, params.subdivisions - 1))
    if faces <= cap:
        return False
    table.fail(desc.get("codec", "wavelet"), _cap_message(faces, cap),
               **{k: v for k, v in desc.items() if k != "codec"}, decoded_faces=faces)
    return True


# --- neural -----------------------------------------------------------------------------------


def neural_params_for(budget: int, n_vertices: int, cfg: CompressConfig,
                      n_faces: int | None = None, max_faces: int | None = None) -> NeuralParams:
    """A neural configuration whose expected file size is slightly above ``budget``.

    The coarse size follows the paper's table (2000 vertices at 85 KB), scaled with the budget;
    the network keeps the paper's depth/width ratio (l = 20, k = 56 at 85 KB) and is sized so the
    coded weights fill what the base mesh leaves (then trimmed after training). With a cap of
    ``max_faces`` decoded faces (``n_faces``: the input's), ``s`` is lowered until
    :func:`expected_faces` is within it.
    """
    from nmc.field import FieldConfig, get_preset

    v = int(np.clip(2000 * (budget / 85_000) ** 0.5, 100, max(100, n_vertices // 4)))
    v = min(v, n_vertices)
    s = int(np.clip(round(math.log(max(1.0, n_vertices / v), 4)), 1, 3))
    if max_faces is not None:
        ratio = n_faces / n_vertices if n_faces else 2.0
        while s > 0 and expected_faces(v, s, ratio) > max_faces:
            s -= 1
    base = v * BASE_BYTES_PER_VERTEX
    weight_bytes = max(1000.0, budget - base - 200) * 1.05
    best = (1, 8)
    bpp = bits_per_parameter(cfg.weight_bits)
    for k in range(8, 129, 2):
        l_ = max(2, round(k * 20 / 56))
        if field_parameters(l_, k, min(4, l_), 10) * bpp / 8 <= weight_bytes:
            best = (l_, k)
    l_, k = best
    train = get_preset("fast").train
    if cfg.epochs is not None:
        train = replace(train, epochs=cfg.epochs)
    return NeuralParams(coarse_vertices=v, subdivisions=s, base_coding=cfg.base_coding or "draco",
                        base_bits=_neural_base_bits(cfg), weight_bits=cfg.weight_bits,
                        field=FieldConfig(hidden_layers=l_, width=k, ring_layers=min(4, l_)),
                        train=train)


#: Base-mesh bits of the neural field (the paper's table has no base-mesh coding).
NEURAL_BASE_BITS = 11


def _neural_base_bits(cfg: CompressConfig) -> int:
    return cfg.base_bits if cfg.base_bits is not None else NEURAL_BASE_BITS


def _fit_neural_budget(remesher: Remesher, params: NeuralParams, budget: int | None,
                       cfg: CompressConfig) -> Encoded:
    codec = by_name("neural")
    enc = codec.encode(remesher, params, device=cfg.device, seed=cfg.seed, progress=cfg.progress)
    if budget is None or enc.n_bytes <= budget:
        return enc
    lo, hi = 0.0, 1.0  # extra density: lo fits (after search), hi does not
    best = None
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        e = codec.encode(remesher, replace(params, extra_density=mid), fitted=enc.fitted,
                         progress=False)
        if e.n_bytes <= budget:
            lo, best = mid, e
            if e.n_bytes >= 0.97 * budget:
                break
        else:
            hi = mid
    if best is None:
        raise BudgetError(
            f"the neural field does not fit {budget} bytes even fully pruned (the base mesh "
            "alone may be too large); give a larger --size or use --codec wavelet"
        )
    return best


def _neural(remesher: Remesher, cfg: CompressConfig, cap: int | None = None) -> Encoded:
    """The neural file of ``cfg``; BudgetError when it decodes to more than ``cap`` faces."""
    from nmc.field import get_preset

    m = remesher.mesh
    if cfg.preset is not None:
        p = get_preset(cfg.preset, **({"epochs": cfg.epochs} if cfg.epochs else {}))
        params = NeuralParams(p.coarse_vertices, p.subdivisions, cfg.base_coding or "draco",
                              _neural_base_bits(cfg),
                              cfg.weight_bits, p.field, p.train)
        cap = cfg.max_faces or None  # a preset is held to an explicit cap only
    else:
        params = neural_params_for(cfg.size, m.n_vertices, cfg, m.n_faces, cap)
    if cfg.threads is not None:
        params = replace(params, train=replace(params.train, num_threads=cfg.threads))
    if cap is not None:
        dec, _ = remesher.decimation(params.coarse_vertices)
        faces = decoded_faces(len(dec.faces), params.subdivisions)
        if faces > cap:
            raise BudgetError(f"the neural field ({params.coarse_vertices} coarse vertices, "
                              f"{params.subdivisions} subdivisions) {_cap_message(faces, cap)}; "
                              "give a larger max_faces (--max-faces) or 0 for no cap")
    return _fit_neural_budget(remesher, params, cfg.size, cfg)


# --- entry point ------------------------------------------------------------------------------


def _draco_within(enc: Encoded, cap: int | None) -> Encoded:
    """``enc`` (a QS-DRC file), or BudgetError when it decodes to more than ``cap`` faces.

    QS-DRC only decimates, so this happens only with a cap below the input's face count.
    """
    if cap is not None and enc.mesh.n_faces > cap:
        raise BudgetError(f"the QS-DRC file {_cap_message(enc.mesh.n_faces, cap)}; give a "
                          "larger max_faces (--max-faces) or 0 for no cap")
    return enc


def _cuda() -> bool:
    """Whether CUDA is available; on Linux without an NVIDIA driver, known without torch."""
    if sys.platform.startswith("linux") and not any(
            os.path.exists(p) for p in ("/proc/driver/nvidia", "/dev/nvidiactl", "/dev/dxg")):
        return False  # no driver: importing torch (seconds) cannot find a device either
    try:
        import torch

        return bool(torch.cuda.is_available())
    except ImportError:  # pragma: no cover - torch is a core dependency
        return False


def compress(mesh: Mesh, cfg: CompressConfig, *, remesher: Remesher | None = None,
             qsdrc=None, scorer: _Scorer | None = None) -> Encoded:
    """Compress ``mesh`` under ``cfg`` (see the module docstring).

    ``remesher`` (a :class:`~nmc.remesh.Remesher` of ``mesh``), ``qsdrc`` (a
    :func:`~nmc.codecs.draco.qsdrc_search` of it) and ``scorer`` (the search metric) carry work
    over from earlier calls, e.g. when one mesh is compressed at several budgets
    (:func:`compress_sizes`).

    Returns
    -------
    Encoded
        The chosen file, its reconstruction and every candidate tried (``candidates``: one row
        per try; failed tries carry an ``error``, the chosen one ``chosen: True``).

    Raises
    ------
    BudgetError
        When no codec fits the budget.
    GeometryError
        When every candidate failed and one failed on the geometry (e.g. a base mesh that
        cannot be coded).
    """
    t0 = time.perf_counter()
    remesher = remesher or Remesher(mesh, progress=cfg.progress)
    cap = cfg.face_cap(remesher.mesh.n_faces)
    plan = plan_for(cfg.effort)
    if cfg.codec == "neural" or (cfg.codec == "auto" and cfg.preset is not None):
        enc = _neural(remesher, cfg, cap)
        enc.candidates = [_row(enc, (float("nan"), float("nan")))]
        enc.seconds = time.perf_counter() - t0
        return enc
    draco = by_name("draco")
    draco_params = DracoParams(cfg.size, cfg.seed, cfg.search_samples)
    if cfg.codec == "draco":
        enc = _draco_within(draco.encode(remesher, draco_params, progress=cfg.progress,
                                         search=qsdrc), cap)
        enc.candidates = [_row(enc, (float("nan"), float("nan")))]
        enc.seconds = time.perf_counter() - t0
        return enc
    if scorer is None or (scorer.samples, scorer.seed) != (cfg.search_samples, cfg.seed):
        scorer = _Scorer(remesher.mesh, cfg.search_samples, cfg.seed)
    table = _Candidates(scorer.with_screen(plan.screen_samples), keep=max(1, plan.rescore))
    model = _StepModel(plan if plan.rate_model else None)
    token = _STEP_MODEL.set(model)
    try:
        errors: list[NMCError] = [] if cfg.codec == "fullres" else list(
            _search_wavelet(remesher, cfg.size, cfg, table, cap, plan))
    finally:
        _STEP_MODEL.reset(token)
    if cfg.codec == "fullres":  # the whole mesh (or its decimations): the best that fits
        _add_fullres(remesher.mesh, cfg.size, cap, table)
        if not table.found:
            raise BudgetError(
                f"--codec fullres needs at least {FULLRES_MIN_BPV:g} bits per input vertex "
                f"({math.ceil(FULLRES_MIN_BPV * remesher.mesh.n_vertices / 8)} bytes for this "
                f"mesh) and a face cap of at least its {remesher.mesh.n_faces} faces; give a "
                "larger --size or another --codec")
    if cfg.codec == "auto":
        n = remesher.mesh.n_vertices
        if plan.qsdrc == "always" or qsdrc_can_win(cfg.size, n):
            grid = {} if plan.qsdrc_grid == "full" else {"grid": plan.qsdrc_grid}
            from nmc.progress import stage

            with stage(f"QS-DRC {_kb(cfg.size)}", 1, disable=not cfg.progress) as bar:
                bar.step(f"{plan.qsdrc_grid} grid")
            try:
                table.add(_draco_within(draco.encode(remesher, draco_params, search=qsdrc,
                                                     **grid), cap))
            except BudgetError as e:
                table.fail("draco", e, fits=False)
            except NMCError as e:
                table.fail("draco", e)
                errors.append(e)
        else:
            table.fail("draco", f"not tried: {cfg.size} bytes is under "
                       f"{_QSDRC_WHY} ({n} input vertices; effort {cfg.effort})", skipped=True)
        _add_fullres(remesher.mesh, cfg.size, cap, table)  # the whole mesh, if it fits
        use_neural = cfg.neural_in_auto if cfg.neural_in_auto is not None else _cuda()
        if use_neural:
            try:
                table.add(_neural(remesher, cfg, cap))
            except BudgetError as e:
                table.fail("neural", e, fits=False)
            except GeometryError as e:
                table.fail("neural", e)
                errors.append(e)
    table.rescore(plan.rescore)
    remesher.clear_remeshes()  # a remesher shared across budgets keeps only its decimations
    if not table.found:
        if errors:
            raise errors[-1]
        raise BudgetError(
            f"nothing fits {cfg.size} bytes: even the coarsest base mesh with the coarsest "
            "displacements is larger; give a larger --size"
        )
    enc = table.choose()
    enc.params = {**enc.params, "effort": cfg.effort, "step_sizings": model.sizings}
    enc.seconds = time.perf_counter() - t0
    return enc


_QSDRC_WHY = "the budget from which QS-DRC can win (nmc.effort.QSDRC_MIN_BYTES_PER_VERTEX)"


def compress_sizes(mesh: Mesh, cfg: CompressConfig, sizes: list[int]) -> list[Encoded]:
    """``compress`` at every budget of ``sizes`` (``cfg.size`` ignored), sharing the work.

    One :class:`~nmc.remesh.Remesher` (input preparation, and the decimations to every coarse
    size any budget's candidates use, made in one run of the greedy loop), one search metric
    (the input's samples and distance tree) and one QS-DRC search (its decimations and Draco
    sizes) serve every budget. Returns one :class:`Encoded` per budget, in
    the order given; a budget nothing fits raises as :func:`compress` does.
    """
    if not sizes:
        raise ConfigError("give at least one budget")
    remesher = Remesher(mesh, progress=cfg.progress)
    scorer = _Scorer(remesher.mesh, cfg.search_samples, cfg.seed)
    search = None
    if cfg.codec in ("auto", "draco"):
        from nmc.codecs.draco import qsdrc_search

        search = qsdrc_search(remesher.mesh, seed=cfg.seed, search_samples=cfg.search_samples,
                              progress=cfg.progress)
    if cfg.codec == "wavelet" or (cfg.codec == "auto" and cfg.preset is None):
        # every budget's coarse sizes in one decimation run
        plan, cap = plan_for(cfg.effort), cfg.face_cap(remesher.mesh.n_faces)
        remesher.prefetch(v for size in sizes for v in _ladder(
            _wavelet_pairs(remesher.mesh, int(size), cap, plan), remesher.mesh.n_vertices, plan))
    out = []
    for size in sizes:
        out.append(compress(mesh, replace(cfg, size=int(size)), remesher=remesher,
                            qsdrc=search, scorer=scorer))
    return out
