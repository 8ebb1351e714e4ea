"""Midpoint subdivision: exact small cases, invariants, determinism, one-ring graph."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc.errors import ConfigError, MeshError
from nmc.subdivide import edge_lengths, one_ring, subdivide, unique_edges


def test_one_triangle_exact():
    v = np.array([[0.0, 0, 0], [4, 0, 0], [0, 4, 0]])
    sub = subdivide(v, np.array([[0, 1, 2]]), 1)
    # edges in key order: (0,1), (0,2), (1,2) -> vertices 3, 4, 5
    np.testing.assert_array_equal(sub.vertices[3:], [[2, 0, 0], [0, 2, 0], [2, 2, 0]])
    np.testing.assert_array_equal(
        sub.faces, [[0, 3, 4], [3, 1, 5], [4, 5, 2], [3, 5, 4]]
    )
    assert sub.level_sizes == (3, 6)
    np.testing.assert_array_equal(sub.barycentric[3], [0.5, 0.5, 0])


@pytest.mark.parametrize("levels", [0, 1, 2, 3])
def test_counts_operator_and_barycentric(levels):
    v, f = icosphere(1)
    sub = subdivide(v, f, levels)
    assert len(sub.faces) == len(f) * 4**levels
    n_edges = len(unique_edges(f, len(v))[0])
    if levels >= 1:
        assert sub.level_sizes[1] == len(v) + n_edges
    np.testing.assert_allclose(sub.operator @ v, sub.vertices, atol=1e-14)
    assert len(sub.parents) == len(sub.vertices) - len(v)
    new = np.arange(len(v), len(sub.vertices))
    assert np.all(sub.parents.max(axis=1) < np.repeat(sub.level_sizes[:-1],
                                                       np.diff(sub.level_sizes)))
    np.testing.assert_array_equal(
        sub.vertices[new], 0.5 * (sub.vertices[sub.parents[:, 0]] + sub.vertices[sub.parents[:, 1]])
    )
    recon = np.einsum("nk,nkd->nd", sub.barycentric, v[f[sub.coarse_face]])
    np.testing.assert_allclose(recon, sub.vertices, atol=1e-14)
    assert np.all(sub.barycentric >= 0)
    np.testing.assert_allclose(sub.barycentric.sum(1), 1.0)
    # every face has positive area and consistent orientation with its coarse ancestor
    fine = sub.vertices[sub.faces]
    n_fine = np.cross(fine[:, 1] - fine[:, 0], fine[:, 2] - fine[:, 0])
    anc = v[f[np.arange(len(sub.faces)) // 4**levels]]
    n_anc = np.cross(anc[:, 1] - anc[:, 0], anc[:, 2] - anc[:, 0])
    assert np.all(np.einsum("ij,ij->i", n_fine, n_anc) > 0)


def test_matches_igl_upsample_as_point_set():
    igl = pytest.importorskip("igl")
    v, f = icosphere(1)
    sub = subdivide(v, f, 2)
    uv, _ = igl.upsample(v, f, number_of_subdivs=2)
    a = np.unique(np.round(sub.vertices, 12), axis=0)
    b = np.unique(np.round(uv, 12), axis=0)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_deterministic_under_recompute_and_closed_mesh_stays_closed():
    v, f = icosphere(1)
    s1, s2 = subdivide(v, f, 2), subdivide(v.copy(), f.copy(), 2)
    assert s1.vertices.tobytes() == s2.vertices.tobytes()
    assert s1.faces.tobytes() == s2.faces.tobytes()
    edges, face_edge = unique_edges(s1.faces, len(s1.vertices))
    counts = np.bincount(face_edge.ravel())
    assert np.all(counts == 2)  # closed manifold
    euler = len(s1.vertices) - len(edges) + len(s1.faces)
    assert euler == 2


def test_one_ring_and_edge_lengths():
    v, f = icosphere(0)
    indptr, indices = one_ring(f, len(v))
    assert np.all(np.diff(indptr) == 5)  # icosahedron: valence 5
    for i in range(len(v)):
        nb = indices[indptr[i]:indptr[i + 1]]
        assert np.all(np.diff(nb) > 0)
        assert i not in nb
    e = edge_lengths(v, indptr, indices)
    np.testing.assert_allclose(e, e[0])  # regular icosahedron


def test_bad_input():
    v, f = icosphere(0)
    with pytest.raises(ConfigError):
        subdivide(v, f, -1)
    with pytest.raises(ConfigError):
        subdivide(v, f, 99)
    with pytest.raises(MeshError):
        subdivide(v, f + 100, 1)
    with pytest.raises(MeshError):
        subdivide(v, np.zeros((0, 3), int), 1)


def test_loop_shares_connectivity_and_matches_its_operator():
    v, f = icosphere(1)
    mid, loop = subdivide(v, f, 3), subdivide(v, f, 3, "loop")
    assert loop.scheme == "loop" and mid.scheme == "midpoint"
    for name in ("faces", "parents", "coarse_face", "barycentric"):
        np.testing.assert_array_equal(getattr(loop, name), getattr(mid, name))
    assert loop.level_sizes == mid.level_sizes
    np.testing.assert_allclose(loop.operator @ v, loop.vertices, atol=1e-14)
    np.testing.assert_allclose(loop.operator.sum(axis=1), 1.0, atol=1e-14)  # affine weights


def test_loop_stencils_on_the_first_level():
    v, f = icosphere(1)  # valence 5 and 6
    sub = subdivide(v, f, 1, "loop")
    edges, face_edge = unique_edges(f, len(v))
    e = 7
    a, b = edges[e]
    opposite = [f[i, k] for i in range(len(f)) for k in range(3) if face_edge[i, k] == e]
    assert len(opposite) == 2
    np.testing.assert_allclose(sub.vertices[len(v) + e],
                               0.375 * (v[a] + v[b]) + 0.125 * (v[opposite[0]] + v[opposite[1]]))
    indptr, indices = one_ring(f, len(v))
    for i in (0, 20):
        nb = indices[indptr[i]:indptr[i + 1]]
        beta = 3.0 / (8.0 * len(nb))
        np.testing.assert_allclose(sub.vertices[i], (1 - len(nb) * beta) * v[i]
                                   + beta * v[nb].sum(axis=0))


def _max_dihedral_deg(vertices, faces):
    fn = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                  vertices[faces[:, 2]] - vertices[faces[:, 0]])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    half = np.stack([faces[:, [1, 2]], faces[:, [2, 0]], faces[:, [0, 1]]], 1).reshape(-1, 2)
    key = np.sort(half, axis=1) @ np.array([len(vertices), 1])
    order = np.argsort(key, kind="stable")
    pairs = order.reshape(-1, 2)  # closed mesh: every edge twice
    assert np.all(key[pairs[:, 0]] == key[pairs[:, 1]])
    dot = np.einsum("ij,ij->i", fn[pairs[:, 0] // 3], fn[pairs[:, 1] // 3])
    return float(np.degrees(np.arccos(np.clip(dot, -1, 1))).max())


def test_loop_surface_is_smooth_where_midpoint_keeps_the_coarse_creases():
    v, f = icosphere(1)
    mid, loop = subdivide(v, f, 3), subdivide(v, f, 3, "loop")
    assert _max_dihedral_deg(mid.vertices, mid.faces) > 15.0  # the coarse edges stay creases
    assert _max_dihedral_deg(loop.vertices, loop.faces) < 0.3 * _max_dihedral_deg(
        mid.vertices, mid.faces)


def test_loop_keeps_boundaries_fixed_and_planes_planar():
    n = 6
    xs, ys = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    sub = subdivide(v, f, 2, "loop")
    assert np.all(sub.vertices[:, 2] == 0.0)
    boundary = (v[:, 0] == 0) | (v[:, 0] == n - 1) | (v[:, 1] == 0) | (v[:, 1] == n - 1)
    np.testing.assert_array_equal(sub.vertices[:len(v)][boundary], v[boundary])
    assert sub.vertices[:, :2].min() >= 0 and sub.vertices[:, :2].max() <= n - 1


def test_bad_scheme():
    v, f = icosphere(0)
    with pytest.raises(ConfigError, match="scheme"):
        subdivide(v, f, 1, "butterfly")

