"""Tests of the SSP ground-truth remesh and of the training-data assembly."""

from __future__ import annotations

import igl
import numpy as np
import pytest
from conftest import icosphere, shared_path
from test_decimate import grid, torus, two_spheres

from nmc.errors import ConfigError, GeometryError, NonManifoldError
from nmc.mesh.core import Mesh
from nmc.remesh import ssp_remesh, training_data


def _diag(v):
    return float(np.linalg.norm(v.max(0) - v.min(0)))


@pytest.mark.parametrize("make", [lambda: icosphere(3), torus, lambda: grid(12, True), two_spheres],
                         ids=["icosphere", "torus", "grid_hole", "two_spheres"])
def test_targets_lie_on_the_original_surface(make):
    v, f = make()
    mesh = Mesh(v, f)
    res = ssp_remesh(mesh, 40, 2, progress=False)
    sub = res.subdivision
    assert len(res.targets) == len(sub.vertices) == sub.level_sizes[-1]
    sq, _, _ = igl.point_mesh_squared_distance(res.targets, v, f)
    assert np.sqrt(sq.max()) <= 1e-9 * _diag(v)
    # the reported input faces and barycentrics reproduce the targets
    pts = np.einsum("ni,nij->nj", res.target_barycentric, v[f[res.target_face]])
    assert np.abs(pts - res.targets).max() <= 1e-12 * _diag(v)
    assert np.array_equal(res.displacements, res.targets - sub.vertices)
    # coarse vertices map to their own images; level meshes share them
    lv0 = res.level(0)
    assert lv0.n_vertices == res.coarse.n_vertices
    assert np.array_equal(lv0.vertices, res.targets[: res.coarse.n_vertices])


def test_training_data_layout_and_decoded_base_hook():
    v, f = icosphere(3)
    res = ssp_remesh(Mesh(v, f), 50, 2, progress=False)
    td = training_data(res)
    n = len(res.targets)
    assert td.positions.shape == td.targets.shape == td.displacements.shape == (n, 3)
    assert td.indptr.shape == (n + 1,) and td.indptr[-1] == len(td.indices)
    for i in range(0, n, 97):
        row = td.indices[td.indptr[i]:td.indptr[i + 1]]
        assert np.all(np.diff(row) > 0)
        assert np.allclose(td.edge_lengths[td.indptr[i]:td.indptr[i + 1]],
                           np.linalg.norm(td.positions[row] - td.positions[i], axis=1))
    assert np.array_equal(td.positions, res.subdivision.vertices)
    # a quantized base mesh: positions follow it, targets stay at the same SSP images
    step = 1e-3
    decoded = np.round(res.coarse.vertices / step) * step
    tq = training_data(res, decoded)
    assert np.allclose(tq.positions, res.subdivision.operator @ decoded)
    assert np.array_equal(tq.targets, td.targets)
    assert np.allclose(tq.displacements, td.targets - tq.positions)
    with pytest.raises(GeometryError):
        training_data(res, decoded[:-1])


def test_remesh_is_deterministic():
    v, f = torus()
    a = ssp_remesh(Mesh(v, f), 40, 1, progress=False)
    b = ssp_remesh(Mesh(v, f), 40, 1, progress=False)
    assert a.targets.tobytes() == b.targets.tobytes()
    assert a.coarse.faces.tobytes() == b.coarse.faces.tobytes()


def test_remesh_refuses_non_manifold_input():
    v, f = icosphere(1)
    v2 = np.vstack([v, [[0.0, 0.0, 3.0]]])
    f2 = np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]])
    with pytest.raises(NonManifoldError):
        ssp_remesh(Mesh(v2, f2), 10, 1, progress=False)


def test_golden_midpoint_bunny():
    golden = shared_path("golden", "ssp-midpoint-bunny")
    from scipy.spatial import cKDTree

    from nmc.decimate import coarse_to_fine, decimate, fine_points
    from nmc.mesh.io import load_mesh
    from nmc.subdivide import subdivide

    mesh = load_mesh(golden / "input_bunny.obj")
    diag = _diag(mesh.vertices)
    dec = decimate(mesh.vertices, mesh.faces, target_faces=500, cost="midpoint")
    sub = subdivide(dec.vertices, dec.faces, 2)
    m = coarse_to_fine(dec, sub.coarse_face, sub.barycentric)
    pts = fine_points(dec, m.face, m.barycentric)
    for level in range(3):
        ref = load_mesh(golden / f"output_s{level}.obj").vertices
        n = sub.level_sizes[level]
        assert n == len(ref)
        da, _ = cKDTree(ref).query(pts[:n])
        db, _ = cKDTree(pts[:n]).query(ref)
        assert max(da.max(), db.max()) <= 1e-6 * diag


def test_one_decimation_serves_several_levels():
    from nmc.decimate import decimate
    from nmc.remesh import remesh_from_decimation

    v, f = torus()
    dec = decimate(v, f, target_vertices=40)
    direct = ssp_remesh(Mesh(v, f), 40, 2, progress=False)
    for s in (1, 2):
        res = remesh_from_decimation(dec, s)
        assert res.subdivision.levels == s
        assert len(res.targets) == res.subdivision.level_sizes[-1]
    assert res.targets.tobytes() == direct.targets.tobytes()


def test_remesher_is_the_one_front_end_and_makes_the_input_manifold():
    """A non-manifold input that the plain routine refuses goes through the input path."""
    from nmc.prepare import prepare_input
    from nmc.remesh import Remesher

    v, f = icosphere(2)
    v2 = np.vstack([v * 5.0 + 3.0, [[3.0, 3.0, 20.0]]])
    f2 = np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]])  # a fin on one edge: non-manifold
    with pytest.raises(NonManifoldError):
        ssp_remesh(Mesh(v2, f2), 30, 1, progress=False)
    r = Remesher(Mesh(v2, f2))
    assert r.split and r.prepared.manifold_info.n_added_vertices > 0
    assert np.ptp(r.unit.vertices, axis=0).max() == pytest.approx(1.0)  # the unit frame
    res = r.remesh(30, 1, base_coding=None)
    assert res.coded is None and res.subdivision.levels == 1
    u = r.unit
    sq, _, _ = igl.point_mesh_squared_distance(res.targets, u.vertices, u.faces)
    assert np.sqrt(sq.max()) <= 1e-9
    pts = np.einsum("ni,nij->nj", res.target_barycentric, u.vertices[u.faces[res.target_face]])
    assert np.abs(pts - res.targets).max() <= 1e-12
    assert prepare_input(r.prepared) is r.prepared


def test_remesh_from_a_decoded_base_mesh():
    """The same routine with a coded base: subdivide the decoded mesh, same SSP images."""
    from nmc.basemesh import code_base_mesh
    from nmc.decimate import decimate
    from nmc.remesh import Remesher, remesh_from_decimation

    v, f = torus()
    mesh = Mesh(v, f)
    r = Remesher(mesh)
    coded_rm = r.remesh(40, 2, "draco", 12)
    plain = r.remesh(40, 2, base_coding=None)
    assert coded_rm.coded is not None and coded_rm.coded.bits == 12
    assert np.array_equal(coded_rm.coarse.vertices, coded_rm.coded.vertices)
    # positions follow the decoded (quantized) base, targets stay on the surface, near the
    # unquantized remesh's
    sq, _, _ = igl.point_mesh_squared_distance(coded_rm.targets, r.unit.vertices, r.unit.faces)
    assert np.sqrt(sq.max()) <= 1e-9
    assert not np.array_equal(coded_rm.positions, plain.positions[: len(coded_rm.positions)])
    step = 1.0 / (2**12 - 1)
    assert np.abs(np.sort(coded_rm.coarse.vertices, axis=0)
                  - np.sort(plain.coarse.vertices, axis=0)).max() <= step
    # the routine on a fresh decimation of the same unit mesh gives the same remesh
    dec = decimate(r.unit.vertices, r.unit.faces, target_vertices=40)
    again = remesh_from_decimation(dec, 2, code_base_mesh(dec.vertices, dec.faces, "draco", 12))
    assert again.targets.tobytes() == coded_rm.targets.tobytes()
    with pytest.raises(ConfigError, match="targets"):
        r.remesh(40, 2, targets="sideways")


def test_bad_input_is_refused_by_the_input_path():
    from nmc.errors import EmptyMeshError, InvalidCoordinatesError, InvalidFaceIndexError
    from nmc.prepare import prepare_input

    v, f = icosphere(1)
    with pytest.raises(EmptyMeshError, match="no faces"):
        prepare_input(Mesh(v, np.zeros((0, 3), np.int64)))
    bad = v.copy()
    bad[f[0, 0]] = np.nan
    with pytest.raises(InvalidCoordinatesError, match="NaN"):
        prepare_input(Mesh(bad, f))
    p = prepare_input(Mesh(v, f), manifold=False)
    assert p.manifold_info is None and not p.split
    assert p.frame.apply(v).tobytes() == p.unit.vertices.tobytes()
    with pytest.raises(InvalidFaceIndexError, match="face indices"):
        prepare_input(Mesh(v, f + 1))


def test_prefetch_makes_every_count_in_one_run(monkeypatch):
    """Remesher.prefetch decimates once for all counts; each equals its own decimation."""
    import nmc.remesh as remesh_mod
    from nmc.decimate import decimate
    from nmc.remesh import Remesher

    v, f = torus(40, 20)
    runs = []
    real = remesh_mod.decimate_ladder
    monkeypatch.setattr(remesh_mod, "decimate_ladder",
                        lambda *a, **k: runs.append(a[2]) or real(*a, **k))
    rem = Remesher(Mesh(v, f))
    rem.prefetch([200, 60, 120])
    rem.prefetch([60, 200])  # cached: no second run
    assert runs == [[60, 120, 200]]
    for n in (60, 120, 200):
        want = decimate(rem.unit.vertices, rem.unit.faces, target_vertices=n)
        got = rem.decimation(n)[0]
        assert np.array_equal(got.vertices, want.vertices)
        assert np.array_equal(got.faces, want.faces)
        assert np.array_equal(got.labels, want.labels)
    assert runs == [[60, 120, 200]]
