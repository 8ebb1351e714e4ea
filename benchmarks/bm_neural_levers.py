"""Three levers of the neural displacement field at one operating point (paper §3.4–3.5).

Armadillo at the configuration :func:`nmc.rate.neural_params_for` picks for a 32 KB budget
(V_coarse, s, l, k from the rate model; Draco base mesh at 11 bits), trained for ``--epochs``
epochs of the paper-shaped schedule (AdamW, cosine lr, progressive pruning to density 0.5) on one
torch thread, same seed for every variant. Levers (../shared/docs/weight-coding.md):

* ``baseline`` — nmc's neural path: :class:`nmc.field.Trainer` (the loop of
  :func:`nmc.field.fit`, run in stages and cloned so that variants branch from one state; MSE
  only), 8-bit per-tensor quantization and entropy coding
  through :func:`nmc.codecs.neural.encode_neural`, decoded with
  :func:`nmc.decode.decompress`. The row's
  ``config.rate_control`` also holds the codec's own budget fit (extra magnitude pruning bisected
  into 32,000 B, as ``nmc compress --codec neural --size 32KB`` does).
* ``2 weight bits`` — the baseline's weights post-training quantized at 6, 5 and 4 bits.
* ``2 QAT`` — the baseline's state at 75 % of the epochs, continued for the last 25 % with every
  stored tensor fake-quantized in the forward pass (straight-through gradient; per-tensor range,
  scale, zero point and rounding of :func:`nmc.codecs.neural.quantize_model`) at 8, 6, 5 and 4 bits.
* ``5 loss`` — MSE plus ``lam * mean(((pred - target) . n)^2)`` (point-to-plane, ``n`` the
  original's face normal at the target's closest point, from ``igl.point_mesh_squared_distance``)
  and optionally ``mu * mean(tilt^2)``, ``tilt_ij = ((err_i - err_j) . n_i) * mean_edge / e_ij``
  over the one-ring edges of each batch vertex, ``err_j`` taken from a detached cache of the
  latest prediction of every vertex (refreshed by each batch, and once in full before training):
  the first-order change of the reconstructed face normals.
* ``4 latents`` — a learned C-channel latent per decoded coarse vertex, interpolated with the
  subdivision's barycentric coordinates (``Subdivision.coarse_face``, ``.barycentric``), appended
  to the positional encoding of a smaller network of the same kind (its ``l``, ``k`` sized so that
  the file matches the baseline's); latents quantized at 8 bits per channel and entropy coded with
  the weights' coder in two extra container sections, decoded from the file bytes alone.

Bytes are whole ``.nmc`` containers (header, base mesh, quantization parameters, coded weights,
latents); d_pm / d_norm from :class:`nmc.metrics.ReferenceEvaluator` with ``--samples`` samples a
side on the decoded mesh.

Usage::

    python benchmarks/bm_neural_levers.py [--epochs 72] [--samples 300000] [--seed 0]
        [--only baseline,qat,loss,latents] [--losses plane=1,plane=10,tilt=1]
        [--latent-dims 4,8] [--latent-lr 10] [--cache /tmp/nmc_neural_levers] [--fresh]

Writes benchmarks/results/ablation/neural_levers.json after every run (schema of
``benchmarks/results_schema.py``; runs already there are kept and skipped unless ``--fresh``;
trained models are cached under ``--cache``) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from nmc.field import (
    DisplacementField,
    FieldConfig,
    FieldData,
    Normalization,
    TrainCallback,
    TrainConfig,
    Trainer,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MESH = REPO.parent / "shared" / "meshes" / "armadillo.obj"
OUT = REPO / "benchmarks" / "results" / "ablation" / "neural_levers.json"
BUDGET = 32_000
#: Container section ids of the latent variant (outside nmc's registered SectionId values).
LATENT_PARAMS_ID, LATENTS_ID = 0x100, 0x101


# --- training loop ------------------------------------------------------------------------------


@dataclass(frozen=True)
class LossConfig:
    """Training loss: ``MSE + plane * point-to-plane + tilt * normal-tilt`` (module docstring)."""

    plane: float = 0.0
    tilt: float = 0.0


@dataclass(frozen=True)
class LatentFieldConfig(FieldConfig):
    """:class:`FieldConfig` whose network input is ``[positional encoding, latent]``."""

    latent_dim: int = 8

    @property
    def in_features(self) -> int:
        return 6 * self.frequencies + self.latent_dim


class LatentField(DisplacementField):
    """A :class:`DisplacementField` fed with the positional encoding and a per-vertex latent.

    ``z`` ((N, C) float32 tensor, set before :meth:`encode`) holds the interpolated latents of
    the vertices that :meth:`encode` is called with, so the codec's decode helpers run unchanged.
    """

    def __init__(self, cfg: LatentFieldConfig, norm: Normalization) -> None:
        super().__init__(cfg, norm)
        self.z: torch.Tensor | None = None

    def encode(self, positions: np.ndarray) -> torch.Tensor:
        pe = super().encode(positions)
        if self.z is None or len(self.z) != len(pe):
            raise ValueError("set LatentField.z to the (N, C) interpolated latents first")
        return torch.cat([pe, self.z.to(pe.dtype)], dim=1)


def interpolate_latents(latents: torch.Tensor, base_faces: np.ndarray, coarse_face: np.ndarray,
                        barycentric: np.ndarray) -> torch.Tensor:
    """Latents of subdivided vertices from those of the coarse vertices.

    Parameters
    ----------
    latents : (V_c, C) float tensor
    base_faces : (F_c, 3) int
        Faces of the coarse mesh the subdivision was built on.
    coarse_face : (N,) int
    barycentric : (N, 3) float
        ``Subdivision.coarse_face`` / ``.barycentric``: vertex n lies at
        ``sum_k barycentric[n, k] * coarse_vertex[base_faces[coarse_face[n], k]]``.

    Returns
    -------
    (N, C) tensor, same dtype as ``latents``, differentiable in ``latents``.
    """
    corners = torch.from_numpy(np.asarray(base_faces, np.int64)[np.asarray(coarse_face)])
    w = torch.from_numpy(np.asarray(barycentric, np.float64)).to(latents.dtype)
    return (latents[corners] * w[:, :, None]).sum(dim=1)


class LatentInput:
    """``[positional encoding, interpolated latent]`` of the vertices a forward pass reads.

    :meth:`DisplacementField.forward` reads its input only through ``index_select(0, ids)``
    (the batch and its one-ring union), so latents are interpolated for those vertices alone.

    Parameters
    ----------
    pe : (N, 6 Q) float32 tensor
    latents : (V_c, C) float32 tensor (trainable)
    base_faces, coarse_face, barycentric : see :func:`interpolate_latents`
    """

    def __init__(self, pe: torch.Tensor, latents: torch.Tensor, base_faces: np.ndarray,
                 coarse_face: np.ndarray, barycentric: np.ndarray) -> None:
        self.pe, self.latents = pe, latents
        self.corners = torch.from_numpy(np.asarray(base_faces, np.int64)[coarse_face])
        self.bary = torch.from_numpy(np.asarray(barycentric, np.float32))

    def index_select(self, dim: int, ids: torch.Tensor) -> torch.Tensor:
        assert dim == 0
        z = (self.latents[self.corners[ids]] * self.bary[ids][:, :, None]).sum(dim=1)
        return torch.cat([self.pe.index_select(0, ids), z], dim=1)

    def full(self) -> torch.Tensor:
        return self.index_select(0, torch.arange(len(self.pe)))


class TiltTerm(TrainCallback):
    """The normal-tilt loss term ``weight * mean(tilt^2)`` (module docstring) as a callback.

    Keeps a detached cache of the latest error of every vertex: filled by one full forward at
    setup, refreshed with each batch's errors.

    Parameters
    ----------
    weight : float
    normals : (N, 3) float array
        Unit normal of the original at each target.
    """

    def __init__(self, weight: float, normals: np.ndarray) -> None:
        self.weight = float(weight)
        self.normals = torch.from_numpy(np.asarray(normals, np.float32))
        self.cache: torch.Tensor | None = None

    def setup(self, trainer: Trainer) -> None:
        if trainer.graph is None:
            raise ValueError("the tilt term needs the one-ring graph (ring_layers > 0)")
        with torch.no_grad():
            self.cache = trainer.forward(None) - trainer.target

    def loss_terms(self, trainer: Trainer, err: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        g = trainer.graph
        n = self.normals.index_select(0, rows)
        start = g.indptr[rows]
        count = g.indptr[rows + 1] - start
        i = torch.repeat_interleave(torch.arange(len(rows)), count)
        crow = torch.zeros(len(rows) + 1, dtype=torch.int64)
        torch.cumsum(count, 0, out=crow[1:])
        pos = start[i] + torch.arange(len(i)) - crow[i]
        j, w = g.indices[pos], g.weights[pos]  # w = e_ij / mean edge
        tilt = ((err[i] - self.cache[j]) * n[i]).sum(dim=1) / w
        self.cache[rows] = err.detach()
        return self.weight * torch.mean(tilt ** 2)


class LatentTrainer(Trainer):
    """:class:`nmc.field.Trainer` of a :class:`LatentField` and its trainable coarse latents.

    Parameters
    ----------
    latent : dict
        ``{"base_faces", "coarse_face", "barycentric", "n_coarse", "lr", "init_std"}``:
        the subdivision's interpolation (:func:`interpolate_latents`), the number of coarse
        vertices, the latents' learning rate as a multiple of the network's and their initial
        standard deviation. ``field_cfg`` must be a :class:`LatentFieldConfig`.
    """

    def __init__(self, data, field_cfg: LatentFieldConfig, train_cfg: TrainConfig, *,
                 latent: dict, **kw) -> None:
        self.latent = latent
        super().__init__(data, field_cfg, train_cfg, **kw)

    def build_model(self, norm: Normalization) -> LatentField:
        model = LatentField(self.field_cfg, norm)
        self.latents = torch.nn.Parameter(
            torch.randn(self.latent["n_coarse"], self.field_cfg.latent_dim)
            * self.latent["init_std"])
        return model

    def param_groups(self) -> list[dict]:
        mult = self.latent["lr"]
        return [*super().param_groups(),
                {"params": [self.latents], "lr": self.train_cfg.lr * mult, "weight_decay": 0.0,
                 "lr_scale": mult}]

    def inputs(self, rows: torch.Tensor | None):
        lat = self.latent
        inp = LatentInput(self.gamma, self.latents, lat["base_faces"], lat["coarse_face"],
                          lat["barycentric"])
        return inp.full() if rows is None else inp

    def final_latents(self) -> np.ndarray:
        return self.latents.detach().numpy().copy()


def make_trainer(data: FieldData, field_cfg: FieldConfig, train_cfg: TrainConfig, *,
                 seed: int = 0, loss: LossConfig = LossConfig(),
                 normals: np.ndarray | None = None, latent: dict | None = None) -> Trainer:
    """The trainer of one variant: nmc's loop with the point-to-plane weight ``loss.plane``,
    the tilt term as a callback and, with ``latent``, a :class:`LatentTrainer`.

    With ``loss == LossConfig()`` and no ``latent`` this is :func:`nmc.field.fit`'s loop with
    plane weight 0, bit for bit. ``normals`` ((N, 3), the original's at the targets) are needed
    by either loss term.
    """
    if (loss.plane or loss.tilt) and normals is None:
        raise ValueError("the plane and tilt terms need the normals at the targets")
    if normals is not None:
        data = replace(data, normals=normals)
    tcfg = replace(train_cfg, plane_weight=loss.plane)
    callbacks = [TiltTerm(loss.tilt, normals)] if loss.tilt else []
    if latent is None:
        tr = Trainer(data, field_cfg, tcfg, device="cpu", seed=seed, callbacks=callbacks)
    else:
        tr = LatentTrainer(data, field_cfg, tcfg, device="cpu", seed=seed, callbacks=callbacks,
                           latent=latent)
    tr.loss_config = loss
    return tr


# --- coding and scoring -------------------------------------------------------------------------


def code_latents(latents: np.ndarray, bits: int = 8) -> tuple[bytes, bytes]:
    """(params, stream): per-channel quantization of (V_c, C) latents and one entropy stream."""
    from nmc.coding.entropy import encode_symbols
    from nmc.coding.quantize import pack_tensor_params, quantize_tensor, tensor_symbols

    chans = [quantize_tensor(latents[:, c], bits) for c in range(latents.shape[1])]
    return pack_tensor_params(chans), encode_symbols(tensor_symbols(chans))


def decode_latents(params: bytes, stream: bytes) -> np.ndarray:
    """Inverse of :func:`code_latents`: (V_c, C) float32 dequantized latents."""
    from nmc.coding.quantize import decode_tensors, dequantize

    return np.stack([dequantize(t) for t in decode_tensors(params, stream)], axis=1)


def encode_latent_file(remesher, rm, model: LatentField, latents: np.ndarray, weight_bits: int,
                       extra_density: float = 1.0) -> bytes:
    """A ``.nmc`` container of the latent field: the neural header, base mesh, weights, latents."""
    from nmc.bitstream.container import Header, write_container
    from nmc.bitstream.ids import CodecKind, SectionId
    from nmc.codecs.neural import ACTIVATIONS, extra_prune, quantize_model
    from nmc.codecs.surface import SurfaceFields, base_header
    from nmc.coding.quantize import encode_tensors

    m = copy.deepcopy(model)
    extra_prune(m, extra_density)
    qparams, weights = encode_tensors(quantize_model(m, weight_bits))
    lparams, lstream = code_latents(latents)
    cfg, norm = m.cfg, m.normalization
    header = Header(
        **base_header(rm, remesher, CodecKind.NEURAL_FIELD),
        pe_frequencies=cfg.frequencies, layers=cfg.hidden_layers, width=cfg.width,
        ring_layers=cfg.ring_layers, activation=ACTIVATIONS[cfg.activation],
        weight_bits=weight_bits,
        extra={**SurfaceFields(seams=int(remesher.split)).to_extra(), "f.cx": float(norm.center[0]),
               "f.cy": float(norm.center[1]), "f.cz": float(norm.center[2]),
               "f.s": float(norm.scale), "f.e": float(norm.edge_scale),
               "f.o": float(norm.out_scale), "l.c": int(latents.shape[1])},
    )
    return write_container(header, [(SectionId.BASE_MESH, rm.coded.data),
                                    (SectionId.QUANT_PARAMS, qparams), (SectionId.WEIGHTS, weights),
                                    (LATENT_PARAMS_ID, lparams), (LATENTS_ID, lstream)])


def decode_latent_file(data: bytes):
    """Reconstruct the mesh of :func:`encode_latent_file` from its bytes alone (a Mesh)."""
    from nmc.bitstream.container import read_container
    from nmc.bitstream.ids import SectionId
    from nmc.codecs.neural import ACTIVATION_NAMES, field_displacements, model_tensors
    from nmc.codecs.surface import close_seams, decode_base
    from nmc.coding.quantize import decode_tensors, dequantize
    from nmc.mesh.core import Frame, Mesh
    from nmc.subdivide import subdivide

    c = read_container(data)
    h = c.header
    ex = h.extra
    cfg = LatentFieldConfig(hidden_layers=h.layers, width=h.width, ring_layers=h.ring_layers,
                            frequencies=h.pe_frequencies,
                            activation=ACTIVATION_NAMES[h.activation], latent_dim=ex["l.c"])
    norm = Normalization(center=np.array([ex["f.cx"], ex["f.cy"], ex["f.cz"]]), scale=ex["f.s"],
                         edge_scale=ex["f.e"], out_scale=ex["f.o"])
    model = LatentField(cfg, norm)
    tensors = decode_tensors(c.section(SectionId.QUANT_PARAMS), c.section(SectionId.WEIGHTS))
    with torch.no_grad():
        for (_, p), t in zip(model_tensors(model), tensors, strict=True):
            p.copy_(torch.from_numpy(dequantize(t)))
    model.eval()
    v, f = decode_base(c, h)
    sub = subdivide(v, f, h.subdivisions)
    lat = torch.from_numpy(decode_latents(c.section(LATENT_PARAMS_ID), c.section(LATENTS_ID)))
    if len(lat) != len(v):
        raise ValueError(f"{len(lat)} latents for {len(v)} base vertices")
    model.z = interpolate_latents(lat, f, sub.coarse_face, sub.barycentric)
    n = len(sub.vertices)
    pts = sub.vertices + field_displacements(model, sub, n)
    faces = sub.faces
    if ex.get("seams") == 1:
        pts, faces = close_seams(pts, faces)
    frame = Frame(center=np.asarray(h.center, dtype=np.float64), scale=h.scale)
    return Mesh(frame.invert(pts), faces)


class Bench:
    """The operating point: mesh, remesh, training data, normals at targets, evaluator."""

    def __init__(self, args) -> None:
        import igl

        from nmc.mesh.io import load_mesh
        from nmc.metrics import ReferenceEvaluator, face_normals
        from nmc.rate import CompressConfig, neural_params_for
        from nmc.remesh import Remesher
        from nmc.subdivide import edge_lengths, one_ring

        self.mesh = load_mesh(MESH)
        p = neural_params_for(BUDGET, self.mesh.n_vertices,
                              CompressConfig(size=BUDGET, codec="neural", progress=False))
        self.params = replace(p, train=replace(p.train, epochs=args.epochs, num_threads=1))
        self.remesher = Remesher(self.mesh)
        self.rm = self.remesher.remesh(p.coarse_vertices, p.subdivisions, p.base_coding,
                                       p.base_bits)
        sub = self.rm.subdivision
        ip, ix = one_ring(sub.faces, len(sub.vertices))
        self.data = FieldData(self.rm.positions, self.rm.displacements, ip, ix,
                              edge_lengths(self.rm.positions, ip, ix))
        unit = self.remesher.unit
        _, face, _ = igl.point_mesh_squared_distance(self.rm.targets, unit.vertices, unit.faces)
        self.normals = face_normals(unit.vertices, unit.faces)[0][face]
        self.ev = ReferenceEvaluator(self.mesh, samples=args.samples, seed=0)
        self.seed = args.seed

    def latent_spec(self, lr: float, init_std: float) -> dict:
        sub = self.rm.subdivision
        return {"base_faces": self.rm.coded.faces, "coarse_face": sub.coarse_face,
                "barycentric": sub.barycentric, "n_coarse": len(self.rm.coded.vertices),
                "lr": lr, "init_std": init_std}

    def score(self, data: bytes, recon) -> dict:
        t0 = time.perf_counter()
        m = self.ev.evaluate(recon).to_json_dict()
        return {"bytes": len(data), "d_pm_x1e4": m["d_pm_x1e4"], "d_norm_deg": m["d_norm_deg"],
                "hausdorff_x1e4": m["hausdorff_x1e4"], "eval_seconds": time.perf_counter() - t0}

    def encode_standard(self, tr: Trainer, bits: int, extra_density: float = 1.0):
        """The codec's own file for a standard field (``encode_neural`` with the trained model)."""
        from nmc.codecs.neural import encode_neural

        fitted = SimpleNamespace(model=tr.model, seconds=tr.seconds,
                                 loss_history=np.asarray(tr.history))
        params = replace(self.params, field=tr.field_cfg, weight_bits=bits,
                         extra_density=extra_density)
        return encode_neural(self.remesher, params, fitted=fitted, progress=False)

    def score_standard(self, tr: Trainer, bits: int) -> dict:
        enc = self.encode_standard(tr, bits)
        return {**self.score(enc.data, enc.mesh),
                "weights_bytes": enc.sections["WEIGHTS"] + enc.sections["QUANT_PARAMS"],
                "base_bytes": enc.sections["BASE_MESH"], "density": enc.params["density"]}

    def rate_control(self, tr: Trainer, bits: int = 8) -> dict:
        """Extra pruning bisected into the budget, as the neural rate control of ``nmc compress``
        does."""
        enc = self.encode_standard(tr, bits)
        keep = 1.0
        if enc.n_bytes > BUDGET:
            lo, hi, best = 0.0, 1.0, None
            for _ in range(10):
                mid = 0.5 * (lo + hi)
                e = self.encode_standard(tr, bits, mid)
                if e.n_bytes <= BUDGET:
                    lo, best, keep = mid, e, mid
                    if e.n_bytes >= 0.97 * BUDGET:
                        break
                else:
                    hi = mid
            enc = best
        return {**self.score(enc.data, enc.mesh), "extra_density": keep}

    def score_latent(self, tr: Trainer, bits: int, extra_density: float = 1.0) -> dict:
        data = encode_latent_file(self.remesher, self.rm, tr.model, tr.final_latents(), bits,
                                  extra_density)
        from nmc.bitstream.container import read_container

        sec = {int(x.id): len(x.payload) for x in read_container(data).sections}
        return {**self.score(data, decode_latent_file(data)),
                "weights_bytes": sec[2] + sec[3], "latent_bytes": sec[LATENT_PARAMS_ID]
                + sec[LATENTS_ID], "base_bytes": sec[1], "extra_density": extra_density,
                "density": _density(tr.model, extra_density)}


# --- driver -------------------------------------------------------------------------------------


def _density(model, extra_density: float = 1.0) -> float:
    """Non-zero fraction of the Linear weights after the codec's extra pruning."""
    from nmc.codecs.neural import density as d
    from nmc.codecs.neural import extra_prune

    m = copy.deepcopy(model)
    extra_prune(m, extra_density)
    return d(m)


def _fmt(x: float | None, spec: str) -> str:
    return "" if x is None else format(x, spec)


def _load() -> float:
    return float(os.getloadavg()[0])


class Results:
    """The results file (``benchmarks/results_schema.py``, ``benchmark: "neural_levers"``),
    rewritten after every run."""

    def __init__(self, path: Path, args) -> None:
        self.path = path
        meta = {"mesh": "armadillo", "budget": BUDGET, "epochs": args.epochs,
                "samples": args.samples}
        self.doc = ResultsFile("neural_levers", [], meta)
        if path.exists() and not args.fresh:
            old = ResultsFile.load(path)
            if (old.meta.get("epochs"), old.meta.get("samples")) == (args.epochs, args.samples):
                self.doc.runs = old.runs

    def has(self, variant: str) -> bool:
        return self.doc.has(variant=variant)

    def add(self, lever: str, variant: str, scored: dict, seconds: float, load: float,
            config: dict) -> None:
        scored = dict(scored)
        metrics = {k: scored.pop(k) for k in ("d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4")}
        n_bytes, eval_s = scored.pop("bytes"), scored.pop("eval_seconds", None)
        run = Run("armadillo", "nmc-neural", budget=BUDGET, bytes=n_bytes, metrics=metrics,
                  timings={"train_s": seconds, "eval_s": eval_s, "load": load},
                  decoded_faces=scored.pop("decoded_faces", None), lever=lever,
                  variant=variant, config={**config, **scored})
        self.doc.upsert(run, key=lambda r: r.variant)
        self.doc.save(self.path)
        print(f"{lever:14s} {variant:34s} {run.bytes:6d} B  d_pm {run.d_pm:.3f}  "
              f"d_norm {run.d_norm:.2f}  {seconds:.0f} s  load {load:.1f}", flush=True)


def _cached(cache: Path, name: str, make):
    """A Trainer from ``cache/name.pt``, else ``make()`` saved there."""
    path = cache / f"{name}.pt"
    if path.exists():
        return torch.load(path, weights_only=False)
    tr = make()
    cache.mkdir(parents=True, exist_ok=True)
    torch.save(tr, path)
    return tr


def _train_config(tr: Trainer) -> dict:
    return {"field": asdict(tr.field_cfg), "train": asdict(tr.train_cfg),
            "loss": asdict(tr.loss_config),
            "seed": tr.seed, "final_loss": tr.history[-1] if tr.history else None,
            "steps": tr.step}


def latent_network(bench: Bench, target_bytes: float, bits_per_param: float, latent_dim: int,
                   latent_bits: float) -> LatentFieldConfig:
    """The largest l/k (paper depth/width ratio) whose weights plus latents fit ``target_bytes``."""
    base = bench.params.field
    budget = target_bytes - len(bench.rm.coded.vertices) * latent_dim * latent_bits / 8
    best = None
    for k in range(8, 129, 2):
        l_ = max(2, round(k * 20 / 56))
        cfg = LatentFieldConfig(hidden_layers=l_, width=k, ring_layers=min(4, l_),
                                frequencies=base.frequencies, activation=base.activation,
                                latent_dim=latent_dim)
        n = sum(p.numel() for p in DisplacementField(cfg, Normalization(
            np.zeros(3), 1.0, 1.0, 1.0)).parameters())
        if n * bits_per_param / 8 <= budget:
            best = cfg
    if best is None:
        raise ValueError("the latents alone exceed the weight budget")
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--epochs", type=int, default=72)
    ap.add_argument("--samples", type=int, default=300_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--qat-fraction", type=float, default=0.25)
    ap.add_argument("--only", default="baseline,qat,loss,latents",
                    help="comma-separated lever groups to run")
    ap.add_argument("--losses", default="plane=1,plane=10,tilt=1",
                    help="loss variants, each 'plane=L' / 'tilt=M' / 'plane=L+tilt=M'")
    ap.add_argument("--latent-dims", default="4,8")
    ap.add_argument("--latent-lr", type=float, default=10.0,
                    help="latent learning rate as a multiple of the network's")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/nmc_neural_levers"))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--fresh", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    groups = set(args.only.split(","))
    cache = args.cache / f"e{args.epochs}_s{args.seed}"
    res = Results(args.out, args)
    t0 = time.perf_counter()
    bench = Bench(args)
    print(f"setup {time.perf_counter() - t0:.1f} s: {len(bench.data.positions)} vertices, "
          f"base {len(bench.rm.coded.data)} B, field {bench.params.field}", flush=True)
    e = args.epochs
    e_qat = e - round(args.qat_fraction * e)

    def new(**kw) -> Trainer:
        return make_trainer(bench.data, kw.pop("field", bench.params.field), bench.params.train,
                            seed=args.seed, normals=bench.normals, **kw)

    head = _cached(cache, "baseline_head", lambda: new().run(e_qat))
    base = _cached(cache, "baseline", lambda: head.clone().run(e))
    load = _load()
    b = bench.score_standard(base, 8)
    bpp = b["weights_bytes"] * 8 / sum(p.numel() for p in base.model.parameters())
    if "baseline" in groups:
        if not res.has("baseline"):
            rc = bench.rate_control(base, 8)
            res.add("baseline", "baseline", b, base.seconds, load,
                    {**_train_config(base), "weight_bits": 8, "rate_control": rc})
        for bits in (6, 5, 4):
            v = f"ptq-{bits}bit"
            if not res.has(v):
                res.add("2 weight bits", v, bench.score_standard(base, bits), base.seconds, load,
                        {**_train_config(base), "weight_bits": bits, "qat": False})
    if "qat" in groups:
        for bits in (8, 6, 5, 4):
            v = f"qat-{bits}bit"
            if res.has(v):
                continue
            tr = head.clone().run(e, qat_bits=bits)
            res.add("2 QAT", v, bench.score_standard(tr, bits), tr.seconds, _load(),
                    {**_train_config(tr), "weight_bits": bits, "qat": True,
                     "qat_epochs": [e_qat + 1, e]})
    if "loss" in groups:
        for spec in args.losses.split(","):
            lc = LossConfig(**{k: float(x) for k, x in
                               (t.split("=") for t in spec.split("+"))})
            v = "loss-" + "+".join(f"{k}{val:g}" for k, val in asdict(lc).items() if val)
            if res.has(v):
                continue
            tr = new(loss=lc).run(e)
            res.add("5 loss", v, bench.score_standard(tr, 8), tr.seconds, _load(),
                    {**_train_config(tr), "weight_bits": 8})
    if "latents" in groups:
        for c in (int(x) for x in args.latent_dims.split(",")):
            v = f"latents-c{c}"
            if res.has(v):
                continue
            cfg = latent_network(bench, b["weights_bytes"], bpp, c, latent_bits=7.0)
            spec = bench.latent_spec(args.latent_lr, 0.1)
            tr = new(field=cfg, latent=spec).run(e)
            s = bench.score_latent(tr, 8)
            if s["bytes"] > 1.1 * b["bytes"]:  # trim to the baseline's size by extra pruning
                lo, hi = 0.0, 1.0
                for _ in range(10):
                    mid = 0.5 * (lo + hi)
                    n = len(encode_latent_file(bench.remesher, bench.rm, tr.model,
                                               tr.final_latents(), 8, mid))
                    lo, hi = (mid, hi) if n <= b["bytes"] else (lo, mid)
                s = bench.score_latent(tr, 8, lo)
            res.add("4 latents", v, s, tr.seconds, _load(),
                    {**_train_config(tr), "weight_bits": 8, "latent_dim": c,
                     "latent_bits": 8, "latent_lr_multiple": args.latent_lr,
                     "latent_init_std": 0.1, "sizing_bits_per_param": bpp})
    print(f"\ntotal {time.perf_counter() - t0:.0f} s\n")
    print("| lever | variant | bytes | d_pm x1e4 | d_norm ° | train s | load |")
    print("|---|---|---|---|---|---|---|")
    for r in res.doc.runs:
        t = r.timings
        print(f"| {r.lever} | {r.variant} | {r.bytes} | {r.d_pm:.3f} | {r.d_norm:.2f} | "
              f"{_fmt(t.get('train_s', t.get('seconds')), '.0f')} | {_fmt(t.get('load'), '.1f')} |")


if __name__ == "__main__":
    main()
