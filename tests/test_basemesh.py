"""Base-mesh coding: Draco round trip with correspondence, raw layout, corrupt data."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc.basemesh import code_base_mesh, decode_base_mesh, decode_raw, encode_raw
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
