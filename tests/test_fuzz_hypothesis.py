"""Property tests of the decoder (docs/format.md): arbitrary bytes raise only NMCError.

Hypothesis draws random byte strings (bare, or behind the valid magic and version), every strict
prefix of a real wavelet file, and single-byte edits of it; :func:`nmc.decode.decompress` must
decode or raise an :class:`~nmc.errors.NMCError`, never anything else. Prefixes are always
rejected (the container records every section's length and checks the file ends there).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nmc.codecs.wavelet import WaveletParams, encode_wavelet
from nmc.decode import decompress
from nmc.errors import NMCError, TruncatedFileError
from nmc.mesh.core import Mesh
from nmc.remesh import Remesher
from nmc.wavelet import WaveletConfig

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])

_FILE: bytes | None = None


def valid_file() -> bytes:
    global _FILE
    if _FILE is None:
        v, f = icosphere(2)
        mesh = Mesh(v * (1 + 0.1 * np.sin(4 * v[:, :1])), f)
        _FILE = encode_wavelet(Remesher(mesh),
                               WaveletParams(40, 1, wavelet=WaveletConfig(step=1e-3))).data
        decompress(_FILE)
    return _FILE


def _decode_or_nmc_error(data: bytes) -> str:
    try:
        decompress(data)
    except NMCError as e:
        return type(e).__name__
    return "decoded"


@SETTINGS
@given(st.binary(max_size=600), st.booleans())
def test_random_bytes_raise_only_nmc_errors(junk, with_magic):
    data = (b"NMC\x00\x01\x00" + junk) if with_magic else junk
    assert _decode_or_nmc_error(data) != "decoded"


@SETTINGS
@given(st.data())
def test_every_truncation_is_rejected(data):
    full = valid_file()
    n = data.draw(st.integers(0, len(full) - 1))
    with pytest.raises(NMCError) as ei:
        decompress(full[:n])
    if n >= 4:
        assert isinstance(ei.value, TruncatedFileError) or "truncat" in str(ei.value).lower()


@SETTINGS
@given(st.data())
def test_byte_edits_decode_or_raise_nmc_errors(data):
    buf = bytearray(valid_file())
    for _ in range(data.draw(st.integers(1, 4))):
        buf[data.draw(st.integers(0, len(buf) - 1))] = data.draw(st.integers(0, 255))
    _decode_or_nmc_error(bytes(buf))
