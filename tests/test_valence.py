"""The valence connectivity coder (nmc.coding.valence, docs/format.md §12.5).

Every round trip is checked against the input itself: the decoded faces, mapped back through
``source``, are the input's oriented faces (each rotated to start at its smallest vertex), and
the stream decodes to the encoder's face list exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
import spec_valence
from conftest import SHARED, icosphere

from nmc.coding import valence
from nmc.errors import CorruptFileError
from nmc.example import grid_faces
from nmc.kernels import backend


def _canon(faces: np.ndarray) -> list[tuple[int, ...]]:
    return sorted(tuple(np.roll(t, -int(np.argmin(t)))) for t in np.asarray(faces).tolist())


def _roundtrip(faces: np.ndarray, n: int) -> bytes:
    """Encode, check the decoded faces against the input, and decode with the reference and
    with the decoder written from the spec (tests/spec_valence.py)."""
    data, df, source = valence.encode(faces, n)
    assert _canon(source[df]) == _canon(faces)
    assert len(np.unique(source)) == len(source) == len(np.unique(faces))
    dec, nv = valence.decode(data)
    assert nv == len(source)
    np.testing.assert_array_equal(dec, df)
    spec, nv2 = spec_valence.decode(data)
    assert nv2 == nv
    np.testing.assert_array_equal(np.array(spec), df)
    return data


def _shuffled(faces: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, int]:
    """The faces in random order, each with a random rotation, over randomly relabelled vertices
    with a few unreferenced ones."""
    rng = np.random.default_rng(seed)
    f = faces[rng.permutation(len(faces))]
    rot = rng.integers(0, 3, len(f))
    f = np.stack([np.roll(t, -r) for t, r in zip(f, rot)])
    label = rng.permutation(n + 5)[:n]
    return label[f], n + 5


def _open_patch(n: int = 9) -> np.ndarray:
    return grid_faces(n, n, closed=False)


def _holes(faces: np.ndarray, seed: int, k: int) -> np.ndarray:
    """Faces with ``k`` faces removed that share no vertex (each opens a hole of three edges)."""
    rng = np.random.default_rng(seed)
    keep = np.ones(len(faces), bool)
    used: set[int] = set()
    for i in rng.permutation(len(faces)):
        if k == 0:
            break
        if used.isdisjoint(faces[i].tolist()):
            keep[i] = False
            used.update(faces[i].tolist())
            k -= 1
    return faces[keep]


CASES = {
    "sphere": lambda: (icosphere(3)[1], 642),
    "torus": lambda: (grid_faces(12, 9, closed=True), 108),
    "open patch": lambda: (_open_patch(), 81),
    "sphere with holes": lambda: (_holes(icosphere(2)[1], 0, 6), 162),
    "two components": lambda: (np.concatenate([icosphere(1)[1], grid_faces(6, 5, True) + 42]),
                               72),
    "single triangle": lambda: (np.array([[0, 1, 2]]), 3),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("seed", [0, 1])
def test_roundtrip_gives_the_input_faces(case, seed):
    faces, n = CASES[case]()
    f, m = _shuffled(faces, n, seed)
    _roundtrip(f, m)


def test_genus_and_boundary_together():
    """A torus with holes cut in it: splits, merges and hole vertices in one stream."""
    f = _holes(grid_faces(16, 12, closed=True), 3, 10)
    _roundtrip(*_shuffled(f, 192, 7))


def test_regular_sphere_costs_almost_nothing():
    """Every vertex of a subdivided icosahedron but twelve has valence 6: the stream is a few
    bytes per thousand vertices, a quarter of Draco's edgebreaker (144 bytes)."""
    from nmc.basemesh import CONNECTIVITY_BITS, _index_coords, encode_draco

    v, f = icosphere(4)
    data = _roundtrip(f, len(v))
    draco = encode_draco(_index_coords(len(v)), f, CONNECTIVITY_BITS, 4096.0, 8)
    assert len(data) < 0.3 * len(draco)
    assert 8 * len(data) / len(v) < 0.15  # bits per vertex


@pytest.mark.skipif(not (SHARED / "meshes" / "stanford_dragon.drc").exists(),
                    reason="../shared/meshes is absent (the dragon, genus 55 once decimated)")
def test_decimated_scan_with_handles_is_smaller_than_draco():
    from nmc.basemesh import CONNECTIVITY_BITS, _index_coords, encode_draco
    from nmc.mesh.io import load_mesh
    from nmc.remesh import Remesher

    mesh = load_mesh(SHARED / "meshes" / "stanford_dragon.drc")
    dec, _ = Remesher(mesh).decimation(3000)
    f = dec.faces
    euler = len(dec.vertices) - len(np.unique(np.sort(np.concatenate(
        [f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)) + len(f)
    assert euler < -50  # many handles: merges in the stream
    data = _roundtrip(f, len(dec.vertices))
    pts = _index_coords(len(dec.vertices))
    draco = min(len(encode_draco(pts, f, CONNECTIVITY_BITS, 4096.0, lv)) for lv in (8, 10))
    assert len(data) < 0.9 * draco


@pytest.mark.parametrize("name,faces", [
    ("edge with three faces", np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])),
    ("two fans at a vertex", np.array([[0, 1, 2], [0, 3, 4]])),
    ("flipped face", np.array([[0, 1, 2], [0, 1, 3]])),
    ("repeated corner", np.array([[0, 1, 1], [0, 1, 2]])),
    ("valence two (a pillow)", np.array([[0, 1, 2], [0, 2, 1]])),
])
def test_meshes_the_coder_does_not_take(name, faces):
    with pytest.raises(valence.ValenceError):
        valence.encode(faces, int(faces.max()) + 1)


def test_numpy_twin_decodes_the_same():
    f, n = _shuffled(_holes(grid_faces(10, 8, closed=True), 1, 4), 80, 2)
    data, df, _ = valence.encode(f, n)
    with backend("numpy"):
        dec, nv = valence.decode(data)
    np.testing.assert_array_equal(dec, df)


def test_corrupt_streams_are_refused():
    f, n = _shuffled(_holes(icosphere(2)[1], 2, 3), 162, 4)
    data, _, _ = valence.encode(f, n)
    with pytest.raises(CorruptFileError, match="not a valence stream"):
        valence.decode(b"DRACO" + data[5:])
    with pytest.raises(CorruptFileError, match="impossible"):
        valence.decode(data[:4] + (0).to_bytes(4, "little") + data[8:])
    for cut in (12, 13, len(data) // 2, len(data) - 1):
        with pytest.raises(CorruptFileError):
            valence.decode(data[:cut])
    with pytest.raises(CorruptFileError):
        valence.decode(data + b"\x00")
    # a wrong face count: the decoder runs out of faces or ends short of them
    for nf in (len(f) - 1, len(f) + 1):
        with pytest.raises(CorruptFileError):
            valence.decode(data[:8] + int(nf).to_bytes(4, "little") + data[12:])


def test_flipped_bits_never_crash_or_hang():
    """Any single flipped bit either fails with CorruptFileError or decodes to a valid mesh."""
    f, n = _shuffled(_holes(grid_faces(8, 8, closed=True), 5, 3), 64, 5)
    data = bytearray(valence.encode(f, n)[0])
    rng = np.random.default_rng(0)
    for pos in rng.integers(12, len(data), 60):
        bad = bytearray(data)
        bad[pos] ^= 1 << int(rng.integers(0, 8))
        try:
            faces, nv = valence.decode(bytes(bad))
        except CorruptFileError:
            continue
        assert faces.min() >= 0 and faces.max() < nv


def test_face_count_is_bounded_by_the_stream_size():
    """Before allocating, F must fit 2^16 + 2^8 faces per byte of the rANS stream (as §8.3
    bounds the subdivided vertices per byte; the encoder keeps Draco for a mesh beyond it), in
    the reference and in the spec decoder."""
    data, _, _ = valence.encode(grid_faces(12, 9, closed=True), 108)
    n = len(data) - 12
    limit = valence.FACES_FREE + valence.FACES_PER_BYTE * n
    for nf, ok in ((limit, True), (limit + 1, False)):
        bad = data[:8] + int(nf).to_bytes(4, "little") + data[12:]
        with pytest.raises(CorruptFileError) as e:  # a wrong count fails either way ...
            valence.decode(bad)
        assert ("faces in a valence stream" in str(e.value)) != ok  # ... but before the work
        with pytest.raises(spec_valence.Corrupt) as s:
            spec_valence.decode(bad)
        assert ("for the stream's size" in str(s.value)) != ok


def test_long_walks_are_refused(monkeypatch):
    """The splits' and merges' walks along the border are bounded (WALK_FREE + WALK_PER_FACE
    steps per face emitted so far), so decoding is linear in the faces. The torus's stream walks
    16 steps in all; with the bound at zero the decoder refuses it (the plain-Python twin reads
    the module's constants, the numba kernel has them compiled in)."""
    data, df, _ = valence.encode(grid_faces(12, 9, closed=True), 108)
    with backend("numpy"):
        np.testing.assert_array_equal(valence.decode(data)[0], df)
        monkeypatch.setattr(valence, "WALK_FREE", 0)
        monkeypatch.setattr(valence, "WALK_PER_FACE", 0)
        with pytest.raises(CorruptFileError, match="walk too far"):
            valence.decode(data)
