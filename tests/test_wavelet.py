"""Explicit displacement coder: lifting invertibility, compaction, quantizer, entropy round trip."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from conftest import icosphere

from nmc.errors import ChecksumError, ConfigError, CorruptFileError
from nmc.subdivide import subdivide
from nmc.wavelet import (
    WaveletConfig,
    decode_coefficient_levels,
    decode_coefficients,
    decode_displacements,
    decode_displacements_prefix,
    encode_coefficients,
    encode_displacements,
    lifting_forward,
    lifting_inverse,
    quantize,
    quantize_rdo,
    rate_bits,
    steps,
    vertex_normals,
)


@pytest.fixture(scope="module")
def sphere_sub():
    v, f = icosphere(1)
    return v, f, subdivide(v, f, 3)


@pytest.mark.parametrize("update", [0.0, 0.125, 0.3])
def test_lifting_perfect_reconstruction(sphere_sub, update):
    _, _, sub = sphere_sub
    x = np.random.default_rng(1).normal(size=(len(sub.vertices), 3))
    y = lifting_inverse(lifting_forward(x, sub, 0.5, update), sub, 0.5, update)
    np.testing.assert_allclose(y, x, atol=1e-12)


def test_affine_signal_has_zero_details_without_update(sphere_sub):
    _, _, sub = sphere_sub
    x = sub.vertices @ np.array([[1.0], [2.0], [-0.5]]) + 0.3
    c = lifting_forward(x, sub, 0.5, 0.0)
    assert np.abs(c[sub.level_sizes[0]:]).max() < 1e-12
    c = lifting_forward(np.ones((len(sub.vertices), 1)), sub, 0.5, 0.125)
    assert np.abs(c[sub.level_sizes[0]:]).max() < 1e-12


def test_sphere_details_drop_per_level(sphere_sub):
    v, f, sub = sphere_sub
    radial = sub.vertices / np.linalg.norm(sub.vertices, axis=1, keepdims=True) - sub.vertices
    normal_part = np.linalg.norm(radial, axis=1, keepdims=True)
    c = lifting_forward(normal_part, sub, 0.5, 0.0)
    rms = [np.sqrt(np.mean(c[a:b] ** 2)) for a, b in zip(sub.level_sizes[:-1],
                                                          sub.level_sizes[1:])]
    assert rms[0] / rms[1] > 3 and rms[1] / rms[2] > 3


def test_quantizer_bounds():
    x = np.random.default_rng(2).normal(size=10000)
    q = quantize(x, 0.1, 1 / 3)
    assert np.all(np.abs(x - 0.1 * q) < 2 / 3 * 0.1 + 1e-12)
    np.testing.assert_array_equal(quantize(-x, 0.1, 1 / 3), -q)


def _rdo_brute_force(u, q_model, weight):
    """Magnitude of least (u - k)^2 + weight * bits(k) over every k in 0..ceil(u) + 3, bits from
    the geometric model of ``q_model`` written out here (independent of nmc.wavelet)."""
    mag = np.abs(q_model)
    p0 = np.mean(mag == 0)
    excess = np.mean(mag[mag > 0] - 1)
    r = excess / (1 + excess)
    out = np.empty(len(u), dtype=np.int64)
    for i, x in enumerate(u):
        best = None
        for k in range(int(np.ceil(x)) + 4):
            if k == 0:
                bits = -np.log2(p0)
            else:
                bits = -np.log2((1 - p0) * (1 - r) * r ** (k - 1)) + 1
            cost = (x - k) ** 2 + weight * bits
            if best is None or cost < best[0] - 1e-12:
                best = (cost, k)
        out[i] = best[1]
    return out


@pytest.mark.parametrize("weight", [0.05, 0.3, 1.0])
def test_rdo_quantizer_one_pass_is_the_brute_force_optimum(weight):
    rng = np.random.default_rng(5)
    sizes = (150, 400)  # two levels x two components: four contexts, each with its own model
    x = (rng.laplace(scale=[[1.5, 0.4]], size=(400, 2))
         * (rng.random((400, 2)) > [[0.5, 0.2]]))
    x[:150] *= 3.0
    q = quantize_rdo(x, sizes, weight, rounds=1)
    for a, b in ((0, 150), (150, 400)):
        for c in range(2):
            u = np.abs(x[a:b, c])
            plain = np.floor(u + 0.5)  # the first pass takes plain rounding's model
            np.testing.assert_array_equal(np.abs(q[a:b, c]), _rdo_brute_force(u, plain, weight))
    np.testing.assert_array_equal(np.sign(q[q != 0]), np.sign(x[q != 0]))
    with pytest.raises(ConfigError, match="not finite"):
        quantize_rdo(np.array([[0.4], [np.nan]]), (2,), weight)


def test_rdo_quantizer_trades_error_for_bits():
    rng = np.random.default_rng(6)
    sizes = (300, 1200, 4800)
    x = rng.laplace(scale=[[2.0, 0.6]], size=(4800, 2))
    plain = np.floor(np.abs(x) + 0.5) * np.sign(x)
    np.testing.assert_array_equal(quantize_rdo(x, sizes, 0.0), plain)
    prev_bytes, prev_err = len(encode_coefficients(plain.astype(np.int64), sizes)), 0.0
    for w in (0.1, 0.4, 1.5):
        q = quantize_rdo(x, sizes, w)
        n_bytes, err = len(encode_coefficients(q, sizes)), float(np.sum((x - q) ** 2))
        assert n_bytes < prev_bytes and err > prev_err  # each larger weight: fewer bytes
        assert np.all(np.abs(q) <= np.floor(np.abs(x)) + 1)  # never above the ceiling
        prev_bytes, prev_err = n_bytes, err
    k = np.arange(6)
    bits = rate_bits(k, np.array([0, 0, 0, 1, 2]))  # p0 = 0.6, r = 1/3
    np.testing.assert_allclose(bits, [-np.log2(0.6),
                                      *(1 - np.log2(0.4 * (2 / 3) / 3.0 ** (k[1:] - 1)))])


def test_entropy_round_trip_and_near_ideal():
    rng = np.random.default_rng(3)
    sizes = (100, 400, 1600)
    q = np.round(rng.laplace(scale=[[3.0]] * 1600) * (rng.random((1600, 1)) > 0.3)).astype(int)
    data = encode_coefficients(q, sizes)
    np.testing.assert_array_equal(decode_coefficients(data, sizes, 1), q)
    ideal = 0.0
    for a, b in zip((0, 100, 400), sizes):
        vals, counts = np.unique(q[a:b], return_counts=True)
        p = counts / counts.sum()
        ideal += -(counts * np.log2(p)).sum() / 8
    assert len(data) < ideal * 1.15 + 40


@pytest.mark.parametrize("frame", ["normal", "local", "xyz"])
def test_displacement_round_trip(sphere_sub, frame):
    _, _, sub = sphere_sub
    target = sub.vertices / np.linalg.norm(sub.vertices, axis=1, keepdims=True)
    d = target - sub.vertices
    cfg = WaveletConfig(step=1e-4, frame=frame)
    data, dec = encode_displacements(d, sub, cfg)
    np.testing.assert_allclose(decode_displacements(data, sub, cfg), dec, atol=1e-15)
    err = np.linalg.norm(sub.vertices + dec - target, axis=1).max()
    # normal-only coding drops the (small) tangential part of the radial displacement
    assert err < (2e-2 if frame == "normal" else 1e-2)
    coarse = WaveletConfig(step=1e-2, frame=frame)
    assert len(encode_displacements(d, sub, coarse)[0]) < len(data)


def test_bad_config_and_corrupt_stream(sphere_sub):
    with pytest.raises(ConfigError):
        WaveletConfig(frame="polar")
    with pytest.raises(CorruptFileError):
        decode_coefficients(b"\x00\x01", (10, 20), 1)


def test_level_segments_decode_from_every_prefix():
    rng = np.random.default_rng(5)
    sizes = (50, 200, 800)
    q = np.round(rng.laplace(scale=2.0, size=(800, 3)) * (rng.random((800, 3)) > 0.4))
    q = q.astype(np.int64)
    q[200:, 2] = 0  # an all-zero context
    data = encode_coefficients(q, sizes)
    ends, pos = [], 24
    for lev in range(3):  # the level table of docs/format.md §3.5, read by hand
        size, crc = struct.unpack_from("<II", data, 8 * lev)
        assert zlib.crc32(data[pos:pos + size]) == crc
        pos += size
        ends.append(pos)
    assert ends[-1] == len(data)
    for cut in range(0, len(data) + 1, 7):
        if cut < 24:
            with pytest.raises(CorruptFileError, match="level table"):
                decode_coefficient_levels(data[:cut], sizes, 3)
            continue
        got, top = decode_coefficient_levels(data[:cut], sizes, 3)
        assert top == sum(e <= cut for e in ends) - 1
        n = sizes[top] if top >= 0 else 0
        np.testing.assert_array_equal(got[:n], q[:n])
        assert not got[n:].any()
    bad = bytearray(data)
    bad[ends[0] + 2] ^= 1
    with pytest.raises(ChecksumError, match="level 1"):
        decode_coefficient_levels(bytes(bad[:ends[1]]), sizes, 3)
    assert decode_coefficient_levels(bytes(bad[:ends[1] - 1]), sizes, 3)[1] == 0


def test_prefix_displacements_are_the_inverse_lifting_with_finer_levels_zeroed(sphere_sub):
    _, _, sub = sphere_sub
    target = sub.vertices * (1 + 0.05 * np.sin(9 * sub.vertices[:, :1]))
    cfg = WaveletConfig(step=2e-4, update=0.125)
    data, _ = encode_displacements(target - sub.vertices, sub, cfg)
    q = decode_coefficients(data, sub.level_sizes, 1)
    end = 8 * 4 + sum(struct.unpack_from("<I", data, 8 * lev)[0] for lev in range(2))
    d, top = decode_displacements_prefix(data[:end], sub, cfg)
    assert top == 1
    st = np.repeat(steps(cfg, 3), np.diff((0, *sub.level_sizes)), axis=0)
    zeroed = q * st
    zeroed[sub.level_sizes[1]:] = 0
    comp = _brute_lifting(zeroed, sub, cfg.predict, cfg.update, True)
    want = comp * vertex_normals(sub.vertices, sub.faces)
    n = sub.level_sizes[1]
    np.testing.assert_allclose(d[:n], want[:n], rtol=0, atol=1e-15)


# --- the compiled kernels against brute force ----------------------------------------------------


def _brute_lifting(x, sub, predict, update, inverse):
    d = np.array(x, dtype=float)
    sizes, n0 = sub.level_sizes, sub.level_sizes[0]
    levels = range(len(sizes) - 1) if inverse else range(len(sizes) - 2, -1, -1)
    for lev in levels:
        new = range(sizes[lev], sizes[lev + 1])
        par = {i: tuple(sub.parents[i - n0]) for i in new}
        if inverse:
            for side in (0, 1):
                for i in new:
                    d[par[i][side]] -= update * d[i]
        for i in new:
            d[i] += (1 if inverse else -1) * predict * (d[par[i][0]] + d[par[i][1]])
        if not inverse:
            for side in (0, 1):
                for i in new:
                    d[par[i][side]] += update * d[i]
    return d


@pytest.mark.parametrize("update", [0.0, 0.125])
def test_lifting_matches_brute_force(update):
    v, f = icosphere(0)
    sub = subdivide(v, f, 2, "loop")
    x = np.random.default_rng(4).normal(size=(len(sub.vertices), 2))
    for inverse, fn in ((False, lifting_forward), (True, lifting_inverse)):
        np.testing.assert_allclose(fn(x, sub, 0.5, update), _brute_lifting(x, sub, 0.5, update,
                                                                            inverse),
                                   rtol=0, atol=1e-13)
    one_d = lifting_forward(x[:, 0], sub, 0.5, update)
    assert one_d.shape == (len(sub.vertices),)
    np.testing.assert_allclose(one_d, _brute_lifting(x[:, :1], sub, 0.5, update, False)[:, 0],
                               rtol=0, atol=1e-13)


def test_vertex_normals_and_frames_match_brute_force():
    from nmc.wavelet import local_frames, vertex_normals

    v, f = icosphere(1)
    v = v * np.random.default_rng(5).uniform(0.5, 1.5, size=(len(v), 1))
    v = np.vstack([v, [[3, 3, 3], [4, 4, 4], [5, 5, 5]]])  # a zero-area face and a lone vertex
    f = np.vstack([f, [[len(v) - 3, len(v) - 2, len(v) - 3]]])
    n = vertex_normals(v, f)
    for i in range(len(v)):
        acc = np.zeros(3)
        for a, b, c in f:
            if i in (a, b, c):
                acc += np.cross(v[b] - v[a], v[c] - v[a]) * [a, b, c].count(i)
        expect = acc / np.linalg.norm(acc) if np.linalg.norm(acc) > 0 else [0.0, 0.0, 1.0]
        np.testing.assert_allclose(n[i], expect, rtol=0, atol=1e-14)
    fr = local_frames(n)
    for i in range(len(v)):
        axis = int(np.argmin(np.abs(n[i])))
        t = np.eye(3)[axis] - n[i][axis] * n[i]
        t /= np.linalg.norm(t)
        np.testing.assert_allclose(fr[i], [n[i], t, np.cross(n[i], t)], rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", fr, fr),
                               np.broadcast_to(np.eye(3), fr.shape), atol=1e-14)
