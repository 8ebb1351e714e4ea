"""Configuration of the neural displacement field and its training (paper §3.4, §3.5, §4).

:class:`FieldConfig` describes the network of §3.4 (positional encoding with ``Q`` frequencies, an
MLP with ``l`` hidden layers of width ``k``, the first ``g`` of them with one-ring feature
accumulation). :class:`TrainConfig` describes the optimisation of §4 "Experiment Setup" (AdamW,
lr 1e-3 with cosine decay, batch 2048, 3500 epochs) and the progressive pruning of §3.5 (overall
density 0.5 in ``z = 5`` steps after epochs 200, 400, 600, 800 and 1000).

The paper's hyper-parameter table lives in :data:`PRESETS`, together with the project's ``fast``
and ``smoke`` presets. Every preset is a :class:`Preset`: the coarse mesh size, the number of
subdivisions, a :class:`FieldConfig` and a :class:`TrainConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from dataclasses import field as _field
from typing import Literal

from nmc.errors import ConfigError

__all__ = [
    "Activation",
    "FieldConfig",
    "TrainConfig",
    "Preset",
    "PRESETS",
    "PAPER_EPOCHS",
    "PAPER_PRUNE_EPOCHS",
    "get_preset",
]

Activation = Literal["silu", "relu", "gelu"]

#: The paper's epoch count (§4), the reference the pruning schedule is given against.
PAPER_EPOCHS = 3500
#: Epochs after which the paper prunes (§4), for a run of :data:`PAPER_EPOCHS` epochs.
PAPER_PRUNE_EPOCHS = (200, 400, 600, 800, 1000)


@dataclass(frozen=True)
class FieldConfig:
    """Architecture of :class:`nmc.field.model.DisplacementField` (paper §3.4).

    Every field below changes the decoded output, so the codec stores all of them.
    """

    hidden_layers: int = 20
    """``l``: hidden layers of the main MLP, each Linear -> LayerNorm -> activation."""
    width: int = 56
    """``k``: features of every hidden layer (main and auxiliary branch)."""
    ring_layers: int = 4
    """``g``: the first ``g`` hidden layers use one-ring accumulation (Eq. 2); 0 = plain MLP."""
    frequencies: int = 10
    """``Q``: positional-encoding frequencies (Eq. 1); the MLP input has ``6 Q`` features."""
    activation: Activation = "silu"
    """Nonlinearity of both branches (the paper does not name one; see docs of the model module)."""
    edge_weighting: Literal["mean", "unit"] = "mean"
    """How ``e_ij`` of Eq. 2 is scaled: ``"mean"`` divides by the mean edge length of the graph
    (weights average 1, invariant to mesh scale and resolution); ``"unit"`` uses the length in the
    unit box. The resulting factor is part of the model's stored state."""

    def __post_init__(self) -> None:
        if self.hidden_layers < 1:
            raise ConfigError(f"hidden_layers must be >= 1, got {self.hidden_layers}")
        if self.width < 1:
            raise ConfigError(f"width must be >= 1, got {self.width}")
        if not 0 <= self.ring_layers <= self.hidden_layers:
            raise ConfigError(
                f"ring_layers must be in [0, hidden_layers={self.hidden_layers}], "
                f"got {self.ring_layers}"
            )
        if not 1 <= self.frequencies <= 24:
            raise ConfigError(f"frequencies (Q) must be in [1, 24], got {self.frequencies}")
        if self.activation not in ("silu", "relu", "gelu"):
            raise ConfigError(
                f"activation must be 'silu', 'relu' or 'gelu', got {self.activation!r}"
            )
        if self.edge_weighting not in ("mean", "unit"):
            raise ConfigError(
                f"edge_weighting must be 'mean' or 'unit', got {self.edge_weighting!r}"
            )

    @property
    def in_features(self) -> int:
        """Width of the positional encoding, ``6 Q``."""
        return 6 * self.frequencies


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and progressive pruning (paper §3.5, §4)."""

    epochs: int = PAPER_EPOCHS
    """Passes over all vertices of the subdivided mesh."""
    batch_size: int = 2048
    """Vertices per step."""
    lr: float = 1e-3
    """Initial AdamW learning rate; it decays to ``lr_min`` along a cosine over all steps."""
    lr_min: float = 0.0
    """Learning rate at the last step."""
    weight_decay: float = 0.01
    """AdamW decoupled weight decay (torch's default; the paper does not give one)."""
    prune_density: float = 0.5
    """Fraction of Linear weights left non-zero at the end (1.0 disables pruning)."""
    prune_epochs: tuple[int, ...] = PAPER_PRUNE_EPOCHS
    """Prune after these epochs, given for a run of ``schedule_epochs`` epochs and scaled by
    ``epochs / schedule_epochs``. Each step keeps ``prune_density ** (1 / len(prune_epochs))`` of
    the weights still present (0.87 for the paper's 0.5 in 5 steps)."""
    schedule_epochs: int = PAPER_EPOCHS
    """The epoch count that ``prune_epochs`` refers to."""
    plane_weight: float = 0.0
    """Weight of a point-to-plane term added to the MSE: the squared error along the original's
    normal at the target (beyond the paper, which trains on MSE alone; nmc's own schedules use 10,
    measured by ``benchmarks/bm_neural_levers.py``)."""
    qat_bits: int | None = None
    """Quantization-aware fine-tuning: over the last ``qat_fraction`` of the steps the forward pass
    uses every parameter fake-quantized to this many bits exactly as the codec stores it
    (:func:`nmc.coding.quantize.fake_quantize`, straight-through gradient). None = off. The codec
    turns it on for weight widths below 8 bits (``benchmarks/bm_neural_levers.py`` measures it
    against post-training quantization)."""
    qat_fraction: float = 0.25
    """Fraction of the steps, at the end, trained with fake-quantized weights."""
    prune_scope: Literal["global", "layer"] = "global"
    """Magnitude percentile over all Linear weights together, or per weight matrix (see
    :mod:`nmc.field.prune`)."""
    batching: Literal["random", "patches"] = "random"
    """``"random"``: a fresh uniform permutation of the vertices each epoch. ``"patches"``: the
    vertices are cut once into runs of ``patch_size`` along a Morton (Z-order) curve and the runs
    are shuffled each epoch, so a batch's one-ring neighbours overlap and the auxiliary branch
    runs on fewer vertices."""
    patch_size: int = 16
    """Vertices per patch when ``batching == "patches"``."""
    num_threads: int | None = None
    """torch CPU threads during training; None = ``os.cpu_count()``. On a machine whose cores are
    busy with other jobs one thread can be much faster than all cores (OpenMP workers wait on each
    other; ``benchmarks/bm_field_speed.py``)."""

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ConfigError(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1, got {self.batch_size}")
        if not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")
        if not 0 <= self.lr_min <= self.lr:
            raise ConfigError(f"lr_min must be in [0, lr={self.lr}], got {self.lr_min}")
        if self.weight_decay < 0:
            raise ConfigError(f"weight_decay must be >= 0, got {self.weight_decay}")
        if not 0 < self.prune_density <= 1:
            raise ConfigError(f"prune_density must be in (0, 1], got {self.prune_density}")
        if self.schedule_epochs < 1:
            raise ConfigError(f"schedule_epochs must be >= 1, got {self.schedule_epochs}")
        if any(e < 1 for e in self.prune_epochs) or list(self.prune_epochs) != sorted(
            self.prune_epochs
        ):
            raise ConfigError(
                f"prune_epochs must be ascending epoch numbers >= 1, got {self.prune_epochs}"
            )
        if self.prune_density < 1 and not self.prune_epochs:
            raise ConfigError("prune_density < 1 needs at least one entry in prune_epochs")
        if not (self.plane_weight >= 0 and math.isfinite(self.plane_weight)):
            raise ConfigError(f"plane_weight must be finite and >= 0, got {self.plane_weight}")
        if self.qat_bits is not None and not 2 <= self.qat_bits <= 16:
            raise ConfigError(f"qat_bits must be in [2, 16] or None, got {self.qat_bits}")
        if not 0 < self.qat_fraction <= 1:
            raise ConfigError(f"qat_fraction must be in (0, 1], got {self.qat_fraction}")
        if self.prune_scope not in ("global", "layer"):
            raise ConfigError(
                f"prune_scope must be 'global' or 'layer', got {self.prune_scope!r}"
            )
        if self.batching not in ("random", "patches"):
            raise ConfigError(f"batching must be 'random' or 'patches', got {self.batching!r}")
        if self.patch_size < 1:
            raise ConfigError(f"patch_size must be >= 1, got {self.patch_size}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ConfigError(f"num_threads must be >= 1 or None, got {self.num_threads}")

    @property
    def prune_keep(self) -> float:
        """Fraction of the remaining weights each pruning step keeps."""
        if self.prune_density >= 1 or not self.prune_epochs:
            return 1.0
        return self.prune_density ** (1.0 / len(self.prune_epochs))

    def scaled_prune_epochs(self) -> tuple[int, ...]:
        """Epochs (1-based, "after epoch e") at which to prune for this run's ``epochs``.

        Entries are ``round(e * epochs / schedule_epochs)`` clipped to ``[1, epochs]``; several
        steps may fall on the same epoch of a very short run, and are then applied one after
        another.
        """
        if self.prune_density >= 1:
            return ()
        f = self.epochs / self.schedule_epochs
        return tuple(min(self.epochs, max(1, round(e * f))) for e in self.prune_epochs)


@dataclass(frozen=True)
class Preset:
    """A named operating point: remeshing resolution, network and training."""

    description: str
    """One line saying what the preset is for."""
    coarse_vertices: int
    """``V_coarse``: vertices of the decimated mesh."""
    subdivisions: int
    """``s``: midpoint subdivisions of the coarse mesh."""
    field: FieldConfig = _field(default_factory=FieldConfig)
    train: TrainConfig = _field(default_factory=TrainConfig)


def _paper(size: str, v: int, s: int, l: int, k: int) -> Preset:
    return Preset(
        description=f"paper §4 table, {size} operating point (3500 epochs)",
        coarse_vertices=v,
        subdivisions=s,
        field=FieldConfig(hidden_layers=l, width=k, ring_layers=4, frequencies=10),
        train=TrainConfig(),
    )


#: The fast schedule (beyond the paper): 400 epochs, pruned to 0.5 per weight matrix within the
#: first 2 % of training (after epochs 1, 2, 4, 6, 8: a sparse network trained almost from the
#: start, rather than a dense one cut down after 200-1000 epochs), and the point-to-plane term
#: with weight 10 (measured against the paper schedule by ``benchmarks/bm_field_armadillo.py`` and
#: ``benchmarks/bm_paper_reproduction.py``; numbers in ``benchmarks/README.md``).
FAST_TRAIN = TrainConfig(epochs=400, schedule_epochs=400, prune_epochs=(1, 2, 4, 6, 8),
                         prune_scope="layer", plane_weight=10.0)

PRESETS: dict[str, Preset] = {
    "paper-85KB": _paper("85KB", 2000, 2, 20, 56),
    "paper-130KB": _paper("130KB", 2500, 2, 24, 70),
    "paper-187KB": _paper("187KB", 3000, 3, 28, 82),
    "paper-260KB": _paper("260KB", 3500, 3, 32, 96),
    "fast": Preset(
        description="85KB network and remeshing with the fast schedule (400 epochs)",
        coarse_vertices=2000,
        subdivisions=2,
        field=FieldConfig(hidden_layers=20, width=56, ring_layers=4, frequencies=10),
        train=FAST_TRAIN,
    ),
    "smoke": Preset(
        description="tiny network and a few epochs: the whole pipeline in seconds (tests, CI)",
        coarse_vertices=200,
        subdivisions=1,
        field=FieldConfig(hidden_layers=3, width=16, ring_layers=2, frequencies=4),
        train=TrainConfig(epochs=12, batch_size=256, lr=3e-3, prune_epochs=(2, 4, 6, 8, 10),
                          schedule_epochs=12),
    ),
}


def get_preset(name: str, **train_overrides) -> Preset:
    """The preset called ``name``, optionally with some :class:`TrainConfig` fields replaced.

    Raises
    ------
    ConfigError
        If no preset has that name.
    """
    try:
        p = PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"unknown preset {name!r}; choose one of {', '.join(sorted(PRESETS))}"
        ) from None
    if train_overrides:
        p = replace(p, train=replace(p.train, **train_overrides))
    return p
