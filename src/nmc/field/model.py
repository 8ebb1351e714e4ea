"""The neural displacement field: positional encoding and an MLP with one-ring accumulation.

Implements §3.4 ("Neural Mesh Compression Architecture") of *Mesh Compression with Quantized Neural
Displacement Fields*:

* **Positional encoding** (Eq. 1). Each coordinate ``p`` of a vertex, taken in the unit box
  (bounding box centred at 0, largest side 1, so ``p`` lies in ``[-1/2, 1/2]`` and
  ``sin(pi p)`` is injective), is mapped to ``sin(pi p 2^q), cos(pi p 2^q)`` for
  ``q = 0 .. Q-1``. Columns are ordered ``[sin_0(x, y, z), cos_0(x, y, z), sin_1(...), ...]``,
  ``6 Q`` in all. The encoding is computed in float64 and rounded once to float32.
* **MLP.** ``l`` hidden layers of width ``k``, each ``Linear -> LayerNorm -> activation`` (layer
  normalization, no batch normalization, as the paper advises), then ``Linear(k, 3)``.
* **One-ring feature accumulation** (Eq. 2) in the first ``g`` hidden layers::

      a^{l+1}_j = w_hat^l . f_hat^l_j + b_hat^l                         (auxiliary branch)
      z^{l+1}_i = (w^l . f^l_i + b^l + sum_{j in N(i)} e_ij a^{l+1}_j) * 0.5
      f^{l+1}_i = act(LayerNorm(z^{l+1}_i))

  **What f_hat is.** The paper says that f_hat "of each vertex are obtained from an independent
  MLP" and that "any vertex i is only influenced by vertices at most one edge away". If f_hat^l_j
  were the main branch's activations of neighbour j, then from the second ring layer on they would
  already hold j's own neighbours, and vertex i would see two, three, ... edges away. So the
  auxiliary branch is a separate chain that starts from the neighbour's own encoding and never
  reads the main branch: ``f_hat^0_j = gamma(p_j)`` and
  ``f_hat^{l+1}_j = act(LayerNorm(a^{l+1}_j))``.
  The value aggregated is the pre-normalization ``a^{l+1}_j``, literally Eq. 2; the nonlinearity
  between auxiliary layers makes the chain an MLP (without it, ``g`` stacked affine maps collapse to
  one). Every f_hat_j depends on ``p_j`` only, so the output at vertex i depends on ``p_i`` and the
  positions and edge lengths of its one-ring, and on nothing else.
* **Edge weights.** ``e_ij`` is the length of edge (i, j) of the subdivided mesh times a stored
  factor (``edge_scale``): by default ``1 / mean edge length``, so the weights average 1 whatever
  the mesh's size and resolution (``FieldConfig.edge_weighting``).
* **Output.** The network predicts the displacement divided by ``out_scale`` (the RMS training
  displacement), so that its targets have unit scale; :meth:`DisplacementField.displacement`
  multiplies back.

**Activation.** The paper does not name one. SiLU is the default: smooth (so the field and the
reconstructed normals vary smoothly), and in the comparison of SiLU, GELU and ReLU trained the
same way (``benchmarks/bm_field_armadillo.py``, numbers in ``benchmarks/README.md``) as good as
GELU and clearly better than ReLU. GELU and ReLU are stored in the file header like SiLU.

**Evaluation cost.** The auxiliary branch runs once per *vertex*, not once per neighbour slot: for
a batch of vertices, the union of their neighbours (sorted) goes through the auxiliary chain and the
weighted sums are one sparse CSR ``(batch x union)`` product per ring layer (``torch.sparse.mm``,
see docs/ecosystem.md §8). Evaluating the full graph is the same computation with the batch = all
vertices. Morton-patch batching (``TrainConfig.batching = "patches"``) shrinks the union of a
batch's neighbours. Throughputs (ring on and off, random and patch batches, ``torch.compile``) are
measured by ``benchmarks/bm_field_speed.py`` and listed in ``benchmarks/README.md``.

The normalization (``center``, ``scale``, ``edge_scale``, ``out_scale``) is part of the module's
state dict (float64 buffers); the decoder needs only the vertex positions of the subdivided mesh.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from nmc.errors import (
    ConfigError,
    CorruptFileError,
    GeometryError,
    InvalidCoordinatesError,
)
from nmc.field.config import FieldConfig

__all__ = ["Normalization", "RingGraph", "DisplacementField", "positional_encoding", "ring_sum"]

_ACT = {"silu": nn.SiLU, "relu": nn.ReLU, "gelu": nn.GELU}


def positional_encoding(unit_positions: np.ndarray, frequencies: int) -> np.ndarray:
    """Eq. 1 applied to every coordinate.

    Parameters
    ----------
    unit_positions : (N, 3) float
        Positions in the unit box (``[-1/2, 1/2]^3`` for the training vertices).
    frequencies : int
        ``Q``.

    Returns
    -------
    (N, 6 Q) float32
        Columns ``[sin(pi 2^0 p), cos(pi 2^0 p), sin(pi 2^1 p), ...]``, three coordinates each,
        computed in float64.
    """
    p = np.asarray(unit_positions, dtype=np.float64)
    ang = (math.pi * (2.0 ** np.arange(frequencies)))[None, :, None] * p[:, None, :]  # (N, Q, 3)
    out = np.stack([np.sin(ang), np.cos(ang)], axis=2)  # (N, Q, 2, 3)
    return np.ascontiguousarray(out.reshape(len(p), 6 * frequencies), dtype=np.float32)


@dataclass(frozen=True)
class Normalization:
    """Affine normalization stored with the model.

    Attributes
    ----------
    center : (3,) float64
        Centre of the bounding box of the training positions.
    scale : float
        1 / largest side of that box: ``unit = (p - center) * scale``.
    edge_scale : float
        Ring weight of edge (i, j) is ``e_ij * edge_scale`` (``e_ij`` in original units).
    out_scale : float
        Displacement in original units = network output * ``out_scale``.
    """

    center: np.ndarray
    scale: float
    edge_scale: float
    out_scale: float

    @classmethod
    def from_data(
        cls,
        positions: np.ndarray,
        edge_lengths: np.ndarray,
        displacements: np.ndarray | None,
        edge_weighting: str = "mean",
    ) -> Normalization:
        """Normalization of positions (N, 3), edge lengths (K,) and displacements (N, 3)."""
        p = np.asarray(positions, dtype=np.float64)
        lo, hi = p.min(axis=0), p.max(axis=0)
        side = float((hi - lo).max())
        scale = 1.0 / side if side > 0 else 1.0
        e = np.asarray(edge_lengths, dtype=np.float64)
        if edge_weighting == "mean":
            m = float(e.mean()) if len(e) else 0.0
            edge_scale = 1.0 / m if m > 0 else 1.0
        elif edge_weighting == "unit":
            edge_scale = scale
        else:
            raise ConfigError(f"edge_weighting must be 'mean' or 'unit', got {edge_weighting!r}")
        out_scale = 0.0
        if displacements is not None:
            d = np.asarray(displacements, dtype=np.float64)
            out_scale = float(np.sqrt(np.mean(d * d))) if d.size else 0.0
        if not out_scale > 0:
            out_scale = 1e-3 / scale  # no displacement information: 1e-3 of the box
        return cls(center=(lo + hi) * 0.5, scale=scale, edge_scale=edge_scale, out_scale=out_scale)


class RingGraph:
    """The one-ring CSR graph on a device, with float32 ring weights.

    Parameters
    ----------
    indptr : (N + 1,) int
    indices : (K,) int
        Neighbours of vertex i are ``indices[indptr[i]:indptr[i+1]]``.
    weights : (K,) float
        Ring weight ``e_ij * edge_scale`` aligned with ``indices``.
    device : torch.device or str
    """

    def __init__(self, indptr, indices, weights, device="cpu") -> None:
        self.indptr = torch.as_tensor(np.asarray(indptr, dtype=np.int64), device=device)
        self.indices = torch.as_tensor(np.asarray(indices, dtype=np.int64), device=device)
        self.weights = torch.as_tensor(np.asarray(weights, dtype=np.float32), device=device)
        self.n = int(self.indptr.numel()) - 1
        self._full = None

    def full(self) -> torch.Tensor:
        """The (N, N) sparse CSR matrix of ring weights."""
        if self._full is None:
            self._full = _csr(self.indptr, self.indices, self.weights, (self.n, self.n))
        return self._full

    def batch(self, rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Ring matrix of a batch of vertices against the sorted union of their neighbours.

        Parameters
        ----------
        rows : (B,) int64 tensor
            Vertex ids of the batch.

        Returns
        -------
        matrix : sparse CSR tensor, shape (B, U)
        union : (U,) int64 tensor
            Sorted ids of every vertex that is a neighbour of some batch vertex.
        """
        start = self.indptr[rows]
        count = self.indptr[rows + 1] - start
        crow = torch.zeros(rows.numel() + 1, dtype=torch.int64, device=rows.device)
        torch.cumsum(count, 0, out=crow[1:])
        total = int(crow[-1])
        pos = torch.repeat_interleave(start - crow[:-1], count, output_size=total)
        pos += torch.arange(total, device=rows.device)
        union, col = torch.unique(self.indices[pos], sorted=True, return_inverse=True)
        mat = _csr(crow, col, self.weights[pos], (rows.numel(), union.numel()))
        return mat, union


_FLOAT32_MAX = float(np.finfo(np.float32).max)

#: Largest ring weight a decoder accepts (docs/format.md §7.2; the encoder's mean is 1).
MAX_RING_WEIGHT = 2.0 ** 20


def _check_float32(x: np.ndarray, what: str, factor: float) -> None:
    """CorruptFileError unless every value of ``x`` is finite in float32 (checked before a cast).

    Only a stored normalization (``scale``, ``edge_scale`` read from a file) can be this far off:
    the encoder's keep the unit box and the mean ring weight at 1.
    """
    if x.size and not (np.isfinite(x).all() and float(np.abs(x).max()) <= _FLOAT32_MAX):
        raise CorruptFileError(f"the field's {what} (factor {factor:g}) overflow float32; the "
                               "stored normalization is corrupt")


def _csr(crow, col, val, size) -> torch.Tensor:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ss]parse CSR tensor support is in beta.*")
        return torch.sparse_csr_tensor(crow, col, val, size=size, check_invariants=False)


def ring_sum(mat: torch.Tensor, dense: torch.Tensor) -> torch.Tensor:
    """The one-ring sums of Eq. 2: ``mat @ dense``.

    Parameters
    ----------
    mat : sparse CSR tensor, (B, U)
        Ring weights of a batch against the union of its neighbours (:meth:`RingGraph.batch`)
        or of the full graph (:meth:`RingGraph.full`, U = B = N).
    dense : (U, k) float tensor
        Auxiliary features of the union's vertices.

    Returns
    -------
    (B, k) tensor
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ss]parse CSR tensor support is in beta.*")
        return torch.sparse.mm(mat, dense)


class DisplacementField(nn.Module):
    """MLP with positional encoding and one-ring accumulation (see the module docstring).

    Parameters
    ----------
    cfg : FieldConfig
    norm : Normalization
        Stored as float64 buffers (``center``, ``scale``, ``edge_scale``, ``out_scale``).
    """

    def __init__(self, cfg: FieldConfig, norm: Normalization) -> None:
        super().__init__()
        self.cfg = cfg
        k, d_in, n_ring = cfg.width, cfg.in_features, cfg.ring_layers
        self.main = nn.ModuleList(
            nn.Linear(d_in if i == 0 else k, k) for i in range(cfg.hidden_layers)
        )
        self.norms = nn.ModuleList(nn.LayerNorm(k) for _ in range(cfg.hidden_layers))
        self.aux = nn.ModuleList(nn.Linear(d_in if i == 0 else k, k) for i in range(n_ring))
        self.aux_norms = nn.ModuleList(nn.LayerNorm(k) for _ in range(max(0, n_ring - 1)))
        self.head = nn.Linear(k, 3)
        self.act = _ACT[cfg.activation]()
        f64 = torch.float64
        self.register_buffer("center", torch.tensor(np.asarray(norm.center), dtype=f64))
        self.register_buffer("scale", torch.tensor(float(norm.scale), dtype=f64))
        self.register_buffer("edge_scale", torch.tensor(float(norm.edge_scale), dtype=f64))
        self.register_buffer("out_scale", torch.tensor(float(norm.out_scale), dtype=f64))

    # --- stored state ---------------------------------------------------------------------

    @property
    def normalization(self) -> Normalization:
        """The stored normalization as plain numbers."""
        return Normalization(
            center=self.center.detach().cpu().numpy().copy(),
            scale=float(self.scale),
            edge_scale=float(self.edge_scale),
            out_scale=float(self.out_scale),
        )

    def prunable(self) -> list[tuple[str, nn.Parameter]]:
        """(name, weight) of every Linear weight matrix, in a fixed order (pruning targets)."""
        return [(n, p) for n, p in self.named_parameters() if n.endswith("weight") and p.ndim == 2]

    # --- inputs ---------------------------------------------------------------------------

    def encode(self, positions: np.ndarray) -> torch.Tensor:
        """Positional encoding of raw positions (N, 3) -> (N, 6 Q) float32 tensor (CPU)."""
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise GeometryError(f"positions must have shape (N, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise InvalidCoordinatesError("positions contain NaN or infinity; clean the mesh first")
        with np.errstate(over="ignore", invalid="ignore"):
            unit = (p - self.center.cpu().numpy()) * float(self.scale)
        _check_float32(unit, "unit positions (p - center) * scale", float(self.scale))
        return torch.from_numpy(positional_encoding(unit, self.cfg.frequencies))

    def graph(self, indptr, indices, edge_lengths, device="cpu") -> RingGraph:
        """The :class:`RingGraph` with this model's edge weights ``e_ij * edge_scale``."""
        with np.errstate(over="ignore", invalid="ignore"):
            w = np.asarray(edge_lengths, dtype=np.float64) * float(self.edge_scale)
        _check_float32(w, "ring weights e_ij * edge_scale", float(self.edge_scale))
        if w.size and float(np.abs(w).max()) > MAX_RING_WEIGHT:
            raise CorruptFileError(f"a ring weight e_ij * edge_scale exceeds 2^20 (edge_scale "
                                   f"{float(self.edge_scale):g}; the encoder's average 1): the "
                                   "stored normalization is corrupt")
        return RingGraph(indptr, indices, w, device=device)

    # --- evaluation -----------------------------------------------------------------------

    def forward(
        self, gamma: torch.Tensor, graph: RingGraph | None, rows: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Normalized displacement of the vertices ``rows`` (or of all vertices).

        Parameters
        ----------
        gamma : (N, 6 Q) float32 tensor
            Positional encoding of *all* vertices (the ring needs the neighbours' encodings).
        graph : RingGraph
            One-ring graph over the same N vertices (may be None when ``ring_layers == 0``).
        rows : (B,) int64 tensor, optional
            Vertex ids to evaluate; None evaluates every vertex.

        Returns
        -------
        (B, 3) or (N, 3) float32 tensor
            Displacement / ``out_scale``.
        """
        n_ring = self.cfg.ring_layers
        h = gamma if rows is None else gamma.index_select(0, rows)
        if n_ring:
            if graph is None:
                raise ConfigError("this model has ring layers: pass the one-ring graph")
            if rows is None:
                mat, xa = graph.full(), gamma
            else:
                mat, union = graph.batch(rows)
                xa = gamma.index_select(0, union)
        for i, (lin, ln) in enumerate(zip(self.main, self.norms, strict=True)):
            z = lin(h)
            if i < n_ring:
                a = self.aux[i](xa)
                z = (z + ring_sum(mat, a)) * 0.5
                if i + 1 < n_ring:
                    xa = self.act(self.aux_norms[i](a))
            h = self.act(ln(z))
        return self.head(h)

    def displacement(self, out: torch.Tensor) -> torch.Tensor:
        """Network output -> displacement in original units (same dtype as ``out``)."""
        return out * self.out_scale.to(out.dtype)
