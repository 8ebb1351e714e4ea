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
* sane counts: at least 20 faces or the input's own count (a coarse hull is not a decode; the
  12-face cube may come back whole), at most ``FACES_PER_BYTE``
  faces per byte of the file, every index in range, every coordinate finite.

Beast (../shared) is checked the same way at 16 KB through the CLI (slow, shared).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, icosphere, shared_path
from test_robustness import (
    cube_mesh,
    degenerate_and_duplicate_faces_mesh,
    duplicate_vertices_mesh,
    holes_mesh,
    icosahedron_mesh,
    inconsistent_winding_mesh,
    many_components_mesh,
    non_manifold_edge_mesh,
    non_manifold_vertex_mesh,
    quads_and_polygons_mesh,
    tiny_components_mesh,
    triangle_soup_mesh,
    unreferenced_vertices_mesh,
    write_obj,
)

from nmc.decode import decompress, info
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


# --- inputs, one per defect class (built in tests/test_robustness.py) ----------------------------

CASES = {
    "holes": holes_mesh,
    "many_components": many_components_mesh,
    "degenerate_and_duplicate_faces": degenerate_and_duplicate_faces_mesh,
    "unreferenced_vertices": unreferenced_vertices_mesh,
    "duplicate_vertices": duplicate_vertices_mesh,
    "triangle_soup": triangle_soup_mesh,
    "tiny_components": tiny_components_mesh,
    "cube_smaller_than_coarse_size": cube_mesh,
    "icosahedron_smaller_than_coarse_size": icosahedron_mesh,
    "non_manifold_edge": non_manifold_edge_mesh,
    "non_manifold_vertex": non_manifold_vertex_mesh,
    "quads_and_polygons_obj": quads_and_polygons_mesh,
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
    assert min(20, original.n_faces) <= out.n_faces <= FACES_PER_BYTE * n_bytes, out.n_faces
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
    assert info(enc.data)["codec"] == enc.codec in ("wavelet", "draco", "fullres")
    m = assert_close(mesh, decode_elsewhere(enc.data, tmp_path), enc.n_bytes)
    print(f"{case}: {enc.codec} {enc.n_bytes} B, d_pm {m.d_pm:.2e}, hausdorff {m.hausdorff:.3f}")


def test_the_bounds_catch_a_lost_component():
    """The Hausdorff bound fails when one of twelve spheres is missing from a decode."""
    full = many_components_mesh()
    lost = Mesh(full.vertices, full.faces[: 11 * (full.n_faces // 12)])
    m = evaluate(full, lost, samples=SAMPLES)
    assert m.hausdorff >= HAUSDORFF_MAX


def test_inconsistent_winding_through_auto_in_reasonable_time(tmp_path):
    """The 320-face sphere with every other face flipped, through auto within 150 s."""
    mesh = inconsistent_winding_mesh()
    src = tmp_path / "flipped.obj"
    write_obj(src, mesh.vertices, mesh.faces)
    dst = tmp_path / "flipped.nmc"
    try:
        cli("compress", str(src), "-o", str(dst), "--size", str(BUDGET), "--quiet",
            timeout=150)
    except subprocess.TimeoutExpired:
        pytest.fail("compressing a 320-face mesh took longer than 150 s")
    assert_close(mesh, decode_elsewhere(dst.read_bytes(), tmp_path), dst.stat().st_size)


def test_unreferenced_vertices_do_not_coarsen_the_draco_candidate():
    """auto on a sphere plus far unreferenced vertices is as close as on the sphere alone.

    The chosen QS-DRC file of the 320-face sphere keeps 16 bits over the unit box: a grid step
    of 1/65535, so d_pm (two mean distances) stays well under 1e-4 when the stray vertices play
    no part (the sphere alone decodes at about 5e-6).
    """
    mesh = unreferenced_vertices_mesh()
    enc = compress(mesh, CFG)
    assert evaluate(mesh, decompress(enc.data), samples=SAMPLES).d_pm < 1e-4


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
@pytest.mark.filterwarnings("ignore:.*UVs are not compressed")
def test_beast_16kb_through_the_cli(tmp_path):
    """beast.obj (quads, UVs, 2 non-manifold edges, 3 components) at 16 KB, default codec."""
    src = shared_path("meshes", "beast.obj")
    nmc, ply = tmp_path / "beast.nmc", tmp_path / "beast.ply"
    cli("compress", str(src), "-o", str(nmc), "--size", "16KB", "--quiet", timeout=900)
    assert 0 < nmc.stat().st_size <= 16_000
    cli("decompress", str(nmc), "-o", str(ply))
    res = json.loads(cli("eval", str(src), str(ply), "--json").stdout)
    original, out = load_mesh(src), load_mesh(ply)  # beast's UVs are dropped, with a warning
    assert 20 <= out.n_faces <= FACES_PER_BYTE * nmc.stat().st_size
    assert np.isfinite(out.vertices).all()
    # 1e-3 of the largest side (the wavelet decode at 16 KB measures about 2.8e-4); a decode in
    # the wrong frame, or one that loses one of beast's three pieces, is 1e-2 or more.
    assert res["d_pm_x1e4"] < 10.0, res
    assert evaluate(original, out, samples=SAMPLES).hausdorff < HAUSDORFF_MAX


def test_qslim_obstacle_names_inconsistent_winding_and_passes_clean_meshes():
    """The check that sends a mesh straight to the fallback, against counted half-edges."""
    from nmc.baselines.qsdrc import qslim_obstacle

    mesh = inconsistent_winding_mesh()
    assert "directed edges" in qslim_obstacle(mesh)
    v, f = icosphere(2)
    assert qslim_obstacle(Mesh(v, f)) == ""
