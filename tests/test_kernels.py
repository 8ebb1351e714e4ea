"""The numpy back end (nmc.kernels_numpy) against the numba kernels: bit-identical results.

Two implementations of every decoder kernel, written differently (vectorized numpy vs compiled
loops), must agree bit for bit on meshes that exercise every rule: closed and open surfaces,
non-manifold edges, repeated corners (self edges), unreferenced vertices, zero-area faces.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc import kernels
from nmc.coding.rangecoder import RansDecoder, RansEncoder, quantize_counts
from nmc.errors import ConfigError, CorruptFileError
from nmc.subdivide import one_ring, subdivide, unique_edges
from nmc.wavelet import (
    lifting_forward,
    lifting_inverse,
    local_frames,
    model_frequencies,
    vertex_normals,
)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def _both(fn, *args):
    with kernels.backend("numba"):
        a = fn(*args)
    with kernels.backend("numpy"):
        b = fn(*args)
    return a, b


def _meshes():
    rng = np.random.default_rng(7)
    v, f = icosphere(2)
    v = v + rng.normal(scale=0.02, size=v.shape)
    yield "sphere", v, f
    keep = f[np.flatnonzero(v[f].mean(1)[:, 2] < 0.3)]  # open: a boundary loop
    yield "cap", v, keep
    # a fin: a third face on one edge (non-manifold), a face with a repeated corner, a
    # zero-area face and an unreferenced vertex
    extra = np.array([[f[0, 0], f[0, 1], len(v)], [f[5, 0], f[5, 0], f[5, 1]],
                      [f[9, 0], f[9, 1], f[9, 1]]])
    vv = np.vstack([v, [[2.0, 2.0, 2.0], [9.0, 9.0, 9.0]]])
    yield "nonmanifold", vv, np.vstack([f, extra])
    # random triangle soup on few vertices: many repeated and non-manifold edges
    soup = rng.integers(0, 30, size=(80, 3))
    yield "soup", rng.normal(size=(31, 3)), soup


@pytest.mark.parametrize("name,v,f", list(_meshes()), ids=lambda x: x if isinstance(x, str)
                         else "")
@pytest.mark.parametrize("scheme", ["midpoint", "loop"])
def test_subdivision_is_bit_identical(name, v, f, scheme):
    a, b = _both(subdivide, v, f, 3, scheme)
    assert a.level_sizes == b.level_sizes
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.parents, b.parents)
    np.testing.assert_array_equal(a.first_slot, b.first_slot)
    np.testing.assert_array_equal(_bits(a.vertices), _bits(b.vertices))
    if scheme == "loop" and name == "sphere":  # and the rule moved the vertices at all
        assert not np.allclose(a.vertices[:len(v)], v)


@pytest.mark.parametrize("name,v,f", list(_meshes()), ids=lambda x: x if isinstance(x, str)
                         else "")
def test_edges_rings_normals_frames_are_bit_identical(name, v, f):
    (ea, fa), (eb, fb) = _both(unique_edges, f, len(v))
    np.testing.assert_array_equal(ea, eb)
    np.testing.assert_array_equal(fa, fb)
    (pa, ia), (pb, ib) = _both(one_ring, f, len(v))
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(ia, ib)
    na, nb = _both(vertex_normals, v, f)
    np.testing.assert_array_equal(_bits(na), _bits(nb))
    assert np.all(na[np.setdiff1d(np.arange(len(v)), f)] == [0, 0, 1])  # lone vertex: +z
    ta, tb = _both(local_frames, na)
    np.testing.assert_array_equal(_bits(ta), _bits(tb))


def test_frames_of_special_normals_agree():
    n = np.array([[0.0, 0, 1], [1, 0, 0], [np.nan, 0, 0], [0, np.nan, 1], [0.6, 0.8, 0],
                  [-0.0, 0.0, -1.0], [1 / 3 ** 0.5] * 3])
    a, b = _both(local_frames, n)
    np.testing.assert_array_equal(_bits(a), _bits(b))


@pytest.mark.parametrize("update", [0.0, 0.125])
def test_lifting_is_bit_identical(update):
    v, f = icosphere(1)
    sub = subdivide(v, f, 3, "loop")
    rng = np.random.default_rng(3)
    d = rng.normal(size=(len(sub.vertices), 3)) * rng.integers(0, 2, size=(len(sub.vertices), 1))
    for fn in (lifting_forward, lifting_inverse):
        a, b = _both(fn, d, sub, 0.5, update)
        # bincount's accumulation may turn a -0.0 into 0.0, which no decoded position sees
        np.testing.assert_array_equal(_bits(a + 0.0), _bits(b + 0.0))
        assert not np.array_equal(a, d)


def test_range_coder_models_and_decoder_agree():
    rng = np.random.default_rng(11)
    for k, total in [(3, 8), (40, 1 << 16), (1000, 1 << 18), (5, 1 << 16)]:
        counts = rng.integers(0, 50, size=k) * rng.integers(0, 2, size=k)
        a, b = _both(quantize_counts, counts, total)
        np.testing.assert_array_equal(a, b)
        assert a.sum() == total and a.min() >= 1
    for p0, ratio, m in [(60000, 30000, 40), (1, 65534, 300), (65535, 1, 2)]:
        a, b = _both(model_frequencies, p0, ratio, m)
        np.testing.assert_array_equal(a, b)
    freq = model_frequencies(50000, 40000, 30)
    sym = np.minimum(rng.geometric(0.6, size=5000) - 1, 30)
    enc = RansEncoder()
    enc.encode(sym, freq, 16)
    enc.encode(sym[:7], freq, 16)  # few symbols: the numpy decoder bisects instead
    data = enc.finish()
    for be in ("numba", "numpy"):
        with kernels.backend(be):
            dec = RansDecoder(data)
            np.testing.assert_array_equal(dec.decode(5000, freq, 16), sym)
            np.testing.assert_array_equal(dec.decode(7, freq, 16), sym[:7])
            dec.finish()
            short = RansDecoder(data[:len(data) // 2])
            with pytest.raises(CorruptFileError, match="ends before"):
                short.decode(5000, freq, 16)


def test_backend_selection():
    assert kernels.current() == "numba"
    with kernels.backend("numpy"):
        assert kernels.current() == "numpy" and kernels.choose(10 ** 9) == "numpy"
    with kernels.backend("auto"):
        assert kernels.current() == "numba"
        assert kernels.choose(kernels.NUMPY_MAX_VERTICES + 1) == "numba"
    with pytest.raises(ConfigError, match="back end"):
        with kernels.backend("cuda"):
            pass


def test_every_numpy_twin_names_a_kernel():
    """A twin whose name matches no kernel would never be called."""
    import inspect

    from nmc import kernels_numpy, meshcoder, refine, subdivide, wavelet
    from nmc.coding import entropy, rangecoder, valence

    wrapped = {n for mod in (subdivide, wavelet, rangecoder, entropy, meshcoder, refine, valence)
               for n, obj in vars(mod).items() if hasattr(obj, "py_func")}
    twins = {n for n, obj in vars(kernels_numpy).items()
             if inspect.isfunction(obj) and obj.__module__ == kernels_numpy.__name__
             and n.startswith("_") and not n.startswith("__")}
    helpers = {"_group_starts", "_row_sums", "_accumulate"}
    assert twins - helpers <= wrapped, twins - helpers - wrapped


@pytest.mark.parametrize("predictor, frame, snap, dz", [
    ("parallelogram", "gate", False, 0.0), ("midpoint", "xyz", False, 0.0),
    ("multi", "gate", False, 0.0), ("multi", "fan", False, 0.0), ("multi", "gate", True, 0.0),
    ("parallelogram", "fan", True, 0.0), ("midpoint", "xyz", True, 0.0),
    ("multi", "gate", True, 0.2), ("parallelogram", "fan", False, 0.4),
    ("midpoint", "xyz", False, 0.4)])
def test_mesh_coder_twins_are_bit_identical(predictor, frame, snap, dz):
    """The plain-Python traversal and quantizer against the numba kernels, encoding (also
    snapped, also with a tangent dead zone) and decoding, on a torus with repeated corners,
    repeated faces and unused vertices."""
    from conftest import torus

    from nmc.mesh.core import unit_normals
    from nmc.meshcoder import code_positions, traverse

    rng = np.random.default_rng(7)
    v, f = torus(12, 8)
    f = f[rng.permutation(len(f))]
    f[::11, 1] = f[::11, 0]
    f = np.vstack([f, f[:4], [[3, 3, 3]]])
    nv = len(v) + 3
    target = np.vstack([v, rng.normal(size=(3, 3))]) * 0.3
    normal = unit_normals(target, f) if snap else None
    runs = {}
    for name in ("numba", "numpy"):
        with kernels.backend(name):
            trav = traverse(f, nv)
            P, q = code_positions(trav, 2.0 ** -9, 1.0 if frame == "xyz" else 3.0,
                                  target=target, predictor=predictor, frame=frame,
                                  normal=normal, deadzone=dz)
            D, _ = code_positions(trav, 2.0 ** -9, 1.0 if frame == "xyz" else 3.0, q=q,
                                  predictor=predictor, frame=frame)
        runs[name] = (trav, P, q, D)
    (ta, Pa, qa, Da), (tb, Pb, qb, Db) = runs["numba"], runs["numpy"]
    for k in ("order", "kind", "ra", "rb", "ro"):
        assert np.array_equal(getattr(ta, k), getattr(tb, k)), k
    assert np.array_equal(qa, qb)
    assert np.array_equal(Pa, Pb) and np.array_equal(Da, Db) and np.array_equal(Pa, Da)
    if snap or dz:  # snapping and the dead zone change residuals in a gate frame and
        # nothing in the xyz frame
        _, q0 = code_positions(ta, 2.0 ** -9, 1.0 if frame == "xyz" else 3.0, target=target,
                               predictor=predictor, frame=frame)
        assert np.array_equal(q0, qa) == (frame == "xyz")


@pytest.mark.parametrize("quantile", [0.0, 0.3, 0.9, 1.0])
def test_refine_kernel_is_bit_identical(quantile):
    """The adaptive finest level on numba and on its numpy twin: the same kept vertices and faces,
    also with a threshold equal to a vertex's own deviation (kept only when strictly above)."""
    from conftest import icosphere

    from nmc.refine import chord_deviation, refine

    v, f = icosphere(1)
    sub = subdivide(v * (1 + 0.1 * np.sin(5 * v[:, :1])), f, 2, "loop")
    pts = sub.vertices + 0.01 * np.cos(9 * sub.vertices)
    lo, hi = sub.level_sizes[1], sub.level_sizes[2]
    rt = float(np.quantile(chord_deviation(pts, sub.parents, lo, hi, len(v)), quantile))
    a = refine(pts, sub.faces, sub.level_sizes, sub.parents, rt)
    with kernels.backend("numpy"):
        b = refine(pts, sub.faces, sub.level_sizes, sub.parents, rt)
    assert a[0].tobytes() == b[0].tobytes()
    np.testing.assert_array_equal(a[1], b[1])
    assert len(a[0]) < hi or quantile == 0.0
