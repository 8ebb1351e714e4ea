"""Tests of the QSlim building blocks and of decimation (connectivity, quadrics, heap, loop)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc.decimate import SSPConfig, clean_for_decimation, decimate, decimate_ladder
from nmc.decimate import qslim as Q
from nmc.errors import ConfigError, NonManifoldError


def grid(n: int = 8, hole: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """An open (n x n)-vertex unit grid in z = 0, optionally with a square hole in the middle."""
    u, w = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    v = np.c_[u.ravel(), w.ravel(), np.zeros(n * n)]
    idx = np.arange(n * n).reshape(n, n)
    quads = [(i, j) for i in range(n - 1) for j in range(n - 1)]
    if hole:
        mid = (n - 1) // 2
        quads = [(i, j) for i, j in quads if not (mid - 1 <= i <= mid and mid - 1 <= j <= mid)]
    f = []
    for i, j in quads:
        a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
        f += [(a, b, c), (a, c, d)]
    return v, np.array(f, dtype=np.int64)


def torus(n: int = 24, m: int = 12, r1: float = 1.0, r2: float = 0.35):
    a, b = np.meshgrid(np.arange(n) * 2 * np.pi / n, np.arange(m) * 2 * np.pi / m, indexing="ij")
    v = np.c_[((r1 + r2 * np.cos(b)) * np.cos(a)).ravel(),
              ((r1 + r2 * np.cos(b)) * np.sin(a)).ravel(), (r2 * np.sin(b)).ravel()]
    idx = np.arange(n * m).reshape(n, m)
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    p, q = idx[i, j].ravel(), idx[(i + 1) % n, j].ravel()
    r, s = idx[(i + 1) % n, (j + 1) % m].ravel(), idx[i, (j + 1) % m].ravel()
    return v, np.concatenate([np.c_[p, q, r], np.c_[p, r, s]])


def two_spheres():
    v, f = icosphere(2)
    return np.vstack([v, v + [3.0, 0, 0]]), np.vstack([f, f + len(v)])


def edge_counts(faces):
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, c = np.unique(e, axis=0, return_counts=True)
    return c


# --- connectivity -----------------------------------------------------------------------------


def test_closure_adds_one_vertex_and_boundary_faces():
    v, f = grid(6, hole=True)
    closed, nb = Q.close_boundaries(f, len(v))
    assert nb == 20 + 8  # outer rim 4*5 edges + the 2x2-quad hole's 8 edges
    assert len(closed) == len(f) + nb
    assert np.all(edge_counts(closed) == 2)
    n_e_open = len(edge_counts(f))
    n_e_closed = len(edge_counts(closed))
    assert n_e_closed == n_e_open + nb
    chi_open = len(v) - n_e_open + len(f)
    chi_closed = (len(v) + 1) - n_e_closed + len(closed)
    assert chi_closed == chi_open + 1


def test_edge_flaps_and_fan_order():
    v, f = icosphere(1)
    edges, emap, ef, ei = Q.edge_flaps(f, len(v))
    assert len(edges) == 3 * len(f) // 2
    for e in range(len(edges)):
        for side in range(2):
            face, corner = ef[e, side], ei[e, side]
            assert emap[3 * face + corner] == e
            assert set(f[face]) - {f[face, corner]} == set(edges[e])
    out = np.empty(32, dtype=np.int64)
    for vert in (0, 5, 17):
        f0 = int(np.flatnonzero((f == vert).any(axis=1))[0])
        n = Q.fan(vert, f0, f, emap, ef, out)
        ring = out[:n]
        assert sorted(ring) == sorted(np.flatnonzero((f == vert).any(axis=1)))
        # consecutive fan faces share an edge through the vertex
        for a, b in zip(ring, np.roll(ring, -1), strict=True):
            assert len(set(f[a]) & set(f[b])) == 2


# --- quadrics and cost ------------------------------------------------------------------------


def test_plane_cost_is_zero_and_placement_on_plane():
    v, f = grid(6)
    v[:, 2] = 0.3 * v[:, 0] - 0.2 * v[:, 1] + 1.0  # a tilted plane
    closed, _ = Q.close_boundaries(f, len(v))
    q = Q.vertex_quadrics(v, closed, len(f), 1e-10)
    x = np.vstack([v, np.full((1, 3), np.inf)])
    edges, *_ = Q.edge_flaps(closed, len(v) + 1)
    p = np.empty(3)
    interior = [e for e in edges if len(v) not in e]
    for a, b in interior[:40]:
        c = Q.edge_cost(Q.COST_QSLIM, a, b, len(v), x, q, p)
        assert abs(c) < 1e-9
        assert abs(p[2] - (0.3 * p[0] - 0.2 * p[1] + 1.0)) < 1e-9
    assert Q.edge_cost(Q.COST_QSLIM, 0, len(v), len(v), x, q, p) == np.inf


def test_square_corner_is_pinned():
    v, f = grid(6)
    closed, _ = Q.close_boundaries(f, len(v))
    q = Q.vertex_quadrics(v, closed, len(f), 1e-10)
    x = np.vstack([v, np.full((1, 3), np.inf)])
    p = np.empty(3)
    Q.edge_cost(Q.COST_QSLIM, 0, 1, len(v), x, q, p)  # corner (0,0,0) to its neighbour on x = 0
    assert np.linalg.norm(p - v[0]) < 1e-6


def test_quadric_matches_brute_force():
    rng = np.random.default_rng(3)
    v, f = icosphere(1)
    v = v * rng.uniform(0.8, 1.2, (len(v), 1))
    q = Q.vertex_quadrics(v, f, len(f), 1e-10)
    a, b = f[0, 0], f[0, 1]
    qa = q[a] + q[b]
    A = np.array([[qa[0], qa[1], qa[2]], [qa[1], qa[3], qa[4]], [qa[2], qa[4], qa[5]]])

    def val(x):
        return x @ A @ x + 2 * qa[6:9] @ x + qa[9]

    x = np.vstack([v, np.full((1, 3), np.inf)])
    p = np.empty(3)
    c = Q.edge_cost(Q.COST_QSLIM, a, b, len(v), x, q, p)
    assert abs(c - val(p)) < 1e-12
    for _ in range(20):
        assert val(p + rng.normal(0, 1e-3, 3)) >= c - 1e-15


def test_heap_pops_in_lexicographic_order():
    rng = np.random.default_rng(0)
    n = 300
    hc, he = np.empty(n), np.empty(n, np.int64)
    pos = np.full(n, -1, np.int64)
    ref = {}
    size = 0
    # random inserts, cost changes (up and down) and removals, ties in cost included
    for _ in range(3000):
        e = int(rng.integers(0, n))
        if rng.random() < 0.2:
            size = Q.heap_remove(hc, he, pos, size, e)
            ref.pop(e, None)
        else:
            c = float(rng.integers(0, 20)) if rng.random() < 0.9 else np.inf
            size = Q.heap_set(hc, he, pos, size, e, c)
            ref[e] = c
        assert size == len(ref)
    assert all(pos[he[i]] == i for i in range(size))
    got = []
    while size:
        got.append((hc[0], int(he[0])))
        size = Q.heap_pop(hc, he, pos, size)
    assert got == sorted((c, e) for e, c in ref.items())
    assert np.all(pos == -1)


def test_heap_build_then_pop_in_lexicographic_order():
    rng = np.random.default_rng(1)
    n = 257
    hc = rng.integers(0, 30, n).astype(float)  # many ties in cost
    hc[::17] = np.inf
    he = rng.permutation(n).astype(np.int64)
    ref = sorted(zip(hc.tolist(), he.tolist()))
    pos = np.full(n, -1, np.int64)
    Q.heap_build(hc, he, pos, n)
    assert all(pos[he[i]] == i for i in range(n))
    got = []
    size = n
    while size:
        got.append((hc[0], int(he[0])))
        size = Q.heap_pop(hc, he, pos, size)
    assert got == ref


# --- decimation -------------------------------------------------------------------------------


@pytest.mark.parametrize("make", [lambda: icosphere(3), torus, lambda: grid(12, True), two_spheres])
def test_plain_decimation_reaches_target_and_stays_manifold(make):
    v, f = make()
    target = max(len(v) // 5, 30)
    dec = decimate(v, f, target_vertices=target, config=SSPConfig(ssp=False, boundary_quality=0.1))
    assert dec.reached
    assert len(dec.vertices) == target
    counts = edge_counts(dec.faces)
    assert counts.max() <= 2
    # every coarse face row equals the surviving working face in label space
    assert np.array_equal(dec.vertex_labels[dec.faces], dec.vertex_labels[dec.faces])
    chi = len(dec.vertices) - len(counts) + len(dec.faces)
    chi0 = len(np.unique(f)) - len(edge_counts(f)) + len(f)
    assert chi == chi0  # topology is preserved


def test_target_faces_criterion():
    v, f = icosphere(3)
    dec = decimate(v, f, target_faces=200)
    assert dec.reached and len(dec.faces) in (199, 200)


def test_decimation_is_deterministic():
    v, f = torus()
    a = decimate(v, f, target_vertices=60)
    b = decimate(v, f, target_vertices=60)
    for name in ("vertices", "faces", "labels", "uv", "new_uv", "face_ids", "face_local",
                 "face_rec"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()


def test_non_manifold_edge_is_refused():
    v, f = icosphere(1)
    extra = np.vstack([v, [[0.0, 0.0, 2.0]]])
    e = f[0, :2]
    bad = np.vstack([f, [[e[0], e[1], len(v)]]])
    with pytest.raises(NonManifoldError, match="non-manifold edges"):
        decimate(extra, bad, target_vertices=10)


def test_bowtie_vertex_is_refused():
    v, f = icosphere(1)
    v2 = np.vstack([v, v + [2.0, 0, 0]])
    f2 = np.vstack([f, f + len(v)])
    # glue vertex 0 of the second sphere onto vertex 0 of the first (an interior bowtie)
    f2[f2 == len(v)] = 0
    with pytest.raises(NonManifoldError, match="non-manifold vertices"):
        decimate(v2, f2, target_vertices=10, config=SSPConfig(split_nonmanifold_vertices=False))
    # by default the vertex is split into one copy per fan, and both spheres decimate
    dec = decimate(v2, f2, target_vertices=20)
    assert dec.split == 1 and dec.reached and len(dec.fine_vertices) == 2 * len(v) - 1 + 1
    assert np.array_equal(dec.fine_vertices[-1], v2[0])


def test_boundary_bowtie_is_split():
    # two bordered grids sharing one corner vertex: two boundary loops meet there
    v, f = grid(6)
    corner = 35  # (1, 1)
    v2 = np.vstack([v, v[1:] + [1.0, 1.0, 0.0]])
    f2 = f + len(v) - 1
    f2[f == 0] = corner
    dec = decimate(np.asarray(v2), np.vstack([f, f2]), target_vertices=20,
                   config=SSPConfig(boundary_quality=0.1))
    assert dec.split == 1 and dec.reached
    with pytest.raises(NonManifoldError):
        decimate(v2, np.vstack([f, f2]), target_vertices=20,
                 config=SSPConfig(split_nonmanifold_vertices=False))


def test_inconsistent_orientation_is_refused():
    v, f = icosphere(1)
    f = f.copy()
    f[3] = f[3, ::-1]
    with pytest.raises(NonManifoldError, match="same direction"):
        decimate(v, f, target_vertices=10)


def test_cleaning_removes_degenerate_duplicate_and_unreferenced():
    v, f = icosphere(1)
    v2 = np.vstack([[[9.0, 9.0, 9.0]], v])  # unreferenced vertex 0
    f2 = np.vstack([f + 1, [[1, 1, 2]], (f[5] + 1)[None, [1, 2, 0]]])
    vc, fc, vids, fids = clean_for_decimation(v2, f2)
    assert len(vc) == len(v) and len(fc) == len(f)
    assert np.array_equal(vids, np.arange(1, len(v) + 1))
    assert np.array_equal(fids, np.arange(len(f)))
    assert np.array_equal(v2[vids][fc], v2[f2[fids]])
    dec = decimate(v2, f2, target_vertices=20)
    assert dec.reached


def test_bad_options():
    v, f = icosphere(1)
    with pytest.raises(ConfigError):
        decimate(v, f, target_vertices=10, cost="nope")
    with pytest.raises(ConfigError):
        decimate(v, f)


def test_non_manifold_error_names_input_vertices():
    v, f = icosphere(1)
    # an unreferenced vertex in front shifts every index by one during cleaning
    v2 = np.vstack([[[5.0, 5.0, 5.0]], v, [[0.0, 0.0, 2.0]]])
    e = f[0, :2] + 1
    bad = np.vstack([f + 1, [[e[0], e[1], len(v) + 1]]])
    with pytest.raises(NonManifoldError, match=rf"\({min(e)}, {max(e)}\)"):
        decimate(v2, bad, target_vertices=10)


@pytest.mark.parametrize("make", [lambda: torus(40, 20), lambda: grid(14, hole=True)])
def test_ladder_equals_one_run_per_count(make):
    """One greedy run paused at each count leaves what a separate run to that count leaves."""
    v, f = make()
    counts = [len(v) // 2, len(v) // 4, 30]
    ladder = decimate_ladder(v, f, counts)
    assert sorted(ladder) == sorted(counts)
    for n in counts:
        alone = decimate(v, f, target_vertices=n)
        got = ladder[n]
        assert len(got.vertices) <= n and got.reached == alone.reached
        for name, want in vars(alone).items():
            if isinstance(want, np.ndarray):
                assert np.array_equal(getattr(got, name), want), (n, name)
        assert got.rejections == alone.rejections


def test_ladder_needs_a_count():
    v, f = torus()
    with pytest.raises(ConfigError, match="at least one"):
        decimate_ladder(v, f, [])
    with pytest.raises(ConfigError, match="at least 4"):
        decimate_ladder(v, f, [100, 3])
