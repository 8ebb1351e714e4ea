"""Tests of nmc.mesh.inspect: exact counts on hand-built meshes, a loop reference, cleaning."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from conftest import icosphere, shared_path

from nmc.mesh.core import Mesh
from nmc.mesh.inspect import (
    clean_mesh,
    describe_file,
    format_report,
    inspect_file,
    inspect_mesh,
)
from nmc.mesh.io import save_mesh


def cone(apex_z: float, n: int = 6, flip: bool = False, offset: int = 0):
    """A closed cone: apex, n rim vertices at z=0, rim centre; (V, 3), (F, 3)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.vstack([[0, 0, apex_z], np.c_[np.cos(t), np.sin(t), np.zeros(n)], [0, 0, 0]])
    i = np.arange(n)
    side = np.c_[np.zeros(n, int), 1 + i, 1 + (i + 1) % n]
    base = np.c_[np.full(n, n + 1), 1 + (i + 1) % n, 1 + i]
    f = np.vstack([side, base])
    if (apex_z < 0) != flip:
        f = f[:, ::-1]
    return v, f + offset


def test_icosphere_is_watertight():
    v, f = icosphere(2)
    r = inspect_mesh(Mesh(v, f))
    assert (r.n_vertices, r.n_faces, r.n_edges) == (162, 320, 480)
    assert r.is_closed and r.is_manifold and r.is_watertight and not r.inconsistent_winding
    assert r.n_components == r.n_edge_components == 1
    assert r.euler_characteristic == 2
    assert r.n_boundary_edges == r.n_nonmanifold_edges == r.n_nonmanifold_vertices == 0
    assert r.n_degenerate_faces == r.n_duplicate_faces == r.n_duplicate_vertices == 0
    np.testing.assert_allclose(r.bbox_min, v.min(0))
    assert 3.5 < r.signed_volume < 4 * np.pi / 3  # inscribed in the unit ball, outward
    assert inspect_mesh(Mesh(v, f[:, ::-1])).signed_volume == pytest.approx(-r.signed_volume)
    assert "outward" in format_report(r)
    json.dumps(r.to_dict())


def test_two_cones_sharing_apex():
    v1, f1 = cone(1.0)
    v2, f2 = cone(-1.0, offset=len(v1) - 1)  # reuse apex 0: drop cone 2's own apex
    v2 = v2[1:]
    f2 = np.where(f2 == len(v1) - 1, 0, f2)
    r = inspect_mesh(Mesh(np.vstack([v1, v2]), np.vstack([f1, f2])))
    assert r.n_nonmanifold_vertices == 1 and r.nonmanifold_vertex_sample == [0]
    assert r.n_nonmanifold_edges == 0 and r.n_boundary_edges == 0
    assert r.n_components == 1 and r.n_edge_components == 2
    assert r.is_closed and not r.is_manifold and not r.is_watertight
    assert not r.inconsistent_winding


def test_three_faces_on_one_edge():
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    r = inspect_mesh(Mesh(v, f))
    assert r.n_nonmanifold_edges == 1 and r.nonmanifold_edge_sample == [(0, 1)]
    assert r.n_boundary_edges == 6 and r.n_edges == 7
    assert not r.is_manifold and not r.is_closed
    assert "(0, 1)" in format_report(r)


def test_flipped_face_is_inconsistent():
    v, f = icosphere(1)
    f = f.copy()
    f[7] = f[7, ::-1]
    r = inspect_mesh(Mesh(v, f))
    assert r.inconsistent_winding and r.n_inconsistent_edges == 3
    assert r.is_watertight  # orientation is reported separately


def test_degenerate_duplicate_unreferenced():
    v = np.array([
        [0, 0, 0], [1, 0, 0], [0, 1, 0],  # a real triangle
        [2, 0, 0], [3, 0, 0],  # collinear with vertex 1 -> zero area
        [0, 1, 0],  # same position as vertex 2
        [9, 9, 9],  # unreferenced
    ], float)  # fmt: skip
    f = np.array([
        [0, 1, 2],
        [1, 3, 4],  # zero area
        [0, 0, 1],  # repeated index
        [2, 0, 1],  # duplicate of face 0 (same vertex set, same winding)
        [1, 0, 2],  # duplicate of face 0 (opposite winding)
    ])  # fmt: skip
    r = inspect_mesh(Mesh(v, f))
    assert r.n_unreferenced_vertices == 2  # vertices 5 and 6
    assert r.n_zero_area_faces == 1 and r.n_repeated_index_faces == 1
    assert r.n_degenerate_faces == 2
    assert r.n_duplicate_faces == 2 and r.n_duplicate_vertices == 1
    np.testing.assert_array_equal(r.bbox_max, [3, 1, 0])  # the unreferenced vertex is left out


def test_tiny_but_real_face_is_not_degenerate():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.5, 1e-6], [0.5, 0.5, 0]], float)
    # face 1: vertex 3 lifted 1e-6 off the edge 1-2 (area ~ 7e-7, real); face 2: exactly collinear
    r = inspect_mesh(Mesh(v, [[0, 1, 2], [1, 2, 3], [1, 2, 4]]))
    assert r.n_zero_area_faces == 1
    r2 = inspect_mesh(Mesh(v, [[0, 1, 2], [1, 2, 3], [1, 2, 4]]), area_rel_tol=1e-5)
    assert r2.n_zero_area_faces == 2


# --- a loop-based reference on random meshes -------------------------------------------------


def _naive(v, f):
    """Edge counts, non-manifold vertices and winding by plain Python loops."""
    edge_faces = defaultdict(list)
    for fi, t in enumerate(f.tolist()):
        if len(set(t)) < 3:
            continue
        for k in range(3):
            a, b = t[k], t[(k + 1) % 3]
            edge_faces[(min(a, b), max(a, b))].append((fi, a < b))
    boundary = sum(len(x) == 1 for x in edge_faces.values())
    nm_edges = sum(len(x) > 2 for x in edge_faces.values())
    incons = sum(len(x) == 2 and x[0][1] == x[1][1] for x in edge_faces.values())
    vert_faces = defaultdict(set)
    for fi, t in enumerate(f.tolist()):
        if len(set(t)) == 3:
            for a in t:
                vert_faces[a].add(fi)
    nm_verts = 0
    for a, fs in vert_faces.items():
        # fans: faces around a linked by an edge (a, b) they share
        fs = sorted(fs)
        parent = {x: x for x in fs}

        def find(x, parent=parent):
            while parent[x] != x:
                x = parent[x]
            return x

        for (p, q), lst in edge_faces.items():
            if a in (p, q):
                ids = [fi for fi, _ in lst]
                for x in ids[1:]:
                    parent[find(x)] = find(ids[0])
        nm_verts += len({find(x) for x in fs}) > 1
    return boundary, nm_edges, nm_verts, incons


@pytest.mark.parametrize("seed", range(6))
def test_against_loop_reference(seed):
    rng = np.random.default_rng(seed)
    v, f = icosphere(1)
    f = f[rng.random(len(f)) < 0.8]  # holes
    f = np.vstack([f, rng.integers(0, len(v), size=(6, 3))])  # random extra faces
    flip = rng.random(len(f)) < 0.1
    f[flip] = f[flip, ::-1]
    r = inspect_mesh(Mesh(v, f))
    b, nme, nmv, inc = _naive(v, f)
    assert (r.n_boundary_edges, r.n_nonmanifold_edges, r.n_nonmanifold_vertices,
            r.n_inconsistent_edges) == (b, nme, nmv, inc)


# --- cleaning -------------------------------------------------------------------------------


def test_clean_mesh_maps():
    v = np.array([[0, 0, 0], [9, 9, 9], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]], float)
    f = np.array([
        [0, 2, 3],
        [2, 2, 3],  # repeated index
        [3, 0, 2],  # duplicate of face 0
        [4, 5, 3],  # uses vertex 4, a copy of vertex 2
    ])  # fmt: skip
    m, rep = clean_mesh(Mesh(v, f))
    assert (rep.n_removed_degenerate, rep.n_removed_duplicate_faces,
            rep.n_removed_unreferenced, rep.n_merged_vertices) == (1, 1, 1, 0)
    np.testing.assert_array_equal(rep.kept_faces, [0, 3])
    np.testing.assert_array_equal(rep.face_map, [0, -1, -1, 1])
    np.testing.assert_array_equal(rep.vertex_map, [0, -1, 1, 2, 3, 4])
    np.testing.assert_array_equal(m.vertices, v[rep.kept_vertices])
    for old, new in enumerate(rep.face_map):
        if new >= 0:
            np.testing.assert_array_equal(m.faces[new], rep.vertex_map[f[old]])

    m2, rep2 = clean_mesh(Mesh(v, f), merge_duplicate_vertices=True)
    assert rep2.n_merged_vertices == 1 and m2.n_vertices == 4
    np.testing.assert_array_equal(rep2.vertex_map, [0, -1, 1, 2, 1, 3])
    np.testing.assert_array_equal(m2.faces, [[0, 1, 2], [1, 3, 2]])
    np.testing.assert_array_equal(m2.vertices[rep2.vertex_map[4]], v[4])
    json.dumps(rep2.to_dict())

    m3, rep3 = clean_mesh(Mesh(v, f), remove_unreferenced=False, remove_degenerate=False,
                          remove_duplicate_faces=False)
    np.testing.assert_array_equal(m3.vertices, v)
    np.testing.assert_array_equal(m3.faces, f)


def test_clean_result_inspects_clean():
    v1, f1 = cone(1.0)
    v = np.vstack([v1, v1[:2]])  # two duplicate positions, unreferenced
    f = np.vstack([f1, f1[:3], [[0, 0, 1]]])
    m, _ = clean_mesh(Mesh(v, f), merge_duplicate_vertices=True)
    r = inspect_mesh(m)
    assert (r.n_unreferenced_vertices, r.n_degenerate_faces, r.n_duplicate_faces,
            r.n_duplicate_vertices) == (0, 0, 0, 0)
    assert r.is_watertight and m.n_faces == len(f1)


def test_describe_file(tmp_path):
    v, f = icosphere(1)
    p = save_mesh(tmp_path / "s.ply", (v, f))
    text = describe_file(p)
    assert "watertight: yes" in text and "80" in text and str(p) in text
    d = json.loads(describe_file(p, as_json=True))
    assert d["n_faces"] == 80 and d["is_watertight"] and d["source"] == str(p)
    assert inspect_file(p).n_vertices == 42


# --- shared meshes --------------------------------------------------------------------------


@pytest.mark.shared
def test_shared_bunny_and_igea():
    r = inspect_file(shared_path("meshes", "stanford-bunny.obj"))
    assert r.n_unreferenced_vertices == 1113 and r.n_boundary_edges == 223
    assert r.n_components == 1 and r.n_nonmanifold_edges == 0
    g = inspect_file(shared_path("meshes", "igea.ply"))
    # strips decoded with alternating winding give a closed, consistently oriented surface
    assert g.is_watertight and not g.inconsistent_winding and g.n_components == 1


@pytest.mark.shared
def test_shared_dragon_zero_area_faces():
    r = inspect_file(shared_path("meshes", "stanford_dragon.drc"))
    assert r.n_faces == 871306 and r.n_zero_area_faces == 105118


# --- `nmc inspect` in a subprocess ------------------------------------------------------------


def _nmc(*args: str):
    import os
    import subprocess
    import sys

    import nmc

    env = dict(os.environ)
    src = str(Path(nmc.__file__).resolve().parents[1])
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "nmc", *args], capture_output=True, text=True,
                          env=env, timeout=120)


def _fin_and_junk_obj(path: Path) -> Mesh:
    """Two triangles in a plane, a fin on their shared edge (3 faces on it), a repeated-index
    face, two duplicate faces and two unreferenced vertices; written as OBJ."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1],
                  [5, 5, 5], [6, 6, 6]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [2, 2, 0], [2, 1, 0], [0, 2, 1]])
    text = "".join(f"v {x} {y} {z}\n" for x, y, z in v)
    text += "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    path.write_text(text)
    return Mesh(v, f)


def test_cli_inspect_says_what_compress_does(tmp_path):
    from nmc.mesh.repair import repair

    p = tmp_path / "fin.obj"
    mesh = _fin_and_junk_obj(p)
    res = _nmc("inspect", str(p))
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert "repair it first" not in out and "clean_mesh" not in out
    assert ("note: compress will split the 1 non-manifold edge and 2 vertices into manifold "
            "pieces (2 vertex copies added") in out
    assert ("note: compress will drop the 1 face with a repeated vertex, 2 duplicate faces, "
            "2 unreferenced vertices") in out
    # and that is what compress's repair does
    fixed, rep = repair(mesh)
    r = inspect_mesh(fixed)
    assert r.is_manifold and not r.inconsistent_winding
    assert rep.manifold.n_dropped_faces == 1 + 2 and rep.n_removed_unreferenced == 2
    assert rep.manifold.n_nonmanifold_edges == 1


def test_cli_inspect_clean_mesh_has_no_notes(tmp_path):
    v, f = icosphere(1)
    p = save_mesh(tmp_path / "s.obj", (v, f))
    res = _nmc("inspect", str(p))
    assert res.returncode == 0 and "note:" not in res.stdout


def test_cli_inspect_obj_errors_count_from_one(tmp_path):
    p = tmp_path / "bad.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\n")
    res = _nmc("inspect", str(p))
    assert res.returncode != 0
    assert "line 5, face 2: refers to vertex 7, but the file has vertices 1..3" in res.stderr
    q = tmp_path / "nan.obj"
    q.write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nf 1 2 3\n")
    res = _nmc("inspect", str(q))
    assert res.returncode != 0 and "line 3, vertex 3 = [0.0, nan, 0.0]" in res.stderr
