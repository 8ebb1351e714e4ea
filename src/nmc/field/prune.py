"""Progressive global L1 unstructured pruning of the displacement field (paper §3.5).

The paper zeroes "those parameters with the lowest (1 - S) x 100 percentile of L1-norm" and
reaches the target density ``S`` in ``z`` steps, each keeping ``S^(1/z)`` of what remains
(0.87 for S = 0.5, z = 5). Here the percentile is taken **globally** over every Linear weight
matrix of the model (main branch, auxiliary branch and output layer); biases and LayerNorm
parameters are not pruned (they are a few percent of the parameters and each carries a whole
feature's offset or gain).

Each step targets the cumulative density exactly: after step ``j`` the ``round(T * keep^j)``
largest-magnitude weights of the ``T`` prunable ones survive (ties broken by a stable sort over
the fixed parameter order), so 5 steps at keep = 0.5^(1/5) end at density 0.5 up to one weight.

``scope="layer"`` takes the percentile per weight matrix instead (what
``torch.nn.utils.prune.l1_unstructured`` does when applied module by module): every matrix keeps
the same fraction. Behind a LayerNorm the scale of a Linear's weights is arbitrary (the norm
divides it out), so global magnitudes are not comparable across layers and a global percentile
empties some matrices much more than others; ``benchmarks/bm_field_armadillo.py`` measures both.

The masks are kept for the rest of training and re-applied after every optimizer step
(:meth:`Pruner.apply`): without that, AdamW's momentum and weight decay revive pruned weights
within a few steps (docs/ecosystem.md §8). This is cheaper than ``torch.nn.utils.prune``'s
re-parametrisation (no ``weight_orig``, no per-forward multiply) and leaves plain parameters.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["Pruner", "density", "global_l1_masks"]


def global_l1_masks(
    weights: list[torch.Tensor], masks: list[torch.Tensor] | None, n_keep: int
) -> list[torch.Tensor]:
    """Boolean masks keeping the ``n_keep`` largest ``|w|`` among the weights still alive.

    Parameters
    ----------
    weights : list of tensors
    masks : list of bool tensors (same shapes), or None (everything alive)
    n_keep : int
        Weights to keep in total, across all tensors.

    Returns
    -------
    list of bool tensors, same shapes as ``weights``.
    """
    flat = []
    for i, w in enumerate(weights):
        s = w.detach().abs().flatten().float()
        if masks is not None:
            s = torch.where(masks[i].flatten(), s, torch.full_like(s, -1.0))
        flat.append(s)
    scores = torch.cat(flat)
    order = torch.argsort(scores, descending=True, stable=True)
    keep = torch.zeros_like(scores, dtype=torch.bool)
    keep[order[:n_keep]] = True
    out, o = [], 0
    for w in weights:
        out.append(keep[o:o + w.numel()].view_as(w))
        o += w.numel()
    return out


def density(model: nn.Module) -> float:
    """Fraction of non-zero entries over the model's Linear weight matrices."""
    ws = [p for n, p in model.named_parameters() if n.endswith("weight") and p.ndim == 2]
    total = sum(w.numel() for w in ws)
    return sum(int(torch.count_nonzero(w)) for w in ws) / max(total, 1)


class Pruner:
    """Holds the pruning masks of a model and applies them.

    Parameters
    ----------
    model : nn.Module
        Pruned tensors are its parameters named ``*weight`` with two dimensions.
    keep : float
        Fraction of the remaining weights that each :meth:`step` keeps.
    scope : {"global", "layer"}
        Percentile over all pruned tensors together, or over each tensor separately.
    """

    def __init__(self, model: nn.Module, keep: float, scope: str = "global") -> None:
        if scope not in ("global", "layer"):
            raise ValueError(f"scope must be 'global' or 'layer', got {scope!r}")
        self.scope = scope
        self.params = [p for n, p in model.named_parameters()
                       if n.endswith("weight") and p.ndim == 2]
        self.total = sum(p.numel() for p in self.params)
        self.keep = float(keep)
        self.steps = 0
        self.masks: list[torch.Tensor] | None = None

    def step(self) -> None:
        """One pruning step: cumulative density becomes ``keep ** steps``."""
        self.steps += 1
        frac = self.keep ** self.steps
        if self.scope == "global":
            self.masks = global_l1_masks(self.params, self.masks, round(self.total * frac))
        else:
            old = self.masks or [None] * len(self.params)
            self.masks = [
                global_l1_masks([p], None if m is None else [m], round(p.numel() * frac))[0]
                for p, m in zip(self.params, old, strict=True)
            ]
        self.apply()

    @torch.no_grad()
    def apply(self) -> None:
        """Zero the pruned weights (call after every optimizer step)."""
        if self.masks is None:
            return
        for p, m in zip(self.params, self.masks, strict=True):
            p.mul_(m)

    def density(self) -> float:
        """Fraction of weights the masks keep (1.0 before the first step)."""
        if self.masks is None:
            return 1.0
        return sum(int(m.sum()) for m in self.masks) / max(self.total, 1)
