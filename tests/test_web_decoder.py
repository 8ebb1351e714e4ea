"""The JavaScript decoder (web/, docs/format.md) against the reference decoder nmc.decode.

Small procedural meshes are encoded with the Python encoder (wavelet with Loop and midpoint,
every frame, raw, Draco and predictive base meshes; the Draco codec), then one node process
decodes them all (``web/bin/nmc-batch.mjs``); faces must be identical and vertices bit-identical to
:func:`nmc.decode.decompress`, also for every level, every level prefix (``partial``) and
``max_faces``. Truncated and corrupted files must give an NmcError in JavaScript (its class name,
no other exception). Skips when ``node`` or ``web/node_modules`` is absent.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
WEB = REPO / "web"
BATCH = WEB / "bin" / "nmc-batch.mjs"


def node_available() -> str | None:
    """Why the JavaScript decoder cannot run here, or None when it can."""
    if shutil.which("node") is None:
        return "node is not on PATH (the JavaScript decoder needs node >= 18)"
    version = subprocess.run(["node", "--version"], capture_output=True, text=True,
                             timeout=30).stdout.strip()
    if int(version.lstrip("v").split(".")[0] or 0) < 18:
        return f"node {version} is too old (the JavaScript decoder needs node >= 18)"
    if not (WEB / "node_modules" / "draco3d").is_dir():
        return "web/node_modules is absent: run `npm ci` in web/"
    return None


def js_decode_batch(jobs: list[dict], workdir: Path, timeout_ms: int = 60_000,
                    total_timeout: float | None = None) -> list[dict]:
    """Decode ``jobs`` ({"path", "level"?, "partial"?, "fill"?, "maxFaces"?}) in one node process.

    Returns one dict per job: the batch tool's result (``ok``, ``error``, ``message``, ``nmc``,
    ``ms``, ...) plus ``vertices`` ((V, 3) float64) and ``faces`` ((F, 3) int64) when it decoded.
    """
    workdir.mkdir(parents=True, exist_ok=True)
    spec = workdir / "jobs.json"
    spec.write_text(json.dumps([{k: (str(v) if k == "path" else v) for k, v in j.items()}
                                for j in jobs]))
    out = workdir / "out"
    if out.exists():
        shutil.rmtree(out)
    limit = total_timeout if total_timeout is not None else 60 + len(jobs) * timeout_ms / 1000
    subprocess.run(["node", str(BATCH), str(spec), str(out), "--timeout-ms", str(timeout_ms)],
                   check=True, timeout=limit, capture_output=True)
    results = json.loads((out / "results.json").read_text())
    for i, r in enumerate(results):
        if r.get("ok"):
            r["vertices"] = np.fromfile(out / f"{i}.f64", dtype="<f8").reshape(-1, 3)
            r["faces"] = np.fromfile(out / f"{i}.u32", dtype="<u4").astype(np.int64).reshape(-1, 3)
    return results


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    """Max |a - b| over the bounding-box diagonal of ``b`` (inf when the shapes differ)."""
    if a.shape != b.shape:
        return float("inf")
    if a.size == 0:
        return 0.0
    diag = float(np.linalg.norm(b.max(axis=0) - b.min(axis=0))) or 1.0
    return float(np.abs(a - b).max()) / diag


pytestmark = pytest.mark.skipif(node_available() is not None, reason=str(node_available()))


@pytest.fixture(scope="module")
def files() -> dict[str, bytes]:
    from conftest import icosphere

    from nmc.bitstream.container import read_header
    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.mesh.core import Mesh
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    v, f = icosphere(3)
    v = v * (1.0 + 0.08 * np.sin(5 * v[:, :1]) * np.cos(3 * v[:, 1:2]))
    r = Remesher(Mesh(v * 2.0 + [0.5, -1.0, 3.0], f))
    out = {}
    for name, base, sub, w in [
        ("loop-normal", "draco", 2, WaveletConfig(step=1e-3, scheme="loop")),
        ("midpoint-local", "draco", 2, WaveletConfig(step=1e-3, scheme="midpoint", frame="local")),
        ("loop-xyz-raw", "raw", 2, WaveletConfig(step=2e-3, scheme="loop", frame="xyz",
                                                 update=0.0)),
        ("midpoint-raw-s3", "raw", 3, WaveletConfig(step=1e-3, scheme="midpoint",
                                                    level_factor=1.7)),
        ("loop-predictive", "predictive", 2, WaveletConfig(step=1e-3, scheme="loop")),
        ("midpoint-local-predictive", "predictive", 3, WaveletConfig(step=1e-3,
                                                                     scheme="midpoint",
                                                                     frame="local")),
    ]:
        p = WaveletParams(coarse_vertices=50, subdivisions=sub, base_coding=base, wavelet=w,
                          base_bits=9 if base == "predictive" else 11)
        out[name] = encode_wavelet(r, p, decode=False).data
    for name, sub, w, cap in [  # an adaptive finest level (format 1.5, w.rt)
        ("loop-refined", 2, WaveletConfig(step=1e-3, scheme="loop"), 1000),
        ("midpoint-local-refined-s3", 3, WaveletConfig(step=1e-3, scheme="midpoint",
                                                       frame="local"), 3000),
    ]:
        p = WaveletParams(coarse_vertices=50, subdivisions=sub, base_coding="predictive",
                          base_bits=9, wavelet=w, max_faces=cap)
        out[name] = encode_wavelet(r, p, decode=False).data
        assert "w.rt" in read_header(out[name]).header.extra
    return out


@pytest.fixture(scope="module")
def draco_file() -> bytes:
    from conftest import icosphere

    from nmc.baselines.draco import draco_encode
    from nmc.bitstream import BaseMeshCoding, CodecKind, Header, SectionId, write_container
    from nmc.mesh.core import Mesh

    v, f = icosphere(2)
    data = draco_encode(Mesh(v, f), quantization_bits=12)
    h = Header(codec=CodecKind.DRACO, base_mesh_coding=BaseMeshCoding.DRACO, base_mesh_bits=12)
    return write_container(h, [(SectionId.BASE_MESH, data)])


def _reference(data: bytes, **kw):
    from nmc.decode import decompress

    return decompress(data, **kw)


def _write(tmp: Path, name: str, data: bytes) -> Path:
    p = tmp / f"{name}.nmc"
    p.write_bytes(data)
    return p


def test_js_decodes_like_the_reference(files, draco_file, tmp_path):
    from nmc.decode import level_prefixes

    jobs, want = [], []
    for name, data in {**files, "draco": draco_file}.items():
        path = _write(tmp_path, name, data)
        jobs.append({"path": path})
        want.append((name, _reference(data)))
        if name == "draco":
            continue
        s = int(data[18 + 1])  # header byte 1: subdivisions
        for lev in range(s):
            jobs.append({"path": path, "level": lev})
            want.append((f"{name} level {lev}", _reference(data, level=lev)))
        for lev, cut in enumerate(level_prefixes(data)[:-1]):
            cp = _write(tmp_path, f"{name}-prefix{lev}", data[:cut])
            jobs.append({"path": cp, "partial": True})
            want.append((f"{name} prefix B_{lev}", _reference(data[:cut], partial=True)))
        for mf in sorted({len(_reference(data, level=1).faces), len(_reference(data).faces)}):
            jobs.append({"path": path, "maxFaces": mf})
            want.append((f"{name} max_faces {mf}", _reference(data, max_faces=mf)))
    got = js_decode_batch(jobs, tmp_path / "js")
    for (what, ref), r in zip(want, got, strict=True):
        assert r["ok"], f"{what}: {r.get('error')}: {r.get('message')}"
        np.testing.assert_array_equal(r["faces"], ref.faces, err_msg=what)
        assert r["vertices"].shape == ref.vertices.shape, what
        # bit-identical (also the sign of zero)
        assert r["vertices"].tobytes() == np.ascontiguousarray(ref.vertices).tobytes(), (
            f"{what}: max error / diagonal {relative_error(r['vertices'], ref.vertices)}")


def test_js_raises_nmc_errors_on_bad_files(files, tmp_path):
    rng = np.random.default_rng(5)
    jobs, cases = [], []
    data = files["loop-normal"]
    raw = files["loop-xyz-raw"]
    for cut in (0, 3, 17, 40, 200, len(data) // 2, len(data) - 1):
        jobs.append({"path": _write(tmp_path, f"cut{cut}", data[:cut])})
        cases.append(f"truncated at {cut}")
    for i in range(12):
        b = bytearray(raw if i % 2 else data)
        for _ in range(1 + i % 3):
            j = int(rng.integers(len(b)))
            b[j] ^= 1 << int(rng.integers(8))
        jobs.append({"path": _write(tmp_path, f"flip{i}", bytes(b))})
        cases.append(f"bit flips {i}")
    jobs.append({"path": _write(tmp_path, "text", b"solid cube\nfacet normal 0 0 1\n")})
    cases.append("not an nmc file")
    refined = files["loop-refined"]
    from conftest import rewrite

    for what, bad in (("w.rt < 0", rewrite(refined, {"w.rt": -1.0})),
                      ("w.rt in a 1.4 file", rewrite(refined, minor=4))):
        jobs.append({"path": _write(tmp_path, what.replace(" ", "_"), bad)})
        cases.append(what)
    got = js_decode_batch(jobs, tmp_path / "js")
    names = []
    for what, r in zip(cases, got, strict=True):
        assert not r["ok"], f"{what}: decoded"
        assert r["nmc"], f"{what}: {r['error']}: {r.get('stack')}"
        names.append(r["error"])
    assert "TruncatedFileError" in names and "ChecksumError" in names
    assert names[-3] == "NotAnNMCFileError" and names[-2:] == ["CorruptFileError"] * 2
    # the reference agrees that these files do not decode
    from nmc.decode import decompress
    from nmc.errors import NMCError

    for j in jobs[:7]:
        with pytest.raises(NMCError):
            decompress(Path(j["path"]).read_bytes())


HAVE_NEURAL = (WEB / "src" / "neural.js").exists()
HAVE_SEAMS = (WEB / "src" / "seams.js").exists()


def _neural_file(activation: int, seams: int = 0, edge_scale: float = 2.0,
                 weight_sigma: float = 0.3) -> bytes:
    """A NEURAL_FIELD file of random quantized weights (docs/format.md §7.1 shapes), untrained."""
    from conftest import icosphere

    from nmc.bitstream import BaseMeshCoding, CodecKind, Header, SectionId, write_container
    from nmc.bitstream.container import pack_raw_mesh
    from nmc.coding.quantize import encode_tensors, quantize_tensor

    rng = np.random.default_rng(activation)
    q, layers, k, g = 4, 2, 16, 1
    shapes = []
    for i in range(layers):
        shapes += [(k, 6 * q if i == 0 else k), (k,)]
    shapes += [(k,)] * (2 * layers)
    for j in range(g):
        shapes += [(k, 6 * q if j == 0 else k), (k,)]
    shapes += [(k,)] * (2 * max(0, g - 1)) + [(3, k), (3,)]
    tensors = [quantize_tensor(rng.normal(0, weight_sigma, s), 8) for s in shapes]
    params, weights = encode_tensors(tensors)
    v, f = icosphere(1)
    extra = {"f.cx": 0.0, "f.cy": 0.0, "f.cz": 0.0, "f.s": 0.5, "f.e": edge_scale, "f.o": 0.01}
    if seams:
        extra["seams"] = 1
    h = Header(codec=CodecKind.NEURAL_FIELD, subdivisions=2, pe_frequencies=q, layers=layers,
               width=k, ring_layers=g, activation=activation, weight_bits=8,
               center=(0.1, 0.2, 0.3), scale=0.5, base_mesh_coding=BaseMeshCoding.RAW_F32,
               extra=extra)
    return write_container(h, [(SectionId.BASE_MESH, pack_raw_mesh(v, f, BaseMeshCoding.RAW_F32)),
                               (SectionId.QUANT_PARAMS, params), (SectionId.WEIGHTS, weights)])


@pytest.mark.skipif(not HAVE_NEURAL, reason="web/src/neural.js is not in this tree")
def test_js_neural_files_within_tolerance(tmp_path):
    jobs, refs = [], []
    for act in (1, 2, 3):  # RELU, SILU, GELU
        data = _neural_file(act)
        jobs.append({"path": _write(tmp_path, f"neural{act}", data)})
        refs.append(_reference(data))
        jobs.append({"path": jobs[-1]["path"], "level": 1})
        refs.append(_reference(data, level=1))
    for (r, ref) in zip(js_decode_batch(jobs, tmp_path / "js"), refs, strict=True):
        assert r["ok"], f"{r.get('error')}: {r.get('message')}"
        np.testing.assert_array_equal(r["faces"], ref.faces)
        assert relative_error(r["vertices"], ref.vertices) <= 1e-6


@pytest.mark.skipif(not HAVE_NEURAL, reason="web/src/neural.js is not in this tree")
def test_weights_and_ring_weights_beyond_the_bounds_are_corrupt_in_both_decoders(tmp_path):
    """docs/format.md §3.3 and §7.2: |w| <= 2^32 and |e_ij| <= 2^20, so no binary32 sum of the
    forward pass can overflow in one decoder and not in the other."""
    from nmc.decode import decompress
    from nmc.errors import CorruptFileError

    bad = {"ring": _neural_file(2, edge_scale=1e9), "weights": _neural_file(2, weight_sigma=1e10)}
    near = _neural_file(2, edge_scale=1e6)  # ring weights of order 2^15: still decodes
    jobs = [{"path": _write(tmp_path, k, d)} for k, d in bad.items()]
    jobs.append({"path": _write(tmp_path, "near", near)})
    got = js_decode_batch(jobs, tmp_path / "js")
    for (what, data), r in zip(bad.items(), got, strict=False):
        with pytest.raises(CorruptFileError, match="2\\^20" if what == "ring" else "2\\^32"):
            decompress(data)
        assert not r["ok"] and r["error"] == "CorruptFileError", (what, r)
    ref = _reference(near)
    assert got[-1]["ok"] and relative_error(got[-1]["vertices"], ref.vertices) <= 1e-6


@pytest.mark.skipif(not HAVE_SEAMS, reason="web/src/seams.js is not in this tree")
def test_js_seam_files_within_tolerance(tmp_path):
    from conftest import icosphere

    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.mesh.core import Mesh
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    v, f = icosphere(3)
    a, b = f[0, 0], f[0, 1]
    v = np.vstack([v, (v[a] + v[b]) * 0.8])  # a fin: edge (a, b) gets a third face
    r = Remesher(Mesh(v, np.vstack([f, [[a, b, len(v) - 1]]])))
    assert r.split
    data = encode_wavelet(r, WaveletParams(coarse_vertices=60, subdivisions=2,
                                           wavelet=WaveletConfig(step=1e-3)), decode=False).data
    jobs = [{"path": _write(tmp_path, "seams", data)}, {"path": _write(tmp_path, "seams", data),
                                                        "level": 1}]
    refs = [_reference(data), _reference(data, level=1)]
    for (r, ref) in zip(js_decode_batch(jobs, tmp_path / "js"), refs, strict=True):
        assert r["ok"], f"{r.get('error')}: {r.get('message')}"
        np.testing.assert_array_equal(r["faces"], ref.faces)
        assert relative_error(r["vertices"], ref.vertices) <= 1e-9


def _wavelet_file_of(v: np.ndarray, f: np.ndarray, scheme: str, s: int, frame: int,
                     seed: int) -> bytes:
    """A WAVELET file of a raw base mesh (any faces, also degenerate) with random coefficients."""
    from nmc.bitstream import BaseMeshCoding, CodecKind, Header, SectionId, write_container
    from nmc.bitstream.container import pack_raw_mesh
    from nmc.subdivide import subdivide
    from nmc.wavelet import encode_coefficients

    sub = subdivide(v, f, s, scheme)
    rng = np.random.default_rng(seed)
    q = rng.integers(-4, 5, size=(len(sub.vertices), 1 if frame == 0 else 3))
    q[rng.random(q.shape) < 0.5] = 0
    extra = {"w.step": 1e-3, "w.lf": 1.5, "w.tf": 3.0, "w.frame": frame, "w.p": 0.5,
             "w.u": 0.125, "w.dz": 0.25, "w.sub": int(scheme == "loop")}
    h = Header(codec=CodecKind.WAVELET, subdivisions=s, center=(1.0, -2.0, 0.5), scale=0.7,
               base_mesh_coding=BaseMeshCoding.RAW_F32, extra=extra)
    return write_container(h, [(SectionId.BASE_MESH,
                                pack_raw_mesh(v, f, BaseMeshCoding.RAW_F32)),
                               (SectionId.DISPLACEMENTS, encode_coefficients(q, sub.level_sizes))])


def test_js_degenerate_base_meshes_like_the_reference(tmp_path):
    """Faces with repeated corners and repeated faces (edges (i, i), non-manifold edges), both
    position rules and every frame: bit-identical to the reference."""
    from conftest import icosphere

    rng = np.random.default_rng(11)
    v, f = icosphere(1)
    f = f.copy()
    f[::5, 1] = f[::5, 0]  # repeated corners
    f = np.vstack([f, f[:4], [[0, 0, 0], [1, 2, 1]]])  # repeated and fully degenerate faces
    v = v + rng.normal(0, 0.01, v.shape)
    jobs, refs = [], []
    for i, (scheme, frame) in enumerate([("loop", 0), ("loop", 1), ("midpoint", 2),
                                         ("loop", 2)]):
        data = _wavelet_file_of(v, f, scheme, 3, frame, i)
        path = _write(tmp_path, f"degenerate{i}", data)
        for lev in (None, 1):
            jobs.append({"path": path, "level": lev})
            refs.append(_reference(data, level=lev))
    for r, ref in zip(js_decode_batch(jobs, tmp_path / "js"), refs, strict=True):
        assert r["ok"], f"{r.get('error')}: {r.get('message')}"
        np.testing.assert_array_equal(r["faces"], ref.faces)
        assert r["vertices"].tobytes() == np.ascontiguousarray(ref.vertices).tobytes(), (
            relative_error(r["vertices"], ref.vertices))


# --- FULLRES (docs/format.md §12) ------------------------------------------------------------


def _fullres_files() -> dict[str, bytes]:
    """Small FULLRES files: every mesh of tests/test_fullres.py (boundaries, two components,
    unreferenced and non-manifold vertices) under each predictor and frame."""
    from test_fullres import meshes

    from nmc.codecs.fullres import FullresCoder, FullresParams

    variants = {"gate-t1": FullresParams(2.0 ** -11), "gate-t4": FullresParams(2.0 ** -12, 4.0),
                "midpoint": FullresParams(2.0 ** -10, 2.0, predictor="midpoint"),
                "xyz": FullresParams(2.0 ** -12, frame="xyz"),
                "fan": FullresParams(2.0 ** -13, 3.0, frame="fan")}
    out = {}
    for name, mesh in sorted(meshes().items()):
        coder = FullresCoder(mesh)
        for vname, p in variants.items():
            out[f"{name}-{vname}"] = coder.encode(p, decode=False).data
    return out


@pytest.fixture(scope="module")
def fullres_files() -> dict[str, bytes]:
    return _fullres_files()


def _assert_same(r: dict, ref, what: str) -> None:
    assert r["ok"], f"{what}: {r.get('error')}: {r.get('message')}"
    np.testing.assert_array_equal(r["faces"], ref.faces, err_msg=what)
    assert r["vertices"].tobytes() == np.ascontiguousarray(ref.vertices).tobytes(), (
        f"{what}: max error / diagonal {relative_error(r['vertices'], ref.vertices)}")


def test_js_fullres_files_like_the_reference(fullres_files, tmp_path):
    jobs, want = [], []
    for name, data in fullres_files.items():
        path = _write(tmp_path, name, data)
        ref = _reference(data)
        jobs += [{"path": path}, {"path": path, "level": 0},
                 {"path": path, "maxFaces": len(ref.faces)}, {"path": path, "level": 1},
                 {"path": path, "maxFaces": len(ref.faces) - 1}]
        want += [(name, ref), (f"{name} level 0", ref), (f"{name} max_faces", ref),
                 (f"{name} level 1", None), (f"{name} max_faces below", None)]
    got = js_decode_batch(jobs, tmp_path / "js")
    for (what, ref), r in zip(want, got, strict=True):
        if ref is None:  # a single level (0); max_faces below the file's faces
            assert not r["ok"] and r["error"] == "ConfigError", (what, r)
        else:
            _assert_same(r, ref, what)


def _long_varint(v: int, n: int) -> bytes:
    """``v`` (< 2^14) as an ``n``-byte LEB128 varint (over-long: trailing zero groups)."""
    out = [(v & 0x7F) | 0x80, ((v >> 7) & 0x7F) | 0x80] + [0x80] * (n - 3) + [0]
    return bytes(out)


def _geometry_with_long_first_frequency(geo: bytes, n: int) -> bytes:
    """GEOMETRY with the first class frequency written in ``n`` bytes (same value)."""
    pos = 0
    while geo[pos] & 0x80:  # V
        pos += 1
    pos += 2  # last byte of V, K
    end = pos
    v, sh = 0, 0
    while True:
        v |= (geo[end] & 0x7F) << sh
        sh += 7
        end += 1
        if not geo[end - 1] & 0x80:
            break
    assert v < 1 << 14
    return geo[:pos] + _long_varint(v, n) + geo[end:]


def _edit(payload: bytes, rng, mode: int, lo: int) -> bytes:
    """``payload`` altered: 1-3 bytes from ``lo`` on flipped (mode 0), truncated (1), bytes
    appended (2), or one of its first 12 bytes replaced (3)."""
    b = bytearray(payload)
    if mode == 0:
        for j in rng.integers(lo, len(b), rng.integers(1, 4)):
            b[j] ^= int(rng.integers(1, 256))
    elif mode == 1:
        b = b[:int(rng.integers(0, len(b)))]
    elif mode == 2:
        b += bytes(rng.integers(0, 256, int(rng.integers(1, 5)), dtype=np.uint8))
    else:
        for j in rng.integers(0, min(len(b), 12), 1):
            b[j] = int(rng.integers(256))
    return bytes(b)


def test_js_fullres_bad_files_raise_nmc_errors_like_the_reference(fullres_files, tmp_path):
    """Truncations, bit flips (CRCs), header entries, the version, and GEOMETRY and valence
    BASE_MESH edits under a valid CRC: the JavaScript decoder raises an NmcError exactly where
    the reference raises one, and otherwise decodes the reference's mesh."""
    from conftest import rewrite
    from test_fullres import _rewrite

    from nmc.bitstream.container import read_container
    from nmc.bitstream.ids import SectionId
    from nmc.errors import NMCError

    data = fullres_files["two-components-fan"]
    geo = read_container(data).section(SectionId.GEOMETRY)
    rng = np.random.default_rng(13)
    cases: list[tuple[str, bytes]] = []
    for cut in (0, 5, 17, 60, 120, len(data) // 2, len(data) - 1):
        cases.append((f"truncated at {cut}", data[:cut]))
    for i in range(8):
        b = bytearray(data)
        for j in rng.integers(0, len(b), 1 + i % 3):
            b[j] ^= 1 << int(rng.integers(8))
        cases.append((f"bit flips {i}", bytes(b)))
    for bad in ({"r.h": -1.0}, {"r.h": 2.0 ** -41}, {"r.t": 0.5}, {"r.t": 1025.0},
                {"r.frame": 3}, {"r.frame": 1}, {"r.pred": 2}, {"r.h": 3}):
        cases.append((f"header {bad}", _rewrite(data, extra=bad)))
    cases.append(("format 1.2", _rewrite(data, minor=2)))
    for n in (9, 10):  # a class frequency of 9 bytes is allowed, of 10 bytes corrupt
        cases.append((f"{n}-byte frequency", _rewrite(
            data, geometry=_geometry_with_long_first_frequency(geo, n))))
    for i in range(40):
        cases.append((f"GEOMETRY edit {i}", _rewrite(data, geometry=_edit(geo, rng, i % 4, 0))))
    conn = read_container(data).section(SectionId.BASE_MESH)
    assert bytes(conn[:4]) == b"NMCV"  # the faces as a valence stream (§12.5)
    for i in range(24):  # bit flips after the counts, truncations, the counts
        b = _edit(conn, rng, (0, 1, 3)[i % 3], 12)
        cases.append((f"BASE_MESH edit {i}",
                       rewrite(data, None, None, sections={SectionId.BASE_MESH: b})))
    jobs = [{"path": _write(tmp_path, f"case{i}", d)} for i, (_, d) in enumerate(cases)]
    got = js_decode_batch(jobs, tmp_path / "js")
    decoded = refused = 0
    for (what, d), r in zip(cases, got, strict=True):
        try:
            ref = _reference(d)
        except NMCError as e:
            assert not r["ok"] and r["nmc"], (what, type(e).__name__, r)
            refused += 1
            continue
        _assert_same(r, ref, what)
        decoded += 1
    assert refused >= 30 and decoded >= 2  # the 9-byte frequency case decodes in both
    names = {r["error"] for r in got if not r["ok"]}
    assert {"TruncatedFileError", "ChecksumError", "CorruptFileError"} <= names


_TRAVERSE_JS = """
import { readFileSync, writeFileSync } from 'node:fs';
const m = await import(process.argv[1]);
const job = JSON.parse(readFileSync(process.argv[2], 'utf8'));
const faces = Uint32Array.from(job.faces);
const t = m.traverse(faces, job.nv);
const P = m.positions(t, Int32Array.from(job.q), faces, job.fields);
writeFileSync(process.argv[3], JSON.stringify({order: [...t.order], kind: [...t.kind],
  ra: [...t.ra], rb: [...t.rb], ro: [...t.ro]}));
writeFileSync(process.argv[3] + '.f64', new Uint8Array(P.buffer));
"""


@pytest.mark.parametrize("frame, predictor", [(0, 0), (1, 0), (2, 1), (0, 2), (2, 2)])
def test_js_traversal_and_positions_on_degenerate_faces(frame, predictor, tmp_path):
    """web/src/fullres.js traverse() and positions() against nmc.meshcoder on faces no Draco
    stream holds: repeated corners, repeated faces, an edge of four faces, unused vertices."""
    from test_fullres import torus

    from nmc.meshcoder import FRAMES, PREDICTORS, code_positions, traverse

    rng = np.random.default_rng(frame + 3 * predictor)
    _, f = torus(8, 6)
    nv = 48 + 6  # the last vertices: fins, then unused
    f = f[rng.permutation(len(f))]
    f[::9, 1] = f[::9, 0]
    f = np.vstack([f, f[:5], f[7:9, ::-1], [[2, 2, 2], [3, 4, 3]],
                   [[5, 6, 48], [6, 5, 49], [5, 6, 50]]])
    trav = traverse(f, nv)
    q = rng.integers(-40, 41, (nv, 3))
    q[rng.random(q.shape) < 0.3] = 0
    h, t = 2.0 ** -6, (1.0 if frame == 1 else 2.5)
    ref, _ = code_positions(trav, h, t, q=q, predictor=PREDICTORS[predictor],
                            frame=FRAMES[frame])
    job = tmp_path / "job.json"
    job.write_text(json.dumps({"faces": f.reshape(-1).tolist(), "nv": nv,
                               "q": q.reshape(-1).tolist(),
                               "fields": {"step": h, "tangent": t, "frame": frame,
                                          "predictor": predictor}}))
    out = tmp_path / "out.json"
    subprocess.run(["node", "--input-type=module", "-e", _TRAVERSE_JS,
                    str(WEB / "src" / "fullres.js"), str(job), str(out)],
                   check=True, timeout=120, capture_output=True)
    got = json.loads(out.read_text())
    for k in ("order", "kind", "ra", "rb", "ro"):
        np.testing.assert_array_equal(got[k], getattr(trav, k), err_msg=k)
    assert trav.n_gate > 10 and trav.n_free > 5
    P = np.fromfile(str(out) + ".f64", dtype="<f8").reshape(-1, 3)
    assert P.tobytes() == np.ascontiguousarray(ref).tobytes()


def _valence_decisions(stream: bytes) -> list[tuple[int, int]]:
    """The (context, bit) decisions of a valence stream (context -1: a bypass bit), read by the
    decoder written from the spec (tests/spec_valence.py)."""
    import spec_valence as sv

    out: list[tuple[int, int]] = []

    class Recording(sv._Bits):
        def bit(self, ctx):
            b = super().bit(ctx)
            out.append((ctx, b))
            return b

        def bypass(self):
            b = super().bypass()
            out.append((-1, b))
            return b

    plain, sv._Bits = sv._Bits, Recording
    try:
        sv.decode(stream)
    finally:
        sv._Bits = plain
    return out


def _valence_stream(decisions: list[tuple[int, int]], head: bytes) -> bytes:
    """A valence stream of ``decisions`` under §12.5's count models (``head``: magic, V, F)."""
    import spec_valence as sv

    from nmc.coding.valence import _rans_bits

    model = sv.Counts()
    probs = []
    for ctx, b in decisions:
        probs.append(32768 if ctx < 0 else model.p(ctx))
        if ctx >= 0:
            model.update(ctx, b)
    bits = np.array([b for _, b in decisions], np.int8)
    return head + _rans_bits(bits, np.array(probs, np.int64), np.int64(len(bits))).tobytes()


def test_js_refuses_a_valence_past_32_bits_like_the_reference(fullres_files, tmp_path):
    """A vertex's valence of 2^32 + u (an exp-Golomb escape) is above 3F however it is stored:
    both decoders refuse it (a 32-bit store would wrap it to a small valid one)."""
    from conftest import rewrite

    from nmc.bitstream.container import read_container
    from nmc.bitstream.ids import SectionId
    from nmc.errors import CorruptFileError

    data = fullres_files["two-components-fan"]
    conn = bytes(read_container(data).section(SectionId.BASE_MESH))
    dec = _valence_decisions(conn)
    assert _valence_stream(dec, conn[:12]) == conn  # the decisions re-code to the same stream
    i = dec.index((1, 0))  # the first vertex's HOLE bit, then its unary valence bits
    j = i + 1
    while dec[j][1] == 1:
        j += 1
    u = (1 << 32) + (j - i - 1)
    w = u - 12 + 1
    n = w.bit_length() - 1
    escape = ([(19 + min(k, 31), 1) for k in range(n)] + [(19 + min(n, 31), 0)]
              + [(-1, (w >> k) & 1) for k in range(n - 1, -1, -1)])
    bad = rewrite(data, None, None, sections={SectionId.BASE_MESH: _valence_stream(
        dec[:i + 1] + [(7 + k, 1) for k in range(12)] + escape + dec[j + 1:], conn[:12])})
    with pytest.raises(CorruptFileError):
        _reference(bad)
    (r,) = js_decode_batch([{"path": _write(tmp_path, "wrap", bad)}], tmp_path / "js")
    assert not r["ok"] and r["error"] == "CorruptFileError", r
