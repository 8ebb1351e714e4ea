"""Tests of the SSP ground-truth remesh and of the training-data assembly."""

from __future__ import annotations

import igl
import numpy as np
import pytest
from conftest import icosphere, shared_path
from test_decimate import grid, torus, two_spheres

from nmc.errors import GeometryError, NonManifoldError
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
