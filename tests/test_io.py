"""Tests of nmc.mesh.io: readers on hand-written files, round trips, error paths, shared meshes."""

from __future__ import annotations

import base64
import json
import struct

import numpy as np
import pytest
from conftest import icosphere, shared_path
from scipy.spatial import cKDTree

from nmc.errors import (
    EmptyMeshError,
    InvalidCoordinatesError,
    InvalidFaceIndexError,
    MeshFormatError,
    NMCError,
    OutputExistsError,
)
from nmc.mesh.core import Mesh
from nmc.mesh.io import (
    DroppedAttributesWarning,
    MeshFileNotFoundError,
    detect_format,
    load_mesh,
    save_mesh,
)


@pytest.fixture
def ico():
    v, f = icosphere(2)
    # an unreferenced vertex at the end, with awkward float64 digits
    v = np.vstack([v, [[np.pi, -1e-300, 1.0 / 3.0]]])
    return Mesh(v, f)


def _write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


# ---------------------------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name, kw", [
    ("m.obj", {}), ("m.ply", {}), ("m.ply", {"ascii": True}), ("m.off", {}),
])  # fmt: skip
def test_roundtrip_exact(tmp_path, ico, name, kw):
    p = save_mesh(tmp_path / name, ico, **kw)
    m = load_mesh(p)
    assert m.vertices.dtype == np.float64 and m.faces.dtype == np.int64
    np.testing.assert_array_equal(m.vertices, ico.vertices)
    np.testing.assert_array_equal(m.faces, ico.faces)


def test_roundtrip_ply_float32(tmp_path, ico):
    p = save_mesh(tmp_path / "m.ply", ico, dtype="float32")
    m = load_mesh(p)
    np.testing.assert_array_equal(m.vertices, ico.vertices.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(m.faces, ico.faces)
    assert p.stat().st_size < save_mesh(tmp_path / "m64.ply", ico).stat().st_size


def test_roundtrip_glb(tmp_path, ico):
    m = load_mesh(save_mesh(tmp_path / "m.glb", ico))
    np.testing.assert_array_equal(m.vertices, ico.vertices.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(m.faces, ico.faces)


def test_roundtrip_stl_unshares_corners(tmp_path):
    v, f = icosphere(1)
    m = load_mesh(save_mesh(tmp_path / "m.stl", (v, f)))
    assert m.n_vertices == 3 * len(f) and m.n_faces == len(f)
    np.testing.assert_allclose(m.vertices[m.faces], v[f], atol=1e-7)


@pytest.mark.parametrize("bits", [10, 14])
def test_roundtrip_drc_within_quantization(tmp_path, bits):
    v, f = icosphere(2)
    p = save_mesh(tmp_path / "m.drc", (v, f), quantization_bits=bits, compression_level=7)
    m = load_mesh(p)
    assert m.n_vertices == len(v) and m.n_faces == len(f)
    step = float(np.ptp(v, axis=0).max()) / (2**bits - 1)
    dist, nn = cKDTree(v).query(m.vertices)
    assert dist.max() <= step  # half a step per axis, plus float32
    assert len(np.unique(nn)) == len(v)
    # faces as a set of oriented triangles (Draco reorders vertices and faces)
    def canon(faces):
        r = np.argmin(faces, axis=1)
        rolled = np.stack([np.roll(t, -k) for t, k in zip(faces, r, strict=True)])
        return {tuple(t) for t in rolled.tolist()}

    assert canon(nn[m.faces]) == canon(f)


def test_save_drc_options_change_size(tmp_path):
    v, f = icosphere(3)
    a = save_mesh(tmp_path / "a.drc", (v, f), quantization_bits=8).stat().st_size
    b = save_mesh(tmp_path / "b.drc", (v, f), quantization_bits=16).stat().st_size
    assert a < b


def test_save_refuses_overwrite(tmp_path, ico):
    p = save_mesh(tmp_path / "m.obj", ico)
    with pytest.raises(OutputExistsError, match="overwrite=True"):
        save_mesh(p, ico)
    v2 = ico.vertices * 2
    save_mesh(p, (v2, ico.faces), overwrite=True)
    np.testing.assert_array_equal(load_mesh(p).vertices, v2)
    assert [q.name for q in tmp_path.iterdir()] == ["m.obj"]  # no temporary left


def test_save_errors(tmp_path, ico):
    with pytest.raises(MeshFormatError, match=r"\.obj"):
        save_mesh(tmp_path / "m.xyz", ico)
    bad = ico.vertices.copy()
    bad[5, 1] = np.nan
    with pytest.raises(InvalidCoordinatesError):
        save_mesh(tmp_path / "m.ply", (bad, ico.faces))
    assert not (tmp_path / "m.ply").exists()
    with pytest.raises(NMCError):
        save_mesh(tmp_path / "m.ply", ico, dtype="float16")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------------
# readers on hand-written files
# ---------------------------------------------------------------------------------------------


def test_obj_polygons_negative_and_slash_forms(tmp_path):
    text = """# comment
mtllib x.mtl
o thing
v 0 0 0
v 1 0 0
v 1 1 0 1.0
v 0 1 0
vt 0 0
vn 0 0 1
  v 2 0 0
v 2 1 0   # trailing comment
f 1//1 2//1 3//1 4//1
f -4/1 -2/1/1 -1/1
v 3 0 0
v 3 1 0
v 3 2 0
f 6/1 7 8 9 3
s off
l 1 2
"""
    with pytest.warns(DroppedAttributesWarning, match="vertex normals and UVs"):
        m = load_mesh(_write(tmp_path, "a.obj", text))
    assert m.n_vertices == 9
    np.testing.assert_array_equal(m.vertices[2], [1, 1, 0])
    np.testing.assert_array_equal(m.vertices[4], [2, 0, 0])
    expected = [
        [0, 1, 2], [0, 2, 3],  # quad fanned
        [2, 4, 5],  # -4 -2 -1 relative to the 6 vertices defined so far
        [5, 6, 7], [5, 7, 8], [5, 8, 2],  # pentagon fanned
    ]  # fmt: skip
    np.testing.assert_array_equal(m.faces, expected)


def test_obj_keeps_unreferenced_and_order(tmp_path):
    text = "v 5 5 5\nv 0 0 0\nv 1 0 0\nv 5 5 5\nv 0 1 0\nf 2 3 5\n"
    m = load_mesh(_write(tmp_path, "a.obj", text))
    assert m.n_vertices == 5  # duplicate and unreferenced positions kept
    np.testing.assert_array_equal(m.faces, [[1, 2, 4]])


ASCII_PLY_STRIPS = """ply
format ascii 1.0
comment strips with a restart and a degenerate joint
element vertex 7
property float x
property float y
property float z
element tristrips 1
property list int int vertex_indices
end_header
0 0 0
1 0 0
0 1 0
1 1 0
0 2 0
1 2 0
5 5 5
13 0 1 2 3 3 4 -1 4 5 2 -1 1 3
"""


def test_ply_ascii_tristrips(tmp_path):
    m = load_mesh(_write(tmp_path, "s.ply", ASCII_PLY_STRIPS))
    assert m.n_vertices == 7
    # strip 0 1 2 3 3 4: (0,1,2) (2,1,3) [(2,3,3) (3,3,4) dropped]; strip 4 5 2: (4,5,2);
    # strip 1 3 has no triangle
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [2, 1, 3], [4, 5, 2]])
    e1 = m.vertices[m.faces[:, 1]] - m.vertices[m.faces[:, 0]]
    e2 = m.vertices[m.faces[:, 2]] - m.vertices[m.faces[:, 0]]
    nz = np.cross(e1, e2)[:, 2]
    assert np.all(nz[:2] > 0)  # the strip's triangles keep one winding


def test_ply_ascii_mixed_polygons_and_extra_props(tmp_path):
    text = """ply
format ascii 1.0
element vertex 5
property float x
property float y
property float z
property uchar red
element face 2
property uchar flags
property list uchar int vertex_indices
property float quality
end_header
0 0 0 1
1 0 0 2
1 1 0 3
0 1 0 4
2 2 2 5
7 4 0 1 2 3 0.5
8 3 1 4 2 0.25
"""
    with pytest.warns(DroppedAttributesWarning, match="vertex colours are"):
        m = load_mesh(_write(tmp_path, "p.ply", text))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    np.testing.assert_array_equal(m.vertices[4], [2, 2, 2])


def _binary_ply(endian: str, vertices, polys, with_extras=True) -> bytes:
    fmt = "binary_big_endian" if endian == ">" else "binary_little_endian"
    head = f"ply\nformat {fmt} 1.0\nelement vertex {len(vertices)}\n"
    head += "property double x\nproperty double y\nproperty double z\n"
    if with_extras:
        head += "property float confidence\nproperty uchar red\nproperty uchar green\n"
    head += f"element face {len(polys)}\nproperty list uchar int vertex_indices\n"
    if with_extras:
        head += "property ushort tag\n"
    head += "end_header\n"
    body = b""
    for i, (x, y, z) in enumerate(vertices):
        body += struct.pack(endian + "ddd", x, y, z)
        if with_extras:
            body += struct.pack(endian + "fBB", 0.5, i % 256, 7)
    for j, p in enumerate(polys):
        body += struct.pack(endian + "B" + "i" * len(p), len(p), *p)
        if with_extras:
            body += struct.pack(endian + "H", j)
    return head.encode() + body


@pytest.mark.parametrize("endian", [">", "<"])
@pytest.mark.parametrize("polys", [
    [[0, 1, 2], [0, 2, 3], [1, 4, 2]],  # constant length: fast path
    [[0, 1, 2, 3], [1, 4, 2]],  # varying length: record walk
])  # fmt: skip
def test_ply_binary(tmp_path, endian, polys):
    v = [(0.1, 0.2, 0.3), (1.0, 0.0, 0.0), (1.0, 1.0, 1e-17), (0.0, 1.0, 0.0), (2.0, 2.0, 2.0)]
    with pytest.warns(DroppedAttributesWarning, match="vertex colours and the vertex property "
                                                      "'confidence' are not compressed"):
        m = load_mesh(_write(tmp_path, "b.ply", _binary_ply(endian, v, polys)))
    np.testing.assert_array_equal(m.vertices, v)  # doubles read exactly
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2]])


def test_off_reader(tmp_path):
    text = """OFF
# a comment
5 3 0
0 0 0
1 0 0  255 0 0
1 1 0
0 1 0
2 2 2

4 0 1 2 3  255 0 0
3 1 4 2
3 4 3 2
"""
    m = load_mesh(_write(tmp_path, "a.off", text))
    assert m.n_vertices == 5
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 2], [4, 3, 2]])
    # counts on the header line
    m2 = load_mesh(_write(tmp_path, "b.off", "OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"))
    np.testing.assert_array_equal(m2.faces, [[0, 1, 2]])


def test_stl_ascii_and_binary(tmp_path):
    tri = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    text = "solid t\n"
    for t in tri:
        text += "facet normal 0 0 1\n outer loop\n"
        text += "".join(f"  vertex {x:e} {y} {z}\n" for x, y, z in t)
        text += " endloop\nendfacet\n"
    text += "endsolid t\n"
    a = load_mesh(_write(tmp_path, "a.stl", text))
    # binary whose 80-byte header starts with 'solid', as many exporters write
    rec = b"".join(struct.pack("<3f9fH", 0, 0, 1, *t.ravel(), 0) for t in tri)
    b = load_mesh(_write(tmp_path, "b.stl", b"solid binary".ljust(80) + struct.pack("<I", 2) + rec))
    for m in (a, b):
        assert m.n_vertices == 6
        np.testing.assert_array_equal(m.faces, [[0, 1, 2], [3, 4, 5]])
        np.testing.assert_array_equal(m.vertices, tri.reshape(-1, 3))


def _glb(gl: dict, binary: bytes) -> bytes:
    js = json.dumps(gl).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(binary), 0x004E4942) + binary)


def _two_mesh_gltf():
    """Mesh 0: a quad as a uint16 triangle list with interleaved (stride 24) positions.
    Mesh 1: a 4-vertex triangle strip without indices. Node 1 (child of node 0) uses mesh 1."""
    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    inter = np.hstack([quad, np.ones((4, 3), np.float32)]).tobytes()  # pos + fake normal
    idx = np.array([0, 1, 2, 0, 2, 3], np.uint16).tobytes()
    strip = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]], np.float32).tobytes()
    binary = inter + idx + b"\0\0" + strip
    o_idx, o_strip = len(inter), len(inter) + len(idx) + 2
    gl = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "translation": [10, 0, 0], "children": [1]},
                  {"mesh": 1, "scale": [2, 2, 2]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]},
                   {"primitives": [{"attributes": {"POSITION": 2}, "mode": 5},
                                   {"attributes": {"POSITION": 2}, "mode": 1}]}],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(inter), "byteStride": 24},
            {"buffer": 0, "byteOffset": o_idx, "byteLength": len(idx)},
            {"buffer": 0, "byteOffset": o_strip, "byteLength": len(strip)},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"},
            {"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC3"},
        ],
    }  # fmt: skip
    return gl, binary, quad, np.frombuffer(strip, np.float32).reshape(4, 3)


def test_glb_reader_all_primitives(tmp_path):
    gl, binary, quad, strip = _two_mesh_gltf()
    p = _write(tmp_path, "t.glb", _glb(gl, binary))
    m = load_mesh(p)  # no transforms
    np.testing.assert_array_equal(m.vertices, np.vstack([quad, strip]))
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 3], [4, 5, 6], [6, 5, 7]])
    t = load_mesh(p, apply_transforms=True)
    np.testing.assert_array_equal(t.faces, m.faces)
    np.testing.assert_allclose(t.vertices[:4], quad + [10, 0, 0])
    np.testing.assert_allclose(t.vertices[4:], strip * 2 + [10, 0, 0])


def test_glb_mirror_transform_flips_winding(tmp_path):
    gl, binary, quad, _ = _two_mesh_gltf()
    gl["nodes"] = [{"mesh": 0, "scale": [-1, 1, 1]}]
    t = load_mesh(_write(tmp_path, "m.glb", _glb(gl, binary)), apply_transforms=True)
    np.testing.assert_allclose(t.vertices, quad * [-1, 1, 1])
    np.testing.assert_array_equal(t.faces, [[0, 2, 1], [0, 3, 2]])


def _draco_glb():
    """A GLB whose one primitive is an icosphere in KHR_draco_mesh_compression, with (v, f)."""
    import DracoPy

    v, f = icosphere(1)
    blob = DracoPy.encode(v.astype(np.float32), f.astype(np.uint32), quantization_bits=14)
    gl = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}], "extensionsUsed": ["KHR_draco_mesh_compression"],
        "meshes": [{"primitives": [{
            "attributes": {"POSITION": 0},
            "extensions": {"KHR_draco_mesh_compression": {"bufferView": 0,
                                                          "attributes": {"POSITION": 0}}},
        }]}],
        "buffers": [{"byteLength": len(blob)}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(blob)}],
        "accessors": [{"componentType": 5126, "count": len(v), "type": "VEC3"}],
    }  # fmt: skip
    return _glb(gl, blob), v, f


def test_glb_draco_extension(tmp_path):
    data, v, f = _draco_glb()
    m = load_mesh(_write(tmp_path, "d.glb", data))
    assert (m.n_vertices, m.n_faces) == (len(v), len(f))
    assert cKDTree(v).query(m.vertices)[0].max() < 1e-3


def test_gltf_with_data_uri(tmp_path):
    gl, binary, quad, strip = _two_mesh_gltf()
    gl["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(
        binary).decode()
    m = load_mesh(_write(tmp_path, "t.gltf", json.dumps(gl)))
    assert m.n_vertices == 8 and m.n_faces == 4


def test_format_sniffing(tmp_path, ico):
    p = save_mesh(tmp_path / "m.ply", ico)
    q = tmp_path / "renamed.obj"  # wrong extension, strong magic wins
    q.write_bytes(p.read_bytes())
    np.testing.assert_array_equal(load_mesh(q).faces, ico.faces)
    r = tmp_path / "noext"
    r.write_bytes(save_mesh(tmp_path / "m.glb", ico).read_bytes())
    assert detect_format(r, r.read_bytes()[:16]) == "gltf"
    assert load_mesh(r).n_faces == ico.n_faces


# ---------------------------------------------------------------------------------------------
# error paths
# ---------------------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    with pytest.raises(MeshFileNotFoundError, match="no such file") as ei:
        load_mesh(tmp_path / "nope.obj")
    assert isinstance(ei.value, NMCError) and isinstance(ei.value, FileNotFoundError)


@pytest.mark.parametrize("name, content", [
    ("e.obj", ""), ("e.ply", "  \n"),
    ("v.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n"),  # no faces
    ("p.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
              "property float z\nend_header\n0 0 0\n"),  # point cloud
    ("z.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n"),
])  # fmt: skip
def test_empty(tmp_path, name, content):
    with pytest.raises(EmptyMeshError):
        load_mesh(_write(tmp_path, name, content))


def test_nan_coordinates(tmp_path):
    text = "v 0 0 0\nv nan 0 0\nv 0 1 0\nv inf 0 0\nf 1 2 3\nf 1 3 4\n"
    # OBJ counts from 1: the NaN is vertex 2, on line 2
    with pytest.raises(InvalidCoordinatesError, match=r"2 vertices.*line 2, vertex 2 = \[nan"):
        load_mesh(_write(tmp_path, "n.obj", text))
    ply = ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
           "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
           "end_header\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(InvalidCoordinatesError, match=r"vertex 1, counting from 0"):
        load_mesh(_write(tmp_path, "n.ply", ply))


@pytest.mark.parametrize("name, content, pattern", [
    # OBJ: 1-based vertex and face numbers, with the line
    ("i.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\n",
     r"line 5, face 2: refers to vertex 7, but the file has vertices 1\.\.3"),
    ("j.obj", "v 0 0 0\n# c\nv 1 0 0\nv 0 1 0\n\nf 1 2 3 4\n",
     r"line 6, face 1: refers to vertex 4, but the file has vertices 1\.\.3"),
    ("z.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 0 1 2\n", r"line 5, face 2: .*start at 1"),
    ("n.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -5\n", r"line 4, face 1: refers to vertex -5"),
    # OFF counts from 0, and so does its message
    ("i.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", r"face 0, counting from 0"),
])  # fmt: skip
def test_bad_face_index(tmp_path, name, content, pattern):
    with pytest.raises(InvalidFaceIndexError, match=pattern):
        load_mesh(_write(tmp_path, name, content))


def test_unknown_extension(tmp_path):
    with pytest.raises(MeshFormatError, match=r"supported: .*\.obj.*\.drc"):
        load_mesh(_write(tmp_path, "a.xyz", "hello"))


@pytest.mark.parametrize("name, content", [
    ("g.obj", "v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
    ("g.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n"),
    ("h.obj", "v 0 0\nf 1 1 1\n"),
    ("g.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\n"
              "property float y\nproperty float z\nelement face 1\n"
              "property list uchar int vertex_indices\nend_header\n" + "\0" * 40),  # truncated
    ("h.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float32x x\nend_header\n"),
    ("i.ply", "ply\nno header end"),
    ("g.off", "NOTOFF\n"),
    ("h.off", "OFF\n10 10 0\n0 0 0\n"),
    ("g.stl", "\x01" * 100),
    ("g.glb", b"glTF" + struct.pack("<II", 2, 30) + b"\x05\0\0\0JSON{bad"),
    ("g.gltf", '{"meshes": [{"primitives": [{"attributes": {"POSITION": 3}}]}]}'),
    ("g.drc", b"DRACO" + bytes(range(60))),
])  # fmt: skip
def test_unparseable(tmp_path, name, content):
    with pytest.raises(MeshFormatError) as ei:
        load_mesh(_write(tmp_path, name, content))
    assert str(tmp_path) in str(ei.value)


def test_wrapped_errors_have_no_chained_traceback(tmp_path):
    with pytest.raises(MeshFormatError) as ei:
        load_mesh(_write(tmp_path, "g.drc", b"DRACO" + bytes(range(60))))
    assert ei.value.__cause__ is None and ei.value.__suppress_context__


@pytest.mark.parametrize("name, kw", [
    ("f.obj", {}), ("f.ply", {}), ("g.ply", {"ascii": True}), ("f.off", {}), ("f.stl", {}),
    ("f.glb", {}), ("f.drc", {}),
])  # fmt: skip
def test_corrupted_files_raise_only_nmc_errors(tmp_path, name, kw):
    v, f = icosphere(1)
    data = save_mesh(tmp_path / name, (v, f), **kw).read_bytes()
    rng = np.random.default_rng(1)
    q = tmp_path / ("fuzz" + name[1:])
    for _ in range(60):
        b = bytearray(data)
        if rng.random() < 0.3:
            b = b[: rng.integers(len(b))]
        else:
            for _ in range(rng.integers(1, 6)):
                b[rng.integers(len(b))] = b" 0123456789-.e\n/\xff"[rng.integers(17)]
        q.write_bytes(bytes(b))
        try:
            m = load_mesh(q)
        except NMCError:
            continue
        assert m.faces.min() >= 0 and m.faces.max() < m.n_vertices
        assert np.isfinite(m.vertices).all()


# ---------------------------------------------------------------------------------------------
# the project's shared meshes
# ---------------------------------------------------------------------------------------------


@pytest.mark.shared
@pytest.mark.filterwarnings("ignore::nmc.mesh.io.DroppedAttributesWarning")
@pytest.mark.parametrize("name, nv, nf", [
    ("stanford-bunny.obj", 35947, 69451),
    ("beast.obj", 32311, 64618),  # 32,311 'v' lines; quads fanned
    ("igea.ply", 134345, 268686),  # tristrips
    ("horse.ply", 48485, 96966),
    ("stanford_dragon.drc", 435545, 871306),
])  # fmt: skip
def test_shared_meshes(name, nv, nf):
    m = load_mesh(shared_path("meshes", name))
    assert (m.n_vertices, m.n_faces) == (nv, nf)
    assert m.faces.min() >= 0 and m.faces.max() < nv


# ---------------------------------------------------------------------------------------------
# glTF writing
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("gltf_bin", [False, True])
def test_roundtrip_gltf(tmp_path, ico, gltf_bin):
    p = save_mesh(tmp_path / "m.gltf", ico, gltf_bin=gltf_bin)
    gl = json.loads(p.read_text())
    uri = gl["buffers"][0]["uri"]
    if gltf_bin:
        assert uri == "m.bin"
        raw = (tmp_path / "m.bin").read_bytes()
    else:
        assert uri.startswith("data:application/octet-stream;base64,")
        raw = base64.b64decode(uri.split(",", 1)[1])
        assert sorted(q.name for q in tmp_path.iterdir()) == ["m.gltf"]
    assert len(raw) == gl["buffers"][0]["byteLength"]
    # decode the buffer by hand, by the glTF specification (not with our reader)
    acc, views = gl["accessors"], gl["bufferViews"]
    prim = gl["meshes"][0]["primitives"][0]
    pa, ia = acc[prim["attributes"]["POSITION"]], acc[prim["indices"]]
    assert (pa["componentType"], pa["type"], ia["componentType"]) == (5126, "VEC3", 5125)
    pv, iv = views[pa["bufferView"]], views[ia["bufferView"]]
    pos = np.frombuffer(raw, "<f4", pa["count"] * 3, pv["byteOffset"]).reshape(-1, 3)
    idx = np.frombuffer(raw, "<u4", ia["count"], iv["byteOffset"]).reshape(-1, 3)
    want = ico.vertices.astype(np.float32)
    np.testing.assert_array_equal(pos, want)
    np.testing.assert_array_equal(idx, ico.faces)
    np.testing.assert_array_equal(pa["min"], want.min(axis=0))
    # and back through load_mesh
    m = load_mesh(p)
    np.testing.assert_array_equal(m.vertices, want.astype(np.float64))
    np.testing.assert_array_equal(m.faces, ico.faces)


def test_gltf_bin_refuses_to_overwrite_a_bin(tmp_path, ico):
    (tmp_path / "m.bin").write_bytes(b"keep")
    with pytest.raises(OutputExistsError, match=r"m\.bin"):
        save_mesh(tmp_path / "m.gltf", ico, gltf_bin=True)
    assert (tmp_path / "m.bin").read_bytes() == b"keep"
    save_mesh(tmp_path / "m.gltf", ico, gltf_bin=True, overwrite=True)
    assert load_mesh(tmp_path / "m.gltf").n_faces == ico.n_faces


def test_save_format_glb_alias(tmp_path, ico):
    p = save_mesh(tmp_path / "m.bin3d", ico, format="glb")
    assert p.read_bytes()[:4] == b"glTF"
    assert load_mesh(p, format="gltf").n_faces == ico.n_faces


# ---------------------------------------------------------------------------------------------
# dropped vertex attributes
# ---------------------------------------------------------------------------------------------

_TRI_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


@pytest.mark.parametrize("name, content, expect", [
    ("n.obj", _TRI_OBJ + "vn 0 0 1\nvt 0 0\n", "vertex normals and UVs are not compressed"),
    ("c.obj", "v 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 0 1 0 0 0 1\nf 1 2 3\n",
     "vertex colours are not compressed"),
    ("p.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
              "property float z\nproperty float nx\nproperty float ny\nproperty float nz\n"
              "property uchar red\nproperty float quality\nelement face 1\n"
              "property list uchar int vertex_indices\nend_header\n"
              "0 0 0 0 0 1 9 1\n1 0 0 0 0 1 9 1\n0 1 0 0 0 1 9 1\n3 0 1 2\n",
     "vertex normals, vertex colours and the vertex property 'quality' are not compressed"),
])  # fmt: skip
def test_dropped_attributes_warn_once(tmp_path, name, content, expect):
    p = _write(tmp_path, name, content)
    with pytest.warns(DroppedAttributesWarning) as rec:
        m = load_mesh(p)
    assert len(rec) == 1
    msg = str(rec[0].message)
    assert msg.startswith(f"{p}: ") and expect in msg and "dropped" in msg
    assert m.n_faces == 1


def test_dropped_attributes_gltf(tmp_path):
    gl, binary, _, _ = _two_mesh_gltf()
    # the quad's interleaved second triple becomes a NORMAL, the strip gets TEXCOORD_0
    gl["accessors"].append({"bufferView": 0, "byteOffset": 12, "componentType": 5126,
                            "count": 4, "type": "VEC3"})
    gl["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = 3
    gl["meshes"][1]["primitives"][0]["attributes"]["TEXCOORD_0"] = 3
    with pytest.warns(DroppedAttributesWarning, match="vertex normals and UVs are not"):
        load_mesh(_write(tmp_path, "a.glb", _glb(gl, binary)))


@pytest.mark.parametrize("name, kw", [
    ("m.obj", {}), ("m.ply", {}), ("m.off", {}), ("m.stl", {}), ("m.glb", {}), ("m.gltf", {}),
    ("m.drc", {}),
])  # fmt: skip
def test_no_warning_without_attributes(tmp_path, ico, name, kw):
    import warnings

    p = save_mesh(tmp_path / name, ico, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_mesh(p)


# ---------------------------------------------------------------------------------------------
# why OBJ, PLY, OFF and glTF keep their own parsers: trimesh 5.2.4 reads these files wrongly
# (or differently from the rule above). Each test fails once trimesh reads the file like
# load_mesh does, which is the signal to switch that format to trimesh.
# ---------------------------------------------------------------------------------------------


def _trimesh_load(path, **kw):
    import warnings

    trimesh = pytest.importorskip("trimesh")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = trimesh.load(path, process=False, maintain_order=True, force="mesh", **kw)
    return np.asarray(m.vertices), np.asarray(m.faces)


_QUAD_FIRST_OBJ = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nf 2 5 3\nf 1 2 3 4\nf 1 2 5\n"


def test_trimesh_obj_reorders_polygons(tmp_path):
    p = _write(tmp_path, "q.obj", _QUAD_FIRST_OBJ)
    want = [[1, 4, 2], [0, 1, 2], [0, 2, 3], [0, 1, 4]]  # file order, quad fanned from v0
    np.testing.assert_array_equal(load_mesh(p).faces, want)
    _, f = _trimesh_load(p)
    assert f.tolist() != want
    # trimesh: the quad's triangles after all triangles, split as (v0 v1 v2) (v2 v3 v0)
    assert f.tolist() == [[1, 4, 2], [0, 1, 2], [2, 3, 0], [0, 1, 4]]


def test_trimesh_obj_relative_indices_and_index_zero(tmp_path):
    # -4 -2 -1 relative to the 4 vertices before the line: vertices 1, 3, 4
    p = _write(tmp_path, "r.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\n"
                                  "f -4/1 -2/1/1 -1/1\n")
    with pytest.warns(DroppedAttributesWarning):
        assert load_mesh(p).faces.tolist() == [[0, 2, 3]]
    _, f = _trimesh_load(p)
    assert f.tolist() == [[0, 2, 0]]  # a degenerate face instead
    z = _write(tmp_path, "z.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    with pytest.raises(InvalidFaceIndexError):
        load_mesh(z)
    _, f = _trimesh_load(z)
    assert f.tolist() == [[0, 0, 1]]  # the invalid index 0 silently becomes a face


def test_trimesh_ply_drops_tristrips_and_varying_lists(tmp_path):
    p = _write(tmp_path, "s.ply", ASCII_PLY_STRIPS)
    assert load_mesh(p).n_faces == 3
    v, f = _trimesh_load(p)
    assert len(f) == 0  # igea.ply (one tristrips element) loads as an empty mesh the same way
    q = _write(tmp_path, "b.ply", _binary_ply("<", [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0),
                                                    (2, 2, 2)], [[0, 1, 2, 3], [1, 4, 2]]))
    with pytest.warns(DroppedAttributesWarning):
        assert load_mesh(q).n_faces == 3
    with pytest.raises(ValueError):
        _trimesh_load(q)


def test_trimesh_off_reorders_faces(tmp_path):
    text = "OFF\n5 3 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n2 2 2\n4 0 1 2 3\n3 1 4 2\n3 4 3 2\n"
    p = _write(tmp_path, "a.off", text)
    want = [[0, 1, 2], [0, 2, 3], [1, 4, 2], [4, 3, 2]]
    np.testing.assert_array_equal(load_mesh(p).faces, want)
    _, f = _trimesh_load(p)
    assert f.tolist() != want and sorted(map(sorted, f.tolist())) == sorted(map(sorted, want))


def test_trimesh_gltf_loses_draco_and_shares_nothing(tmp_path):
    data, v, f = _draco_glb()
    p = _write(tmp_path, "d.glb", data)
    assert load_mesh(p).n_faces == len(f)
    tv, tf = _trimesh_load(p)
    assert len(tf) == len(v) // 3 != len(f)  # the placeholder accessor read as a triangle soup
    # two primitives on one POSITION accessor: one vertex set for us, two copies for trimesh
    gl2, binary, quad, _ = _two_mesh_gltf()
    gl2["nodes"] = [{"mesh": 0}]
    prim = {"attributes": {"POSITION": 0}, "indices": 1}
    gl2["meshes"] = [{"primitives": [prim, dict(prim)]}]
    q = _write(tmp_path, "s.glb", _glb(gl2, binary))
    assert load_mesh(q).n_vertices == 4
    assert len(_trimesh_load(q)[0]) == 8


def test_stl_matches_trimesh_and_hand_decoding(tmp_path):
    """STL is read by trimesh: check it against a by-hand decoding of the binary records."""
    v, f = icosphere(1)
    p = save_mesh(tmp_path / "m.stl", (v, f))
    data = p.read_bytes()
    n = struct.unpack_from("<I", data, 80)[0]
    assert n == len(f) and len(data) == 84 + 50 * n
    rec = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                        n, 84)
    m = load_mesh(p)
    np.testing.assert_array_equal(m.vertices, rec["v"].reshape(-1, 3).astype(np.float64))
    np.testing.assert_array_equal(m.faces, np.arange(3 * n).reshape(-1, 3))
    nrm = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    np.testing.assert_allclose(rec["n"], nrm, atol=1e-6)


@pytest.mark.shared
@pytest.mark.parametrize("name, what", [
    ("pizza.obj", "UVs are"), ("horse.ply", "vertex normals are"), ("armadillo.obj", None),
])  # fmt: skip
def test_shared_meshes_dropped_attributes(name, what):
    import warnings

    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        load_mesh(shared_path("meshes", name))
    got = [str(w.message) for w in rec if w.category is DroppedAttributesWarning]
    if what is None:
        assert got == []
    else:
        assert len(got) == 1 and f"{name}: {what} not compressed and will be dropped" in got[0]
