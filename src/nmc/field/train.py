"""Fitting the displacement field, and evaluating it for the decoder (paper §3.5, §4).

:func:`fit` overfits a :class:`~nmc.field.model.DisplacementField` to the displacements of the
subdivided coarse mesh, as in §4 "Experiment Setup": mean squared error on the displacements,
AdamW with lr 1e-3 decaying along a cosine (per step, to ``lr_min``), batches of 2048 vertices,
3500 epochs, and progressive L1 unstructured pruning (§3.5) to an overall density of 0.5 in 5
steps after epochs 200, 400, 600, 800 and 1000 (scaled with the epoch count; see
:mod:`nmc.field.prune`). The pruning masks are re-applied after every optimizer step, so pruned
weights are exactly zero at every step and at the end.

Targets are the displacements divided by the model's ``out_scale`` (their RMS), so the loss is
the MSE in units of the RMS displacement; its minimiser is the same as that of the MSE in mesh
units.

:func:`predict` is the decoder's path: a full-graph forward on the CPU in float32, deterministic
for a given machine and thread count.

**Measured schedules** (armadillo, SSP remesh at V_coarse 2000, s = 2, 31,970 vertices; 85KB
network; seed 0 unless noted; 1 torch thread on a 2-core machine shared with other jobs at load
1-10, so seconds are only comparable within a row's load; ``benchmarks/bm_field_armadillo.py``,
all rows in ``benchmarks/results/field_armadillo.json``; d_pm in 1e-4, d_norm in degrees;
"pruned" = to density 0.5 in 5 steps, global percentile after the paper's epochs scaled to the
run unless noted):

    ==============================================  =====  ======  =======  =======  ====
    schedule                                         d_pm  d_norm  train s  s/epoch  load
    ==============================================  =====  ======  =======  =======  ====
    SSP targets (GT)                                 4.53    7.82
    subdivided coarse mesh, no field                17.61   13.89
    3500 epochs, paper (full codec, 8-bit weights)   5.90    8.81     3058     0.87  2-9
    400 epochs, pruned                               8.54   10.70     2198     5.50   7
    400 epochs, not pruned                           5.51    8.51      634     1.59   3
    400 epochs, pruned, batch 512                    8.91   10.76      774     1.94   3
    400 epochs, pruned, point-to-plane term 10       5.77    9.02      447     1.12   3
    400 epochs, pruned at 40-80 % of training       14.28   13.25      575     1.44   1
    400 epochs, per-matrix pruning                   8.16   10.42      569     1.42   1
    400 epochs, per-matrix, pruned at 1-10 %         8.03   10.26     1226     3.06   2
    400 epochs, per-matrix, after epochs 1-8         7.64   10.01     1244     3.11   2
      same, lr 2e-3                                  7.55    9.93      713     1.78   2
      same, point-to-plane term 10 (``fast``)        5.48    8.80      682     1.70   4
      ``fast``, no one-ring                          5.89    9.19      292     0.73   2
    ``fast`` through the full codec (8-bit weights)  5.77    9.04      441     1.10   2
    160 epochs, pruned                              11.26   12.16      320     2.00   5
    80 epochs, pruned (seed 0 / seed 1)             13.51   13.04      407     5.09   7
                                                    12.77   12.80      167     2.08   5
    80 epochs, not pruned                           10.80   11.89      424     5.30   8
    80 epochs, pruned, no one-ring                  14.10   13.11      188     2.35   9
    80 epochs, pruned, lr 3e-3                      16.70   13.79      522     6.52   9
    80 epochs, pruned, lr 5e-4                      14.96   13.43      250     3.13   6
    60 epochs, pruned, batch 512                    13.17   12.91      479     7.99   8
    80 epochs, pruned, batch 512                    12.35   12.58      285     3.57   6
    ==============================================  =====  ======  =======  =======  ====

Pruning is the largest cost of short schedules (8.54 against 5.51 unpruned at 400 epochs), and
the later it happens the worse: a network pruned at 40-80 % of its training never recovers
(14.28), one pruned within its first 8 epochs trains as a sparse network from the start (7.64).
A per-matrix percentile is better than a global one (8.16 against 8.54): behind a LayerNorm a
matrix's scale is arbitrary, so global magnitudes are not comparable. The point-to-plane term
(``TrainConfig.plane_weight``) is the largest single gain (8.54 to 5.77 with the paper's pruning);
with per-matrix pruning in the first 8 epochs the 400-epoch network reaches 5.48, within 10 % of
the paper's 3500-epoch schedule (5.90 through the full codec) in 400/3500 of its epochs: that is
the ``fast`` preset; through the whole codec (decoded base mesh, 8-bit weights) it gives 5.77 in
441 s against the paper schedule's 5.90 in 3058 s (``benchmarks/bm_paper_reproduction.py
--presets fast``, ``benchmarks/results/paper_armadillo.json``). One-ring accumulation is worth
7 % d_pm at this schedule (5.48 against 5.89) for 2.3 times the cost per epoch. Batch size and
learning rate changes stay within seed noise (about 5 %).
"""

from __future__ import annotations

import copy
import logging
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from nmc.errors import ConfigError, GeometryError, InvalidCoordinatesError
from nmc.field.config import FieldConfig, TrainConfig
from nmc.field.model import DisplacementField, Normalization
from nmc.field.prune import Pruner

__all__ = ["FieldData", "FitResult", "fit", "predict", "resolve_device", "morton_order"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FieldData:
    """Training arrays of the displacement field.

    Any object with these five attributes (e.g. ``nmc.remesh.TrainingData``) can be passed to
    :func:`fit`; :meth:`from_any` copies and checks them.

    Attributes
    ----------
    positions : (N, 3) float64
        Vertices of the subdivided coarse mesh.
    displacements : (N, 3) float64
        Target minus position for every vertex.
    indptr : (N + 1,) int64
    indices : (K,) int64
        One-ring CSR: neighbours of vertex i are ``indices[indptr[i]:indptr[i+1]]``.
    edge_lengths : (K,) float64
        ``|positions[i] - positions[j]|`` aligned with ``indices``.
    normals : (N, 3) float64, optional
        Unit normal of the original surface at each target (``position + displacement``); needed
        by the point-to-plane term of the loss (``TrainConfig.plane_weight``).
    """

    positions: np.ndarray
    displacements: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    edge_lengths: np.ndarray
    normals: np.ndarray | None = None

    @classmethod
    def from_any(cls, data) -> FieldData:
        """Check and convert an object with the five attributes above."""
        if isinstance(data, FieldData):
            return data
        try:
            arrays = {k: getattr(data, k) for k in (
                "positions", "displacements", "indptr", "indices", "edge_lengths")}
        except AttributeError as exc:
            raise ConfigError(
                f"training data needs attributes positions, displacements, indptr, indices and "
                f"edge_lengths ({exc})"
            ) from None
        return cls(**arrays, normals=getattr(data, "normals", None))

    def __post_init__(self) -> None:
        p = np.ascontiguousarray(self.positions, dtype=np.float64)
        d = np.ascontiguousarray(self.displacements, dtype=np.float64)
        ip = np.ascontiguousarray(self.indptr, dtype=np.int64)
        ix = np.ascontiguousarray(self.indices, dtype=np.int64)
        e = np.ascontiguousarray(self.edge_lengths, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            raise GeometryError(f"positions must have shape (N, 3) with N > 0, got {p.shape}")
        if d.shape != p.shape:
            raise GeometryError(
                f"displacements must have the shape of positions {p.shape}, got {d.shape}"
            )
        if not (np.isfinite(p).all() and np.isfinite(d).all()):
            raise InvalidCoordinatesError(
                "positions or displacements contain NaN or infinity; fix the training data"
            )
        n = len(p)
        if ip.shape != (n + 1,) or ip[0] != 0 or np.any(np.diff(ip) < 0) or ip[-1] != len(ix):
            raise GeometryError(
                f"indptr must be non-decreasing, of length N + 1 = {n + 1}, start at 0 and end at "
                f"len(indices) = {len(ix)}; rebuild it with nmc.subdivide.one_ring"
            )
        if len(ix) and (ix.min() < 0 or ix.max() >= n):
            raise GeometryError(f"indices must lie in [0, {n}); rebuild the one-ring graph")
        if e.shape != ix.shape or not np.isfinite(e).all() or (len(e) and e.min() < 0):
            raise GeometryError(
                f"edge_lengths must be finite, >= 0 and aligned with indices {ix.shape}, got "
                f"{e.shape}; compute them with nmc.subdivide.edge_lengths"
            )
        for k, v in (("positions", p), ("displacements", d), ("indptr", ip), ("indices", ix),
                     ("edge_lengths", e)):
            object.__setattr__(self, k, v)
        if self.normals is not None:
            nrm = np.ascontiguousarray(self.normals, dtype=np.float64)
            if nrm.shape != p.shape or not np.isfinite(nrm).all():
                raise GeometryError(
                    f"normals must be finite with the shape of positions {p.shape}, got "
                    f"{nrm.shape}; compute them with nmc.field.target_normals"
                )
            object.__setattr__(self, "normals", nrm)

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])


def _fake_quantized(model: DisplacementField, bits: int) -> dict[str, torch.Tensor]:
    """Every parameter fake-quantized as the codec stores it (straight-through gradient)."""
    from nmc.coding.quantize import fake_quantize

    return {n: fake_quantize(p, bits) for n, p in model.named_parameters()}


def target_normals(targets: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normal of the surface ``(vertices, faces)`` at the point nearest each target.

    Parameters
    ----------
    targets : (N, 3) float64
    vertices : (V, 3) float64
    faces : (F, 3) int64

    Returns
    -------
    (N, 3) float64, the normal of the face holding the closest point (one AABB query).
    """
    import igl

    from nmc.metrics import face_normals

    _, face, _ = igl.point_mesh_squared_distance(
        np.ascontiguousarray(targets, dtype=np.float64),
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64))
    return face_normals(vertices, faces)[0][np.asarray(face, dtype=np.int64)]


@dataclass
class FitResult:
    """What :func:`fit` returns.

    Attributes
    ----------
    model : DisplacementField
        Trained model on the CPU, in eval mode, pruned weights exactly zero (masks applied).
    loss_history : (epochs,) float64
        Mean training loss of each epoch (MSE of displacement / out_scale).
    prune_epochs : tuple of int
        Epochs after which a pruning step ran.
    density : float
        Fraction of non-zero Linear weights at the end.
    seconds : float
        Wall time of the training loop (data preparation excluded).
    seconds_per_epoch, steps_per_second : float
        ``seconds_per_epoch`` is ``seconds / steps * steps_per_epoch``.
    steps : int
        Optimizer steps.
    device : str
    field_config, train_config : the configs used
    seed : int
    """

    model: DisplacementField
    loss_history: np.ndarray
    prune_epochs: tuple[int, ...]
    density: float
    seconds: float
    seconds_per_epoch: float
    steps_per_second: float
    steps: int
    device: str
    field_config: FieldConfig
    train_config: TrainConfig
    seed: int
    extra: dict = field(default_factory=dict)


def resolve_device(device: str) -> torch.device:
    """``"auto"`` (CUDA if available, else CPU), ``"cpu"`` or ``"cuda"``/``"cuda:N"``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cpu":
        return torch.device("cpu")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(
                f"device {device!r} was asked for but torch sees no CUDA device; use --device cpu "
                "or --device auto"
            )
        return torch.device(device)
    raise ConfigError(f"device must be 'auto', 'cpu' or 'cuda', got {device!r}")


def morton_order(positions: np.ndarray, bits: int = 10) -> np.ndarray:
    """Vertex ids (N,) sorted along a 3D Morton (Z-order) curve of the bounding box, ties by id."""
    p = np.asarray(positions, dtype=np.float64)
    lo = p.min(axis=0)
    side = float((p.max(axis=0) - lo).max()) or 1.0
    m = (1 << bits) - 1
    q = np.minimum(((p - lo) / side * m).astype(np.int64), m)
    code = np.zeros(len(p), dtype=np.int64)
    for b in range(bits):
        for ax in range(3):
            code |= ((q[:, ax] >> b) & 1) << (3 * b + ax)
    return np.argsort(code, kind="stable")


def _epoch_batches(
    rng: np.random.Generator, n: int, cfg: TrainConfig, order: np.ndarray | None
) -> list[np.ndarray]:
    """Vertex ids of each step of one epoch; ``ceil(n / batch_size)`` batches of near-equal size."""
    steps = max(1, math.ceil(n / cfg.batch_size))
    if order is None:
        perm = rng.permutation(n)
    else:
        p = cfg.patch_size
        starts = rng.permutation(math.ceil(n / p)) * p
        idx = (starts[:, None] + np.arange(p)).ravel()
        perm = order[idx[idx < n]]
    return np.array_split(perm, steps)


def fit(
    data,
    field_cfg: FieldConfig,
    train_cfg: TrainConfig,
    *,
    device: str = "auto",
    seed: int = 0,
    progress: bool = True,
    max_steps: int | None = None,
) -> FitResult:
    """Overfit a displacement field to ``data`` (see the module docstring).

    Parameters
    ----------
    data : FieldData or any object with its five attributes
    field_cfg : FieldConfig
    train_cfg : TrainConfig
    device : {"auto", "cpu", "cuda"}
        ``"auto"`` picks CUDA when available.
    seed : int
        Seeds torch (initialisation) and numpy (batch order); on the CPU the result is
        bit-reproducible for a given thread count.
    progress : bool
        Show a tqdm bar (epochs, loss, ETA).
    max_steps : int, optional
        Stop after this many optimizer steps (throughput measurements); the learning-rate and
        pruning schedules stay those of the full ``train_cfg.epochs``. ``loss_history`` then
        holds the epochs begun, the last one averaged over the vertices it reached.

    Returns
    -------
    FitResult
    """
    from nmc.progress import progress_bar as tqdm

    d = FieldData.from_any(data)
    dev = resolve_device(device)
    threads = train_cfg.num_threads or os.cpu_count() or 1
    old_threads = torch.get_num_threads()
    if dev.type == "cpu" and threads != old_threads:
        torch.set_num_threads(threads)
    try:
        torch.manual_seed(seed)
        np.random.seed(seed % 2**32)
        rng = np.random.default_rng(seed)
        norm = Normalization.from_data(
            d.positions, d.edge_lengths, d.displacements, field_cfg.edge_weighting
        )
        model = DisplacementField(field_cfg, norm).to(dev)
        gamma = model.encode(d.positions).to(dev)
        target = torch.from_numpy(
            (d.displacements / norm.out_scale).astype(np.float32)
        ).to(dev)
        plane = float(train_cfg.plane_weight)
        if plane > 0 and d.normals is None:
            raise ConfigError(
                "TrainConfig.plane_weight > 0 needs FieldData.normals (the original's normals at "
                "the targets, nmc.field.target_normals), or set plane_weight=0"
            )
        normals = torch.from_numpy(d.normals.astype(np.float32)).to(dev) if plane > 0 else None
        graph = model.graph(d.indptr, d.indices, d.edge_lengths, device=dev) \
            if field_cfg.ring_layers else None
        opt = torch.optim.AdamW(
            model.parameters(), lr=train_cfg.lr, weight_decay=train_cfg.weight_decay
        )
        pruner = Pruner(model, train_cfg.prune_keep, train_cfg.prune_scope)
        prune_at = list(train_cfg.scaled_prune_epochs())
        order = morton_order(d.positions) if train_cfg.batching == "patches" else None
        n, epochs = d.n, train_cfg.epochs
        steps_per_epoch = max(1, math.ceil(n / train_cfg.batch_size))
        total_steps = epochs * steps_per_epoch
        qat_from = total_steps if train_cfg.qat_bits is None else \
            int(total_steps * (1.0 - train_cfg.qat_fraction))
        lr0, lr1 = train_cfg.lr, train_cfg.lr_min
        if max_steps is not None and max_steps < 1:
            raise ConfigError(f"max_steps must be >= 1 or None, got {max_steps}")
        history = np.zeros(epochs, dtype=np.float64)
        done_prunes: list[int] = []
        step = 0
        bar = tqdm(total=epochs, disable=not progress, unit="epoch", desc="fit", leave=False)
        t0 = time.perf_counter()
        model.train()
        for epoch in range(1, epochs + 1):
            acc = torch.zeros((), dtype=torch.float64, device=dev)
            seen = 0
            for ids in _epoch_batches(rng, n, train_cfg, order):
                if max_steps is not None and step >= max_steps:
                    break
                lr = lr1 + 0.5 * (lr0 - lr1) * (1.0 + math.cos(math.pi * step / total_steps))
                for g in opt.param_groups:
                    g["lr"] = lr
                rows = torch.from_numpy(ids).to(dev)
                if step >= qat_from:
                    pred = torch.func.functional_call(
                        model, _fake_quantized(model, train_cfg.qat_bits), (gamma, graph, rows))
                else:
                    pred = model(gamma, graph, rows)
                err = pred - target.index_select(0, rows)
                loss = torch.mean(err ** 2)
                if normals is not None:  # point-to-plane: the error along the surface normal
                    loss = loss + plane * torch.mean(
                        (err * normals.index_select(0, rows)).sum(dim=1) ** 2)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                pruner.apply()
                acc += loss.detach().double() * len(ids)
                seen += len(ids)
                step += 1
            history[epoch - 1] = float(acc) / max(seen, 1)
            if seen < n:  # stopped by max_steps
                history = history[:epoch] if seen else history[:epoch - 1]
                break
            while prune_at and prune_at[0] <= epoch:
                prune_at.pop(0)
                pruner.step()
                done_prunes.append(epoch)
            bar.set_postfix(loss=f"{history[epoch - 1]:.3e}", density=f"{pruner.density():.3f}",
                            refresh=False)
            bar.update(1)
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        seconds = time.perf_counter() - t0
        bar.close()
    finally:
        if torch.get_num_threads() != old_threads:
            torch.set_num_threads(old_threads)
    pruner.apply()
    model = model.cpu().eval()
    density = pruner.density()
    log.info(
        "fit: %d epochs, %d steps in %.1f s (%.2f steps/s), final loss %.3e, density %.3f",
        epochs, step, seconds, step / seconds, history[-1], density,
    )
    return FitResult(
        model=model,
        loss_history=history,
        prune_epochs=tuple(done_prunes),
        density=density,
        seconds=seconds,
        seconds_per_epoch=seconds * steps_per_epoch / max(step, 1),
        steps_per_second=step / seconds,
        steps=step,
        device=str(dev),
        field_config=field_cfg,
        train_config=train_cfg,
        seed=seed,
    )


def predict(
    model: DisplacementField,
    positions: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    edge_lengths: np.ndarray,
) -> np.ndarray:
    """Displacements of every vertex of the subdivided mesh (the decoder's path).

    Parameters
    ----------
    model : DisplacementField
    positions : (N, 3) float64
        Vertices of the subdivided coarse mesh.
    indptr : (N + 1,) int64
    indices : (K,) int64
        Its one-ring CSR graph (``nmc.subdivide.one_ring``).
    edge_lengths : (K,) float64
        Aligned with ``indices`` (``nmc.subdivide.edge_lengths``).

    Returns
    -------
    (N, 3) float64
        Displacements in the units of ``positions``: the float32 network output times the
        float64 ``out_scale``. Evaluated on the CPU in float32 (full graph, no batching), so the
        result is deterministic for a given machine and thread count.
    """
    d = FieldData(positions, np.zeros_like(np.asarray(positions, dtype=np.float64)), indptr,
                  indices, edge_lengths)
    m = model
    if next(m.parameters()).device.type != "cpu":
        m = copy.deepcopy(model).cpu()
    was_training = m.training
    m.eval()
    try:
        with torch.no_grad():
            gamma = m.encode(d.positions)
            graph = m.graph(d.indptr, d.indices, d.edge_lengths) if m.cfg.ring_layers else None
            out = m(gamma, graph)
    finally:
        m.train(was_training)
    return out.numpy().astype(np.float64) * float(m.out_scale)
