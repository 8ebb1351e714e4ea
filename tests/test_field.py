"""Tests of nmc.field: model shapes, one-ring locality, batching, pruning, training, presets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from conftest import icosphere

from nmc.errors import ConfigError, GeometryError, InvalidCoordinatesError
from nmc.field import (
    PRESETS,
    DisplacementField,
    FieldConfig,
    FieldData,
    Normalization,
    Pruner,
    TrainCallback,
    TrainConfig,
    Trainer,
    density,
    fit,
    get_preset,
    positional_encoding,
    predict,
)
from nmc.field.prune import global_l1_masks
from nmc.subdivide import edge_lengths, one_ring, subdivide

SMALL = FieldConfig(hidden_layers=5, width=16, ring_layers=3, frequencies=4)


def make_data(ico: int = 2, levels: int = 1) -> FieldData:
    """Subdivided icosphere (scaled off the unit box) with a smooth radial displacement."""
    v, f = icosphere(ico)
    sd = subdivide(v * 3.0 + 1.0, f, levels)
    p = sd.vertices
    ip, ix = one_ring(sd.faces, len(p))
    n = (p - 1.0) / 3.0
    disp = 0.2 * np.sin(2.0 * p[:, :1]) * np.cos(3.0 * p[:, 1:2]) * n
    return FieldData(p, disp, ip, ix, edge_lengths(p, ip, ix))


@pytest.fixture(scope="module")
def data() -> FieldData:
    return make_data()


def model_for(d: FieldData, cfg: FieldConfig = SMALL, seed: int = 0) -> DisplacementField:
    torch.manual_seed(seed)
    return DisplacementField(cfg, Normalization.from_data(d.positions, d.edge_lengths,
                                                          d.displacements)).eval()


def two_away(d: FieldData, i: int) -> tuple[int, int]:
    """A neighbour j of i and a vertex k two edges from i (neither i nor a neighbour of i)."""
    nb = set(d.indices[d.indptr[i]:d.indptr[i + 1]].tolist())
    j = min(nb)
    for k in d.indices[d.indptr[j]:d.indptr[j + 1]]:
        if k != i and k not in nb:
            return j, int(k)
    raise AssertionError("no vertex two edges away")


# --- model ----------------------------------------------------------------------------------


def test_positional_encoding_eq1():
    p = np.array([[0.25, -0.5, 0.1]])
    g = positional_encoding(p, 3)
    assert g.shape == (1, 18) and g.dtype == np.float32
    for q in range(3):
        np.testing.assert_allclose(g[0, 6 * q:6 * q + 3], np.sin(np.pi * p[0] * 2**q), atol=1e-7)
        np.testing.assert_allclose(g[0, 6 * q + 3:6 * q + 6], np.cos(np.pi * p[0] * 2**q),
                                   atol=1e-7)


def test_shapes_and_normalization(data):
    m = model_for(data)
    gamma = m.encode(data.positions)
    assert gamma.shape == (data.n, 6 * SMALL.frequencies) and gamma.dtype == torch.float32
    unit = (data.positions - m.normalization.center) * m.normalization.scale
    assert np.abs(unit).max() == pytest.approx(0.5)
    g = m.graph(data.indptr, data.indices, data.edge_lengths)
    assert m(gamma, g).shape == (data.n, 3)
    rows = torch.arange(0, data.n, 7)
    assert m(gamma, g, rows).shape == (len(rows), 3)
    out = predict(m, data.positions, data.indptr, data.indices, data.edge_lengths)
    assert out.shape == (data.n, 3) and out.dtype == np.float64
    # edge weights average 1 with the default weighting
    assert np.mean(data.edge_lengths * m.normalization.edge_scale) == pytest.approx(1.0)
    # the normalization travels in the state dict
    m2 = DisplacementField(SMALL, Normalization(np.zeros(3), 1.0, 1.0, 1.0))
    m2.load_state_dict(m.state_dict())
    np.testing.assert_array_equal(
        predict(m2, data.positions, data.indptr, data.indices, data.edge_lengths), out)


def test_parameter_count_paper_85kb(data):
    m = model_for(data, PRESETS["paper-85KB"].field)
    n = sum(p.numel() for p in m.parameters())
    # 20 main layers of width 56 on a 60-d encoding, 4 auxiliary layers, LayerNorms, 3-d head
    main = 60 * 56 + 56 + 19 * (56 * 56 + 56) + 20 * 2 * 56 + 56 * 3 + 3
    aux = 60 * 56 + 56 + 3 * (56 * 56 + 56) + 3 * 2 * 56
    assert n == main + aux


def test_ring_uses_only_one_ring(data):
    m = model_for(data)
    i = 5
    j, k = two_away(data, i)
    base = predict(m, data.positions, data.indptr, data.indices, data.edge_lengths)

    def moved(v: int) -> np.ndarray:
        p = data.positions.copy()
        p[v] += np.array([0.03, -0.02, 0.04])
        return predict(m, p, data.indptr, data.indices, edge_lengths(p, data.indptr,
                                                                      data.indices))

    far = moved(k)
    assert np.abs(far[k] - base[k]).max() > 1e-6  # the perturbation is felt where it is
    np.testing.assert_array_equal(far[i], base[i])  # bit-identical two edges away
    near = moved(j)
    assert np.abs(near[i] - base[i]).max() > 1e-6


def test_no_ring_is_pointwise(data):
    m = model_for(data, replace(SMALL, ring_layers=0))
    i = 5
    j, _ = two_away(data, i)
    p = data.positions.copy()
    p[j] += 0.05
    a = predict(m, data.positions, data.indptr, data.indices, data.edge_lengths)
    b = predict(m, p, data.indptr, data.indices, edge_lengths(p, data.indptr, data.indices))
    np.testing.assert_array_equal(a[i], b[i])
    assert np.abs(a[j] - b[j]).max() > 1e-6


@pytest.mark.parametrize("act", ["silu", "relu", "gelu"])
def test_batch_forward_equals_full_graph(data, act):
    m = model_for(data, replace(SMALL, activation=act))
    gamma = m.encode(data.positions)
    g = m.graph(data.indptr, data.indices, data.edge_lengths)
    full = m(gamma, g)
    rows = torch.from_numpy(np.random.default_rng(1).choice(data.n, 100, replace=False))
    batch = m(gamma, g, rows)
    torch.testing.assert_close(batch, full[rows], rtol=1e-5, atol=1e-6)
    # and the gradients agree too
    m.zero_grad()
    m(gamma, g, rows).square().sum().backward()
    gb = m.aux[0].weight.grad.clone()
    m.zero_grad()
    m(gamma, g)[rows].square().sum().backward()
    torch.testing.assert_close(gb, m.aux[0].weight.grad, rtol=1e-4, atol=1e-5)


def test_aux_branch_runs_once_per_vertex(data):
    """Each ring layer's auxiliary Linear sees every distinct neighbour of the batch exactly once,
    not once per (vertex, neighbour) slot."""
    m = model_for(data)
    gamma = m.encode(data.positions)
    g = m.graph(data.indptr, data.indices, data.edge_lengths)
    ids = np.random.default_rng(2).choice(data.n, 200, replace=False)
    slots = np.concatenate([data.indices[data.indptr[i]:data.indptr[i + 1]] for i in ids])
    distinct = np.unique(slots)
    assert len(distinct) < len(slots)  # neighbours are shared, so the distinction is testable
    seen: list[int] = []
    hooks = [a.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[0]))
             for a in m.aux]
    try:
        m(gamma, g, torch.from_numpy(ids))
    finally:
        for h in hooks:
            h.remove()
    assert seen == [len(distinct)] * SMALL.ring_layers
    mat, union = g.batch(torch.from_numpy(ids))
    np.testing.assert_array_equal(union.numpy(), distinct)
    assert mat._nnz() == len(slots)


def test_bad_inputs(data):
    with pytest.raises(ConfigError):
        FieldConfig(ring_layers=30, hidden_layers=20)
    with pytest.raises(ConfigError):
        FieldConfig(activation="tanh")
    with pytest.raises(ConfigError):
        TrainConfig(prune_density=0.0)
    with pytest.raises(GeometryError):
        FieldData(data.positions, data.displacements[:-1], data.indptr, data.indices,
                  data.edge_lengths)
    with pytest.raises(GeometryError):
        FieldData(data.positions, data.displacements, data.indptr, data.indices + data.n,
                  data.edge_lengths)
    with pytest.raises(GeometryError):
        FieldData(data.positions, data.displacements, data.indptr, data.indices,
                  data.edge_lengths[:-1])
    bad = data.positions.copy()
    bad[0, 0] = np.nan
    with pytest.raises(InvalidCoordinatesError):
        FieldData(bad, data.displacements, data.indptr, data.indices, data.edge_lengths)
    with pytest.raises(ConfigError):
        fit(object(), SMALL, TrainConfig(epochs=1), progress=False)
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError):
            fit(data, SMALL, TrainConfig(epochs=1), device="cuda", progress=False)
    with pytest.raises(ConfigError):
        get_preset("paper-999KB")


# --- pruning --------------------------------------------------------------------------------


def test_global_l1_masks_keeps_largest():
    w = [torch.tensor([[0.1, -3.0], [2.0, 0.0]]), torch.tensor([[-0.5, 4.0, 0.2]])]
    m = global_l1_masks(w, None, 3)
    assert m[0].tolist() == [[False, True], [True, False]]
    assert m[1].tolist() == [[False, True, False]]
    # already-pruned weights stay pruned even if they are large
    m2 = global_l1_masks(w, [torch.tensor([[True, False], [True, True]]),
                             torch.ones(1, 3, dtype=torch.bool)], 3)
    assert not m2[0][0, 1] and int(sum(x.sum() for x in m2)) == 3


def test_masks_hold_under_adamw(data):
    m = model_for(data)
    pruner = Pruner(m, 0.5 ** 0.2)
    for _ in range(5):
        pruner.step()
    assert pruner.density() == pytest.approx(0.5, abs=0.01)
    zeros = [p == 0 for p in pruner.params]
    gamma = m.encode(data.positions)
    g = m.graph(data.indptr, data.indices, data.edge_lengths)
    opt = torch.optim.AdamW(m.parameters(), lr=1e-2)
    for _ in range(5):
        opt.zero_grad()
        m(gamma, g).square().mean().backward()
        opt.step()
        pruner.apply()
    for p, z in zip(pruner.params, zeros, strict=True):
        assert torch.all(p[z] == 0)
    # without the mask AdamW revives pruned weights
    opt.zero_grad()
    m(gamma, g).square().mean().backward()
    opt.step()
    assert density(m) > pruner.density() + 0.05


def test_layer_scope_prunes_every_matrix_alike(data):
    m = model_for(data)
    with torch.no_grad():  # one matrix with tiny weights: a global percentile would empty it
        m.head.weight.mul_(1e-3)
    for scope in ("global", "layer"):
        pruner = Pruner(m, 0.5 ** 0.2, scope)
        for _ in range(5):
            pruner.step()
        per = [float(x.float().mean()) for x in pruner.masks]
        assert pruner.density() == pytest.approx(0.5, abs=0.01)
        if scope == "layer":
            assert all(abs(d - 0.5) < 0.02 for d in per), per
        else:
            assert max(per) - min(per) > 0.05, per
    with pytest.raises(ValueError, match="scope"):
        Pruner(m, 0.5, "row")


def test_prune_schedule_scales():
    assert TrainConfig().scaled_prune_epochs() == (200, 400, 600, 800, 1000)
    assert TrainConfig(epochs=700).scaled_prune_epochs() == (40, 80, 120, 160, 200)
    assert TrainConfig(prune_density=1.0).scaled_prune_epochs() == ()
    assert TrainConfig().prune_keep == pytest.approx(0.8706, abs=1e-4)


# --- training -------------------------------------------------------------------------------

TINY_TRAIN = TrainConfig(epochs=12, batch_size=128, lr=3e-3, prune_epochs=(2, 4, 6, 8, 10),
                         schedule_epochs=12, num_threads=1)


def test_fit_prunes_to_half_and_zeros_stay_zero(data):
    r = fit(data, SMALL, TINY_TRAIN, device="cpu", progress=False)
    assert r.prune_epochs == (2, 4, 6, 8, 10)
    assert r.density == pytest.approx(0.5, abs=0.01)
    # epochs 11 and 12 trained after the last pruning step: the zeros are still exactly zero
    assert density(r.model) == pytest.approx(r.density, abs=1e-9)
    assert r.steps == 12 * int(np.ceil(data.n / 128))
    assert r.loss_history.shape == (12,) and np.isfinite(r.loss_history).all()
    assert r.steps_per_second > 0 and r.seconds_per_epoch > 0


def test_fit_is_reproducible(data):
    cfg = replace(TINY_TRAIN, epochs=4, prune_epochs=(2,), schedule_epochs=4)
    a = fit(data, SMALL, cfg, device="cpu", seed=3, progress=False)
    b = fit(data, SMALL, cfg, device="cpu", seed=3, progress=False)
    c = fit(data, SMALL, cfg, device="cpu", seed=4, progress=False)
    np.testing.assert_array_equal(a.loss_history, b.loss_history)
    for (ka, va), (_, vb) in zip(a.model.state_dict().items(), b.model.state_dict().items(),
                                 strict=True):
        assert torch.equal(va, vb), ka
    assert not np.array_equal(a.loss_history, c.loss_history)


def test_fit_max_steps(data):
    cfg = replace(TINY_TRAIN, epochs=10, prune_density=1.0)
    steps_per_epoch = int(np.ceil(data.n / cfg.batch_size))
    r = fit(data, SMALL, cfg, device="cpu", progress=False, max_steps=steps_per_epoch + 2)
    assert r.steps == steps_per_epoch + 2
    assert r.loss_history.shape == (2,) and np.isfinite(r.loss_history).all()
    with pytest.raises(ConfigError):
        fit(data, SMALL, cfg, device="cpu", progress=False, max_steps=0)


class _Recorder(TrainCallback):
    """Counts the hooks and optionally adds ``weight * mean(err)^2`` to the loss."""

    def __init__(self, weight: float | None = None) -> None:
        self.weight, self.steps, self.epochs, self.prunes, self.setups = weight, 0, [], [], 0

    def setup(self, trainer):
        self.setups += 1

    def loss_terms(self, trainer, err, rows):
        return None if self.weight is None else self.weight * err.mean() ** 2

    def on_step_end(self, trainer, rows, loss):
        self.steps += 1

    def on_epoch_end(self, trainer, epoch, loss):
        self.epochs.append((epoch, loss))

    def on_prune(self, trainer, epoch):
        self.prunes.append((epoch, trainer.pruner.density()))


def test_trainer_hooks_fire_in_the_loop_and_staged_runs_equal_fit(data):
    cfg = replace(TINY_TRAIN, epochs=6, prune_epochs=(2, 4, 4), schedule_epochs=6)
    ref = fit(data, SMALL, cfg, device="cpu", seed=1, progress=False)
    rec = _Recorder()
    tr = Trainer(data, SMALL, cfg, device="cpu", seed=1, callbacks=[rec])
    tr.run(2)
    tr.clone().run()  # a clone trains on its own
    tr.run(4).run()
    res = tr.result()
    for (n, a), (_, b) in zip(ref.model.state_dict().items(), res.model.state_dict().items()):
        assert torch.equal(a, b), n  # a no-op callback and three stages change nothing
    assert rec.setups == 1 and rec.steps == ref.steps
    assert [e for e, _ in rec.epochs] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_array_equal([x for _, x in rec.epochs], ref.loss_history)
    # one pruning step after epoch 2 and two after epoch 4, each hook seeing its new density
    assert [e for e, _ in rec.prunes] == [2, 4, 4] and res.prune_epochs == ref.prune_epochs
    keep = cfg.prune_keep
    assert [d for _, d in rec.prunes] == pytest.approx([keep, keep ** 2, keep ** 3], abs=0.01)
    # an extra loss term goes into the gradient: other weights
    extra = fit(data, SMALL, cfg, device="cpu", seed=1, progress=False,
                callbacks=[_Recorder(weight=100.0)])
    assert not torch.equal(extra.model.head.weight, ref.model.head.weight)
    with pytest.raises(ConfigError, match="to_epoch"):
        tr.run(3)  # behind the epochs already trained
    with pytest.raises(ConfigError, match="to_epoch"):
        Trainer(data, SMALL, cfg, device="cpu").run(7)


@pytest.mark.parametrize("batching", ["random", "patches"])
def test_loss_goes_down(data, batching):
    cfg = TrainConfig(epochs=60, batch_size=128, lr=3e-3, prune_density=1.0,
                      batching=batching, num_threads=1)
    r = fit(data, SMALL, cfg, device="cpu", progress=False)
    assert r.loss_history[-1] < 0.3 * r.loss_history[0]
    pred = predict(r.model, data.positions, data.indptr, data.indices, data.edge_lengths)
    err = np.mean((pred - data.displacements) ** 2)
    assert err < 0.3 * np.mean(data.displacements ** 2)


# --- presets --------------------------------------------------------------------------------


def _paper_parameter_count(l: int, k: int, g: int = 4, q: int = 10) -> int:
    """Parameters of the §3.4 network: l hidden layers of width k on a 6 Q encoding (Linear +
    LayerNorm each), g auxiliary Linears with a LayerNorm between consecutive ones, a 3-d head."""
    d = 6 * q
    main = (d * k + k) + (l - 1) * (k * k + k) + l * 2 * k + (k * 3 + 3)
    aux = (d * k + k) + (g - 1) * (k * k + k) + (g - 1) * 2 * k
    return main + aux


@pytest.mark.parametrize("name,v,s,l,k", [  # the paper's hyper-parameter table (§4)
    ("paper-85KB", 2000, 2, 20, 56),
    ("paper-130KB", 2500, 2, 24, 70),
    ("paper-187KB", 3000, 3, 28, 82),
    ("paper-260KB", 3500, 3, 32, 96),
])
def test_paper_presets_build_the_papers_network(data, name, v, s, l, k):
    p = PRESETS[name]
    assert (p.coarse_vertices, p.subdivisions) == (v, s)
    m = model_for(data, p.field)
    assert sum(x.numel() for x in m.parameters()) == _paper_parameter_count(l, k)
    # g = 4 ring layers, each with its auxiliary Linear
    assert len(m.aux) == 4 and len(m.main) == l
    # the paper's schedule: 5 pruning steps of keep^5 = 0.5 after epochs 200..1000 of 3500
    pruner = Pruner(m, p.train.prune_keep, p.train.prune_scope)
    for _ in p.train.scaled_prune_epochs():
        pruner.step()
    assert pruner.density() == pytest.approx(0.5, abs=1e-4)
    assert p.train.scaled_prune_epochs()[-1] / p.train.epochs == pytest.approx(1000 / 3500)


def test_get_preset_overrides_drive_training(data):
    """A shortened smoke preset trains the shortened schedule: steps, pruning epochs, density."""
    p = get_preset("smoke", epochs=6, num_threads=1)
    r = fit(data, p.field, p.train, device="cpu", progress=False)
    assert r.steps == 6 * int(np.ceil(data.n / p.train.batch_size))
    # (2, 4, 6, 8, 10) of 12 epochs scaled to 6: after epochs 1, 2, 3, 4, 5
    assert r.prune_epochs == (1, 2, 3, 4, 5)
    assert density(r.model) == pytest.approx(0.5, abs=0.01)
    assert r.loss_history.shape == (6,) and r.loss_history[-1] < r.loss_history[0]
    # the preset table itself is untouched by the override
    assert PRESETS["smoke"].train.epochs == 12


def test_plane_term_cuts_the_error_along_the_normal(data):
    n = (data.positions - 1.0) / 3.0
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    # a large tangential part that competes for the network's capacity
    t = np.cross(n, [0.0, 0.0, 1.0])
    tang = 0.5 * np.sin(7.0 * data.positions[:, 2:3]) * t
    with_n = replace(data, displacements=data.displacements + tang, normals=n)
    cfg = replace(TINY_TRAIN, epochs=8, prune_density=1.0)

    def normal_error(plane: float) -> float:
        r = fit(with_n, SMALL, replace(cfg, plane_weight=plane), device="cpu", progress=False)
        err = predict(r.model, data.positions, data.indptr, data.indices,
                      data.edge_lengths) - with_n.displacements
        return float(np.mean(np.sum(err * n, axis=1) ** 2))

    e10, e0 = normal_error(10.0), normal_error(0.0)
    assert e10 < 0.8 * e0, (e10, e0)
    with pytest.raises(ConfigError, match="normals"):
        fit(data, SMALL, replace(cfg, plane_weight=1.0), device="cpu", progress=False)
    with pytest.raises(GeometryError, match="normals"):
        replace(data, normals=n[:-1])
    with pytest.raises(ConfigError, match="plane_weight"):
        TrainConfig(plane_weight=-1.0)


def test_target_normals_are_the_face_normals_of_the_nearest_point():
    from nmc.field import target_normals

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3]])  # z = 0 facing -z, y = 0 facing -y
    t = np.array([[0.2, 0.2, 0.01], [0.2, 0.01, 0.2]])
    np.testing.assert_allclose(target_normals(t, v, f), [[0, 0, -1], [0, -1, 0]], atol=1e-12)


@pytest.mark.slow
def test_qat_beats_post_training_quantization_at_3_bits(data):
    from nmc.codecs.neural import quantize_model
    from nmc.coding.quantize import dequantize

    cfg = replace(TINY_TRAIN, epochs=80, prune_density=1.0)

    qbits = 3  # coarse enough that quantization, not fitting, dominates the error

    def quantized_mse(qat: int | None) -> float:
        r = fit(data, SMALL, replace(cfg, qat_bits=qat), device="cpu", progress=False)
        m = r.model
        with torch.no_grad():
            for (_, p), qt in zip(m.named_parameters(), quantize_model(m, qbits), strict=True):
                p.copy_(torch.from_numpy(dequantize(qt)))
        err = predict(m, data.positions, data.indptr, data.indices,
                      data.edge_lengths) - data.displacements
        return float(np.mean(err ** 2))

    q, p = quantized_mse(qbits), quantized_mse(None)
    assert q < 0.5 * p, (q, p)
    with pytest.raises(ConfigError, match="qat_bits"):
        TrainConfig(qat_bits=1)
