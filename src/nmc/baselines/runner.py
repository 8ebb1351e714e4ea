"""One entry point for every baseline: ``run_baseline("qsdrc" | "draco", mesh, ...)`` (paper §4).

The paper (§4, "Baselines") measures nmc against QS-DRC (QSlim + Draco, grid-searched) and the
project adds Draco on the full mesh ("Draco alone"). Both are reported the
same way: the exact bytes that would be sent, the decoded mesh's face count, the Draco
quantization bits, and d_pm / d_norm / Hausdorff from :mod:`nmc.metrics` against the input.

* ``"qsdrc"``: needs ``budget_bytes``; runs the grid of :mod:`nmc.baselines.qsdrc` and keeps the
  lowest-d_pm configuration that fits. ``bits`` given restricts the grid to that one
  quantization.
* ``"draco"``: Draco (compression level 10) on the full mesh. ``bits`` given codes at those bits
  (and, with a budget, checks that they fit); otherwise the largest bits from
  :data:`DRACO_AUTO_BITS` (14 down to 8) whose bytes fit ``budget_bytes``, or 14 without a
  budget.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from nmc.baselines.base import MeasuredMesh
from nmc.baselines.draco import draco_decode, draco_encode
from nmc.baselines.qsdrc import QSDRCConfig, run_qsdrc
from nmc.errors import BudgetError, ConfigError
from nmc.mesh.core import Mesh
from nmc.metrics import evaluate
from nmc.prepare import prepare_input
from nmc.units import format_size, parse_size

__all__ = ["BASELINES", "DRACO_AUTO_BITS", "BaselineResult", "run_baseline"]

BASELINES: tuple[str, ...] = ("qsdrc", "draco")
"""Names accepted by :func:`run_baseline` (``"qs-drc"`` is accepted for ``"qsdrc"``)."""

DRACO_AUTO_BITS: tuple[int, ...] = tuple(range(14, 7, -1))
"""Quantization bits tried, largest first, when ``draco`` is given a budget but no bits."""

_ALIASES = {"qsdrc": "qsdrc", "qs-drc": "qsdrc", "qs_drc": "qsdrc", "draco": "draco"}


@dataclass(frozen=True, kw_only=True)
class BaselineResult(MeasuredMesh):
    """One baseline run: the bytes to send, and the decoded mesh measured against the input.

    The shared fields are those of :class:`~nmc.baselines.base.MeasuredMesh` (faces and vertices
    of the decoded mesh; ``seconds`` of the whole run: search, coding and metric). Beyond them:

    Attributes
    ----------
    codec : str
        ``"qsdrc"`` or ``"draco"``.
    details : dict
        Codec-specific scalars (for QS-DRC: target fraction, decimator, search metric, ...).
    """

    codec: str
    details: dict[str, Any] = field(default_factory=dict, repr=False)

    def to_json_dict(self) -> dict[str, Any]:
        """``codec``, the shared scalars and the codec's ``details``."""
        return {"codec": self.codec, **super().to_json_dict(), **self.details}


def _check_bits(bits: int | None) -> int | None:
    if bits is None:
        return None
    if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)) or not 1 <= bits <= 30:
        raise ConfigError(f"bits must be an integer in [1, 30] (Draco quantization), got {bits!r}")
    return int(bits)


def _draco(
    mesh: Mesh, budget: int | None, bits: int | None, compression_level: int
) -> tuple[bytes, int]:
    """Draco bytes and the bits used, for explicit bits or the largest auto bits that fit."""
    if bits is not None:
        data = draco_encode(mesh, bits, compression_level)
        if budget is not None and len(data) > budget:
            raise BudgetError(
                f"Draco at {bits} bits takes {len(data)} bytes, over the budget of "
                f"{format_size(budget)} ({budget} bytes): lower bits, raise the budget, or "
                "use the qsdrc baseline, which also decimates"
            )
        return data, bits
    if budget is None:
        return draco_encode(mesh, DRACO_AUTO_BITS[0], compression_level), DRACO_AUTO_BITS[0]
    smallest = None
    for b in DRACO_AUTO_BITS:
        data = draco_encode(mesh, b, compression_level)
        if len(data) <= budget:
            return data, b
        smallest = (b, len(data))
    assert smallest is not None
    raise BudgetError(
        f"Draco on the full mesh does not fit {format_size(budget)} ({budget} bytes) at any of "
        f"{DRACO_AUTO_BITS[-1]}-{DRACO_AUTO_BITS[0]} bits: {smallest[0]} bits take "
        f"{smallest[1]} bytes; raise the budget to at least that, or use the qsdrc baseline, "
        "which also decimates"
    )


def run_baseline(
    codec: str,
    mesh: Mesh,
    *,
    budget_bytes: int | str | None = None,
    bits: int | None = None,
    seed: int = 0,
    samples: int = 1_000_000,
    progress: bool = False,
    search_samples: int = 100_000,
    config: QSDRCConfig | None = None,
) -> BaselineResult:
    """Run one baseline codec on ``mesh`` and measure its reconstruction.

    Parameters
    ----------
    codec : str
        ``"qsdrc"`` (also ``"qs-drc"``) or ``"draco"``, case-insensitive.
    mesh : Mesh
        The input; also the metric's original.
    budget_bytes : int or str, optional
        Byte budget (``"85KB"`` accepted, see :func:`nmc.units.parse_size`). Required by
        ``qsdrc``; for ``draco`` it picks the bits (when ``bits`` is not given) or is checked.
        ``draco`` with neither budget nor bits codes at 14 bits.
    bits : int, optional
        Draco quantization bits, 1-30. For ``qsdrc`` it restricts the grid to these bits.
    seed : int
        Seed of the metric's samples.
    samples : int
        Samples per direction of the reported metric.
    progress : bool
        Progress bar of the QS-DRC search.
    search_samples : int
        Samples per direction of the metric that ranks QS-DRC configurations.
    config : QSDRCConfig, optional
        QS-DRC grid and settings (``compression_level`` is also used by ``draco``).

    Returns
    -------
    BaselineResult

    Raises
    ------
    ConfigError
        Unknown codec, invalid bits or budget, or ``qsdrc`` without a budget.
    BudgetError
        Nothing fits the budget.
    """
    t0 = time.perf_counter()
    name = _ALIASES.get(str(codec).strip().lower())
    if name is None:
        raise ConfigError(f"unknown baseline {codec!r}: choose one of {', '.join(BASELINES)}")
    mesh = prepare_input(mesh, manifold=False).mesh  # the baselines code the input as it is
    budget = None if budget_bytes is None else parse_size(budget_bytes)
    bits = _check_bits(bits)
    cfg = config or QSDRCConfig()

    if name == "qsdrc":
        if budget is None:
            raise ConfigError("the qsdrc baseline needs a budget (budget_bytes, e.g. 85KB)")
        if bits is not None:
            cfg = replace(cfg, bits=(bits,))
        r = run_qsdrc(
            mesh, budget, seed=seed, search_samples=search_samples, samples=samples,
            progress=progress, config=cfg,
        )
        details = {
            "target_fraction": r.target_fraction,
            "decimator": r.decimator,
            "search_d_pm_x1e4": r.search_d_pm_x1e4,
            "configurations_evaluated": len(r.evaluated),
        }
        return BaselineResult(
            **{**r.shared(), "faces": r.mesh.n_faces, "vertices": r.mesh.n_vertices,
               "seconds": time.perf_counter() - t0},
            codec=name, details=details,
        )

    data, used_bits = _draco(mesh, budget, bits, cfg.compression_level)
    out = draco_decode(data)
    m = evaluate(mesh, out, samples=samples, seed=seed, oriented=cfg.oriented)
    return BaselineResult(
        **MeasuredMesh.measured(data, out, m, bits=used_bits, budget_bytes=budget,
                                seconds=time.perf_counter() - t0),
        codec=name, details={"compression_level": cfg.compression_level},
    )
