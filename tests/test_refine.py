"""The adaptive finest level (nmc.refine, docs/format.md §6.6, format 1.5)."""

from __future__ import annotations

import itertools
import json
import struct

import numpy as np
import pytest
from conftest import icosphere, rewrite, torus

from nmc.bitstream.container import read_container, read_header
from nmc.bitstream.ids import SectionId
from nmc.codecs.surface import decode_base
from nmc.codecs.wavelet import WaveletParams, encode_wavelet
from nmc.decode import decompress
from nmc.errors import ConfigError, CorruptFileError
from nmc.mesh.core import Mesh
from nmc.refine import SPLITS, refine, refined_faces, threshold_for
from nmc.remesh import Remesher
from nmc.subdivide import subdivide
from nmc.wavelet import WaveletConfig, decode_displacements


def _directed_edges(faces: np.ndarray) -> list[tuple[int, int]]:
    return [(int(f[i]), int(f[(i + 1) % 3])) for f in faces for i in range(3)]


def _signed_area(p: np.ndarray, tri) -> float:
    (x0, y0), (x1, y1), (x2, y2) = p[list(tri)]
    return 0.5 * ((x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0))


@pytest.mark.parametrize("mask", range(8))
def test_every_split_tiles_its_face_counter_clockwise(mask):
    """Each table row covers the parent triangle exactly once, all triangles counter-clockwise,
    using its three corners and exactly the kept edge vertices (checked on the plane)."""
    p = np.array([[0, 0], [4, 0], [1, 3], [2, 0], [2.5, 1.5], [0.5, 1.5]], dtype=float)
    tris = SPLITS[mask]
    assert all(_signed_area(p, t) > 0 for t in tris)
    assert sum(_signed_area(p, t) for t in tris) == pytest.approx(_signed_area(p, (0, 1, 2)))
    kept = {3 + k for k in range(3) if mask >> k & 1}
    assert set(itertools.chain(*tris)) == {0, 1, 2} | kept
    # interior edges are shared by two triangles in opposite directions: no overlap, no gap
    edges = _directed_edges(np.array(tris))
    boundary = [e for e in edges if (e[1], e[0]) not in edges]
    assert len(edges) == len(set(edges))
    walk = {a: b for a, b in boundary}  # the boundary is one loop around the parent
    loop, v = [0], walk[0]
    while v != 0:
        loop.append(v)
        v = walk[v]
    expect = [0] + ([3] if 3 in kept else []) + [1] + ([4] if 4 in kept else []) + [2] + (
        [5] if 5 in kept else [])
    assert loop == expect


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_keep_gives_a_closed_manifold_without_t_junctions(seed):
    v, f = icosphere(1)
    sub = subdivide(v, f, 2, "loop")
    rng = np.random.default_rng(seed)
    keep = np.ones(len(sub.vertices), dtype=bool)
    lo = sub.level_sizes[1]
    keep[lo:] = rng.random(len(keep) - lo) < 0.4
    faces = refined_faces(sub.faces, keep)
    edges = _directed_edges(faces)
    # closed and consistently oriented: every directed edge once, its reverse once
    assert len(edges) == len(set(edges)) and all((b, a) in set(edges) for a, b in edges)
    used = np.unique(faces)
    assert set(used.tolist()) == set(np.flatnonzero(keep).tolist())
    n_e = len(edges) // 2
    assert len(used) - n_e + len(faces) == 2  # Euler characteristic of a sphere
    assert len(faces) == len(sub.faces) // 4 + 2 * int(keep[lo:].sum())


def _spec_refine(P, faces, level_sizes, parents, rt):
    """§6.6 as written: plain Python floats and loops."""
    s = len(level_sizes) - 1
    lo, hi, v0 = level_sizes[s - 1], level_sizes[s], level_sizes[0]
    keep = [True] * lo + [False] * (hi - lo)
    for v in range(lo, hi):
        a, b = (int(x) for x in parents[v - v0])
        e = [float(P[v][k]) - 0.5 * (float(P[a][k]) + float(P[b][k])) for k in range(3)]
        keep[v] = (e[0] * e[0] + e[1] * e[1]) + e[2] * e[2] > rt
    table = {0: [(0, 1, 2)], 1: [(0, 3, 2), (3, 1, 2)], 2: [(1, 4, 0), (4, 2, 0)],
             3: [(3, 1, 4), (2, 0, 3), (2, 3, 4)], 4: [(2, 5, 1), (5, 0, 1)],
             5: [(5, 0, 3), (1, 2, 5), (1, 5, 3)], 6: [(4, 2, 5), (0, 1, 4), (0, 4, 5)],
             7: [(0, 3, 5), (3, 1, 4), (5, 4, 2), (3, 4, 5)]}
    out = []
    for f in range(len(faces) // 4):
        a, m_ab, m_ca = (int(x) for x in faces[4 * f])
        b, m_bc = int(faces[4 * f + 1][1]), int(faces[4 * f + 1][2])
        c = int(faces[4 * f + 2][2])
        corner = (a, b, c, m_ab, m_bc, m_ca)
        mask = keep[m_ab] + 2 * keep[m_bc] + 4 * keep[m_ca]
        out += [(corner[i], corner[j], corner[k]) for i, j, k in table[mask]]
    index, n = {}, 0
    for v in range(hi):
        if keep[v]:
            index[v] = n
            n += 1
    return ([P[v] for v in range(hi) if keep[v]],
            np.array([[index[x] for x in t] for t in out], dtype=np.int64))


@pytest.fixture(scope="module")
def refined_file():
    v, f = torus(32, 20)
    mesh = Mesh(v, f)
    p = WaveletParams(120, 2, "predictive", 9, wavelet=WaveletConfig(step=2e-3),
                      max_faces=len(f))
    return mesh, encode_wavelet(Remesher(mesh), p)


def test_decoder_matches_a_refine_written_from_the_spec(refined_file):
    mesh, enc = refined_file
    c = read_container(enc.data)
    assert c.version == (1, 6) and "w.rt" in c.header.extra  # 1.6: valence connectivity
    base_v, base_f = decode_base(c, c.header)
    sub = subdivide(base_v, base_f, c.header.subdivisions, "loop")
    fields = enc.params["wavelet"]
    cfg = WaveletConfig(**fields)
    P = sub.vertices + decode_displacements(c.section(SectionId.DISPLACEMENTS), sub, cfg,
                                            c.version)
    pts, faces = _spec_refine(P, sub.faces, sub.level_sizes, sub.parents, c.header.extra["w.rt"])
    out = decompress(enc.data)
    np.testing.assert_array_equal(out.faces, faces)
    np.testing.assert_array_equal(out.vertices, np.array(pts) / c.header.scale + c.header.center)
    assert len(sub.faces) // 4 < out.n_faces <= mesh.n_faces < len(sub.faces)


def test_threshold_fills_the_face_budget():
    """The chosen threshold keeps as many faces as fit: keeping one more vertex (the next by
    deviation) would exceed the budget (counted by refining again, not by the formula)."""
    v, f = icosphere(2)
    sub = subdivide(v * (1 + 0.05 * np.sin(7 * v[:, :1])), f, 2, "loop")
    P = sub.vertices + 0.01 * np.sin(13 * sub.vertices)
    for budget in (1400, 2000, 3000):
        rt = threshold_for(P, sub.faces, sub.level_sizes, sub.parents, budget)
        _, faces = refine(P, sub.faces, sub.level_sizes, sub.parents, rt)
        assert len(faces) <= budget
        lo = sub.level_sizes[1]
        e = P[lo:] - 0.5 * (P[sub.parents[lo - len(v):, 0]] + P[sub.parents[lo - len(v):, 1]])
        d2 = (e ** 2).sum(axis=1)
        nxt = np.max(d2[d2 <= rt])  # the first vertex left out
        _, more = refine(P, sub.faces, sub.level_sizes, sub.parents, np.nextafter(nxt, -1))
        assert len(more) > budget
    assert threshold_for(P, sub.faces, sub.level_sizes, sub.parents, len(sub.faces)) is None
    assert threshold_for(P, sub.faces, sub.level_sizes, sub.parents, len(sub.faces) // 4 - 1) \
        is None


def test_bad_thresholds_and_versions_are_corrupt(refined_file, monkeypatch):
    import nmc.basemesh as bm
    from nmc.coding.valence import ValenceError

    mesh, enc = refined_file
    for bad in (-1.0, float("nan"), float("inf"), 3):
        with pytest.raises(CorruptFileError, match="w.rt"):
            decompress(rewrite(enc.data, {"w.rt": bad}))
    with pytest.raises(CorruptFileError, match="1.6"):
        decompress(rewrite(enc.data, minor=5))

    def refuse(faces, n):
        raise ValenceError("not here")

    monkeypatch.setattr(bm.valence, "encode", refuse)  # Draco's faces: w.rt alone needs 1.5
    p = WaveletParams(120, 2, "predictive", 9, wavelet=WaveletConfig(step=2e-3),
                      max_faces=mesh.n_faces)
    draco = encode_wavelet(Remesher(mesh), p)
    assert read_container(draco.data).version == (1, 5)
    with pytest.raises(CorruptFileError, match="1.5"):
        decompress(rewrite(draco.data, minor=4))
    flat = encode_wavelet(Remesher(mesh), WaveletParams(120, 0, "predictive", 9,
                                                        wavelet=WaveletConfig(step=2e-3)))
    with pytest.raises(CorruptFileError, match="subdivision"):  # nothing to refine at s = 0
        decompress(rewrite(flat.data, {"w.rt": 1e-6}))


def test_one_subdivision_on_an_open_grid_matches_the_spec():
    """s = 1 and boundary edges (one face each): the decoder against the spec-written Refine."""
    from nmc.example import grid_faces

    n = 12
    u, w = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    v = np.stack([u, w, 0.1 * np.sin(6 * u) * np.cos(5 * w)], -1).reshape(-1, 3)
    sub = subdivide(v, grid_faces(n, n, closed=False), 1, "loop")
    P = sub.vertices + 0.002 * np.sin(40 * sub.vertices)
    lo = sub.level_sizes[0]
    e = P[lo:] - 0.5 * (P[sub.parents[:, 0]] + P[sub.parents[:, 1]])
    rt = float(np.median((e ** 2).sum(axis=1)))
    pts, faces = refine(P, sub.faces, sub.level_sizes, sub.parents, rt)
    want_pts, want_faces = _spec_refine(P, sub.faces, sub.level_sizes, sub.parents, rt)
    np.testing.assert_array_equal(faces, want_faces)
    assert pts.tobytes() == np.array(want_pts).tobytes()
    assert len(sub.faces) // 4 < len(faces) < len(sub.faces)


def test_levels_and_face_caps_of_a_refined_file(refined_file):
    _, enc = refined_file
    s = read_header(enc.data).header.subdivisions
    full = decompress(enc.data)
    coarse = decompress(enc.data, level=s - 1)  # uniform: the level-(s-1) faces
    uniform = decompress(rewrite(enc.data, drop=("w.rt",)), level=s)
    assert uniform.n_faces == 4 * coarse.n_faces
    assert coarse.n_faces < full.n_faces < uniform.n_faces
    assert decompress(enc.data, max_faces=full.n_faces).n_faces == full.n_faces
    assert decompress(enc.data, max_faces=full.n_faces - 1).n_faces == coarse.n_faces
    # the refined mesh is the uniform one's kept vertices, in order
    kept = {tuple(x) for x in full.vertices}
    assert kept <= {tuple(x) for x in uniform.vertices}


def test_a_face_budget_below_the_coarser_level_is_refused(refined_file):
    mesh, _ = refined_file
    p = WaveletParams(120, 2, "predictive", 9, wavelet=WaveletConfig(step=2e-3), max_faces=100)
    with pytest.raises(ConfigError, match="max_faces 100"):
        encode_wavelet(Remesher(mesh), p)


def test_info_shows_the_threshold(capsys):
    from pathlib import Path

    from nmc.cli import main

    path = Path(__file__).parent / "golden" / "wavelet_refined_1_5.nmc"
    assert main(["info", str(path), "--json"]) == 0
    rt = json.loads(capsys.readouterr().out)["refine"]
    assert rt == struct_threshold(path.read_bytes())
    assert main(["info", str(path)]) == 0
    assert f"w.rt {rt:.3g}" in capsys.readouterr().out


def struct_threshold(data: bytes) -> float:
    """The FLOAT entry 'w.rt' read straight from the header bytes (docs/format.md §2.2)."""
    key = b"\x04w.rt\x01"  # blob of 4 bytes, then ValueType FLOAT
    i = data.index(key) + len(key)
    return struct.unpack_from("<d", data, i)[0]
