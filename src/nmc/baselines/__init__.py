"""Baseline codecs that nmc is measured against (paper §4, "Baselines").

* :class:`DracoCodec`: Draco on the full mesh.
* :class:`QSDRCCodec` / :func:`run_qsdrc`: QSlim + Draco with a grid search (paper §4).
* :func:`run_baseline`: either of them by name, with the bytes and the metric of the result.
"""

from nmc.baselines.base import Codec, CodecRun
from nmc.baselines.draco import DracoCodec, draco_decode, draco_encode
from nmc.baselines.qsdrc import (
    QSDRCCodec,
    QSDRCConfig,
    QSDRCResult,
    QSDRCSearch,
    decimate,
    run_qsdrc,
)
from nmc.baselines.runner import BASELINES, DRACO_AUTO_BITS, BaselineResult, run_baseline
from nmc.units import parse_size

__all__ = [
    "BASELINES",
    "BaselineResult",
    "DRACO_AUTO_BITS",
    "Codec",
    "CodecRun",
    "DracoCodec",
    "QSDRCCodec",
    "QSDRCConfig",
    "QSDRCResult",
    "QSDRCSearch",
    "decimate",
    "draco_decode",
    "draco_encode",
    "parse_size",
    "run_baseline",
    "run_qsdrc",
]
