"""The codecs end to end: compress -> .nmc -> decompress, info, levels, determinism, rate control.

Reconstructions are checked against what the encoder was asked to reach (the targets it coded,
the original's surface through the metric) after decoding the bytes alone in a fresh process
(:func:`decode_fresh`), never against the encoder's own decode.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, icosphere

from nmc.bitstream import BaseMeshCoding, read_header
from nmc.codecs.neural import NeuralParams, encode_neural
from nmc.codecs.wavelet import WaveletParams
from nmc.codecs.wavelet import encode_wavelet as _encode_wavelet
from nmc.decode import decompress, info
from nmc.errors import BudgetError, ConfigError, CorruptFileError, NMCError
from nmc.field import PRESETS
from nmc.mesh.core import Mesh
from nmc.metrics import evaluate
from nmc.rate import CompressConfig, compress
from nmc.remesh import Remesher
from nmc.wavelet import WaveletConfig

_CHILD = """
import json, sys
import numpy as np
from nmc.decode import decompress
out = {}
for name in sys.argv[2:]:
    m = decompress(open(f"{sys.argv[1]}/{name}.nmc", "rb").read())
    np.save(f"{sys.argv[1]}/{name}.v.npy", m.vertices)
    np.save(f"{sys.argv[1]}/{name}.f.npy", m.faces)
    out[name] = sorted(k for k in sys.modules if k == "torch" or k.startswith("torch."))
print(json.dumps(out))
"""


def decode_fresh(tmp_path: Path, files: dict[str, bytes]) -> tuple[dict[str, Mesh], dict]:
    """Decode each file from its bytes alone in a new interpreter, in the given order.

    Returns the meshes and, per file, the torch modules loaded once it was decoded.
    """
    for name, data in files.items():
        (tmp_path / f"{name}.nmc").write_bytes(data)
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path), *files], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    mods = json.loads(proc.stdout.strip().splitlines()[-1])
    meshes = {n: Mesh(np.load(tmp_path / f"{n}.v.npy"), np.load(tmp_path / f"{n}.f.npy"))
              for n in files}
    return meshes, mods


def to_unit(remesher, m: Mesh) -> np.ndarray:
    return remesher.frame.apply(m.vertices)


def bumpy_sphere(level: int = 3, scale: float = 7.0) -> Mesh:
    """An icosphere with radial relief, moved off the origin and scaled (tests the frame)."""
    v, f = icosphere(level)
    r = 1.0 + 0.08 * np.sin(5 * v[:, 0]) * np.cos(4 * v[:, 1]) + 0.04 * np.sin(9 * v[:, 2])
    return Mesh(v * r[:, None] * scale + [10.0, -3.0, 2.0], f)


@pytest.fixture(scope="module")
def mesh() -> Mesh:
    return bumpy_sphere()


@pytest.fixture(scope="module")
def remesher(mesh) -> Remesher:
    return Remesher(mesh)


@pytest.fixture(scope="module")
def neural_file(remesher):
    p = PRESETS["smoke"]
    return encode_neural(remesher, NeuralParams(80, 2, field=p.field, train=p.train),
                         progress=False)


def _wavelet_bound(remesher, out: Mesh, scheme: str, step: float, s: int = 2) -> None:
    """Each decoded vertex lies within two finest quantization steps of its coded target."""
    rm = remesher.remesh(80, s, "draco", 11, "normal", scheme)
    assert out.n_vertices == len(rm.targets) and out.n_faces == len(rm.subdivision.faces)
    err = np.linalg.norm(to_unit(remesher, out) - rm.targets, axis=1)
    base = np.linalg.norm(rm.displacements, axis=1)
    assert err.max() <= 2 * step * WaveletConfig().level_factor ** s < 0.1 * base.max()


def test_wavelet_round_trip_in_input_frame(mesh, remesher, tmp_path):
    enc = _encode_wavelet(remesher, WaveletParams(80, 2, wavelet=WaveletConfig(step=2e-4)))
    out = decode_fresh(tmp_path, {"w": enc.data})[0]["w"]
    _wavelet_bound(remesher, out, "loop", 2e-4)
    m = evaluate(mesh, out, samples=20_000)
    # Much closer than the coarse base mesh alone, and in the input's units and position.
    base = Mesh(remesher.frame.invert(remesher.remesh(80, 2).coded.vertices),
                remesher.remesh(80, 2).coded.faces)
    assert m.d_pm < 0.5 * evaluate(mesh, base, samples=20_000).d_pm
    def box(m):
        return np.r_[m.vertices.min(axis=0), m.vertices.max(axis=0)]

    assert np.allclose(box(out), box(mesh), atol=0.02 * np.ptp(mesh.vertices, axis=0).max())


def test_finer_step_means_more_bytes_less_error(mesh, remesher):
    sizes, errors = [], []
    for step in (4e-3, 1e-3, 2.5e-4):
        e = _encode_wavelet(remesher, WaveletParams(80, 2, wavelet=WaveletConfig(step=step)))
        sizes.append(e.n_bytes)
        errors.append(evaluate(mesh, e.mesh, samples=20_000).d_pm)
    assert sizes[0] < sizes[1] < sizes[2]
    assert errors[0] > errors[2]


def _subdivided_base_d_pm(mesh, remesher) -> float:
    sub = remesher.remesh(80, 2).subdivision
    return evaluate(mesh, Mesh(remesher.frame.invert(sub.vertices), sub.faces),
                    samples=10_000).d_pm


def test_neural_round_trip_and_bit_identical_decodes(mesh, remesher, neural_file, tmp_path):
    a = decompress(neural_file.data)
    b = decode_fresh(tmp_path, {"n": neural_file.data})[0]["n"]  # another process, bytes alone
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert np.array_equal(a.faces, b.faces)
    assert a.n_faces == len(remesher.remesh(80, 2).subdivision.faces)
    # the field moves the subdivided base mesh towards the original
    assert evaluate(mesh, b, samples=10_000).d_pm < 0.98 * _subdivided_base_d_pm(mesh, remesher)


def test_neural_pruned_weights_stay_zero(neural_file):
    from nmc.bitstream import SectionId, read_container
    from nmc.coding.quantize import decode_tensors, dequantize

    c = read_container(neural_file.data)
    ts = decode_tensors(c.section(SectionId.QUANT_PARAMS), c.section(SectionId.WEIGHTS))
    weights = [dequantize(t) for t in ts if len(t.shape) == 2]
    zeros = sum(int((w == 0).sum()) for w in weights) / sum(w.size for w in weights)
    assert zeros == pytest.approx(1 - neural_file.params["density"], abs=0.02)
    assert neural_file.params["density"] == pytest.approx(0.5, abs=0.02)


def test_levels_are_a_prefix_of_the_finest_mesh(neural_file, remesher):
    full = decompress(neural_file.data)
    for level in (0, 1):
        m = decompress(neural_file.data, level=level)
        n = remesher.remesh(80, 2).subdivision.level_sizes[level]
        assert m.n_vertices == n
        assert np.allclose(m.vertices, full.vertices[:n], atol=1e-9)
        assert m.faces.max() < n
    with pytest.raises(ConfigError, match="level"):
        decompress(neural_file.data, level=3)


def test_dynamic_activation_quantization_changes_little(mesh, neural_file):
    exact = decompress(neural_file.data)
    q8 = decompress(neural_file.data, activation_bits=8)
    assert not np.array_equal(exact.vertices, q8.vertices)
    e0 = evaluate(mesh, exact, samples=10_000).d_pm
    e8 = evaluate(mesh, q8, samples=10_000).d_pm
    assert e8 < 1.5 * e0


def test_info_sections_add_up(neural_file):
    d = info(neural_file.data)
    assert d["codec"] == "neural"
    assert sum(d["parts"].values()) == d["file_bytes"] == len(neural_file.data)
    assert d["base_mesh_bytes"] + d["displacement_bytes"] < d["file_bytes"]
    assert d["network"]["hidden_layers"] == PRESETS["smoke"].field.hidden_layers
    json.dumps(d)


def test_rate_control_hits_the_budget(mesh):
    budget = 1500
    enc = compress(mesh, CompressConfig(codec="wavelet", size=budget, search_samples=10_000,
                                        progress=False))
    assert 0.95 * budget <= enc.n_bytes <= budget
    assert enc.codec == "wavelet"
    assert len(enc.candidates) >= 2


def test_wavelet_candidates_add_one_deeper_level_within_the_cap():
    from nmc.rate import MAX_REMESH_RATIO, _wavelet_candidates

    c = _wavelet_candidates(50_000, 32_000)
    assert (2000, 3) in c and (3200, 2) in c and (3200, 3) in c and (5600, 3) in c
    assert (2000, 4) not in c  # 512k vertices: over 8x the input
    assert {v for v, _ in c} == {2000, 3200, 4400, 5600, 6800}  # 25 % .. 85 % of 32 KB
    for n, b in ((50_000, 8000), (134_000, 85_000), (435_000, 130_000), (2000, 4000)):
        c = _wavelet_candidates(n, b)
        assert len(set(c)) == len(c) >= 1
        assert all(1 <= s <= 4 for _, s in c)
        depths = {}
        for v, s in c:
            depths.setdefault(v, []).append(s)
        for v, ss in depths.items():
            assert len(ss) <= 2 and (len(ss) == 1 or v * 4.0 ** max(ss) <= MAX_REMESH_RATIO * n)


def test_pick_weighs_both_errors_by_their_relative_change():
    from nmc.rate import _pick

    a, b, c = object(), object(), object()
    # 10 % lower d_pm does not pay for 35 % higher d_norm, and vice versa
    assert _pick([(a, (1.04, 4.4)), (b, (1.17, 3.3))])[0] is b
    assert _pick([(a, (1.00, 5.0)), (b, (1.30, 4.5))])[0] is a
    assert _pick([(a, (1.00, 5.0)), (b, (1.02, 4.0)), (c, (1.10, 1.0))])[0] is c
    assert _pick([(a, (2.0, 3.0)), (b, (3.0, 2.0))])[0] is a  # equal products: lower d_pm
    assert _pick([(a, (2.0, 3.0)), (b, (2.0, 3.0))])[0] is a


def test_auto_keeps_the_lowest_error_and_records_it(mesh):
    enc = compress(mesh, CompressConfig(codec="auto", size=4000, search_samples=10_000,
                                        progress=False))
    rows = enc.candidates
    assert {r["codec"] for r in rows} >= {"wavelet", "draco"}
    chosen = [r for r in rows if r["chosen"]]
    assert len(chosen) == 1
    ok = [r for r in rows if "error" not in r]
    assert {r.get("scheme") for r in ok if r["codec"] == "wavelet"} == {"loop", "midpoint"}
    product = [r["search_d_pm_x1e4"] * r["search_d_norm_deg"] for r in ok]
    assert chosen[0]["search_d_pm_x1e4"] * chosen[0]["search_d_norm_deg"] == min(product)
    assert info(enc.data)["codec"] == enc.codec
    assert enc.n_bytes <= 4000


def test_draco_codec_in_container(mesh):
    enc = compress(mesh, CompressConfig(codec="draco", size=6000, search_samples=10_000,
                                        progress=False))
    assert enc.n_bytes <= 6000
    out = decompress(enc.data)
    assert out.n_faces == enc.params["faces"] <= mesh.n_faces
    assert evaluate(mesh, out, samples=10_000).d_pm < 0.02  # of the bounding box
    with pytest.raises(ConfigError):
        decompress(enc.data, level=1)


def test_neural_rate_control_fits_budget(mesh, remesher):
    from nmc.rate import _fit_neural_budget

    p = PRESETS["smoke"]
    params = NeuralParams(80, 2, field=replace(p.field, width=24), train=p.train)
    cfg = CompressConfig(codec="neural", size=2500, progress=False)
    enc = _fit_neural_budget(remesher, params, 2500, cfg)
    assert 0.9 * 2500 <= enc.n_bytes <= 2500
    assert enc.params["extra_density"] < 1


def test_budget_too_small_is_a_clear_error(mesh):
    with pytest.raises(BudgetError, match="--size"):
        compress(mesh, CompressConfig(codec="wavelet", size=300, progress=False))


def test_bad_configs():
    with pytest.raises(ConfigError, match="--size"):
        CompressConfig()
    with pytest.raises(ConfigError, match="codec"):
        CompressConfig(codec="zip", size=1000)
    with pytest.raises(ConfigError, match="weight_bits"):
        CompressConfig(size=1000, weight_bits=3)


def test_corrupt_payload_with_valid_crc_is_an_nmc_error(neural_file):
    from nmc.bitstream import SectionId, read_container, write_container

    c = read_container(neural_file.data)
    secs = [(s.id, s.payload) for s in c.sections]
    secs = [(sid, p[: len(p) // 2] if sid == SectionId.BASE_MESH else p) for sid, p in secs]
    with pytest.raises(CorruptFileError):
        decompress(write_container(c.header, secs))
    with pytest.raises(NMCError):
        decompress(neural_file.data[:-3])


def test_header_records_frame_and_codec(mesh, neural_file):
    h = read_header(neural_file.data).header
    assert h.scale == pytest.approx(1.0 / np.ptp(mesh.vertices, axis=0).max())
    assert h.subdivisions == 2


def test_low_weight_bits_train_quantization_aware_with_the_plane_term(remesher):
    p = PRESETS["smoke"]
    train = replace(p.train, plane_weight=10.0)
    enc = encode_neural(remesher, NeuralParams(80, 2, weight_bits=5, field=p.field, train=train),
                        progress=False)
    assert enc.params["train"]["qat_bits"] == 5
    assert enc.params["train"]["plane_weight"] == 10.0
    assert read_header(enc.data).header.weight_bits == 5
    out = decompress(enc.data)
    assert out.n_faces == len(remesher.remesh(80, 2).subdivision.faces)
    assert np.isfinite(out.vertices).all()


def test_compress_passes_the_thread_count_to_training(mesh):
    enc = compress(mesh, CompressConfig(codec="neural", preset="smoke", threads=1,
                                        progress=False))
    assert enc.params["train"]["num_threads"] == 1


def test_wavelet_scheme_is_recorded_and_decoded(remesher, tmp_path):
    files = {}
    for scheme in ("loop", "midpoint"):
        enc = _encode_wavelet(remesher, WaveletParams(80, 2, wavelet=WaveletConfig(
            step=2e-4, scheme=scheme)))
        assert info(enc.data)["wavelet"]["scheme"] == scheme
        assert "rdo" not in info(enc.data)["wavelet"]  # the encoder's, not in the file
        files[scheme] = enc.data
    meshes, _ = decode_fresh(tmp_path, files)
    for scheme, out in meshes.items():
        _wavelet_bound(remesher, out, scheme, 2e-4)
    assert not np.allclose(meshes["loop"].vertices, meshes["midpoint"].vertices)
    assert WaveletConfig().scheme == "loop"


def test_a_wavelet_file_without_the_scheme_entry_is_midpoint(remesher):
    """Format 1.0 files have no ``w.sub``: they decode on the midpoint hierarchy."""
    from nmc.bitstream import read_container, write_container

    enc = _encode_wavelet(remesher, WaveletParams(80, 2, wavelet=WaveletConfig(
        step=2e-4, scheme="midpoint")))
    c = read_container(enc.data)
    secs = [(s.id, s.payload) for s in c.sections]
    extra = {k: v for k, v in c.header.extra.items() if k != "w.sub"}
    old = write_container(replace(c.header, extra=extra), secs)
    assert old != enc.data
    assert np.array_equal(decompress(old).vertices, decompress(enc.data).vertices)
    bad = write_container(replace(c.header, extra={**extra, "w.sub": 7}), secs)
    with pytest.raises(CorruptFileError, match="subdivision scheme"):
        decompress(bad)


def test_loop_beats_midpoint_at_the_same_budget(mesh, remesher):
    from nmc.rate import fit_wavelet_step

    err = {}
    for scheme in ("midpoint", "loop"):
        p = WaveletParams(80, 3, "draco", 10, WaveletConfig(scheme=scheme))
        enc = fit_wavelet_step(remesher, p, 2500)
        assert enc.n_bytes <= 2500
        m = evaluate(mesh, enc.mesh, samples=50_000)
        err[scheme] = (m.d_pm, m.d_norm_deg)
    assert err["loop"][0] < 0.9 * err["midpoint"][0]
    assert err["loop"][1] < 0.95 * err["midpoint"][1]


def test_loop_wavelet_files_and_decodes_are_byte_identical_across_runs(mesh):
    p = WaveletParams(80, 3, wavelet=WaveletConfig(step=3e-4, scheme="loop"))
    a = _encode_wavelet(Remesher(mesh), p)
    b = _encode_wavelet(Remesher(mesh), p)
    assert a.data == b.data
    assert decompress(a.data).vertices.tobytes() == decompress(b.data).vertices.tobytes()


# --- the candidate table of rate control -------------------------------------------------------


def test_the_chosen_row_is_the_chosen_file_even_on_a_tie_of_codec_and_bytes():
    from nmc.codecs.base import Encoded
    from nmc.rate import _Candidates

    empty = Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    a = Encoded(b"a" * 100, "wavelet", {"coarse_vertices": 80}, empty)
    b = Encoded(b"b" * 100, "wavelet", {"coarse_vertices": 90}, empty)
    scores = {id(a): (2.0, 3.0), id(b): (1.0, 2.0)}  # same codec, same bytes; b is better
    table = _Candidates(lambda e: scores[id(e)])
    table.add(a)
    table.fail("wavelet", "does not fit", coarse_vertices=70)
    table.add(b)
    enc = table.choose()
    assert enc is b
    assert [r["chosen"] for r in enc.candidates] == [False, False, True]
    assert enc.candidates[2]["coarse_vertices"] == 90


def test_failed_candidates_have_rows_and_auto_goes_on(mesh, monkeypatch):
    import nmc.rate as rate
    from nmc.basemesh import BaseMeshBitsError
    from nmc.codecs import registry
    from nmc.errors import GeometryError

    budget = 2500
    real = rate.fit_wavelet_step
    seen = []  # the first remesh the search codes collides

    def flaky(remesher, params, budget):
        if not seen:
            seen.append((params.coarse_vertices, params.subdivisions))
        if (params.coarse_vertices, params.subdivisions) == seen[0] and params.base_bits < 14:
            raise BaseMeshBitsError("3 base-mesh vertices collide on the Draco grid")
        if params.wavelet.scheme == "midpoint":
            raise GeometryError("the SSP map fails its tolerance")
        return real(remesher, params, budget)

    def no_fit(*args, **kw):
        raise BudgetError("no QS-DRC configuration fits 2500 bytes")

    monkeypatch.setattr(rate, "fit_wavelet_step", flaky)
    monkeypatch.setattr(registry.by_name("draco"), "encode", no_fit)
    monkeypatch.setattr(rate, "fullres_candidates", lambda *a, **k: [])  # wavelet vs draco here
    enc = compress(mesh, CompressConfig(codec="auto", size=budget, search_samples=10_000,
                                        base_coding="draco", progress=False))
    rows = enc.candidates
    tries = [r for r in rows if (r.get("coarse_vertices"), r.get("subdivisions")) == seen[0]
             and r.get("scheme") == "loop"]
    # the colliding Draco base mesh is tried again at 12, then 14 bits
    assert [(r["base_bits"], "error" in r) for r in tries] == [(10, True), (12, True),
                                                                (14, False)]
    assert "collide" in tries[0]["error"] and tries[-1]["bytes"] <= budget
    midpoint = [r for r in rows if r.get("scheme") == "midpoint"]
    assert len(midpoint) == 1 and "SSP map" in midpoint[0]["error"]
    assert [r for r in rows if r["codec"] == "draco"] == [
        {"codec": "draco", "fits": False, "error": "no QS-DRC configuration fits 2500 bytes",
         "chosen": False}]
    chosen = [r for r in rows if r["chosen"]]
    assert len(chosen) == 1 and "error" not in chosen[0] and chosen[0]["bytes"] == enc.n_bytes
    assert enc.codec == "wavelet" and enc.n_bytes <= budget

    # every wavelet candidate failing: --codec wavelet raises that error, auto takes the rest
    def broken(remesher, params, budget):
        raise GeometryError("the SSP map fails its tolerance")

    monkeypatch.setattr(rate, "fit_wavelet_step", broken)
    with pytest.raises(GeometryError, match="SSP map"):
        compress(mesh, CompressConfig(codec="wavelet", size=budget, progress=False))
    monkeypatch.undo()
    monkeypatch.setattr(rate, "fit_wavelet_step", broken)
    monkeypatch.setattr(rate, "fullres_candidates", lambda *a, **k: [])
    enc = compress(mesh, CompressConfig(codec="auto", size=4000, search_samples=10_000,
                                        progress=False))
    assert enc.codec == "draco" and sum(r["chosen"] for r in enc.candidates) == 1
    assert all("error" in r for r in enc.candidates if r["codec"] == "wavelet")


def test_base_bits_option(mesh):
    with pytest.raises(ConfigError, match="base_bits"):
        CompressConfig(size=1000, base_bits=0)
    enc = compress(mesh, CompressConfig(codec="wavelet", size=2500, base_bits=12,
                                        search_samples=10_000, progress=False))
    assert read_header(enc.data).header.base_mesh_bits == 12
    assert all(r["base_bits"] == 12 for r in enc.candidates)


@pytest.mark.parametrize("coding, want, bits, version", [
    (None, BaseMeshCoding.VALENCE, 9, (1, 6)), ("draco", BaseMeshCoding.DRACO, 10, (1, 2))])
def test_wavelet_search_base_coding(mesh, coding, want, bits, version):
    """The wavelet search codes predictive base meshes at 9 bits (their faces as a valence
    stream, 1.6) unless asked for Draco; both decode close to the input (d_pm 3.1e-3 either way
    when measured)."""
    enc = compress(mesh, CompressConfig(codec="wavelet", size=2500, base_coding=coding,
                                        search_samples=10_000, progress=False))
    info = read_header(enc.data)
    if "w.rt" in info.header.extra and version < (1, 5):  # an adaptive finest level: 1.5
        version = (1, 5)
    assert (info.header.base_mesh_coding, info.header.base_mesh_bits, info.version) == (
        want, bits, version)
    out = decompress(enc.data)
    assert evaluate(mesh, out, samples=20_000).d_pm < 5e-3
    assert out.n_faces <= 2 * mesh.n_faces  # the default face cap


@pytest.mark.shared
@pytest.mark.parametrize("base_coding", ["draco", None])
def test_beast_at_8kb_through_auto(base_coding):
    """Its base meshes collide on the 10-bit Draco grid: with a Draco base mesh those candidates
    fail and others win; the predictive base mesh (the default) has no grid to collide on."""
    from conftest import shared_path

    from nmc.mesh.io import load_mesh

    mesh = load_mesh(shared_path("meshes", "beast.obj"))
    enc = compress(mesh, CompressConfig(codec="auto", size=8000, search_samples=30_000,
                                        base_coding=base_coding, progress=False))
    rows = enc.candidates
    assert enc.n_bytes <= 8000 and sum(r["chosen"] for r in rows) == 1
    assert any("collide" in r.get("error", "") for r in rows) == (base_coding == "draco")
    out = decompress(enc.data)
    # better than QS-DRC alone at this budget (d_pm 9.1e-4 with the search metric)
    assert evaluate(mesh, out, samples=50_000).d_pm < 7.5e-4


@pytest.mark.parametrize("key, value", [("f.e", 1e300), ("f.e", 1e40), ("f.s", 1e305)])
def test_a_neural_normalization_that_overflows_float32_is_corrupt(neural_file, key, value):
    """A stored edge or position scale far out of range is refused before any float32 cast."""
    import warnings

    from nmc.bitstream import read_container, write_container

    c = read_container(neural_file.data)
    assert key in c.header.extra
    bad = write_container(replace(c.header, extra={**c.header.extra, key: value}),
                          [(s.id, s.payload) for s in c.sections])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning on the way to the error
        with pytest.raises(CorruptFileError, match="overflow float32"):
            decompress(bad)
