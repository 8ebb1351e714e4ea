"""Baseline codecs that nmc is measured against (docs/baselines.md).

* :class:`DracoCodec`: Draco on the full mesh.
* :class:`QSDRCCodec` / :func:`run_qsdrc`: QSlim + Draco with a grid search (paper §4).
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
from nmc.units import parse_size

__all__ = [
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
    "run_qsdrc",
]
