"""nmc.metrics against a brute-force numpy reference, analytic cases and invariances."""

from __future__ import annotations

import igl
import numpy as np
import pytest
from conftest import icosphere

from nmc.errors import ConfigError, EmptyMeshError
from nmc.mesh import Mesh, bbox_frame
from nmc.metrics import (
    ReferenceEvaluator,
    SurfaceIndex,
    evaluate,
    face_normals,
    morton_order,
)

N = 2000


def closest_point_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Closest point on each of T triangles to one point p (Ericson, Real-Time Collision Detection
    §5.1.5), vectorized over the triangles. Returns (T, 3) points."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = 1.0 / (va + vb + vc)
        v_in, w_in = vb * denom, vc * denom
        out = a + ab * v_in[:, None] + ac * w_in[:, None]
        # edge regions
        t_ab = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        out[m] = a[m] + t_ab[m, None] * ab[m]
        t_ac = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        out[m] = a[m] + t_ac[m, None] * ac[m]
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        out[m] = b[m] + t_bc[m, None] * (c[m] - b[m])
    # vertex regions last (they take precedence)
    m = (d1 <= 0) & (d2 <= 0)
    out[m] = a[m]
    m = (d3 >= 0) & (d4 <= d3)
    out[m] = b[m]
    m = (d6 >= 0) & (d5 <= d6)
    out[m] = c[m]
    return out


def brute_closest(points, v, f):
    """Per point: distance to the mesh and the indices of all faces within 1e-12 of it."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    dist = np.empty(len(points))
    ties = []
    for k, p in enumerate(points):
        d = np.linalg.norm(closest_point_triangles(p, a, b, c) - p, axis=1)
        dist[k] = d.min()
        ties.append(np.flatnonzero(d <= d.min() + 1e-12))
    return dist, ties


def brute_evaluate(orig: Mesh, recon: Mesh, n: int, seed: int):
    """The metric written out directly: frame, igl samples (same seeds), brute-force closest
    faces. Angles: for ties, the range of angles over all tied faces."""
    frame = bbox_frame(orig.vertices, orig.faces)
    vo, vr = frame.apply(orig.vertices), frame.apply(recon.vertices)
    no, nr = face_normals(vo, orig.faces)[0], face_normals(vr, recon.faces)[0]
    out = {}
    for key, (vs, fs, ns, s), (vt, ft, nt) in (
        ("a", (vo, orig.faces, no, seed), (vr, recon.faces, nr)),
        ("b", (vr, recon.faces, nr, seed + 1), (vo, orig.faces, no)),
    ):
        _b, fi, x = igl.random_points_on_mesh(n, vs, fs, s)
        dist, ties = brute_closest(x, vt, ft)
        lo = np.empty(n)
        hi = np.empty(n)
        for k in range(n):
            ang = np.degrees(np.arccos(np.clip(nt[ties[k]] @ ns[fi[k]], -1, 1)))
            lo[k], hi[k] = ang.min(), ang.max()
        out[key] = (dist, lo, hi)
    return out


def noisy_sphere(sub: int, sigma: float, seed: int, shift=(0.0, 0.0, 0.0)) -> Mesh:
    v, f = icosphere(sub)
    rng = np.random.default_rng(seed)
    v = v * (1 + sigma * rng.standard_normal((len(v), 1))) + np.asarray(shift)
    return Mesh(v, f)


@pytest.fixture(scope="module")
def pair():
    orig = noisy_sphere(2, 0.03, 1)
    recon = noisy_sphere(3, 0.05, 2, shift=(0.02, -0.01, 0.0))
    return orig, recon


def test_matches_brute_force(pair):
    orig, recon = pair
    m = evaluate(orig, recon, samples=N, seed=3)
    ref = brute_evaluate(orig, recon, N, seed=3)
    da, la, ha = ref["a"]
    db, lb, hb = ref["b"]
    assert m.orig_to_recon.mean_dist == pytest.approx(da.mean(), rel=1e-10)
    assert m.recon_to_orig.mean_dist == pytest.approx(db.mean(), rel=1e-10)
    assert m.d_pm == pytest.approx(da.mean() + db.mean(), rel=1e-10)
    assert m.hausdorff == pytest.approx(max(da.max(), db.max()), rel=1e-10)
    # normal angles: igl picks one of the tied faces; the mean must lie within the tie range
    assert la.mean() - 1e-9 <= m.orig_to_recon.mean_angle_deg <= ha.mean() + 1e-9
    assert lb.mean() - 1e-9 <= m.recon_to_orig.mean_angle_deg <= hb.mean() + 1e-9
    assert m.d_norm_deg == pytest.approx(
        0.5 * (m.orig_to_recon.mean_angle_deg + m.recon_to_orig.mean_angle_deg)
    )
    assert m.d_norm_deg > 1.0  # the noisy spheres really differ


def test_closest_per_point_matches_brute_force(pair):
    orig, recon = pair
    frame = bbox_frame(orig.vertices, orig.faces)
    idx = SurfaceIndex(recon, frame)
    pts = np.random.default_rng(0).uniform(-0.7, 0.7, (300, 3))  # off-surface too
    d, _n = idx.closest(pts, chunk=64)  # several chunks
    ref, _ = brute_closest(pts, frame.apply(recon.vertices), recon.faces)
    np.testing.assert_allclose(d, ref, rtol=1e-10, atol=1e-13)


def test_identical_meshes_give_zero(pair):
    orig, _ = pair
    m = evaluate(orig, orig, samples=N)
    assert m.d_pm < 1e-12
    assert m.hausdorff < 1e-12
    assert m.d_norm_deg < 1e-4
    assert set(m.to_json_dict()) == {"d_pm_x1e4", "d_norm_deg", "hausdorff_x1e4"}


def test_translated_sphere_analytic():
    v, f = icosphere(4)  # 5120 faces, radius 1: faceting error ~6e-4
    a = 0.2
    orig, recon = Mesh(v, f), Mesh(v + [a, 0, 0], f)
    m = evaluate(orig, recon, samples=20_000, seed=0)
    # a uniform point on the unit sphere has u = p.x uniform in [-1, 1]; its distance to the
    # translated sphere is |sqrt(1 + a^2 - 2 a u) - 1|, the same both ways. Frame scale: 1/2.
    u = np.linspace(-1, 1, 200_001)
    expected = 0.5 * np.mean(np.abs(np.sqrt(1 + a * a - 2 * a * u) - 1))
    assert m.orig_to_recon.mean_dist == pytest.approx(expected, rel=0.02)
    assert m.recon_to_orig.mean_dist == pytest.approx(expected, rel=0.02)
    assert m.d_pm == pytest.approx(2 * expected, rel=0.02)
    assert m.hausdorff == pytest.approx(0.5 * a, rel=0.02)


def test_seed_reproducible(pair):
    orig, recon = pair
    m1 = evaluate(orig, recon, samples=N, seed=7)
    m2 = evaluate(orig, recon, samples=N, seed=7)
    m3 = evaluate(orig, recon, samples=N, seed=8)
    assert m1 == m2
    assert m1.d_pm != m3.d_pm
    assert m3.d_pm == pytest.approx(m1.d_pm, rel=0.1)


def test_invariant_to_scaling_both(pair):
    orig, recon = pair
    m1 = evaluate(orig, recon, samples=N, seed=1)
    s, t = 37.5, np.array([10.0, -3.0, 2.0])
    m2 = evaluate(
        Mesh(orig.vertices * s + t, orig.faces), Mesh(recon.vertices * s + t, recon.faces),
        samples=N, seed=1,
    )
    assert m2.d_pm == pytest.approx(m1.d_pm, rel=1e-9)
    assert m2.hausdorff == pytest.approx(m1.hausdorff, rel=1e-9)
    # a closest point on an edge or vertex ties between faces; rounding in the scaled frame can
    # pick the other face, so the normal error agrees only statistically
    assert m2.d_norm_deg == pytest.approx(m1.d_norm_deg, rel=5e-3)


def test_frame_uses_only_referenced_vertices(pair):
    orig, recon = pair
    far = np.vstack([orig.vertices, [[100.0, 100.0, 100.0]]])  # unreferenced outlier
    m1 = evaluate(orig, recon, samples=N)
    m2 = evaluate(Mesh(far, orig.faces), recon, samples=N)
    assert m2.d_pm == pytest.approx(m1.d_pm, rel=1e-9)


def test_frame_is_the_originals(pair):
    """Scaling only the reconstruction changes the error (it is not renormalized)."""
    orig, _ = pair
    m = evaluate(orig, Mesh(orig.vertices * 1.1, orig.faces), samples=N)
    # radius 1 -> 1.1 in a frame of scale ~1/2: distance ~0.05 each way
    assert m.d_pm == pytest.approx(0.1, rel=0.15)


def test_degenerate_faces_no_nan(pair):
    orig, recon = pair
    v = np.vstack([recon.vertices, recon.vertices[:1], recon.vertices[:1] * 0.5])
    n = len(recon.vertices)
    deg = np.array([[0, n, n + 1], [1, 1, 2], [0, 0, 0]])  # collinear, repeated, point
    bad = Mesh(v, np.vstack([recon.faces, deg]))
    nrm, valid = face_normals(bad.vertices, bad.faces)
    assert np.isfinite(nrm).all() and valid.sum() == recon.n_faces
    m_bad = evaluate(orig, bad, samples=N)
    m_ok = evaluate(orig, recon, samples=N)
    assert all(np.isfinite(list(m_bad.to_json_dict().values())))
    assert m_bad.d_pm == pytest.approx(m_ok.d_pm, rel=1e-12)


def test_oriented_vs_unoriented(pair):
    orig, _ = pair
    flipped = Mesh(orig.vertices, orig.faces[:, ::-1])
    assert evaluate(orig, flipped, samples=N).d_norm_deg == pytest.approx(180.0, abs=1e-3)
    assert evaluate(orig, flipped, samples=N, oriented=False).d_norm_deg < 1e-3


def test_reference_evaluator_reuse(pair):
    orig, recon = pair
    ev = ReferenceEvaluator(orig, samples=N, seed=2)
    assert ev.evaluate(recon) == evaluate(orig, recon, samples=N, seed=2)
    assert ev.evaluate(orig).d_pm < 1e-12


def test_bad_input():
    v, f = icosphere(1)
    with pytest.raises(ConfigError):
        evaluate(Mesh(v, f), Mesh(v, f), samples=0)
    with pytest.raises(EmptyMeshError, match="no faces"):
        evaluate(Mesh(v, f), Mesh(v, np.zeros((0, 3), dtype=np.int64)), samples=10)
    with pytest.raises(EmptyMeshError, match="zero area"):
        evaluate(Mesh(v, f), Mesh(v, np.array([[0, 0, 1]])), samples=10)


def test_morton_order_is_a_local_permutation():
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1, 1, (5000, 3))
    o = morton_order(pts)
    assert o.dtype == np.int64 and np.array_equal(np.sort(o), np.arange(len(pts)))
    # consecutive points along the curve are much closer than in random order
    step = np.linalg.norm(np.diff(pts[o], axis=0), axis=1).mean()
    assert step < 0.2 * np.linalg.norm(np.diff(pts, axis=0), axis=1).mean()
    # on an exact 1024^3 grid spanning the box, the octant with every coordinate below the
    # middle comes first
    g = np.vstack([[0, 0, 0], [1023, 1023, 1023], rng.integers(0, 1024, (3000, 3))]) / 1023
    low = (g < 512 / 1023).all(1)
    og = morton_order(g)
    assert low[og[: low.sum()]].all() and not low[og[low.sum() :]].any()
    assert len(morton_order(np.zeros((0, 3)))) == 0
    assert np.array_equal(morton_order(np.ones((4, 3))), np.arange(4))  # one point: stable


def test_closest_does_not_depend_on_query_order(pair):
    orig, recon = pair
    frame = bbox_frame(orig.vertices, orig.faces)
    idx = SurfaceIndex(recon, frame)
    pts = np.random.default_rng(1).uniform(-0.6, 0.6, (1000, 3))
    perm = np.random.default_rng(2).permutation(len(pts))
    d, n = idx.closest(pts, chunk=128)
    dp, npm = idx.closest(pts[perm], chunk=1000)
    np.testing.assert_array_equal(dp, d[perm])
    np.testing.assert_array_equal(npm, n[perm])


@pytest.mark.parametrize("bits", [1, 4, 10, 21])
def test_morton_order_matches_a_per_point_bit_interleave(bits):
    """The shared Morton order against codes built one point and one bit at a time."""
    from nmc.mesh.morton import morton_order as order_bits

    rng = np.random.default_rng(bits)
    pts = np.round(rng.normal(size=(400, 3)) * [3.0, 1.0, 0.2], 2) + 7.0
    lo = pts.min(axis=0)
    side = float((pts.max(axis=0) - lo).max())
    top = 2**bits - 1
    codes = []
    for p in pts:
        cell = [min(int((p[a] - lo[a]) / side * top), top) for a in range(3)]
        codes.append(sum(((cell[a] >> b) & 1) << (3 * b + a) for b in range(bits)
                         for a in range(3)))
    want = sorted(range(len(pts)), key=lambda i: (codes[i], i))
    assert order_bits(pts, bits).tolist() == want
    with pytest.raises(ConfigError, match="bits"):
        order_bits(pts, 22)
