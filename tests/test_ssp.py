"""Tests of the SSP collapse: joint LSCM, rejection rules, collapse records and the query maps."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere
from test_decimate import grid, torus, two_spheres

from nmc.decimate import (
    SSPConfig,
    coarse_points,
    coarse_to_fine,
    decimate,
    fine_points,
    fine_to_coarse,
    vertex_queries,
)
from nmc.decimate import flatten as FL
from nmc.decimate import ssp as S
from nmc.decimate.query import _raise
from nmc.errors import GeometryError


def _flatten(V, F, s, d, p, s_bnd=False, d_bnd=False, edge_bnd=False):
    """Run the joint flattening on a hand-made patch whose local labels are 0..k-1."""
    k = len(V)
    post = np.array([[s if x == d else x for x in t] for t in F if not (s in t and d in t)])
    patch = FL.Patch(k, F, len(F), post, len(post), V, np.asarray(p, float), s, d, s_bnd, d_bnd,
                     edge_bnd)
    ws = FL.new_workspace(k)
    res = FL.flatten(patch, FL.Limits(0.3, 1e-10, 1e-10, 0.01), ws)
    return res.code, res.new_slot, ws.phi_best


def _planar_patch(seed=1):
    rng = np.random.default_rng(seed)
    ang = np.linspace(0, 2 * np.pi, 7)[:-1]
    V = [[0, 0, 0]] + [[np.cos(a), np.sin(a), 0] for a in ang]
    V += [[2 * np.cos(-0.5), 2 * np.sin(-0.5), 0], [2, 0.3, 0]]
    V += [[2 * np.cos(0.6), 2 * np.sin(0.6), 0]]
    V = np.array(V, float) + rng.normal(0, 0.05, (10, 3)) * [1, 1, 0]
    F = [[0, i, i % 6 + 1] for i in range(1, 7)] + [[1, 6, 7], [1, 7, 8], [1, 8, 9], [1, 9, 2]]
    return V, np.array(F, dtype=np.int64)


def test_planar_patch_flattens_to_a_similarity():
    V, F = _planar_patch()
    rot = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]
    rot *= np.sign(np.linalg.det(rot))
    p = V[[0, 1]].mean(0)
    code, slot, phi = _flatten(V @ rot.T, F, 0, 1, p @ rot.T)
    assert code == 0 and slot == len(V)
    k = len(V)
    uv = phi[: 2 * k].reshape(k, 2)
    z = V[:, 0] + 1j * V[:, 1]
    w = uv[:, 0] + 1j * uv[:, 1]
    A = np.c_[z, np.ones(k)]
    sol = np.linalg.lstsq(A, w, rcond=None)[0]
    assert np.abs(A @ sol - w).max() < 1e-12  # complex-linear: orientation-preserving similarity
    assert np.allclose(uv[0], 0) and np.allclose(uv[1], [0, 1])
    new = phi[2 * k] + 1j * phi[2 * k + 1]
    assert abs(sol[0] * (p[0] + 1j * p[1]) + sol[1] - new) < 1e-12


def test_folded_ring_is_rejected():
    V, F = _planar_patch()
    V[4, 2] = 0.0
    # Placing the merged vertex far outside the ring folds the post patch.
    code, _, _ = _flatten(V, F, 0, 1, [6.0, -5.0, 0.0])
    assert code != 0
    assert S.REJECT_NAMES[code] in ("uv_area", "uv_angle_sum", "uv_quality", "uv_nan")


def _record_checks(dec):
    """Structural and geometric validity of every collapse record."""
    assert np.all(np.diff(dec.label_off) >= 3) and np.all(np.diff(dec.face_off) >= 3)
    for r in range(dec.n_records):
        lab = dec.labels[dec.label_off[r]:dec.label_off[r + 1]]
        uv = dec.uv[dec.label_off[r]:dec.label_off[r + 1]]
        fid = dec.face_ids[dec.face_off[r]:dec.face_off[r + 1]]
        fl = dec.face_local[dec.face_off[r]:dec.face_off[r + 1]].astype(np.int64)
        b0, b1 = dec.b[r]
        assert np.all(np.diff(lab) > 0) and np.all(np.diff(fid) > 0)
        assert 0 <= b0 < b1 < len(lab)
        assert np.allclose(uv[b0], 0, atol=0) and np.allclose(uv[b1], [0, 1], atol=0)
        t = uv[fl]
        cross = ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                 - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))
        assert cross.min() >= 1e-10  # no inverted or degenerate pre UV triangle
        keep = ~((fl == b0).any(1) & (fl == b1).any(1))
        post = np.where(fl[keep] == b1, b0, fl[keep])
        uvp = uv.copy()
        uvp[b0] = dec.new_uv[r]
        tp = uvp[post]
        crp = ((tp[:, 1, 0] - tp[:, 0, 0]) * (tp[:, 2, 1] - tp[:, 0, 1])
               - (tp[:, 2, 0] - tp[:, 0, 0]) * (tp[:, 1, 1] - tp[:, 0, 1]))
        assert crp.min() >= 1e-10  # no inverted post UV triangle
        assert abs(cross.sum() - crp.sum()) < 1e-12 * cross.sum()  # same polygon area
    # face -> record index ascending per face
    for f in range(len(dec.fine_faces)):
        recs = dec.face_rec[dec.face_rec_off[f]:dec.face_rec_off[f + 1]]
        assert np.all(np.diff(recs) > 0)


MESHES = {
    "icosphere": lambda: icosphere(3),
    "torus": torus,
    "grid_hole": lambda: grid(14, hole=True),
    "two_spheres": two_spheres,
    "holed_components": lambda: _two_holed_grids(),
}


def _two_holed_grids():
    """Two separate bordered grids with a hole each: several components and several loops."""
    v, f = grid(12, hole=True)
    v2 = v + [0.0, 0.0, 0.5]
    v2[:, 2] += 0.05 * np.sin(3 * v[:, 0])
    return np.vstack([v, v2]), np.vstack([f, f + len(v)])


@pytest.mark.parametrize("name", list(MESHES))
def test_records_valid_and_maps_round_trip(name):
    v, f = MESHES[name]()
    dec = decimate(v, f, target_vertices=40, config=SSPConfig(boundary_quality=0.1))
    assert dec.reached
    _record_checks(dec)
    # fine -> coarse -> fine reproduces every original vertex
    fq, bq = vertex_queries(dec.fine_faces, len(dec.fine_vertices))
    c = fine_to_coarse(dec, fq, bq)
    back = coarse_to_fine(dec, c.face, c.barycentric)
    assert np.abs(fine_points(dec, back.face, back.barycentric) - dec.fine_vertices).max() < 1e-12
    # coarse -> fine -> coarse reproduces random coarse points
    rng = np.random.default_rng(0)
    g = rng.integers(0, len(dec.faces), 2000)
    b = rng.dirichlet([1, 1, 1], 2000)
    m = coarse_to_fine(dec, g, b)
    assert np.all(m.barycentric >= 0) and np.allclose(m.barycentric.sum(1), 1, atol=1e-15)
    again = fine_to_coarse(dec, m.face, m.barycentric)
    diff = coarse_points(dec, g, b) - coarse_points(dec, again.face, again.barycentric)
    assert np.abs(diff).max() < 1e-12
    assert m.worst_clamp < 1e-12 and c.worst_clamp < 1e-12


def test_shared_coarse_edge_point_maps_to_the_same_target():
    v, f = torus()
    dec = decimate(v, f, target_vertices=50)
    # the midpoint of coarse edge (a, b) seen from both of its faces
    F = dec.faces
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    fid = np.tile(np.arange(len(F)), 3)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, fid = e[order], fid[order]
    same = np.flatnonzero((e[1:] == e[:-1]).all(1))
    pts = []
    for side in (0, 1):
        faces = fid[same + side]
        bary = (F[faces][:, :, None] == e[same][:, None, :]).any(2) * 0.5
        m = coarse_to_fine(dec, faces, bary)
        pts.append(fine_points(dec, m.face, m.barycentric))
    assert np.abs(pts[0] - pts[1]).max() < 1e-12


def test_flat_grid_targets_stay_in_plane():
    v, f = grid(20)
    dec = decimate(v, f, target_vertices=30, config=SSPConfig(boundary_quality=0.1))
    rng = np.random.default_rng(1)
    g = rng.integers(0, len(dec.faces), 5000)
    m = coarse_to_fine(dec, g, rng.dirichlet([1, 1, 1], 5000))
    pts = fine_points(dec, m.face, m.barycentric)
    assert np.all(pts[:, 2] == 0.0)
    t = dec.vertices[dec.faces]
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()
    assert abs(area - 1.0) < 1e-6
    assert np.abs(dec.vertices[:, 2]).max() < 1e-12


def test_boundary_quality_rule_can_stall():
    # an open cylinder: its rims cannot be coarsened under the strict 3D-quality rule
    n, m = 64, 32
    a, h = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.linspace(0, 3, m), indexing="ij")
    v = np.c_[np.cos(a).ravel(), np.sin(a).ravel(), h.ravel()]
    idx = np.arange(n * m).reshape(n, m)
    i, j = np.meshgrid(np.arange(n), np.arange(m - 1), indexing="ij")
    p, q = idx[i, j].ravel(), idx[(i + 1) % n, j].ravel()
    r, s = idx[(i + 1) % n, j + 1].ravel(), idx[i, j + 1].ravel()
    f = np.concatenate([np.c_[p, q, r], np.c_[p, r, s]])
    strict = decimate(v, f, target_faces=50)
    relaxed = decimate(v, f, target_faces=50, config=SSPConfig(boundary_quality=0.1))
    assert not strict.reached and strict.rejections["boundary_3d_quality"] > 0
    assert len(strict.faces) == 134  # the reference method stalls here too (SSP spec §3.6)
    assert relaxed.reached and len(relaxed.faces) <= 50


def test_clamp_beyond_tolerance_raises():
    with pytest.raises(GeometryError, match="clamped"):
        _raise(0, 0, 1e-6, "coarse->fine")
    with pytest.raises(GeometryError, match="location failed"):
        _raise(1, 3, 0.0, "coarse->fine")


def test_query_rejects_bad_input():
    v, f = icosphere(2)
    dec = decimate(v, f, target_vertices=30)
    with pytest.raises(GeometryError):
        coarse_to_fine(dec, np.array([len(dec.faces)]), np.array([[1.0, 0, 0]]))
    with pytest.raises(GeometryError):
        fine_to_coarse(dec, np.array([0, 1]), np.array([[1.0, 0, 0]]))


def _quantized_torus():
    """A torus with one coincident vertex pair and one collinear (zero-area) face, as position
    quantization leaves them; the other faces are unchanged."""
    v, f = torus()
    v = v.copy()
    a, b = f[0, 0], f[0, 1]
    v[b] = v[a]  # edge (a, b) has zero length: two zero-area faces
    p, q, r = f[100]
    v[q] = 0.5 * (v[p] + v[r])  # face 100 is a segment
    return v, f


def test_quantized_input_is_welded_and_degenerate_faces_collapse():
    v, f = _quantized_torus()
    dec = decimate(v, f, target_vertices=40)
    assert dec.reached and dec.welded == 1
    assert len(dec.fine_faces) == len(f) - 2
    # the welded mesh is the same point set: every input vertex has a survivor at its position
    assert np.array_equal(dec.fine_vertices[dec.input_to_fine], v)
    # the collinear face took part in a collapse (it has records and no coarse face)
    deg = int(np.flatnonzero(dec.fine_face_ids == 100)[0])
    assert dec.face_rec_off[deg + 1] > dec.face_rec_off[deg]
    assert dec.face_to_coarse[deg] == -1
    pre, post = S.record_uv_areas(dec)
    assert pre.min() >= 1e-10 and post.min() >= 1e-10
    fq, bq = vertex_queries(dec.fine_faces, len(dec.fine_vertices))
    c = fine_to_coarse(dec, fq, bq)
    back = coarse_to_fine(dec, c.face, c.barycentric)
    assert np.abs(fine_points(dec, back.face, back.barycentric) - dec.fine_vertices).max() < 1e-12


def test_without_welding_a_zero_length_edge_is_never_collapsed():
    v, f = _quantized_torus()
    dec = decimate(v, f, target_vertices=40, config=SSPConfig(weld_coincident=False))
    assert dec.welded == 0
    a, b = f[0, :2]
    flaps = np.flatnonzero((f == a).any(1) & (f == b).any(1))
    # a zero-area face on the zero-length edge is left in the coarse mesh
    assert len(flaps) == 2 and np.any(dec.face_to_coarse[flaps] >= 0)


@pytest.mark.parametrize("last_angle, simple", [(350.0, True), (360.0, False)])
def test_boundary_loop_that_folds_onto_itself_is_detected(last_angle, simple):
    # an open fan around vertex 0; at 360 degrees its first and last radial edges coincide
    ang = np.radians([0.0, 90.0, 180.0, 270.0, last_angle])
    rad = np.array([1.0, 1.0, 1.0, 1.0, 2.0])
    uv = np.vstack([[0.0, 0.0], np.c_[rad * np.cos(ang), rad * np.sin(ang)]])
    lf = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]], dtype=np.int64)
    assert FL._boundary_simple(lf, len(lf), uv.ravel().copy()) == simple
