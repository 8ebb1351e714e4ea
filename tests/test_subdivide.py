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


# --- the compiled kernels against a brute-force statement of the rules -------------------------


def _grid(n=4):
    xs, ys = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    v = np.c_[xs.ravel(), ys.ravel(), np.sin(xs.ravel()) * np.cos(ys.ravel())]
    idx = np.arange(n * n).reshape(n, n)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return v, np.r_[np.c_[a, b, d], np.c_[a, d, c]]


def _tetra_with_fin():
    """A tetrahedron (valence 3), a fin on edge (0, 1) (non-manifold) and an unused vertex."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [5, 5, 5.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3], [1, 0, 4]])
    return v, f


MESHES = {"ico": lambda: icosphere(0), "grid": _grid, "fin": _tetra_with_fin}


def _brute_edges(f):
    """Sorted unique edges, the edge id opposite each corner, and each edge's slots ascending."""
    slots = {}
    for i, (a, b, c) in enumerate(f.tolist()):
        for k, (x, y) in enumerate(((b, c), (c, a), (a, b))):
            slots.setdefault((min(x, y), max(x, y)), []).append(3 * i + k)
    keys = sorted(slots)
    ids = {key: e for e, key in enumerate(keys)}
    face_edge = np.zeros(f.shape, dtype=np.int64)
    for key, sl in slots.items():
        for s in sl:
            face_edge[s // 3, s % 3] = ids[key]
    return keys, face_edge, [sorted(slots[k]) for k in keys]


def _brute_subdivide(v, f, levels, scheme):
    """Subdivision written out face by face and vertex by vertex from the module docstring."""
    v, f = np.array(v, dtype=float), np.array(f, dtype=np.int64)
    n0 = len(v)
    coarse_face, bary = [], []
    for i in range(n0):
        holders = [j for j in range(len(f)) if i in f[j]]
        b = np.zeros(3)
        if holders:
            b[list(f[holders[0]]).index(i)] = 1.0
        coarse_face.append(holders[0] if holders else -1)
        bary.append(b)
    corner_bary = [np.eye(3) for _ in range(len(f))]
    parents = []
    for level in range(levels):
        n = len(v)
        keys, face_edge, slots = _brute_edges(f)
        new_v = []
        for key, sl in zip(keys, slots):
            a, b = key
            if scheme == "loop" and len(sl) == 2:
                c, d = f[sl[0] // 3, sl[0] % 3], f[sl[1] // 3, sl[1] % 3]
                new_v.append(0.375 * (v[a] + v[b]) + 0.125 * (v[c] + v[d]))
            else:
                new_v.append(0.5 * (v[a] + v[b]))
            face, k = divmod(sl[0], 3)
            cb = corner_bary[face]
            bary.append(0.5 * (cb[(k + 1) % 3] + cb[(k + 2) % 3]))
            coarse_face.append(face // 4**level)
            parents.append(key)
        old_v = v.copy()
        if scheme == "loop":
            fixed = {x for key, sl in zip(keys, slots) if len(sl) != 2 for x in key}
            for i in range(n):
                nb = [b if a == i else a for a, b in keys if i in (a, b)]
                if i in fixed or not nb:
                    continue
                beta = 3 / 16 if len(nb) == 3 else 3 / (8 * len(nb))
                v[i] = (1 - len(nb) * beta) * old_v[i] + beta * old_v[nb].sum(axis=0)
        v = np.vstack([v, new_v])
        faces, cbs = [], []
        for i, (a, b, c) in enumerate(f.tolist()):
            mbc, mca, mab = n + face_edge[i]
            faces += [(a, mab, mca), (mab, b, mbc), (mca, mbc, c), (mab, mbc, mca)]
            ba, bb, bc = corner_bary[i]
            bab, bbc, bca = 0.5 * (ba + bb), 0.5 * (bb + bc), 0.5 * (bc + ba)
            cbs += [np.array(x) for x in ((ba, bab, bca), (bab, bb, bbc), (bca, bbc, bc),
                                          (bab, bbc, bca))]
        f, corner_bary = np.array(faces, dtype=np.int64), cbs
    return v, f, np.array(coarse_face), np.array(bary), np.array(parents).reshape(-1, 2)


@pytest.mark.parametrize("name", sorted(MESHES))
def test_unique_edges_and_slots_match_brute_force(name):
    from nmc.subdivide import edge_slots

    v, f = MESHES[name]()
    keys, face_edge, slots = _brute_edges(f)
    edges, fe = unique_edges(f, len(v))
    np.testing.assert_array_equal(edges, np.array(keys))
    np.testing.assert_array_equal(fe, face_edge)
    first, second, interior = edge_slots(fe, len(edges))
    np.testing.assert_array_equal(first, [s[0] for s in slots])
    np.testing.assert_array_equal(second, [s[1] if len(s) == 2 else -1 for s in slots])
    np.testing.assert_array_equal(interior, [len(s) == 2 for s in slots])


@pytest.mark.parametrize("scheme", ["midpoint", "loop"])
@pytest.mark.parametrize("name", sorted(MESHES))
def test_subdivide_matches_brute_force(name, scheme):
    v, f = MESHES[name]()
    sub = subdivide(v, f, 2, scheme)
    bv, bf, bcf, bb, bp = _brute_subdivide(v, f, 2, scheme)
    np.testing.assert_array_equal(sub.faces, bf)
    np.testing.assert_array_equal(sub.coarse_face, bcf)
    np.testing.assert_array_equal(sub.barycentric, bb)
    np.testing.assert_array_equal(sub.parents, bp)
    np.testing.assert_allclose(sub.vertices, bv, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(MESHES))
def test_loop_matrices_match_dense_brute_force(name):
    from nmc.subdivide import level_faces, loop_matrices

    v, f = MESHES[name]()
    sub = subdivide(v, f, 2, "loop")
    x = v
    for lev, (m, lf) in enumerate(zip(loop_matrices(sub), level_faces(sub))):
        n = sub.level_sizes[lev]
        assert m.shape == (sub.level_sizes[lev + 1], n) and m.has_canonical_format
        dense = np.zeros(m.shape)
        for j in range(n):  # column j: the rule applied to the unit vector e_j
            e = np.zeros((n, 3))
            e[j] = 1.0
            dense[:, j] = _brute_subdivide(e, lf, 1, "loop")[0][:, 0]
        np.testing.assert_allclose(m.toarray(), dense, rtol=0, atol=1e-15)
        x = m @ x  # scipy's product of the matrices: the same sums in the same order
    np.testing.assert_array_equal(x, sub.vertices)


@pytest.mark.parametrize("name", sorted(MESHES))
def test_one_ring_and_edge_lengths_match_brute_force(name):
    v, f = MESHES[name]()
    sub = subdivide(v, f, 1)
    indptr, indices = one_ring(sub.faces, len(sub.vertices))
    lengths = edge_lengths(sub.vertices, indptr, indices)
    keys, _, _ = _brute_edges(sub.faces)
    for i in range(len(sub.vertices)):
        nb = sorted([b for a, b in keys if a == i] + [a for a, b in keys if b == i])
        np.testing.assert_array_equal(indices[indptr[i]:indptr[i + 1]], nb)
        expect = [np.sqrt(((sub.vertices[i] - sub.vertices[j]) ** 2).sum()) for j in nb]
        np.testing.assert_allclose(lengths[indptr[i]:indptr[i + 1]], expect, rtol=1e-15)


def test_kernels_refuse_out_of_range_indices():
    v, f = icosphere(0)
    with pytest.raises(MeshError, match="vertex count"):
        unique_edges(f, 5)
    with pytest.raises(MeshError):
        edge_lengths(v, np.array([0, 1]), np.array([0]))
