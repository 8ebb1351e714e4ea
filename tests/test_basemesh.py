"""Base-mesh coding: Draco round trip with correspondence, raw layout, corrupt data."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc.basemesh import code_base_mesh, decode_base_mesh, decode_raw, encode_raw
from nmc.bitstream.ids import BaseMeshCoding
from nmc.errors import CorruptFileError


@pytest.mark.parametrize("bits", [6, 10, 14])
def test_draco_correspondence(bits):
    v, f = icosphere(3)
    v = v * np.array([1.0, 0.7, 0.4])
    coded = code_base_mesh(v, f, "draco", bits)
    step = (v.max(0) - v.min(0)).max() / (2**bits - 1)
    # every decoded vertex is within half a grid step of its original
    assert np.abs(coded.vertices - v[coded.vertex_map]).max() <= 0.51 * step
    assert sorted(coded.vertex_map) == list(range(len(v)))
    # decoded faces equal the original ones after remapping, with the recorded rotation
    for c in range(3):
        np.testing.assert_array_equal(
            coded.vertex_map[coded.faces[:, c]],
            f[coded.face_map, (c + coded.face_rotation) % 3],
        )
    # barycentric transfer: a point in a decoded face is the same point in the original face
    rng = np.random.default_rng(0)
    b = rng.dirichlet([1, 1, 1], size=len(coded.faces))
    fo, bo = coded.to_original_barycentric(np.arange(len(coded.faces)), b)
    p_dec = np.einsum("nk,nkd->nd", b, v[coded.vertex_map[coded.faces]])
    p_org = np.einsum("nk,nkd->nd", bo, v[f[fo]])
    np.testing.assert_allclose(p_dec, p_org, atol=1e-12)
    dv, df = decode_base_mesh(coded.data, "draco")
    np.testing.assert_array_equal(dv, coded.vertices)


def test_draco_smaller_than_raw_and_raw_exact():
    v, f = icosphere(3)
    raw = code_base_mesh(v, f, "raw")
    dra = code_base_mesh(v, f, "draco", 12)
    assert len(dra.data) < len(raw.data) / 4
    np.testing.assert_allclose(raw.vertices, v, atol=1e-7)
    np.testing.assert_array_equal(raw.faces, f)


def test_corrupt_base_mesh():
    v, f = icosphere(1)
    data = encode_raw(v, f)
    with pytest.raises(CorruptFileError):
        decode_raw(data[:-1])
    with pytest.raises(CorruptFileError):
        decode_raw(b"\x01")
    with pytest.raises(CorruptFileError):
        decode_base_mesh(b"not draco at all", "draco")


# --- predictive base mesh (docs/format.md §3.7) ---------------------------------------------


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.zeros_like(v)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    for c in range(3):
        np.add.at(n, f[:, c], fn)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("bits", [7, 9, 12])
def test_predictive_correspondence_and_error_bound(bits):
    from nmc.basemesh import predictive_tangent

    v, f = icosphere(3)
    v = v * np.array([0.5, 0.35, 0.2])  # inside the unit frame's box
    coded = code_base_mesh(v, f, "predictive", bits)
    assert coded.method == "predictive" and coded.bits == bits
    assert sorted(coded.vertex_map) == list(range(len(v)))
    for c in range(3):
        np.testing.assert_array_equal(
            coded.vertex_map[coded.faces[:, c]],
            f[coded.face_map, (c + coded.face_rotation) % 3],
        )
    # each vertex is within half a step of its original along each axis of its own frame
    h = 2.0 ** -bits
    t = predictive_tangent(v, f, bits)
    err = coded.vertices - v[coded.vertex_map]
    bound = 0.5 * h * np.sqrt(1 + 2 * t * t) * (1 + 1e-9)
    assert np.linalg.norm(err, axis=1).max() <= bound
    # the error along the surface normal is the small one when t > 1
    normal = np.abs(np.einsum("nd,nd->n", err, _vertex_normals(v, f)[coded.vertex_map]))
    along = np.linalg.norm(err, axis=1)
    if t >= 4:
        assert normal.mean() < 0.5 * along.mean()
    # the decoder gives the encoder's positions exactly
    dv, df = decode_base_mesh(coded.data, "predictive", bits, coded.coding)
    np.testing.assert_array_equal(dv, coded.vertices)
    np.testing.assert_array_equal(df, coded.faces)


def test_predictive_tangent_is_a_fifth_of_the_mean_edge():
    from nmc.basemesh import predictive_tangent
    from nmc.example import grid_faces

    d = 0.025  # a flat grid: per face two edges of length d and a diagonal d * sqrt(2)
    n = 12
    xy = np.stack(np.meshgrid(np.arange(n) * d, np.arange(n) * d, indexing="ij"), -1)
    v = np.concatenate([xy.reshape(-1, 2), np.zeros((n * n, 1))], axis=1)
    f = grid_faces(n, n, closed=False)
    mean = d * (2 + np.sqrt(2)) / 3  # 0.02845: 0.2 * mean * 2^9 = 2.91
    assert predictive_tangent(v, f, 9) == round(0.2 * mean * 512) == 3
    assert predictive_tangent(v, f, 2) == 1  # never below 1
    assert predictive_tangent(v * 2, f, 9) == 4  # nor above TANGENT_MAX (5.8 by the rule)


def test_predictive_smaller_than_draco_at_equal_normal_step():
    v, f = icosphere(4)
    v = v * 0.5
    draco = code_base_mesh(v, f, "draco", 10)
    pred = code_base_mesh(v, f, "predictive", 10)
    assert len(pred.data) < 0.85 * len(draco.data)


@pytest.mark.parametrize("valence_stream", [True, False])
def test_predictive_corrupt_payloads(valence_stream, monkeypatch):
    import nmc.basemesh as bm

    if not valence_stream:
        monkeypatch.setattr(bm.valence, "encode", _no_valence)
    v, f = icosphere(2)
    coded = code_base_mesh(v * 0.5, f, "predictive", 9)
    data, c = coded.data, coded.coding
    assert (c == BaseMeshCoding.VALENCE) == valence_stream
    with pytest.raises(CorruptFileError, match="tangent"):
        decode_base_mesh(b"\x00" + data[1:], "predictive", 9, c)
    with pytest.raises(CorruptFileError):  # connectivity longer than the payload
        decode_base_mesh(data[:1] + (1 << 30).to_bytes(4, "little") + data[5:], "predictive", 9,
                         c)
    with pytest.raises(CorruptFileError):
        decode_base_mesh(data[: len(data) // 2], "predictive", 9, c)
    with pytest.raises(CorruptFileError, match="bits"):
        decode_base_mesh(data, "predictive", 0, c)
    with pytest.raises(CorruptFileError, match="bits"):
        decode_base_mesh(data, "predictive", 31, c)
    with pytest.raises(CorruptFileError):  # the other connectivity coding than the stream's
        other = BaseMeshCoding.PREDICTIVE if valence_stream else BaseMeshCoding.VALENCE
        decode_base_mesh(data, "predictive", 9, other)
    conn = int.from_bytes(data[1:5], "little")
    for cut in (5 + conn + 1, len(data) - 1):  # inside the positions
        with pytest.raises(CorruptFileError):
            decode_base_mesh(data[:cut], "predictive", 9, c)


def test_predictive_file_levels_and_face_cap_decode_without_numba():
    """A wavelet file with a predictive base mesh: every level and a face cap decode to the
    full decode's levels, and a fresh process decodes it without loading numba."""
    import subprocess
    import sys
    from pathlib import Path

    from nmc.decode import decompress

    golden = Path(__file__).resolve().parent / "golden"
    data = (golden / "wavelet_predictive_1_4.nmc").read_bytes()
    full = decompress(data)
    lev1 = decompress(data, level=1)
    capped = decompress(data, max_faces=len(full.faces) - 1)
    assert np.array_equal(capped.faces, lev1.faces) and np.array_equal(capped.vertices,
                                                                       lev1.vertices)
    assert np.array_equal(lev1.vertices, full.vertices[: len(lev1.vertices)])
    code = ("import sys; from nmc import kernels; from nmc.decode import decompress\n"
            f"data = open({str(golden / 'wavelet_predictive_1_4.nmc')!r}, 'rb').read()\n"
            "with kernels.backend('auto'):\n"
            "    decompress(data); decompress(data, max_faces=10**9)\n"
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def _no_valence(faces, n_vertices):
    from nmc.coding.valence import ValenceError

    raise ValenceError("not tried here")


def _canon(faces):
    return sorted(tuple(np.roll(t, -int(np.argmin(t)))) for t in np.asarray(faces).tolist())


def test_connectivity_prefers_the_smaller_valence_stream_and_falls_back_to_draco():
    """A manifold mesh gets the valence stream (smaller than Draco's at both levels); a mesh with
    an edge of three faces, which the valence coder refuses, gets Draco's; both decode to the
    input's faces through ``source``."""
    import nmc.basemesh as bm

    v, f = icosphere(3)
    data, df, source = bm.encode_connectivity(f, len(v))
    assert bm.connectivity_coding(data) == BaseMeshCoding.VALENCE
    pts = bm._index_coords(len(v))
    assert all(len(data) < len(bm.encode_draco(pts, f, 1, 4096.0, lv)) for lv in (8, 10))
    dec, nv = bm.decode_connectivity(data, BaseMeshCoding.VALENCE)
    assert np.array_equal(dec, df) and nv == len(v)
    assert _canon(source[df]) == _canon(f)
    fin = np.concatenate([f, [[f[0, 0], f[0, 1], len(v)]]])  # a fin on edge f[0, 0]-f[0, 1]
    data, df, source = bm.encode_connectivity(fin, len(v) + 1)
    assert bm.connectivity_coding(data) == BaseMeshCoding.DRACO
    dec, _ = bm.decode_connectivity(data, BaseMeshCoding.DRACO)
    assert np.array_equal(dec, df)
    assert len(df) == len(fin)


@pytest.mark.parametrize("level", [8, 10])
def test_connectivity_keeps_the_smaller_level_and_the_faces(level, monkeypatch):
    """The Draco faces-only stream: no larger than Draco's at either level, its decoded faces
    those of the input through ``source`` (each face rotated to start at its smallest vertex),
    also when only one level is tried."""
    import nmc.basemesh as bm

    monkeypatch.setattr(bm.valence, "encode", _no_valence)
    v, f = icosphere(3)
    rng = np.random.default_rng(3)
    f = f[rng.permutation(len(f))]
    if level == 10:
        monkeypatch.setattr(bm, "CONNECTIVITY_LEVELS", (10,))
    data, df, source = bm.encode_connectivity(f, len(v))
    pts = bm._index_coords(len(v))
    for lv in (8, 10) if level == 8 else (10,):
        assert len(data) <= len(bm.encode_draco(pts, f, 1, 4096.0, lv))
    _, dec = bm.decode_draco(data)
    assert np.array_equal(dec, df)
    assert _canon(source[df]) == _canon(f)


def test_connectivity_falls_back_to_a_level_whose_order_holds(monkeypatch):
    """A level whose labelled twin decodes to other faces (or that Draco refuses) is skipped;
    the other level's stream comes back, and with none left a GeometryError says why."""
    import nmc.basemesh as bm
    from nmc.errors import GeometryError

    monkeypatch.setattr(bm.valence, "encode", _no_valence)
    v, f = icosphere(2)
    real = bm.encode_draco
    calls = []

    def shuffled(pts, faces, bits, rng=None, level=bm.DRACO_LEVEL):
        calls.append((bits, level))
        if level == 8 and bits == bm._LABEL_BITS:  # its labelled twin: other faces
            return real(pts, faces[::-1], bits, rng, level)
        return real(pts, faces, bits, rng, level)

    monkeypatch.setattr(bm, "encode_draco", shuffled)
    data, df, source = bm.encode_connectivity(f, len(v))
    assert data == real(bm._index_coords(len(v)), f, 1, 4096.0, 10)
    assert (bm._LABEL_BITS, 10) in calls

    def refuse(pts, faces, bits, rng=None, level=bm.DRACO_LEVEL):
        if level == 10:
            raise RuntimeError("no")
        return shuffled(pts, faces, bits, rng, level)

    monkeypatch.setattr(bm, "encode_draco", refuse)
    with pytest.raises(GeometryError, match="cannot code"):
        bm.encode_connectivity(f, len(v))
