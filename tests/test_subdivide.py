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
