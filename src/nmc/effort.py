"""Encoder effort: how much of the rate-control search ``nmc compress`` runs (beyond the paper).

:mod:`nmc.rate` searches wavelet configurations ``(V, s)`` and QS-DRC for the best file within a
byte budget. Three efforts trade encoder time against that search (``--effort``):

* ``best`` — every candidate of :func:`nmc.rate._wavelet_candidates`, the quantization step
  bisected (13 sizings per candidate), every candidate scored with ``search_samples``, the
  midpoint retry of the best, the full QS-DRC grid at every budget. These are the candidates
  and the step search of earlier releases (the files differ from theirs since the wavelet
  quantizer became rate-distortion optimized).
* ``default`` — the candidates ranked by the RD model below and only the :attr:`EffortPlan.top_k`
  best tried, the step from the rate model (:func:`fit_step`, a few sizings), candidates screened
  with fewer samples and the best two scored again with ``search_samples``, the midpoint retry of
  the best, QS-DRC only where it can win (:func:`qsdrc_can_win`) and then on its reduced grid.
* ``fast`` — the RD model's first three candidates (Loop), the step from the rate model at a
  looser tolerance, no midpoint retry, QS-DRC as in ``default``.

``best`` and ``default`` then climb in ``V``: while the best candidate has the largest base
mesh tried at its depth, a base mesh :data:`nmc.rate.ASCENT_FACTOR` times larger is tried, up to
:attr:`EffortPlan.ascent` times (lucy at 8 KB, RD tables: d_pm 5.36 / 9.8° on V = 2419 against
5.70 / 10.6° on 1400). The candidates' fractions were placed for Draco's 4 bytes per base
vertex; the predictive base mesh takes about 2, and the adaptive finest level lets larger bases
stay within the face cap.

Rate model. For one remesh the displacement bytes follow a power law of the step,
``log(bytes - fixed) = a + b log(step)`` (``b`` near :data:`RATE_SLOPE`): from one sizing at a
guessed step, the step that fills the budget is predicted with that slope, sized, and then the
slope is refitted on the last two sizings (secant in log-log), inside a bracket of steps known to
fit and not to fit, until the file lands in ``[(1 - tol) B, B]``.

RD model. The search error of a wavelet candidate, relative to the best of its budget, grows with
the distance of the base mesh's share of the budget ``f = BASE_BYTES_PER_VERTEX V / B`` from
:data:`RD_BEST_FRACTION` and with how far its decoded face count falls below
:data:`RD_DENSITY` times the input's::

    log(score / best) ~ RD_FRACTION_WEIGHT * log(f / RD_BEST_FRACTION)**2
                        + RD_DENSITY_WEIGHT * max(0, log(RD_DENSITY * F_in / F_decoded))

The constants were fitted by ``python benchmarks/fit_effort.py --make
benchmarks/results/effort_tables`` (a grid over the four constants, minimising the mean regret of
the first candidate plus that of the best of the first three) on the candidate tables of ``nmc
compress MESH --size 8KB,16KB,32KB --codec wavelet --effort best --max-faces none --json`` (the
whole search of the release before ``--effort``, which ``best`` keeps, without a face cap) for
armadillo, horse, lucy, nefertiti, igea and the dragon: each Loop candidate's ``search_d_pm_x1e4
* search_d_norm_deg`` against the best of its budget. On those 18 tables the mean regret (log of
the score ratio) is 0.022 for the first candidate (max 0.108, lucy 16 KB) and 0.003 for the best
of the first three (max 0.024, lucy 16 KB); fitted on five meshes and measured on the sixth,
0.022 and 0.014. The constants fitted before the dragon and the uncapped tables were in
(``RD_BEST_FRACTION`` 0.55, weight 0.2, density 1.0, weight 0.5) score 0.071 and 0.011 on the
same tables: they left igea's deeper remeshes (1600 and 3200 vertices at s = 4) out of the
first three.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from nmc.errors import ConfigError

__all__ = [
    "EFFORTS",
    "EffortPlan",
    "RATE_SLOPE",
    "fit_step",
    "plan_for",
    "qsdrc_can_win",
    "rank_candidates",
    "rd_penalty",
]

#: Efforts accepted by ``nmc compress --effort``.
EFFORTS = ("fast", "default", "best")

#: Typical slope ``d log(displacement bytes) / d log(step)`` of the wavelet coder (negative);
#: only the first prediction uses it, later ones refit it.
RATE_SLOPE = -1.1
#: First step tried when nothing better is known (unit frame: box side 1).
RATE_FIRST_STEP = 2.0**-9
#: log2-step range the rate model keeps to (that of the bisection).
RATE_LOG2_RANGE = (-20.0, -2.0)

#: Base-mesh share of the budget the RD model prefers (fitted, see the module docstring).
RD_BEST_FRACTION = 0.5
#: Weight of the squared log-distance from that share.
RD_FRACTION_WEIGHT = 0.3
#: Decoded faces, relative to the input's, below which a candidate loses detail.
RD_DENSITY = 1.6
#: Weight of the log-shortfall of the decoded faces.
RD_DENSITY_WEIGHT = 0.8

#: Budget per input vertex from which QS-DRC is tried (``default`` and ``fast``). On the RD
#: meshes (benchmarks/results/rd, armadillo, horse, lucy, nefertiti, igea, dragon) QS-DRC's
#: d_pm x d_norm is at least 1.31 times nmc's at every budget (the closest: lucy at 8 KB), so
#: below 1 byte per input vertex it is not tried at all.
QSDRC_MIN_BYTES_PER_VERTEX = 1.0


@dataclass(frozen=True)
class EffortPlan:
    """What one effort runs (see the module docstring)."""

    effort: str
    top_k: int | None
    """Wavelet candidates tried, best first by the RD model (None: all, in list order)."""
    rate_model: bool
    """Step from :func:`fit_step` (False: bisection)."""
    step_tol: float
    """The rate model stops once the file is within ``[(1 - step_tol) B, B]``."""
    max_sizings: int
    """Most sizings the rate model spends on one candidate."""
    screen_samples: int | None
    """Samples per direction that screen candidates (None: ``search_samples`` for all)."""
    rescore: int
    """Best screened candidates scored again with ``search_samples`` (0: none)."""
    midpoint: bool
    """Try the best Loop candidate once more on the midpoint subdivision."""
    qsdrc: str
    """``"always"`` or ``"gate"`` (:func:`qsdrc_can_win`)."""
    qsdrc_grid: str
    """``"full"`` or ``"top"`` (:meth:`nmc.baselines.QSDRCSearch.run`)."""
    ascent: int = 0
    """Larger base meshes tried, one after the other, while the largest one tried at its depth
    is the best (:func:`nmc.rate._search_wavelet`)."""


_PLANS = {
    "best": EffortPlan("best", None, False, 0.0, 13, None, 0, True, "always", "full", 3),
    "default": EffortPlan("default", 3, True, 0.003, 10, 30_000, 2, True, "gate", "top", 3),
    "fast": EffortPlan("fast", 3, True, 0.01, 6, 30_000, 0, False, "gate", "top"),
}


def plan_for(effort: str) -> EffortPlan:
    """The :class:`EffortPlan` of ``effort`` (ConfigError for an unknown name)."""
    if effort not in _PLANS:
        raise ConfigError(f"effort must be one of {', '.join(EFFORTS)}, got {effort!r}")
    return _PLANS[effort]


def qsdrc_can_win(budget: int, n_vertices: int) -> bool:
    """Whether QS-DRC is worth trying at ``budget`` bytes for an input of ``n_vertices``."""
    return budget >= QSDRC_MIN_BYTES_PER_VERTEX * max(1, n_vertices)


def rd_penalty(coarse_vertices: int, decoded_faces: int, budget: int, input_faces: int,
               bytes_per_vertex: float = 4.0) -> float:
    """The RD model's predicted ``log(score / best score)`` of one wavelet candidate (>= 0)."""
    f = max(1e-9, bytes_per_vertex * coarse_vertices / budget)
    pen = RD_FRACTION_WEIGHT * math.log(f / RD_BEST_FRACTION) ** 2
    short = math.log(RD_DENSITY * max(1, input_faces) / max(1, decoded_faces))
    return pen + RD_DENSITY_WEIGHT * max(0.0, short)


def rank_candidates(pairs: list[tuple[int, int]], budget: int, input_faces: int,
                    faces_of: Callable[[int, int], int],
                    bytes_per_vertex: float = 4.0) -> list[tuple[int, int]]:
    """``pairs`` ((V, s) of wavelet candidates) best first by :func:`rd_penalty`.

    ``faces_of(V, s)`` gives a candidate's decoded face count (expected or real). Ties keep the
    list order.
    """
    keyed = [(rd_penalty(v, faces_of(v, s), budget, input_faces, bytes_per_vertex), i)
             for i, (v, s) in enumerate(pairs)]
    return [pairs[i] for _, i in sorted(keyed)]


@dataclass
class StepFit:
    """Result of :func:`fit_step`."""

    step: float | None
    """Smallest step found whose file fits (None: none fits, even the coarsest)."""
    n_bytes: int | None
    """File bytes at ``step``."""
    sizings: int
    """Sizings spent."""
    slope: float
    """Last fitted ``d log(bytes - fixed) / d log(step)``."""


def fit_step(size_at: Callable[[float], int | None], budget: int, fixed: int = 0, *,
             tol: float = 0.004, max_sizings: int = 8, first_step: float | None = None,
             slope: float = RATE_SLOPE) -> StepFit:
    """The step whose file is the largest within ``budget``, from a power-law rate model.

    Parameters
    ----------
    size_at : callable
        ``size_at(step)``: file bytes at ``step``, or None where the step cannot be coded (too
        fine). Bytes fall as the step grows.
    budget : int
        Bytes the file may take.
    fixed : int
        Bytes that do not depend on the step (header, base mesh); the model is fitted to
        ``bytes - fixed``.
    tol : float
        Stop once a fitting file is within ``[(1 - tol) budget, budget]``.
    max_sizings : int
        Most calls of ``size_at``; the best fitting step so far is returned then. When nothing
        fit by then, the coarsest step of :data:`RATE_LOG2_RANGE` is tried once more.
    first_step, slope : float
        Where to start and the slope of the first prediction (e.g. from another candidate).

    Returns
    -------
    StepFit
    """
    lo_l2, hi_l2 = RATE_LOG2_RANGE
    target = budget * (1.0 - 0.5 * tol)
    fit_x = fit_n = None  # finest step known to fit, and its bytes
    over_x = over_n = None  # coarsest step known not to fit, and its bytes (None: too fine)
    last_side = ""
    same_side = 0
    pts: list[tuple[float, float]] = []  # (log step, log(bytes - fixed)) of sized steps
    n = 0
    x = math.log(first_step if first_step else RATE_FIRST_STEP)
    b = slope
    while n < max_sizings:
        x = min(max(x, lo_l2 * math.log(2)), hi_l2 * math.log(2))
        size = size_at(math.exp(x))
        n += 1
        side = "fit" if size is not None and size <= budget else "over"
        same_side = same_side + 1 if side == last_side else 0
        last_side = side
        if side == "fit":
            if fit_x is None or x < fit_x:
                fit_x, fit_n = x, size
            if size >= (1.0 - tol) * budget or x <= lo_l2 * math.log(2) + 1e-12:
                break  # full enough, or the finest step there is
        elif over_x is None or x > over_x:
            over_x, over_n = x, size
        if size is not None and size > fixed:
            pts.append((x, math.log(size - fixed)))
        if len(pts) >= 2 and abs(pts[-1][0] - pts[-2][0]) > 1e-9:
            est = (pts[-1][1] - pts[-2][1]) / (pts[-1][0] - pts[-2][0])
            if -4.0 < est < -0.2:
                b = est
        if size is None:  # too fine to code: go coarser
            nxt = x + math.log(4.0)
        elif not pts:  # nothing above the fixed bytes: finer
            nxt = x - math.log(4.0)
        else:
            want = math.log(max(1.0, target - fixed))
            nxt = pts[-1][0] + (want - pts[-1][1]) / b
        # inside a bracket (fit_x: fits, over_x: does not): regula falsi between its ends in
        # log-log, bisection when it leaves the bracket or one end has moved twice in a row
        if fit_x is not None and over_x is not None:
            if fit_x - over_x < 1e-4:
                break
            if over_n is not None and fit_n > fixed and over_n > fit_n:
                y0, y1 = math.log(over_n - fixed), math.log(fit_n - fixed)
                want = math.log(max(1.0, target - fixed))
                nxt = over_x + (fit_x - over_x) * (want - y0) / (y1 - y0)
            if not over_x < nxt < fit_x or same_side >= 1:
                nxt = 0.5 * (over_x + fit_x)
        else:  # no bracket yet: a second move to the same side overshoots, to get one
            if same_side >= 1:
                nxt = x + 2.0 * (nxt - x)
            if fit_x is not None and nxt >= fit_x:
                nxt = fit_x - math.log(1.5)
            elif over_x is not None and nxt <= over_x:
                nxt = over_x + math.log(1.5)
        if x >= hi_l2 * math.log(2) and (size is None or size > budget):
            break  # even the coarsest step does not fit
        x = nxt
    if fit_x is None and n >= max_sizings and (over_x is None or over_x < hi_l2 * math.log(2)):
        x = hi_l2 * math.log(2)
        size = size_at(math.exp(x))
        n += 1
        if size is not None and size <= budget:
            fit_x, fit_n = x, size
    return StepFit(None if fit_x is None else math.exp(fit_x), fit_n, n, b)
