"""What a new user hits: every class of messy input through the default codec, decoded elsewhere.

Each case builds a small procedural mesh with one defect (the classes of
``tests/test_robustness.py`` plus duplicated vertices and a triangle soup), compresses it with
the default ``auto`` codec (wavelet candidates and QS-DRC, :mod:`nmc.rate`) at a small budget,
writes the bytes to a file and decodes that file with ``python -m nmc decompress`` in a fresh
interpreter, which sees nothing but the file. The decode is then checked against the input with
:func:`nmc.metrics.evaluate` (in the input's unit frame: largest bounding-box side 1):

* ``d_pm < D_PM_MAX = 0.02``: 2 % of the largest side. Every input here is a smooth closed or
  nearly closed surface of a few hundred to a few thousand triangles; at 6 KB the wavelet or
  QS-DRC decode of such a surface lies within a few 1e-3 of it. A decode in the wrong frame, a
  surface shrunk or blown up, or a lost component moves d_pm by at least its share of the area
  times its distance to the rest (0.1 or more in these layouts).
* ``hausdorff < HAUSDORFF_MAX = 0.15``: no part of either surface farther than 15 % of the
  largest side from the other. Pieces of these inputs lie at least 0.2 apart (in the unit
  frame), so a dropped or misplaced piece, or a stray vertex, fails this bound even when its
  area is too small to move d_pm; :func:`test_the_bounds_catch_a_lost_component` checks that.
* sane counts: at least 20 faces (a coarse hull is not a decode), at most ``FACES_PER_BYTE``
  faces per byte of the file, every index in range, every coordinate finite.

Beast (../shared) is checked the same way at 16 KB through the CLI (slow, shared).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, icosphere, shared_path
from test_robustness import bumpy, pentagonal_prism, quad_cube, union, write_obj

from nmc.decode import info
from nmc.errors import EmptyMeshError, InvalidCoordinatesError
from nmc.mesh.core import Mesh
from nmc.mesh.io import load_mesh
from nmc.metrics import evaluate
from nmc.rate import CompressConfig, compress

BUDGET = 6000
D_PM_MAX = 0.02
HAUSDORFF_MAX = 0.15
FACES_PER_BYTE = 40
SAMPLES = 20_000
CFG = CompressConfig(size=BUDGET, search_samples=5000, progress=False)


# --- inputs, one per defect class -------------------------------------------------------------


def _holes() -> Mesh:
    m = bumpy(3)
    keep = np.ones(m.n_faces, dtype=bool)
    keep[[0, 1, 2, 300, 301, 600]] = False
    return Mesh(m.vertices, m.faces[keep])


def _many_components() -> Mesh:
    return union(*[bumpy(1, center=(3.0 * (i % 4), 3.0 * (i // 4), 0.0), radius=0.8)
                   for i in range(12)])


def _degenerate_and_duplicate_faces() -> Mesh:
    m = bumpy(2)
    f = m.faces
    extra = np.array([[0, 0, 1], [2, 3, 3], f[0], f[5][[1, 2, 0]], f[7]])
    n = m.n_vertices
    v = np.vstack([m.vertices, [[0.2, 0.2, 1.3], [0.3, 0.3, 1.3], [0.4, 0.4, 1.3]],
                   [[0.0, 0.0, 1.4]] * 3])
    return Mesh(v, np.vstack([f, extra, [[n, n + 1, n + 2], [n + 3, n + 4, n + 5]]]))


def _unreferenced_vertices() -> Mesh:
    m = bumpy(2)
    far = np.random.default_rng(0).normal(size=(50, 3)) * 100.0
    return Mesh(np.vstack([m.vertices, far]), m.faces)


def _inconsistent_winding() -> Mesh:
    m = bumpy(2)
    f = m.faces.copy()
    f[::2] = f[::2, ::-1]
    return Mesh(m.vertices, f)


def _duplicate_vertices() -> Mesh:
    """Every vertex of the upper half stored twice; the upper faces use the copies (a seam)."""
    m = bumpy(2)
    n = m.n_vertices
    upper = m.vertices[m.faces].mean(axis=1)[:, 2] > 0
    f = m.faces.copy()
    f[upper] += n
    return Mesh(np.vstack([m.vertices, m.vertices]), f)


def _triangle_soup() -> Mesh:
    """Three vertices of its own for every face, as some exporters write."""
    m = bumpy(2)
    return Mesh(m.vertices[m.faces.ravel()], np.arange(3 * m.n_faces).reshape(-1, 3))


def _tiny_components() -> Mesh:
    tris = [Mesh(np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]) + [1.5 + 0.3 * i, 0, 0],
                 np.array([[0, 1, 2]])) for i in range(6)]
    return union(bumpy(3), *tris)


def _cube() -> Mesh:
    v, quads = quad_cube(1)
    return Mesh(v, np.array([[q[0], q[1], q[2]] for q in quads]
                            + [[q[0], q[2], q[3]] for q in quads]))


def _icosahedron() -> Mesh:
    return Mesh(*icosphere(0))


def _non_manifold_edge() -> Mesh:
    m = bumpy(2)
    a, b = m.faces[0, 0], m.faces[0, 1]
    apex = m.vertices[[a, b]].mean(axis=0) * 1.5
    v = np.vstack([m.vertices, apex])
    return Mesh(v, np.vstack([m.faces, [[a, b, len(v) - 1]]]))


def _non_manifold_vertex() -> Mesh:
    s1, s2 = bumpy(2), bumpy(2, center=(2.0, 0.0, 0.0))
    both = union(s1, s2)
    i = int(np.argmax(s1.vertices[:, 0]))
    j = int(np.argmin(s2.vertices[:, 0])) + s1.n_vertices
    v = both.vertices.copy()
    v[j] = v[i]
    return Mesh(v, np.where(both.faces == j, i, both.faces))


def _quads_and_polygons(tmp_path: Path) -> Mesh:
    v, quads = quad_cube(8)
    pv, polys = pentagonal_prism(center=(0.5, 0.5, 1.3))
    polys = [[i + len(v) for i in p] for p in polys]
    path = tmp_path / "poly.obj"
    write_obj(path, np.vstack([v, pv]), quads + polys)
    return load_mesh(path)


CASES = {
    "holes": _holes,
    "many_components": _many_components,
    "degenerate_and_duplicate_faces": _degenerate_and_duplicate_faces,
    "unreferenced_vertices": _unreferenced_vertices,
    "duplicate_vertices": _duplicate_vertices,
    "triangle_soup": _triangle_soup,
    "tiny_components": _tiny_components,
    "cube_smaller_than_coarse_size": _cube,
    "icosahedron_smaller_than_coarse_size": _icosahedron,
    "non_manifold_edge": _non_manifold_edge,
    "non_manifold_vertex": _non_manifold_vertex,
    "quads_and_polygons_obj": _quads_and_polygons,
}


# --- checks -----------------------------------------------------------------------------------


def _env() -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src"), env.get("PYTHONPATH", "")])
    return env


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m nmc ARGS`` in a fresh interpreter; fails the test on a non-zero exit."""
    p = subprocess.run([sys.executable, "-m", "nmc", *args], capture_output=True, text=True,
                       env=_env(), timeout=timeout)
    assert p.returncode == 0, f"nmc {' '.join(args)} exited {p.returncode}:\n{p.stderr}"
    return p


def decode_elsewhere(data: bytes, tmp_path: Path) -> Mesh:
    """Write ``data`` to a file and decode it with ``python -m nmc decompress`` in a subprocess."""
    src, out = tmp_path / "in.nmc", tmp_path / "out.ply"
    src.write_bytes(data)
    cli("decompress", str(src), "-o", str(out))
    return load_mesh(out)


def assert_close(original: Mesh, out: Mesh, n_bytes: int):
    """The bounds of the module docstring."""
    assert np.isfinite(out.vertices).all()
    assert out.faces.min() >= 0 and out.faces.max() < out.n_vertices
    assert 20 <= out.n_faces <= FACES_PER_BYTE * n_bytes, out.n_faces
    m = evaluate(original, out, samples=SAMPLES)
    assert m.d_pm < D_PM_MAX, m
    assert m.hausdorff < HAUSDORFF_MAX, m
    return m


@pytest.mark.parametrize("case", sorted(CASES))
def test_defect_class_through_auto(case, tmp_path):
    build = CASES[case]
    mesh = build(tmp_path) if case == "quads_and_polygons_obj" else build()
    enc = compress(mesh, CFG)
    assert enc.n_bytes == len(enc.data) <= BUDGET
    assert info(enc.data)["codec"] == enc.codec in ("wavelet", "draco")
    m = assert_close(mesh, decode_elsewhere(enc.data, tmp_path), enc.n_bytes)
    print(f"{case}: {enc.codec} {enc.n_bytes} B, d_pm {m.d_pm:.2e}, hausdorff {m.hausdorff:.3f}")


def test_the_bounds_catch_a_lost_component():
    """The Hausdorff bound fails when one of twelve spheres is missing from a decode."""
    full = _many_components()
    lost = Mesh(full.vertices, full.faces[: 11 * (full.n_faces // 12)])
    m = evaluate(full, lost, samples=SAMPLES)
    assert m.hausdorff >= HAUSDORFF_MAX


@pytest.mark.xfail(strict=True, reason=(
    "QS-DRC (nmc.baselines.qsdrc.decimate, the draco candidate of auto) calls igl.qslim in a "
    "child process for each of its 12 decimation targets; on a mesh whose faces are not "
    "consistently wound igl.qslim grows until the child's 8 GiB cap (std::bad_alloc), tens of "
    "seconds each, so a 320-face input takes about 9 minutes before falling back to "
    "fast_simplification every time"))
def test_inconsistent_winding_through_auto_in_reasonable_time(tmp_path):
    """The 320-face sphere with every other face flipped, through auto within 150 s."""
    mesh = _inconsistent_winding()
    src = tmp_path / "flipped.obj"
    write_obj(src, mesh.vertices, mesh.faces)
    dst = tmp_path / "flipped.nmc"
    try:
        cli("compress", str(src), "-o", str(dst), "--size", str(BUDGET), "--quiet",
            timeout=150)
    except subprocess.TimeoutExpired:
        pytest.fail("compressing a 320-face mesh took longer than 150 s")
    assert_close(mesh, decode_elsewhere(dst.read_bytes(), tmp_path), dst.stat().st_size)


@pytest.mark.parametrize(("text", "exc", "words"), [
    ("", EmptyMeshError, ("empty",)),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", EmptyMeshError, ("no face",)),
    ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", InvalidCoordinatesError, ("nan", "infinite")),
])
def test_unusable_file_is_a_clear_cli_error(tmp_path, text, exc, words):
    """Through the CLI with the default codec: exit code 1 and one line naming the problem."""
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(exc) as ei:
        compress(load_mesh(path), CFG)
    assert any(w in str(ei.value).lower() for w in words), str(ei.value)
    p = subprocess.run([sys.executable, "-m", "nmc", "compress", str(path), "-o",
                        str(tmp_path / "x.nmc"), "--size", "6KB"], capture_output=True,
                       text=True, env=_env(), timeout=120)
    assert p.returncode != 0 and not (tmp_path / "x.nmc").exists()
    assert "Traceback" not in p.stderr
    assert any(w in p.stderr.lower() for w in words), p.stderr


@pytest.mark.shared
@pytest.mark.slow
def test_beast_16kb_through_the_cli(tmp_path):
    """beast.obj (quads, UVs, 2 non-manifold edges, 3 components) at 16 KB, default codec."""
    src = shared_path("meshes", "beast.obj")
    nmc, ply = tmp_path / "beast.nmc", tmp_path / "beast.ply"
    t0 = time.perf_counter()
    cli("compress", str(src), "-o", str(nmc), "--size", "16KB", "--quiet", timeout=600)
    assert time.perf_counter() - t0 < 300
    assert 0 < nmc.stat().st_size <= 16_000
    cli("decompress", str(nmc), "-o", str(ply))
    res = json.loads(cli("eval", str(src), str(ply), "--json").stdout)
    original, out = load_mesh(src), load_mesh(ply)
    assert out.n_faces >= 20 and np.isfinite(out.vertices).all()
    # QS-DRC at 16 KB reaches d_pm ~ 1e-3 on beast's 64k triangles; 5e-3 is a wrong decode.
    assert res["d_pm"] < 5e-3, res
    assert evaluate(original, out, samples=SAMPLES).hausdorff < HAUSDORFF_MAX
