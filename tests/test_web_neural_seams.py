"""The JavaScript decoder's neural field and seam closing against the Python reference.

``web/src/neural.js`` implements docs/format.md §7 and ``web/src/seams.js`` §8.2. This test builds
inputs with the Python package, writes them as raw little-endian arrays to a temporary folder,
runs ``web/test/tools/run_fixtures.mjs`` on them with node, and compares with the reference:

* neural: the displacements of :func:`nmc.codecs.neural.field_displacements` (PyTorch) for the
  golden NEURAL_FIELD file (SiLU) and for small random networks with GELU, SiLU and ReLU
  (dense and pruned weights, 0 to ``l`` ring layers, all rows or the first rows of a lower level):
  within ``1e-6`` of the bounding-box diagonal (§9);
* erf against :func:`math.erf` (relative ``1e-15``), the GELU's building block;
* seams: the unit-frame positions and faces that the Python decoder hands to
  :func:`nmc.codecs.surface.close_seams` when it decodes ``seams = 1`` files (small
  non-manifold meshes through the encoder's repair, and a shared mesh when ../shared is there),
  and that function's result: identical faces, vertices within ``1e-6`` of the diagonal.

Skipped when ``node`` is not on PATH or ``web/node_modules`` is absent (``cd web && npm ci``).
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest
from conftest import REPO, SHARED, icosphere

NODE = shutil.which("node")
WEB = REPO / "web"
RUNNER = WEB / "test" / "tools" / "run_fixtures.mjs"


def _node_major() -> int:
    try:
        out = subprocess.run([NODE, "--version"], capture_output=True, text=True, timeout=30)
        return int(out.stdout.strip().lstrip("v").split(".")[0])
    except (OSError, ValueError, subprocess.SubprocessError):
        return 0


pytestmark = [
    pytest.mark.skipif(NODE is None, reason="needs node (>= 18) on PATH to run web/src"),
    pytest.mark.skipif(NODE is not None and _node_major() < 18,
                       reason="needs node >= 18 (top-level await) to run web/src"),
    pytest.mark.skipif(not (WEB / "node_modules").is_dir(),
                       reason="web/node_modules is absent: run `npm ci` in web/"),
]

ACT_IDS = {"relu": 1, "silu": 2, "gelu": 3}


class Fixtures:
    """Writes the cases' arrays and cases.json into one folder."""

    def __init__(self, root):
        self.root = root
        self.cases = {"neural": [], "seams": [], "erf": None}
        self.ref = {}

    def array(self, name: str, a: np.ndarray, dtype: str) -> str:
        np.ascontiguousarray(a, dtype=dtype).tofile(self.root / name)
        return name

    def neural(self, name: str, model, sub, n: int) -> None:
        """A network (DisplacementField) evaluated on the first n vertices of a Subdivision."""
        from nmc.codecs.neural import field_displacements, model_tensors

        cfg = model.cfg
        norm = model.normalization
        header = {
            "peFrequencies": cfg.frequencies, "layers": cfg.hidden_layers, "width": cfg.width,
            "ringLayers": cfg.ring_layers, "activation": ACT_IDS[cfg.activation],
            "extra": {"f.cx": float(norm.center[0]), "f.cy": float(norm.center[1]),
                      "f.cz": float(norm.center[2]), "f.s": norm.scale, "f.e": norm.edge_scale,
                      "f.o": norm.out_scale},
        }
        tensors = [self.array(f"{name}.t{i}.f32", p.detach().numpy().ravel(), "<f4")
                   for i, (_, p) in enumerate(model_tensors(model))]
        self.cases["neural"].append({
            "name": name, "header": header, "tensors": tensors, "N": int(n),
            "p": self.array(f"{name}.p.f64", sub.vertices, "<f8"),
            "faces": self.array(f"{name}.f.u32", sub.faces, "<u4"),
        })
        self.ref[name] = (field_displacements(model, sub, n), sub.vertices)

    def seams(self, name: str, pts: np.ndarray, faces: np.ndarray) -> None:
        """close_seams's input (unit frame) and its Python result."""
        from nmc.codecs.surface import close_seams

        self.cases["seams"].append({
            "name": name, "positions": self.array(f"{name}.in.f64", pts, "<f8"),
            "faces": self.array(f"{name}.in.u32", faces, "<u4"),
        })
        self.ref[name] = (pts, faces, *close_seams(pts, faces))

    def erf(self, x: np.ndarray) -> None:
        self.cases["erf"] = self.array("erf.x.f64", x, "<f8")
        self.ref["erf"] = np.array([math.erf(float(v)) for v in x])

    def run(self) -> dict:
        (self.root / "cases.json").write_text(json.dumps(self.cases))
        proc = subprocess.run([NODE, str(RUNNER), str(self.root)], capture_output=True,
                              text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return json.loads((self.root / "timings.json").read_text())

    def load(self, name: str, dtype: str) -> np.ndarray:
        return np.fromfile(self.root / name, dtype=dtype)


# --- inputs -------------------------------------------------------------------------------------


def golden_neural(fx: Fixtures) -> None:
    """The golden 1.2 NEURAL_FIELD file through the Python decoder's own reader (SiLU)."""
    from nmc.bitstream.container import read_container
    from nmc.codecs.neural import NeuralCodec
    from nmc.codecs.surface import decode_base, subdivide_checked

    data = (REPO / "tests" / "golden" / "neural_1_2.nmc").read_bytes()
    c = read_container(data)
    codec = NeuralCodec()
    model = codec.model(c)
    v, f = decode_base(c, c.header)
    sub = subdivide_checked(v, f, c.header.subdivisions, len(data))
    fx.neural("golden", model, sub, sub.level_sizes[-1])
    fx.neural("golden_level0", model, sub, sub.level_sizes[0])


def random_network(fx: Fixtures, name: str, sub, *, activation: str, layers: int, width: int,
                   ring: int, freq: int, prune: float = 0.0, n: int | None = None,
                   seed: int = 0) -> None:
    """A random DisplacementField (random weights, LayerNorm gains and offsets)."""
    import torch

    from nmc.field import DisplacementField, FieldConfig, Normalization
    from nmc.subdivide import edge_lengths, one_ring

    torch.manual_seed(seed)
    cfg = FieldConfig(hidden_layers=layers, width=width, ring_layers=ring, frequencies=freq,
                      activation=activation)
    ptr, idx = one_ring(sub.faces, len(sub.vertices))
    norm = Normalization.from_data(sub.vertices, edge_lengths(sub.vertices, ptr, idx), None)
    norm = Normalization(norm.center, norm.scale, norm.edge_scale, out_scale=0.02)
    model = DisplacementField(cfg, norm)
    with torch.no_grad():
        for pname, p in model.named_parameters():
            if "norms" in pname:
                p.copy_(torch.randn_like(p) * 0.5 + (1.0 if pname.endswith("weight") else 0.0))
            elif pname.endswith("weight") and prune > 0:
                p.mul_((torch.rand_like(p) >= prune).to(p.dtype))
    fx.neural(name, model.eval(), sub, len(sub.vertices) if n is None else n)


def bumpy_sphere_subdivision():
    """A bumpy icosphere (642 vertices) subdivided twice: 10242 vertices."""
    from nmc.subdivide import subdivide

    v, f = icosphere(3)
    v = v * (1.0 + 0.1 * np.sin(5 * v[:, :1]) * np.cos(3 * v[:, 1:2]))
    return subdivide(v * 0.7 + 0.1, f, 2)


# --- seams -------------------------------------------------------------------------------------


def fin_sheet(n: int = 21, m: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """A wavy sheet with a fin standing on its middle row: 3 faces on each seam edge."""
    def grid(nx, ny):
        i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
        a = i * ny + j
        return np.concatenate([np.stack([a, a + ny, a + ny + 1], -1).reshape(-1, 3),
                               np.stack([a, a + ny + 1, a + 1], -1).reshape(-1, 3)])

    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(-0.5, 0.5, n), indexing="ij")
    sheet = np.c_[x.ravel(), y.ravel(), 0.08 * np.sin(3 * x.ravel()) * np.cos(2 * y.ravel())]
    seam = np.arange(n) * n + n // 2
    xs, zs = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 0.4, m), indexing="ij")
    fin = np.c_[xs.ravel(), 0.05 * np.sin(4 * xs.ravel()) * zs.ravel(),
                zs.ravel() + sheet[seam][:, 2].repeat(m)].reshape(n, m, 3)
    ids = np.empty((n, m), dtype=np.int64)
    ids[:, 0] = seam
    ids[:, 1:] = (len(sheet) + np.arange(n * (m - 1))).reshape(n, m - 1)
    v = np.vstack([sheet, fin[:, 1:].reshape(-1, 3)])
    return v, np.vstack([grid(n, n), ids.ravel()[grid(n, m)]])


def seam_inputs(mesh, coarse: int, levels: tuple[int, ...]) -> list[tuple]:
    """close_seams's inputs while decoding a wavelet file of ``mesh`` (which must get seams=1)."""
    import nmc.codecs.surface as surface
    from nmc.bitstream.container import read_container
    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.decode import decompress
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    data = encode_wavelet(Remesher(mesh), WaveletParams(
        coarse_vertices=coarse, subdivisions=2, base_coding="raw",
        wavelet=WaveletConfig(step=4e-3)),
        decode=False).data
    assert read_container(data).header.extra.get("seams") == 1
    seen = []
    original = surface.close_seams

    def spy(pts, faces):
        seen.append((pts.copy(), faces.copy()))
        return original(pts, faces)

    surface.close_seams = spy
    try:
        for lv in levels:
            decompress(data, lv)
    finally:
        surface.close_seams = original
    return seen


#: Shared meshes with non-manifold edges, and whether their duplicate positions must be merged
#: first to show them (../shared/meshes/SOURCES.md).
SHARED_SEAMS = {"happy_buddha": True, "beast": False}


def shared_mesh(path, merge: bool):
    import warnings

    from nmc.mesh.inspect import clean_mesh
    from nmc.mesh.io import load_mesh

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # dropped normals and texture coordinates
        m = load_mesh(path)
    if merge:
        m, _ = clean_mesh(m, merge_duplicate_vertices=True, remove_degenerate=False,
                          remove_duplicate_faces=False)
    return m


# --- the run -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from nmc.mesh.core import Mesh

    fx = Fixtures(tmp_path_factory.mktemp("web_neural_seams"))
    golden_neural(fx)
    sub = bumpy_sphere_subdivision()
    random_network(fx, "gelu", sub, activation="gelu", layers=3, width=32, ring=2, freq=6)
    random_network(fx, "relu", sub, activation="relu", layers=2, width=16, ring=0, freq=4)
    random_network(fx, "silu_pruned", sub, activation="silu", layers=4, width=64, ring=4,
                   freq=10, prune=0.7, seed=1)
    random_network(fx, "gelu_ring1_level1", sub, activation="gelu", layers=2, width=24, ring=1,
                   freq=5, n=sub.level_sizes[1], seed=2)
    random_network(fx, "relu_ring3", sub, activation="relu", layers=3, width=16, ring=3, freq=3,
                   seed=3)
    x = np.concatenate([np.linspace(-7, 7, 14001), np.geomspace(1e-300, 8, 3000),
                        -np.geomspace(1e-12, 8, 500), [0.5, 6.0, 5.9999999, 0.4999999999]])
    fx.erf(x)
    v, f = fin_sheet()
    for i, (pts, faces) in enumerate(seam_inputs(Mesh(v, f), 120, (2, 1))):
        fx.seams(f"fin_level{2 - i}", pts, faces)
    for name, merge in SHARED_SEAMS.items():
        path = SHARED / "meshes" / f"{name}.obj"
        if path.exists():
            (pts, faces), = seam_inputs(shared_mesh(path, merge), 3000, (2,))
            fx.seams(name, pts, faces)
    timings = fx.run()
    return fx, timings


NEURAL = ["golden", "golden_level0", "gelu", "relu", "silu_pruned", "gelu_ring1_level1",
          "relu_ring3"]


@pytest.mark.parametrize("name", NEURAL)
def test_neural_displacements_match_pytorch(run, name):
    fx, timings = run
    d_py, p = fx.ref[name]
    d_js = fx.load(f"{name}.d.f64", "<f8").reshape(-1, 3)
    assert d_js.shape == d_py.shape
    diag = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    err = float(np.abs(d_js - d_py).max()) / diag
    print(f"{name}: max |d_js - d_py| / diag = {err:.3g} ({len(d_py)} rows, "
          f"{timings[name]:.3f} s in node)")
    assert float(np.abs(d_py).max()) > 1e-4 * diag  # the field is not trivially zero
    assert err <= 1e-6


def test_erf_matches_math_erf(run):
    fx, _ = run
    x = fx.load("erf.x.f64", "<f8")
    y = fx.load("erf.y.f64", "<f8")
    ref = fx.ref["erf"]
    rel = np.abs(y - ref) / np.maximum(np.abs(ref), 1e-300)
    print(f"erf: max relative error {rel.max():.3g} over {len(x)} points")
    assert rel.max() <= 1e-15
    assert np.array_equal(np.sign(y), np.sign(ref))


@pytest.mark.parametrize("which", ["fin_level2", "fin_level1", *SHARED_SEAMS])
def test_close_seams_matches_python(run, which):
    fx, timings = run
    if which not in fx.ref:
        pytest.skip(f"needs {SHARED / 'meshes' / which}.obj (../shared), absent here")
    pts, faces, v_py, f_py = fx.ref[which]
    v_js = fx.load(f"{which}.v.f64", "<f8").reshape(-1, 3)
    f_js = fx.load(f"{which}.f.u32", "<u4").reshape(-1, 3)
    diag = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    moved = int(np.count_nonzero(np.any(v_py[:len(pts)] != pts, axis=1)))
    print(f"{which}: {len(pts)} -> {len(v_py)} vertices, {len(faces)} -> {len(f_py)} faces, "
          f"{moved} moved; {timings[which]:.3f} s in node")
    assert moved > 0  # the case exercises the snapping
    np.testing.assert_array_equal(f_js, f_py)
    assert v_js.shape == v_py.shape
    err = float(np.abs(v_js - v_py).max()) / diag
    print(f"{which}: max |v_js - v_py| / diag = {err:.3g}")
    assert err <= 1e-6
