"""The neural displacement field (paper §3.4, §3.5): model, training, pruning, presets."""

from __future__ import annotations

from nmc.field.config import (
    PRESETS,
    FieldConfig,
    Preset,
    TrainConfig,
    get_preset,
)
from nmc.field.model import DisplacementField, Normalization, RingGraph, positional_encoding
from nmc.field.prune import Pruner, density
from nmc.field.train import (
    FieldData,
    FitResult,
    TrainCallback,
    Trainer,
    fit,
    predict,
    resolve_device,
    target_normals,
)

__all__ = [
    "PRESETS",
    "DisplacementField",
    "FieldConfig",
    "FieldData",
    "FitResult",
    "Normalization",
    "Preset",
    "Pruner",
    "RingGraph",
    "TrainCallback",
    "TrainConfig",
    "Trainer",
    "density",
    "fit",
    "get_preset",
    "positional_encoding",
    "predict",
    "resolve_device",
    "target_normals",
]
