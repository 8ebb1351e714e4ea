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

:class:`Trainer` is that loop as an object: it can be run in stages (``run(to_epoch)``), cloned
between stages, and extended without copying it, through :class:`TrainCallback` hooks (extra loss
terms, per-step, per-epoch and per-pruning events) and by overriding :meth:`Trainer.build_model`,
:meth:`Trainer.param_groups` and :meth:`Trainer.inputs` (a field with extra inputs or extra
trainable tensors). :func:`fit` is ``Trainer(...).run(...).result()``.

The schedules and their measured quality and cost (paper schedule, ``fast`` preset, pruning
placement and scope, point-to-plane term, short schedules) are in ``benchmarks/README.md``,
measured by ``benchmarks/bm_field_armadillo.py`` and ``benchmarks/bm_paper_reproduction.py``.
"""

from __future__ import annotations

import copy
import logging
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from nmc.errors import ConfigError, GeometryError, InvalidCoordinatesError
from nmc.field.config import FieldConfig, TrainConfig
from nmc.field.model import DisplacementField, Normalization
from nmc.field.prune import Pruner
from nmc.mesh.morton import morton_order

__all__ = [
    "FieldData",
    "FitResult",
    "TrainCallback",
    "Trainer",
    "fit",
    "predict",
    "free_cores",
    "resolve_device",
    "target_normals",
]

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


def free_cores(load: float | None = None, cores: int | None = None) -> int:
    """Training threads when none are given: the cores this process may use that are free.

    Rule: ``max(1, min(cores, floor(cores - load + 0.5)))``, where ``cores`` is the number of
    cores this process may run on (``os.sched_getaffinity``, else ``os.cpu_count``) and ``load``
    the one-minute load average (``os.getloadavg``; 0 where it is unavailable). So never more
    threads than free cores, and one thread on a saturated machine, where OpenMP workers would
    wait on each other (``benchmarks/bm_field_speed.py``). ``load`` and ``cores`` may be given
    (tests).
    """
    if cores is None:
        try:
            cores = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):  # not every platform has an affinity mask
            cores = os.cpu_count() or 1
    if load is None:
        try:
            load = os.getloadavg()[0]
        except (AttributeError, OSError):
            load = 0.0
    cores = max(1, int(cores))
    return max(1, min(cores, int(math.floor(cores - float(load) + 0.5))))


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


class TrainCallback:
    """Hooks into :class:`Trainer`; every method is a no-op here, override the ones you need.

    A callback sees the trainer itself (its ``model``, ``target``, ``graph``, ``step``, ...), so
    it can read or keep any state it wants. Hooks run in the order the callbacks were given.
    """

    def setup(self, trainer: Trainer) -> None:
        """Once, at the end of :class:`Trainer` construction (model, inputs and optimizer exist)."""

    def loss_terms(self, trainer: Trainer, err: torch.Tensor,
                   rows: torch.Tensor) -> torch.Tensor | None:
        """An extra term added to the loss of one step, or None.

        Parameters
        ----------
        err : (B, 3) float32 tensor
            Prediction minus target of the batch, in units of ``out_scale`` (differentiable).
        rows : (B,) int64 tensor
            Vertex ids of the batch.
        """
        return None

    def on_step_end(self, trainer: Trainer, rows: torch.Tensor, loss: torch.Tensor) -> None:
        """After an optimizer step and the mask re-application; ``loss`` is detached."""

    def on_epoch_end(self, trainer: Trainer, epoch: int, loss: float) -> None:
        """After a complete epoch (before its pruning steps); ``loss`` is the epoch's mean."""

    def on_prune(self, trainer: Trainer, epoch: int) -> None:
        """After each pruning step (several may follow one epoch of a very short run)."""


class Trainer:
    """The training loop of :func:`fit`, resumable, clonable and extensible.

    Construction seeds torch (initialisation) and numpy (batch order) with ``seed`` and builds the
    model, the network inputs, the optimizer and the pruner; :meth:`run` trains; :meth:`result`
    packs a :class:`FitResult`. ``Trainer(...).run().result()`` is :func:`fit`, operation for
    operation, so equal seeds give bit-identical weights on the CPU for a given thread count.

    Parameters
    ----------
    data : FieldData or any object with its five attributes
    field_cfg : FieldConfig
    train_cfg : TrainConfig
    device : {"auto", "cpu", "cuda"}
    seed : int
    callbacks : sequence of TrainCallback
        Hooks called by the loop (see :class:`TrainCallback`).

    Attributes
    ----------
    model : DisplacementField
        On ``device``; in eval mode between runs.
    gamma : (N, 6 Q) float32 tensor
        Positional encoding of every vertex (:meth:`DisplacementField.encode`); extra inputs
        go through :meth:`inputs`.
    target : (N, 3) float32 tensor
        Displacements / ``out_scale``.
    normals : (N, 3) float32 tensor or None
        Normals at the targets when ``train_cfg.plane_weight > 0``.
    graph : RingGraph or None
    opt, pruner : the AdamW optimizer and the :class:`~nmc.field.prune.Pruner`
    step, epoch : int
        Optimizer steps and complete epochs done so far.
    history : list of float
        Mean loss of each epoch begun.
    prune_epochs : list of int
        Epochs after which a pruning step ran.
    seconds : float
        Wall time spent in :meth:`run` (all calls).
    """

    def __init__(self, data, field_cfg: FieldConfig, train_cfg: TrainConfig, *,
                 device: str = "auto", seed: int = 0,
                 callbacks: Sequence[TrainCallback] = ()) -> None:
        d = FieldData.from_any(data)
        self.device = resolve_device(device)
        self.field_cfg, self.train_cfg, self.seed = field_cfg, train_cfg, seed
        self.callbacks = list(callbacks)
        dev = self.device
        torch.manual_seed(seed)
        np.random.seed(seed % 2**32)
        self.rng = np.random.default_rng(seed)
        norm = Normalization.from_data(
            d.positions, d.edge_lengths, d.displacements, field_cfg.edge_weighting
        )
        self.model = self.build_model(norm).to(dev)
        # the positional encoding itself, also for subclasses whose encode() adds inputs
        self.gamma = DisplacementField.encode(self.model, d.positions).to(dev)
        self.target = torch.from_numpy(
            (d.displacements / norm.out_scale).astype(np.float32)).to(dev)
        if train_cfg.plane_weight > 0 and d.normals is None:
            raise ConfigError(
                "TrainConfig.plane_weight > 0 needs FieldData.normals (the original's normals at "
                "the targets, nmc.field.target_normals), or set plane_weight=0"
            )
        self.normals = (torch.from_numpy(d.normals.astype(np.float32)).to(dev)
                        if train_cfg.plane_weight > 0 else None)
        self.graph = (self.model.graph(d.indptr, d.indices, d.edge_lengths, device=dev)
                      if field_cfg.ring_layers else None)
        self.opt = torch.optim.AdamW(
            self.param_groups(), lr=train_cfg.lr, weight_decay=train_cfg.weight_decay
        )
        self.pruner = Pruner(self.model, train_cfg.prune_keep, train_cfg.prune_scope)
        self._prune_at = list(train_cfg.scaled_prune_epochs())
        self.order = morton_order(d.positions) if train_cfg.batching == "patches" else None
        self.n = d.n
        self.steps_per_epoch = max(1, math.ceil(self.n / train_cfg.batch_size))
        self.total_steps = train_cfg.epochs * self.steps_per_epoch
        self.qat_from = self.total_steps if train_cfg.qat_bits is None else \
            int(self.total_steps * (1.0 - train_cfg.qat_fraction))
        self.step = 0
        self.epoch = 0
        self.history: list[float] = []
        self.prune_epochs: list[int] = []
        self.seconds = 0.0
        self.stopped = False
        for cb in self.callbacks:
            cb.setup(self)

    # --- extension points -----------------------------------------------------------------

    def build_model(self, norm: Normalization) -> DisplacementField:
        """The network to train (override for a field of another kind; runs after seeding)."""
        return DisplacementField(self.field_cfg, norm)

    def param_groups(self) -> list[dict]:
        """AdamW parameter groups; a group's optional ``"lr_scale"`` multiplies the schedule."""
        return [{"params": list(self.model.parameters())}]

    def inputs(self, rows: torch.Tensor | None):
        """The ``gamma`` argument of the model's forward for a batch (None: every vertex).

        Anything with ``index_select(0, ids)`` works for a batch, since the forward reads its
        input only through that (the batch and the union of its one-ring).
        """
        return self.gamma

    # --- the loop -------------------------------------------------------------------------

    def forward(self, rows: torch.Tensor | None, qat_bits: int | None = None) -> torch.Tensor:
        """Normalized prediction of ``rows`` (None: every vertex); fake-quantized weights if
        ``qat_bits``."""
        gamma = self.inputs(rows)
        if qat_bits is None:
            return self.model(gamma, self.graph, rows)
        return torch.func.functional_call(
            self.model, _fake_quantized(self.model, qat_bits), (gamma, self.graph, rows))

    def loss(self, pred: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """MSE, the point-to-plane term (``plane_weight``) and the callbacks' ``loss_terms``."""
        err = pred - self.target.index_select(0, rows)
        loss = torch.mean(err ** 2)
        if self.normals is not None:  # point-to-plane: the error along the surface normal
            loss = loss + float(self.train_cfg.plane_weight) * torch.mean(
                (err * self.normals.index_select(0, rows)).sum(dim=1) ** 2)
        for cb in self.callbacks:
            extra = cb.loss_terms(self, err, rows)
            if extra is not None:
                loss = loss + extra
        return loss

    def run(self, to_epoch: int | None = None, *, qat_bits: int | None = None,
            max_steps: int | None = None, progress: bool = False) -> Trainer:
        """Train epochs ``epoch + 1 .. to_epoch`` (default: to ``train_cfg.epochs``).

        Parameters
        ----------
        to_epoch : int, optional
            Last epoch of this call; the lr and pruning schedules are always those of the full
            ``train_cfg.epochs``, so runs in stages equal one run.
        qat_bits : int, optional
            Fake-quantize every step of this call at this width (otherwise the steps from
            ``1 - train_cfg.qat_fraction`` of the run on use ``train_cfg.qat_bits``, if set).
        max_steps : int, optional
            Stop once ``step`` reaches this many optimizer steps (throughput measurements); the
            trainer is then ``stopped`` and the last entry of ``history`` averages the vertices
            its epoch reached.
        progress : bool
            Show a tqdm bar.

        Returns
        -------
        self
        """
        from nmc.progress import progress_bar as tqdm

        cfg = self.train_cfg
        to_epoch = cfg.epochs if to_epoch is None else int(to_epoch)
        if max_steps is not None and max_steps < 1:
            raise ConfigError(f"max_steps must be >= 1 or None, got {max_steps}")
        if not self.epoch <= to_epoch <= cfg.epochs:
            raise ConfigError(
                f"to_epoch must lie in [{self.epoch}, epochs={cfg.epochs}], got {to_epoch}")
        dev = self.device
        threads = cfg.num_threads or free_cores()
        old_threads = torch.get_num_threads()
        if dev.type == "cpu" and threads != old_threads:
            torch.set_num_threads(threads)
        lr0, lr1 = cfg.lr, cfg.lr_min
        try:
            bar = tqdm(total=to_epoch - self.epoch, disable=not progress, unit="epoch",
                       desc="fit", leave=False)
            t0 = time.perf_counter()
            self.model.train()
            for epoch in range(self.epoch + 1, to_epoch + 1):
                if self.stopped:
                    break
                acc = torch.zeros((), dtype=torch.float64, device=dev)
                seen = 0
                for ids in _epoch_batches(self.rng, self.n, cfg, self.order):
                    if max_steps is not None and self.step >= max_steps:
                        break
                    lr = lr1 + 0.5 * (lr0 - lr1) * (
                        1.0 + math.cos(math.pi * self.step / self.total_steps))
                    for g in self.opt.param_groups:
                        g["lr"] = lr * g.get("lr_scale", 1.0)
                    rows = torch.from_numpy(ids).to(dev)
                    bits = qat_bits if qat_bits is not None else (
                        cfg.qat_bits if self.step >= self.qat_from else None)
                    loss = self.loss(self.forward(rows, bits), rows)
                    self.opt.zero_grad(set_to_none=True)
                    loss.backward()
                    self.opt.step()
                    self.pruner.apply()
                    loss = loss.detach()
                    acc += loss.double() * len(ids)
                    seen += len(ids)
                    self.step += 1
                    for cb in self.callbacks:
                        cb.on_step_end(self, rows, loss)
                if seen < self.n:  # stopped by max_steps
                    self.stopped = True
                    if seen:
                        self.history.append(float(acc) / seen)
                    break
                mean = float(acc) / seen
                self.history.append(mean)
                self.epoch = epoch
                for cb in self.callbacks:
                    cb.on_epoch_end(self, epoch, mean)
                while self._prune_at and self._prune_at[0] <= epoch:
                    self._prune_at.pop(0)
                    self.pruner.step()
                    self.prune_epochs.append(epoch)
                    for cb in self.callbacks:
                        cb.on_prune(self, epoch)
                bar.set_postfix(loss=f"{mean:.3e}", density=f"{self.pruner.density():.3f}",
                                refresh=False)
                bar.update(1)
            if dev.type == "cuda":
                torch.cuda.synchronize(dev)
            self.seconds += time.perf_counter() - t0
            bar.close()
        finally:
            if torch.get_num_threads() != old_threads:
                torch.set_num_threads(old_threads)
        self.pruner.apply()
        self.model.eval()
        return self

    def clone(self) -> Trainer:
        """An independent copy (model, optimizer, masks, rng, callbacks) sharing the inputs.

        The input tensors (``gamma``, ``target``, ``normals``, ``graph``) are never written by
        the loop, so the copy shares them.
        """
        shared = {id(x): x for x in (self.gamma, self.target, self.graph, self.normals)
                  if x is not None}
        return copy.deepcopy(self, memo=shared)

    def result(self) -> FitResult:
        """The :class:`FitResult` of the training so far (model moved to the CPU, eval mode)."""
        model = self.model.cpu().eval()
        seconds, step = self.seconds, self.step
        history = np.asarray(self.history, dtype=np.float64)
        density = self.pruner.density()
        log.info(
            "fit: %d epochs, %d steps in %.1f s (%.2f steps/s), final loss %.3e, density %.3f",
            self.train_cfg.epochs, step, seconds, step / max(seconds, 1e-12),
            history[-1] if len(history) else float("nan"), density,
        )
        return FitResult(
            model=model,
            loss_history=history,
            prune_epochs=tuple(self.prune_epochs),
            density=density,
            seconds=seconds,
            seconds_per_epoch=seconds * self.steps_per_epoch / max(step, 1),
            steps_per_second=step / seconds if seconds > 0 else 0.0,
            steps=step,
            device=str(self.device),
            field_config=self.field_cfg,
            train_config=self.train_cfg,
            seed=self.seed,
        )


def fit(
    data,
    field_cfg: FieldConfig,
    train_cfg: TrainConfig,
    *,
    device: str = "auto",
    seed: int = 0,
    progress: bool = True,
    max_steps: int | None = None,
    callbacks: Sequence[TrainCallback] = (),
) -> FitResult:
    """Overfit a displacement field to ``data`` (see the module docstring).

    ``data``, ``field_cfg``, ``train_cfg``, ``device`` (``"auto"`` picks CUDA when available),
    ``seed`` and ``callbacks`` are those of :class:`Trainer`. The seed sets torch (initialisation)
    and numpy (batch order); on the CPU the result is bit-reproducible for a given thread count.

    Parameters
    ----------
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
    if max_steps is not None and max_steps < 1:
        raise ConfigError(f"max_steps must be >= 1 or None, got {max_steps}")
    tr = Trainer(data, field_cfg, train_cfg, device=device, seed=seed, callbacks=callbacks)
    return tr.run(progress=progress, max_steps=max_steps).result()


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
