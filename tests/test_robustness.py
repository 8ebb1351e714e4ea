"""Bad input meshes end in a valid ``.nmc`` file or a clear NMCError (paper §3.1, §5 limits).

One test per class of defect. Each builds a small procedural mesh (or file), runs the real
library (``load_mesh`` where a file is involved, ``nmc.rate.compress``, ``nmc.decode.decompress``)
and accepts exactly one of two endings: a decoded result that is sane (finite, faces in range,
about the input's extent and close to its surface), or an :class:`~nmc.errors.NMCError` whose
message names the problem. Where the library currently ends otherwise, the test is marked
``xfail(strict=True)`` with the reason, so that the fix turns it into a failure to un-mark.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import icosphere

from nmc.decode import decompress, info
from nmc.errors import (
    EmptyMeshError,
    InvalidCoordinatesError,
    MeshError,
    NMCError,
    NonManifoldError,
)
from nmc.mesh.core import Mesh
from nmc.mesh.inspect import clean_mesh
from nmc.mesh.io import load_mesh
from nmc.metrics import evaluate
from nmc.rate import CompressConfig, compress

BUDGET = 2000
CFG = CompressConfig(codec="wavelet", size=BUDGET, search_samples=5000, progress=False)


# --- builders ---------------------------------------------------------------------------------


def bumpy(level: int = 2, center=(0.0, 0.0, 0.0), radius: float = 1.0) -> Mesh:
    v, f = icosphere(level)
    r = 1.0 + 0.08 * np.sin(5 * v[:, 0]) * np.cos(4 * v[:, 1])
    return Mesh(v * (r * radius)[:, None] + np.asarray(center), f)


def union(*meshes: Mesh) -> Mesh:
    vs, fs, off = [], [], 0
    for m in meshes:
        vs.append(m.vertices)
        fs.append(m.faces + off)
        off += m.n_vertices
    return Mesh(np.vstack(vs), np.vstack(fs))


def write_obj(path, vertices, polygons) -> None:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float).tolist()]
    lines += ["f " + " ".join(str(int(i) + 1) for i in p) for p in polygons]
    path.write_text("\n".join(lines) + "\n")


def quad_cube(n: int = 8):
    """A closed cube surface of n x n quads per side: (V, 3) float64 and a list of quads."""
    index: dict[tuple[int, int, int], int] = {}
    verts: list[tuple[int, int, int]] = []

    def vid(p):
        if p not in index:
            index[p] = len(verts)
            verts.append(p)
        return index[p]

    quads = []
    for axis in range(3):
        for side in (0, n):
            u, w = [a for a in range(3) if a != axis]
            for i in range(n):
                for j in range(n):
                    corners = []
                    for di, dj in ((0, 0), (1, 0), (1, 1), (0, 1)):
                        p = [0, 0, 0]
                        p[axis], p[u], p[w] = side, i + di, j + dj
                        corners.append(vid(tuple(p)))
                    # outward winding: flip on the low side or for odd axis permutations
                    flip = (side == 0) != (axis == 1)
                    quads.append(corners[::-1] if flip else corners)
    return np.asarray(verts, dtype=np.float64) / n, quads


def pentagonal_prism(center, radius=0.2, height=0.3):
    """Two pentagon caps and five quad sides, outward wound."""
    a = 2 * np.pi * np.arange(5) / 5
    ring = np.c_[radius * np.cos(a), radius * np.sin(a), np.zeros(5)]
    v = np.vstack([ring, ring + [0, 0, height]]) + np.asarray(center)
    polys = [list(range(4, -1, -1)), list(range(5, 10))]
    polys += [[i, (i + 1) % 5, 5 + (i + 1) % 5, 5 + i] for i in range(5)]
    return v, polys


# --- one mesh per defect class (also used by tests/test_new_user.py) -------------------------


def holes_mesh() -> Mesh:
    m = bumpy(3)
    keep = np.ones(m.n_faces, dtype=bool)
    keep[[0, 1, 2, 300, 301, 600]] = False  # a few separate holes
    return Mesh(m.vertices, m.faces[keep])


def many_components_mesh() -> Mesh:
    return union(*[bumpy(1, center=(3.0 * (i % 4), 3.0 * (i // 4), 0.0), radius=0.8)
                   for i in range(12)])


def degenerate_and_duplicate_faces_mesh() -> Mesh:
    m = bumpy(2)
    f = m.faces
    # repeated indices, then the same vertex sets as faces 0, 5 (rotated) and 7
    extra = np.array([[0, 0, 1], [2, 3, 3], f[0], f[5][[1, 2, 0]], f[7]])
    # zero-area faces: three collinear points, three coincident points
    n = m.n_vertices
    v = np.vstack([m.vertices, [[0.2, 0.2, 1.3], [0.3, 0.3, 1.3], [0.4, 0.4, 1.3]],
                   [[0.0, 0.0, 1.4]] * 3])
    return Mesh(v, np.vstack([f, extra, [[n, n + 1, n + 2], [n + 3, n + 4, n + 5]]]))


def unreferenced_vertices_mesh() -> Mesh:
    m = bumpy(2)
    far = np.random.default_rng(0).normal(size=(50, 3)) * 100.0
    return Mesh(np.vstack([m.vertices, far]), m.faces)


def inconsistent_winding_mesh() -> Mesh:
    m = bumpy(2)
    f = m.faces.copy()
    f[::2] = f[::2, ::-1]
    return Mesh(m.vertices, f)


def duplicate_vertices_mesh() -> Mesh:
    """Every vertex of the upper half stored twice; the upper faces use the copies (a seam)."""
    m = bumpy(2)
    n = m.n_vertices
    upper = m.vertices[m.faces].mean(axis=1)[:, 2] > 0
    f = m.faces.copy()
    f[upper] += n
    return Mesh(np.vstack([m.vertices, m.vertices]), f)


def triangle_soup_mesh() -> Mesh:
    """Three vertices of its own for every face, as some exporters write."""
    m = bumpy(2)
    return Mesh(m.vertices[m.faces.ravel()], np.arange(3 * m.n_faces).reshape(-1, 3))


def tiny_components_mesh() -> Mesh:
    tris = [Mesh(np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]) + [1.5 + 0.3 * i, 0, 0],
                 np.array([[0, 1, 2]])) for i in range(6)]
    return union(bumpy(3), *tris)


def cube_mesh() -> Mesh:
    v, quads = quad_cube(1)
    return Mesh(v, np.array([[q[0], q[1], q[2]] for q in quads]
                            + [[q[0], q[2], q[3]] for q in quads]))


def icosahedron_mesh() -> Mesh:
    return Mesh(*icosphere(0))


def non_manifold_edge_mesh() -> Mesh:
    m = bumpy(2)
    a, b = m.faces[0, 0], m.faces[0, 1]
    apex = m.vertices[[a, b]].mean(axis=0) * 1.5  # a fin on an existing edge
    v = np.vstack([m.vertices, apex])
    return Mesh(v, np.vstack([m.faces, [[a, b, len(v) - 1]]]))


def non_manifold_vertex_mesh() -> Mesh:
    s1, s2 = bumpy(2), bumpy(2, center=(2.0, 0.0, 0.0))
    both = union(s1, s2)
    # weld the +x pole of s1 to the -x pole of s2: two closed pieces touching at one vertex
    i = int(np.argmax(s1.vertices[:, 0]))
    j = int(np.argmin(s2.vertices[:, 0])) + s1.n_vertices
    v = both.vertices.copy()
    v[j] = v[i]
    return Mesh(v, np.where(both.faces == j, i, both.faces))


def quads_and_polygons_mesh(tmp_path: Path) -> Mesh:
    v, quads = quad_cube(8)
    pv, polys = pentagonal_prism(center=(0.5, 0.5, 1.3))
    polys = [[i + len(v) for i in p] for p in polys]
    path = tmp_path / "poly.obj"
    write_obj(path, np.vstack([v, pv]), quads + polys)
    return load_mesh(path)


# --- checks -----------------------------------------------------------------------------------


def assert_sane(original: Mesh, cfg: CompressConfig = CFG, max_rel_error: float = 0.02) -> None:
    """Compress, decode and check the reconstruction against ``original``."""
    enc = compress(original, cfg)
    assert enc.n_bytes <= cfg.size
    assert info(enc.data)["codec"] == enc.codec
    out = decompress(enc.data)
    assert out.n_faces > 0 and np.isfinite(out.vertices).all()
    assert out.faces.min() >= 0 and out.faces.max() < out.n_vertices
    used = original.vertices[np.unique(original.faces)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    assert np.all(out.vertices.min(axis=0) >= lo - 0.1 * diag)
    assert np.all(out.vertices.max(axis=0) <= hi + 0.1 * diag)
    # d_pm is in the original's unit frame (largest bbox side 1).
    assert evaluate(original, out, samples=5000).d_pm < max_rel_error


def assert_sane_or_clear(mesh: Mesh, exc_type, words) -> None:
    """A valid output (the codec repairs the defect) or ``exc_type`` naming it; nothing else."""
    try:
        compress(mesh, CFG)
    except NMCError as e:
        assert isinstance(e, exc_type), f"{type(e).__name__}: {e}"
        assert any(w in str(e).lower() for w in words), str(e)
        return
    assert_sane(mesh)


def assert_clear(exc_type, words, fn, *args):
    with pytest.raises(exc_type) as ei:
        fn(*args)
    msg = str(ei.value).lower()
    assert any(w in msg for w in words), msg


# --- cases ------------------------------------------------------------------------------------


def test_open_mesh_with_holes():
    assert_sane(holes_mesh())


def test_many_components():
    assert_sane(many_components_mesh())


def test_degenerate_and_duplicate_faces():
    m = bumpy(2)
    f = m.faces
    # repeated indices, then the same vertex sets as faces 0, 5 (rotated) and 7
    extra = np.array([[0, 0, 1], [2, 3, 3], f[0], f[5][[1, 2, 0]], f[7]])
    # a zero-area face with distinct indices: three collinear points
    n = m.n_vertices
    v = np.vstack([m.vertices, [[0.2, 0.2, 1.3], [0.3, 0.3, 1.3], [0.4, 0.4, 1.3]]])
    assert_sane(Mesh(v, np.vstack([f, extra, [[n, n + 1, n + 2]]])))


def _coincident_face_mesh() -> Mesh:
    m = bumpy(2)
    n = m.n_vertices
    v = np.vstack([m.vertices, [[0.0, 0.0, 1.4]] * 3])
    return Mesh(v, np.vstack([m.faces, [[n, n + 1, n + 2]]]))


def test_zero_area_face_on_coincident_vertices():
    assert_sane(_coincident_face_mesh())


def test_zero_area_face_on_coincident_vertices_after_clean_mesh():
    cleaned, rep = clean_mesh(_coincident_face_mesh())
    assert rep.n_removed_degenerate == 1 and rep.n_removed_unreferenced == 3
    assert_sane(cleaned)


def test_unreferenced_vertices():
    assert_sane(unreferenced_vertices_mesh())


def test_inconsistent_winding():
    assert_sane_or_clear(inconsistent_winding_mesh(), NonManifoldError, ("orient",))


def test_quads_and_polygons_from_obj(tmp_path):
    m = quads_and_polygons_mesh(tmp_path)
    # quads -> 2 triangles, pentagons -> 3
    assert m.n_faces == 2 * 6 * 8 * 8 + 2 * 3 + 5 * 2
    assert_sane(m)


@pytest.mark.parametrize("which", ["cube", "icosahedron"])
def test_mesh_smaller_than_the_coarse_size(which):
    assert_sane(icosahedron_mesh() if which == "icosahedron" else cube_mesh())


def test_tiny_components_decimation_cannot_reduce():
    assert_sane(tiny_components_mesh())


def test_nan_and_inf_in_file(tmp_path):
    v, f = icosphere(1)
    v = v.copy()
    v[3] = [np.nan, 0.0, 0.0]
    v[7] = [0.0, np.inf, 0.0]
    path = tmp_path / "nan.obj"
    write_obj(path, v, f)
    assert_clear(InvalidCoordinatesError, ("nan", "infinite"), load_mesh, path)


def test_nan_and_inf_in_arrays():
    m = bumpy(2)
    v = m.vertices.copy()
    v[3, 0] = np.nan
    v[7, 1] = -np.inf
    assert_clear(MeshError, ("nan", "infinite", "infinity"), compress, Mesh(v, m.faces), CFG)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.obj"
    path.write_bytes(b"")
    assert_clear(EmptyMeshError, ("empty",), load_mesh, path)


def test_no_faces_in_arrays():
    assert_clear(EmptyMeshError, ("no faces",), compress,
                 Mesh(np.zeros((3, 3)), np.zeros((0, 3), np.int64)), CFG)


def test_non_manifold_edge():
    """NonManifoldError, or a valid output once the codec splits such edges (nmc.mesh.manifold)."""
    assert_sane_or_clear(non_manifold_edge_mesh(), NonManifoldError, ("non-manifold",))


def test_non_manifold_vertex():
    assert_sane_or_clear(non_manifold_vertex_mesh(), NonManifoldError, ("non-manifold", "fan"))

