"""glTF 2.0: ``.glb`` (binary) and ``.gltf`` (JSON), own reader and writer.

Read: every primitive of every mesh (modes triangles, strip, fan; points and lines are skipped),
interleaved and sparse accessors, normalized integer positions, buffers in the GLB ``BIN`` chunk,
in data URIs or in files next to the ``.gltf``, and ``KHR_draco_mesh_compression``. Primitives
that share a POSITION accessor share its vertices. By default node transforms are NOT applied:
each entry of ``meshes`` is taken once, in file order, in its own coordinates.
``apply_transforms=True`` instead walks the default scene and places one transformed copy per node
that uses a mesh (a mirroring node flips the winding back). Attributes other than POSITION
(NORMAL, TEXCOORD_n, COLOR_n, ...) are reported by a :class:`~nmc.mesh.io.DroppedAttributesWarning`.

Write: one mesh, one node, one triangle primitive with float32 POSITION (positions are float32 by
the glTF specification) and uint32 indices. ``.glb`` puts the buffer in the BIN chunk; ``.gltf``
embeds it as a base64 data URI, or, with ``save_mesh(..., gltf_bin=True)``, writes it to
``<name>.bin`` beside the ``.gltf``.

trimesh 5.2.4 is not used here: it ignores ``KHR_draco_mesh_compression`` (an 80-face icosphere
comes back as a soup of 14 triangles read from the placeholder accessor), duplicates the vertices
of primitives that share an accessor, and always applies node transforms (``tests/test_io.py``,
``test_trimesh_gltf_*``).
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

from nmc.errors import EmptyMeshError, MeshError, MeshFormatError
from nmc.mesh.io._common import (
    FileFormat,
    ReadContext,
    WriteOptions,
    atomic_write,
    register,
    strip_triangles,
)
from nmc.mesh.io.drc import decode_draco

#: Attribute-name prefixes and how a warning names them.
_GLTF_ATTRIBUTE_KINDS = (
    ("NORMAL", "vertex normals"), ("TEXCOORD_", "UVs"), ("COLOR_", "vertex colours"),
    ("TANGENT", "tangents"), ("JOINTS_", "skinning joints"), ("WEIGHTS_", "skinning weights"),
)  # fmt: skip

_GLTF_COMP = {5120: "i1", 5121: "u1", 5122: "i2", 5123: "u2", 5125: "u4", 5126: "f4"}
_GLTF_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_JSON, _GLB_BIN = 0x4E4F534A, 0x004E4942


def _gltf_load_buffers(gl: dict, bin_chunk: bytes | None, base: Path, source: str) -> list[bytes]:
    out = []
    for i, b in enumerate(gl.get("buffers", [])):
        uri = b.get("uri")
        if uri is None:
            if bin_chunk is None:
                raise MeshFormatError(f"{source}: glTF buffer {i} has no uri and no GLB BIN chunk")
            out.append(bin_chunk)
        elif uri.startswith("data:"):
            try:
                out.append(base64.b64decode(uri.split(",", 1)[1]))
            except (ValueError, IndexError) as exc:
                raise MeshFormatError(f"{source}: bad data URI in buffer {i} ({exc})") from None
        else:
            from urllib.parse import unquote

            p = base / unquote(uri)
            if not p.is_file():
                raise MeshFormatError(
                    f"{source}: glTF buffer {i} refers to {str(p)!r}, which does not exist; keep "
                    "the .bin next to the .gltf or use a .glb"
                )
            out.append(p.read_bytes())
    return out


def _gltf_view_bytes(gl: dict, buffers: list[bytes], view_idx: int) -> tuple[bytes, int, int]:
    bv = gl["bufferViews"][view_idx]
    buf = buffers[bv["buffer"]]
    off = bv.get("byteOffset", 0)
    return buf, off, bv.get("byteStride", 0)


def _gltf_accessor(gl: dict, buffers: list[bytes], idx: int, source: str) -> np.ndarray:
    acc = gl["accessors"][idx]
    dt = np.dtype("<" + _GLTF_COMP[acc["componentType"]])
    nc = _GLTF_NCOMP[acc["type"]]
    count = acc["count"]
    if "bufferView" in acc:
        buf, off, stride = _gltf_view_bytes(gl, buffers, acc["bufferView"])
        off += acc.get("byteOffset", 0)
        elem = dt.itemsize * nc
        stride = stride or elem
        need = off + (count - 1) * stride + elem if count else off
        if need > len(buf):
            raise MeshFormatError(f"{source}: glTF accessor {idx} runs past the end of its buffer")
        raw = np.frombuffer(buf, dtype=np.uint8)
        a = np.lib.stride_tricks.as_strided(
            raw[off:], shape=(count, elem), strides=(stride, 1), writeable=False
        )
        a = np.ascontiguousarray(a).view(dt).reshape(count, nc)
    else:
        if count * nc > 1 << 31:
            raise MeshFormatError(f"{source}: glTF accessor {idx} has an implausible count {count}")
        a = np.zeros((count, nc), dtype=dt)
    if "sparse" in acc:
        sp = acc["sparse"]
        a = a.copy()
        ib, io, _ = _gltf_view_bytes(gl, buffers, sp["indices"]["bufferView"])
        ind = np.frombuffer(ib, dtype="<" + _GLTF_COMP[sp["indices"]["componentType"]],
                            count=sp["count"], offset=io + sp["indices"].get("byteOffset", 0))
        vb, vo, _ = _gltf_view_bytes(gl, buffers, sp["values"]["bufferView"])
        val = np.frombuffer(vb, dtype=dt, count=sp["count"] * nc,
                            offset=vo + sp["values"].get("byteOffset", 0))
        a[ind.astype(np.int64)] = val.reshape(-1, nc)
    if acc.get("normalized") and dt.kind in "iu":
        info = np.iinfo(dt)
        a = a.astype(np.float64) / info.max
        if dt.kind == "i":
            a = np.maximum(a, -1.0)
    return a


def _gltf_node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    t = np.asarray(node.get("translation", [0, 0, 0]), dtype=np.float64)
    x, y, z, w = np.asarray(node.get("rotation", [0, 0, 0, 1]), dtype=np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), dtype=np.float64)
    r = np.array(
        [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    )  # fmt: skip
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _note_dropped(names, ctx: ReadContext) -> None:
    """Record a primitive's attributes other than POSITION by kind."""
    for n in names:
        if n == "POSITION":
            continue
        kind = next((w for p, w in _GLTF_ATTRIBUTE_KINDS if n.startswith(p)), f"attribute {n}")
        ctx.drop(kind)


def _gltf_primitive(gl, buffers, prim, ctx: ReadContext):
    """(vertices (n, 3), faces (m, 3) local to the primitive, vertex-source key) or None."""
    source = ctx.source
    mode = prim.get("mode", 4)
    if mode not in (4, 5, 6):
        return None
    _note_dropped(prim.get("attributes", {}), ctx)
    ext = prim.get("extensions", {}).get("KHR_draco_mesh_compression")
    if ext is not None:
        buf, off, _ = _gltf_view_bytes(gl, buffers, ext["bufferView"])
        length = gl["bufferViews"][ext["bufferView"]]["byteLength"]
        v, f = decode_draco(bytes(buf[off : off + length]), source)
        return v, f, ("draco", ext["bufferView"])
    if "POSITION" not in prim.get("attributes", {}):
        return None
    pos_idx = prim["attributes"]["POSITION"]
    v = _gltf_accessor(gl, buffers, pos_idx, source).astype(np.float64)
    if v.shape[1] != 3:
        raise MeshFormatError(f"{source}: glTF POSITION accessor {pos_idx} is not VEC3")
    if "indices" in prim:
        idx = _gltf_accessor(gl, buffers, prim["indices"], source).reshape(-1).astype(np.int64)
    else:
        idx = np.arange(len(v), dtype=np.int64)
    if mode == 4:
        f = idx[: len(idx) - len(idx) % 3].reshape(-1, 3)
    elif mode == 5:
        f = strip_triangles(idx, restart=None)
    else:
        if len(idx) < 3:
            f = np.zeros((0, 3), np.int64)
        else:
            f = np.stack([idx[1:-1], idx[2:], np.full(len(idx) - 2, idx[0])], axis=1)
    return v, f, ("acc", pos_idx)


def read_gltf(data: bytes, ctx: ReadContext) -> tuple[np.ndarray, np.ndarray]:
    """Parse a GLB or glTF file: vertices (V, 3) float64, faces (F, 3) int64 (see module doc)."""
    source, base, apply_transforms = ctx.source, ctx.path.parent, ctx.apply_transforms
    bin_chunk = None
    try:
        if data[:4] == b"glTF":
            _, version, length = struct.unpack_from("<4sII", data, 0)
            if version != 2:
                raise MeshFormatError(f"{source}: GLB version {version}; only glTF 2.0 is read")
            pos, gl = 12, None
            while pos + 8 <= min(length, len(data)):
                clen, ctype = struct.unpack_from("<II", data, pos)
                chunk = data[pos + 8 : pos + 8 + clen]
                if ctype == _GLB_JSON:
                    gl = json.loads(chunk.decode("utf-8"))
                elif ctype == _GLB_BIN and bin_chunk is None:
                    bin_chunk = chunk
                pos += 8 + clen
            if gl is None:
                raise MeshFormatError(f"{source}: GLB file without a JSON chunk")
        else:
            gl = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, struct.error) as exc:
        raise MeshFormatError(f"{source}: cannot parse glTF ({exc})") from None
    try:
        buffers = _gltf_load_buffers(gl, bin_chunk, base, source)
        meshes = gl.get("meshes", [])
        # (mesh index, 4x4 transform or None) in placement order
        placements: list[tuple[int, np.ndarray | None]] = []
        if apply_transforms and gl.get("nodes"):
            nodes = gl["nodes"]
            scenes = gl.get("scenes", [])
            if scenes:
                roots = scenes[gl.get("scene", 0)].get("nodes", [])
            else:
                children = {c for n in nodes for c in n.get("children", [])}
                roots = [i for i in range(len(nodes)) if i not in children]
            stack = [(r, np.eye(4)) for r in reversed(roots)]
            while stack:
                ni, parent = stack.pop()
                m = parent @ _gltf_node_matrix(nodes[ni])
                if "mesh" in nodes[ni]:
                    placements.append((nodes[ni]["mesh"], m))
                for c in reversed(nodes[ni].get("children", [])):
                    stack.append((c, m))
        else:
            placements = [(i, None) for i in range(len(meshes))]
        vblocks, fblocks, seen = [], [], {}
        nv = 0
        for pi, (mi, mat) in enumerate(placements):
            for prim in meshes[mi].get("primitives", []):
                got = _gltf_primitive(gl, buffers, prim, ctx)
                if got is None:
                    continue
                v, f, key = got
                key = (key, pi if mat is not None else None)
                if key in seen:
                    off = seen[key]
                else:
                    if mat is not None:
                        v = v @ mat[:3, :3].T + mat[:3, 3]
                    off = seen[key] = nv
                    vblocks.append(v)
                    nv += len(v)
                if mat is not None and np.linalg.det(mat[:3, :3]) < 0:
                    f = f[:, [0, 2, 1]]
                fblocks.append(f + off)
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise MeshFormatError(f"{source}: malformed glTF ({type(exc).__name__}: {exc})") from None
    if not vblocks:
        raise EmptyMeshError(f"{source}: the glTF file has no triangle mesh primitives")
    vertices = np.concatenate(vblocks)
    faces = np.concatenate(fblocks) if fblocks else np.zeros((0, 3), np.int64)
    return vertices, faces


def _document(vertices: np.ndarray, faces: np.ndarray) -> tuple[dict, bytes]:
    """The glTF JSON (without the buffer's ``uri``) and the binary buffer, 4-byte aligned."""
    v32 = np.ascontiguousarray(vertices, dtype="<f4")
    if len(faces) and int(faces.max()) > np.iinfo(np.uint32).max:
        raise MeshError("glTF indices are uint32: the mesh has too many vertices")
    i32 = np.ascontiguousarray(faces, dtype="<u4")
    vbytes, ibytes = v32.tobytes(), i32.tobytes()
    pad = (-len(vbytes)) % 4
    binary = vbytes + b"\0" * pad + ibytes
    binary += b"\0" * ((-len(binary)) % 4)
    gl = {
        "asset": {"version": "2.0", "generator": "nmc"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(vbytes), "target": 34962},
            {"buffer": 0, "byteOffset": len(vbytes) + pad, "byteLength": len(ibytes),
             "target": 34963},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(v32), "type": "VEC3",
             "min": v32.min(axis=0).tolist(), "max": v32.max(axis=0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": int(i32.size), "type": "SCALAR"},
        ],
    }  # fmt: skip
    return gl, binary


def write_gltf(fh, vertices: np.ndarray, faces: np.ndarray, opts: WriteOptions) -> None:
    """GLB when ``opts.binary``, else glTF JSON with an embedded (or, ``gltf_bin``, a .bin) buffer.

    With ``gltf_bin`` the ``.bin`` is written (atomically) before the JSON, so a ``.gltf`` never
    refers to a missing buffer.
    """
    gl, binary = _document(vertices, faces)
    if opts.binary:
        js = json.dumps(gl, separators=(",", ":")).encode("utf-8")
        js += b" " * ((-len(js)) % 4)
        total = 12 + 8 + len(js) + 8 + len(binary)
        fh.write(struct.pack("<4sII", b"glTF", 2, total))
        fh.write(struct.pack("<II", len(js), _GLB_JSON) + js)
        fh.write(struct.pack("<II", len(binary), _GLB_BIN) + binary)
        return
    if opts.gltf_bin:
        bin_path = opts.path.with_suffix(".bin")
        atomic_write(bin_path, lambda f: f.write(binary))
        gl["buffers"][0]["uri"] = bin_path.name
    else:
        gl["buffers"][0]["uri"] = ("data:application/octet-stream;base64,"
                                   + base64.b64encode(binary).decode("ascii"))
    fh.write(json.dumps(gl, separators=(",", ":")).encode("utf-8"))


GLTF = register(FileFormat("gltf", (".glb", ".gltf"), read_gltf, write_gltf))
