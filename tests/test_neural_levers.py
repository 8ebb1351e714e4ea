"""benchmarks/bm_neural_levers.py: its trainers, loss terms, QAT forward and latent file.

The variants train through nmc.field.Trainer (staged and cloned runs equal fit bit for bit), the
QAT forward sees exactly the weights the decoder reconstructs, the tilt term is zero for an exact
prediction and grows when one vertex tilts its edges, latents interpolate like the subdivision
operator and survive the file.
"""

from __future__ import annotations

import importlib.util
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import icosphere

from nmc.codecs.neural import model_tensors as _model_tensors
from nmc.codecs.neural import quantize_model
from nmc.coding.quantize import decode_tensors, dequantize, encode_tensors, quantize_tensor
from nmc.field import PRESETS, FieldData, fit
from nmc.mesh.core import Mesh
from nmc.remesh import Remesher
from nmc.subdivide import edge_lengths, one_ring, subdivide

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bm():
    spec = importlib.util.spec_from_file_location(
        "bm_neural_levers", REPO / "benchmarks" / "bm_neural_levers.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bm_neural_levers"] = mod
    spec.loader.exec_module(mod)
    return mod


def _data(level: int = 1) -> FieldData:
    v, f = icosphere(2)
    sub = subdivide(v, f, level)
    p = sub.vertices
    d = 0.05 * np.c_[np.sin(7 * p[:, 0]), np.cos(5 * p[:, 1]), np.sin(3 * p[:, 2] + 1)]
    ip, ix = one_ring(sub.faces, len(p))
    return FieldData(p, d, ip, ix, edge_lengths(p, ip, ix))


SMOKE = PRESETS["smoke"]


@pytest.fixture(autouse=True)
def one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def test_trainer_is_bit_identical_to_fit(bm):
    data = _data()
    tcfg = replace(SMOKE.train, num_threads=1)
    ref = fit(data, SMOKE.field, tcfg, device="cpu", seed=3, progress=False)
    tr = bm.make_trainer(data, SMOKE.field, tcfg, seed=3)
    tr.run(5).clone()  # a clone must not disturb the original
    tr.run(tcfg.epochs)
    for (n, a), (_, b) in zip(ref.model.named_parameters(), tr.model.named_parameters()):
        assert torch.equal(a, b), n
    assert np.allclose(ref.loss_history, tr.history, rtol=1e-12)
    assert tuple(tr.prune_epochs) == ref.prune_epochs
    # a clone continued from the middle reaches the same end point
    tr2 = bm.make_trainer(data, SMOKE.field, tcfg, seed=3).run(5).clone().run(tcfg.epochs)
    assert all(torch.equal(a, b) for a, b in zip(tr.model.parameters(), tr2.model.parameters()))


@pytest.mark.parametrize("bits", [8, 5, 4])
def test_qat_forward_equals_decoded_model(bm, bits):
    data = _data()
    tcfg = replace(SMOKE.train, num_threads=1, epochs=4)
    tr = bm.make_trainer(data, SMOKE.field, tcfg, seed=0).run(3)
    tr.run(4, qat_bits=bits)  # QAT steps run and keep pruned weights at zero
    assert all(torch.all(p[~m] == 0) for p, m in zip(tr.pruner.params, tr.pruner.masks))
    # the weights the decoder rebuilds from the coded sections
    dec = type(tr.model)(tr.model.cfg, tr.model.normalization)
    tensors = decode_tensors(*encode_tensors(quantize_model(tr.model, bits)))
    with torch.no_grad():
        for (_, p), t in zip(_model_tensors(dec), tensors, strict=True):
            p.copy_(torch.from_numpy(dequantize(t)))
    rows = torch.arange(50)
    tr.model.eval()
    out = tr.forward(rows, qat_bits=bits)
    with torch.no_grad():
        ref = dec(tr.gamma, tr.graph, rows)
    assert torch.equal(out.detach(), ref)
    # straight-through: every tensor receives the gradient of the float model at w_hat
    out.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all()
               for p in tr.model.parameters())
    plain = tr.forward(rows)
    assert not torch.equal(plain.detach(), ref)  # quantization does change the output


def test_plane_and_tilt_terms(bm):
    data = _data()
    normals = data.positions / np.linalg.norm(data.positions, axis=1, keepdims=True)
    tcfg = replace(SMOKE.train, num_threads=1)
    tr = bm.make_trainer(data, SMOKE.field, tcfg, seed=0,
                         loss=bm.LossConfig(plane=1.0, tilt=1.0), normals=normals)
    tilt = tr.callbacks[0]
    rows = torch.arange(data.n)
    target = tr.target.index_select(0, rows)
    tilt.cache.zero_()
    assert float(tr.loss(target.clone(), rows)) == 0.0
    # a uniform offset along the normals: plane term > 0, tilt only O(edge) (sphere curvature)
    off = 0.3 * torch.from_numpy(normals.astype(np.float32))
    tilt.cache.copy_(off)
    loss_plane = float(tr.loss(target + off, rows))
    mse = float(torch.mean(off ** 2))
    assert loss_plane == pytest.approx(mse + 0.09, rel=0.05)
    # one vertex pushed along its normal tilts its edges: the tilt term grows
    tilt.cache.zero_()
    bump = torch.zeros_like(target)
    bump[0] = tr.normals[0]
    with_tilt = float(tr.loss(target + bump, rows))
    no_tilt = float(torch.mean(bump ** 2) + torch.mean((bump * tr.normals).sum(1) ** 2))
    assert with_tilt > no_tilt * 1.5
    assert torch.equal(tilt.cache[0], bump[0])  # the cache holds the latest errors


def test_latent_interpolation_matches_operator_and_codes_per_channel(bm):
    v, f = icosphere(1)
    sub = subdivide(v, f, 3)
    lat = torch.randn(len(v), 6, dtype=torch.float64)
    z = bm.interpolate_latents(lat, f, sub.coarse_face, sub.barycentric)
    assert torch.allclose(z, torch.from_numpy(sub.operator @ lat.numpy()), atol=1e-12)
    lat32 = lat.numpy().astype(np.float32) * np.array([1, 10, 0.1, 3, 1, 1], np.float32)
    back = bm.decode_latents(*bm.code_latents(lat32))
    for c in range(lat32.shape[1]):
        assert np.array_equal(back[:, c], dequantize(quantize_tensor(lat32[:, c], 8)))


def test_latent_file_decodes_from_bytes(bm):
    vv, ff = icosphere(3)
    r = 1.0 + 0.08 * np.sin(5 * vv[:, 0]) * np.cos(4 * vv[:, 1])
    mesh = Mesh(vv * r[:, None] * 3.0 + 1.0, ff)
    rem = Remesher(mesh)
    rm = rem.remesh(80, 2)
    sub = rm.subdivision
    ip, ix = one_ring(sub.faces, len(sub.vertices))
    data = FieldData(rm.positions, rm.displacements, ip, ix, edge_lengths(rm.positions, ip, ix))
    cfg = bm.LatentFieldConfig(hidden_layers=3, width=16, ring_layers=2, frequencies=4,
                               latent_dim=4)
    spec = {"base_faces": rm.coded.faces, "coarse_face": sub.coarse_face,
            "barycentric": sub.barycentric, "n_coarse": len(rm.coded.vertices), "lr": 10.0,
            "init_std": 0.1}
    tr = bm.make_trainer(data, cfg, replace(SMOKE.train, num_threads=1, epochs=4), seed=0,
                         latent=spec).run(4)
    lat = tr.final_latents()
    blob = bm.encode_latent_file(rem, rm, tr.model, lat, 8)
    out = bm.decode_latent_file(blob)
    # encoder side: dequantized weights and latents, float forward over all vertices
    q = decode_tensors(*encode_tensors(quantize_model(tr.model, 8)))
    with torch.no_grad():
        for (_, p), t in zip(_model_tensors(tr.model), q):
            p.copy_(torch.from_numpy(dequantize(t)))
        zq = bm.interpolate_latents(torch.from_numpy(bm.decode_latents(*bm.code_latents(lat))),
                                    rm.coded.faces, sub.coarse_face, sub.barycentric)
        pred = tr.model(torch.cat([tr.gamma, zq], 1), tr.graph).double().numpy()
    pts = rem.frame.invert(rm.positions + pred * float(tr.model.out_scale))
    assert out.n_faces == len(sub.faces)
    assert np.allclose(out.vertices, pts, rtol=0, atol=1e-5 * np.ptp(pts))
    # the latents are in the file: a file without them is smaller by their coded size
    plain = len(bm.code_latents(lat)[0]) + len(bm.code_latents(lat)[1])
    assert len(blob) > plain > 0


def test_results_are_written_in_the_schema_and_resume(bm, tmp_path):
    from types import SimpleNamespace

    from results_schema import ResultsFile

    args = SimpleNamespace(epochs=3, samples=100, fresh=False)
    path = tmp_path / "neural_levers.json"
    res = bm.Results(path, args)
    scored = {"bytes": 1234, "d_pm_x1e4": 5.0, "d_norm_deg": 9.0, "hausdorff_x1e4": 50.0,
              "eval_seconds": 0.5, "weights_bytes": 800}
    res.add("baseline", "baseline", scored, 12.0, 1.5, {"weight_bits": 8})
    res.add("2 QAT", "qat-4bit", {**scored, "d_pm_x1e4": 6.0}, 3.0, 1.0, {"weight_bits": 4})
    res.add("2 QAT", "qat-4bit", {**scored, "d_pm_x1e4": 5.5}, 3.0, 1.0, {"weight_bits": 4})
    doc = ResultsFile.load(path)
    assert doc.benchmark == "neural_levers" and doc.meta["epochs"] == 3
    assert [(r.variant, r.d_pm) for r in doc.runs] == [("baseline", 5.0), ("qat-4bit", 5.5)]
    r = doc.runs[0]
    assert (r.bytes, r.budget, r.codec) == (1234, bm.BUDGET, "nmc-neural")
    assert r.timings == {"train_s": 12.0, "eval_s": 0.5, "load": 1.5}
    assert r.config == {"weight_bits": 8, "weights_bytes": 800}
    assert bm.Results(path, args).has("qat-4bit")  # a rerun skips what is there
    assert not bm.Results(path, SimpleNamespace(epochs=4, samples=100, fresh=False)).has(
        "baseline")  # another schedule starts afresh
