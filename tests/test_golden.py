"""Golden files: committed ``.nmc`` files of every format version decode to frozen meshes.

Each file in ``tests/golden/`` is decoded in a fresh Python process from its bytes alone (no state
shared with the encoder or with other tests), and the result is compared with
``tests/golden/expected.json``, written when the file was made (``tests/golden/make_golden.py``).

Faces must match exactly (their hash). Vertices are compared by hash first; when the hash differs
the vertices must still lie within a tolerance relative to the bounding-box diagonal, on 64 probe
vertices and on the coordinate sums, because bit-exactness of float64 results is not promised
across numpy builds (SIMD paths of ``einsum``, ``linalg.norm`` and pairwise summation may round
differently) and the neural field runs in float32 torch, whose reductions depend on the CPU kernel
chosen. Wavelet and Draco files: 1e-9; neural files: 1e-6 (float32 network outputs are scaled by the
RMS displacement, so their rounding is about 1e-7 of it).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"
EXPECTED = json.loads((GOLDEN / "expected.json").read_text())

_CHILD = r"""
import json, sys
sys.path.insert(0, sys.argv[2])
from make_golden import _codec, mesh_digest
from nmc.bitstream.container import read_header
data = open(sys.argv[1], "rb").read()
m = _codec().decompress(data)
print(json.dumps({"format_version": list(read_header(data).version),
                  **mesh_digest(m.vertices, m.faces)}))
"""


def _decode_in_child(path: Path) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path), str(GOLDEN)], env=env,
                         capture_output=True, text=True, timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_golden_set_covers_every_version_and_codec():
    from nmc.bitstream.container import FORMAT_VERSION

    versions = {tuple(e["format_version"]) for e in EXPECTED.values()}
    assert {(1, 0), (1, 1), FORMAT_VERSION} <= versions
    for kind in ("wavelet_loop", "wavelet_midpoint", "wavelet_raw", "neural", "neural_huffman",
                 "draco"):  # written as 1.2, the lowest version that describes them
        assert kind + "_1_2.nmc" in EXPECTED, kind
    assert "fullres_1_3.nmc" in EXPECTED and "fullres_1_4.nmc" in EXPECTED
    assert "wavelet_predictive_1_4.nmc" in EXPECTED and "wavelet_refined_1_5.nmc" in EXPECTED
    for name in ("wavelet_predictive_1_6.nmc", "wavelet_refined_1_6.nmc", "fullres_1_6.nmc"):
        assert name in EXPECTED, name  # faces as valence streams
    assert "wavelet_raw_1_0.nmc" in EXPECTED
    for name in EXPECTED:
        assert (GOLDEN / name).stat().st_size < 30_000


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_golden_file_decodes_to_frozen_mesh(name):
    exp = EXPECTED[name]
    data = (GOLDEN / name).read_bytes()
    assert hashlib.sha256(data).hexdigest() == exp["file_sha256"], "golden file was altered"
    got = _decode_in_child(GOLDEN / name)
    assert got["format_version"] == exp["format_version"]
    assert (got["n_vertices"], got["n_faces"]) == (exp["n_vertices"], exp["n_faces"])
    assert got["faces_sha256"] == exp["faces_sha256"]
    if got["vertices_sha256"] == exp["vertices_sha256"]:
        return
    tol = (1e-6 if name.startswith("neural") else 1e-9) * exp["bbox_diagonal"]
    assert got["probe_index"] == exp["probe_index"]
    err = np.abs(np.array(got["probe_vertices"]) - np.array(exp["probe_vertices"])).max()
    assert err <= tol, f"{name}: probe vertices differ by {err:.3e} > {tol:.3e}"
    n = exp["n_vertices"]
    for key in ("vertex_sum", "vertex_abs_sum"):
        d = np.abs(np.array(got[key]) - np.array(exp[key])).max()
        assert d <= tol * n, f"{name}: {key} differs by {d:.3e}"


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED if not n.startswith("neural")))
def test_numpy_kernels_decode_golden_files_bit_identically(name):
    """The numpy back end (what ``nmc decompress`` runs on small files) gives the frozen mesh."""
    sys.path.insert(0, str(GOLDEN))
    from make_golden import mesh_digest

    from nmc import kernels
    from nmc.decode import decompress

    with kernels.backend("numpy"):
        m = decompress((GOLDEN / name).read_bytes())
    got = mesh_digest(m.vertices, m.faces)
    assert got["faces_sha256"] == EXPECTED[name]["faces_sha256"]
    assert got["vertices_sha256"] == EXPECTED[name]["vertices_sha256"]


def _spec_decoder():
    sys.path.insert(0, str(GOLDEN))
    import spec_decoder

    return spec_decoder


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED if n.endswith("_1_2.nmc")))
def test_decoder_written_from_the_spec_agrees(name):
    """tests/golden/spec_decoder.py follows docs/format.md only; it must reproduce the mesh.

    (On the platform the files were made on its wavelet and Draco results are bit-identical to
    the reference decoder's; the check uses the tolerances of the module docstring.)"""
    exp = EXPECTED[name]
    v, f = _spec_decoder().decode((GOLDEN / name).read_bytes())
    assert hashlib.sha256(np.ascontiguousarray(f, "<i8").tobytes()).hexdigest() == \
        exp["faces_sha256"]
    assert len(v) == exp["n_vertices"]
    tol = (1e-6 if name.startswith("neural") else 1e-9) * exp["bbox_diagonal"]
    err = np.abs(v[exp["probe_index"]] - np.array(exp["probe_vertices"])).max()
    assert err <= tol


@pytest.mark.parametrize("name", sorted(n for n in EXPECTED
                                        if n.startswith("wavelet") and n.endswith("_1_2.nmc")))
def test_level_prefixes_of_golden_files_decode_as_the_spec_says(name):
    """Each prefix B_L (docs/format.md §3.5) decodes to level L, in the reference decoder and in
    the decoder written from the specification (§8.1 DecodePartial); one byte less gives L - 1."""
    from nmc.decode import decompress_partial, level_prefixes
    from nmc.errors import TruncatedFileError

    data = (GOLDEN / name).read_bytes()
    spec = _spec_decoder()
    tol = 1e-9 * EXPECTED[name]["bbox_diagonal"]
    pre = level_prefixes(data)
    assert pre[-1] == len(data) and len(pre) == data[19] + 1
    for lev, n in enumerate(pre):
        got = decompress_partial(data[:n])
        v, f, spec_level = spec.decode(data[:n], partial=True)
        assert got.level == spec_level == lev
        assert np.array_equal(got.mesh.faces, f)
        assert np.abs(got.mesh.vertices - v).max() <= tol
        if lev:
            assert decompress_partial(data[:n - 1]).level == lev - 1
        else:
            with pytest.raises(TruncatedFileError):
                decompress_partial(data[:n - 1])
