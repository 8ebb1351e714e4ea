"""Stanford PLY: ascii, binary little- and big-endian (own parser; trimesh drops tristrips).

Read: the ``vertex`` element's ``x y z`` (any numeric type), ``face`` lists of any size
(fan-triangulated) and ``tristrips`` lists (-1 restarts the strip; every second triangle has its
winding flipped; triangles with a repeated index are dropped). Other elements and properties are
skipped; vertex normals, UVs, colours and other vertex properties are reported by a
:class:`~nmc.mesh.io.DroppedAttributesWarning`. Records with lists of varying length are walked
by a numba kernel, compiled on first use.

Write: binary little-endian (or ascii), float64 positions (exact) or float32, ``uchar int`` lists.

trimesh 5.2.4 is not used here: it returns an empty mesh for igea.ply (a ``tristrips`` element),
raises on binary files whose face lists vary in length, and emits a file's quads after its
triangles. ``tests/test_io.py`` (``test_trimesh_ply_*``) records these.
"""

from __future__ import annotations

import re

import numpy as np

from nmc.errors import EmptyMeshError, MeshError, MeshFormatError
from nmc.mesh.io._common import (
    FileFormat,
    ReadContext,
    fan_triangulate,
    register,
    strip_triangles,
    to_float,
)

_NORMAL_PROPS = {"nx", "ny", "nz", "normal_x", "normal_y", "normal_z"}
_UV_PROPS = {"s", "t", "u", "v", "texture_u", "texture_v", "texture_s", "texture_t"}
_COLOUR_PROPS = {"red", "green", "blue", "alpha", "r", "g", "b", "a",
                 "diffuse_red", "diffuse_green", "diffuse_blue", "diffuse_alpha"}  # fmt: skip


def _note_dropped(names: list[str], ctx: ReadContext) -> None:
    """Record the vertex properties other than x, y, z by kind (normals, UVs, colours, other)."""
    extra = [n for n in names if n not in ("x", "y", "z")]
    if any(n in _NORMAL_PROPS for n in extra):
        ctx.drop("vertex normals")
    if any(n in _UV_PROPS for n in extra):
        ctx.drop("UVs")
    if any(n in _COLOUR_PROPS for n in extra):
        ctx.drop("vertex colours")
    other = [n for n in extra if n not in _NORMAL_PROPS | _UV_PROPS | _COLOUR_PROPS]
    if other:
        names = ", ".join(repr(n) for n in other)
        ctx.drop(f"the vertex propert{'y' if len(other) == 1 else 'ies'} {names}")


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip


class _PlyProp:
    __slots__ = ("name", "dtype", "count_dtype")

    def __init__(self, name: str, dtype: str, count_dtype: str | None = None):
        self.name = name
        self.dtype = dtype
        self.count_dtype = count_dtype

    @property
    def is_list(self) -> bool:
        return self.count_dtype is not None


class _PlyElement:
    __slots__ = ("name", "count", "props")

    def __init__(self, name: str, count: int):
        self.name = name
        self.count = count
        self.props: list[_PlyProp] = []


def _parse_ply_header(data: bytes, source: str) -> tuple[str, list[_PlyElement], int]:
    m = re.search(rb"end_header[ \t]*\r?\n", data[:1 << 20])
    if not data.startswith(b"ply") or m is None:
        raise MeshFormatError(f"{source}: not a PLY file (no 'ply' magic or no 'end_header')")
    header = data[: m.start()].decode("ascii", errors="replace")
    fmt = None
    elements: list[_PlyElement] = []
    for raw in header.splitlines()[1:]:
        t = raw.split()
        if not t or t[0] in ("comment", "obj_info"):
            continue
        try:
            if t[0] == "format":
                fmt = t[1]
            elif t[0] == "element":
                elements.append(_PlyElement(t[1], int(t[2])))
            elif t[0] == "property":
                if not elements:
                    raise ValueError("property before any element")
                if t[1] == "list":
                    prop = _PlyProp(t[4], _PLY_TYPES[t[3]], _PLY_TYPES[t[2]])
                else:
                    prop = _PlyProp(t[2], _PLY_TYPES[t[1]])
                elements[-1].props.append(prop)
            else:
                raise ValueError(f"unknown keyword {t[0]!r}")
        except (IndexError, KeyError, ValueError) as exc:
            raise MeshFormatError(f"{source}: bad PLY header line {raw!r} ({exc})") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFormatError(f"{source}: unknown PLY format {fmt!r}")
    return fmt, elements, m.end()


def _ply_binary_element(buf: bytes, pos: int, el: _PlyElement, endian: str, source: str):
    """Read one binary element; returns ({prop: array or (counts, flat)}, new position)."""
    n = el.count
    out: dict[str, object] = {}
    if not any(p.is_list for p in el.props):
        dt = np.dtype([(f"p{j}", endian + p.dtype) for j, p in enumerate(el.props)])
        end = pos + n * dt.itemsize
        if end > len(buf):
            raise MeshFormatError(
                f"{source}: truncated PLY: element '{el.name}' needs {end} bytes, "
                f"the file has {len(buf)}"
            )
        rec = np.frombuffer(buf, dtype=dt, count=n, offset=pos)
        for j, p in enumerate(el.props):
            out[p.name] = rec[f"p{j}"]
        return out, end
    if n == 0:
        for p in el.props:
            out[p.name] = (np.zeros(0, np.int64), np.zeros(0)) if p.is_list else np.zeros(0)
        return out, pos
    # fast path: every list of this element has the length it has in the first record
    fields, q = [], pos
    try:
        for j, p in enumerate(el.props):
            if p.is_list:
                cdt = np.dtype(endian + p.count_dtype)
                k = int(np.frombuffer(buf, dtype=cdt, count=1, offset=q)[0])
                fields.append((f"c{j}", cdt))
                fields.append((f"p{j}", endian + p.dtype, (k,)))
                q += cdt.itemsize + k * np.dtype(p.dtype).itemsize
            else:
                fields.append((f"p{j}", endian + p.dtype))
                q += np.dtype(p.dtype).itemsize
        dt = np.dtype(fields)
        if pos + n * dt.itemsize <= len(buf):
            rec = np.frombuffer(buf, dtype=dt, count=n, offset=pos)
            firsts = {f"c{j}": rec[f"c{j}"][0] for j, p in enumerate(el.props) if p.is_list}
            if all(np.all(rec[c] == v) for c, v in firsts.items()):
                for j, p in enumerate(el.props):
                    if p.is_list:
                        vals = rec[f"p{j}"]
                        cnt = np.full(n, vals.shape[1] if vals.ndim == 2 else 1, np.int64)
                        out[p.name] = (cnt, vals.reshape(-1))
                    else:
                        out[p.name] = rec[f"p{j}"]
                return out, pos + n * dt.itemsize
    except (ValueError, IndexError):
        pass  # fall through to the general walk
    return _ply_binary_walk(buf, pos, el, endian, source)


def _walk_binary(buf, pos, n, sizes, items, signed, little):  # pragma: no cover - numba
    """Byte offset of every property of every record, and list lengths (-1 end: truncated).

    buf : (B,) uint8; sizes : (P,) scalar size or list-count size; items : (P,) list item size
    (0 for scalars); signed : (P,) whether the list count type is signed.
    """
    nprop = sizes.shape[0]
    offs = np.zeros((n, nprop), dtype=np.int64)
    counts = np.zeros((n, nprop), dtype=np.int64)
    total = buf.shape[0]
    for r in range(n):
        for j in range(nprop):
            offs[r, j] = pos
            sz = sizes[j]
            if pos + sz > total:
                return offs, counts, -1
            if items[j] == 0:
                pos += sz
                continue
            val = 0
            for b in range(sz):
                byte = np.int64(buf[pos + b]) if little else np.int64(buf[pos + sz - 1 - b])
                val |= byte << (8 * b)
            if signed[j] and val >= (np.int64(1) << (8 * sz - 1)):
                val -= np.int64(1) << (8 * sz)
            if val < 0:
                return offs, counts, -1
            counts[r, j] = val
            pos += sz + val * items[j]
    if pos > total:
        return offs, counts, -1
    return offs, counts, pos


def _walk_tokens(values, pos, n, is_list):  # pragma: no cover - numba
    """Token index of every property of every record of an ascii PLY element, and list lengths."""
    nprop = is_list.shape[0]
    offs = np.zeros((n, nprop), dtype=np.int64)
    counts = np.zeros((n, nprop), dtype=np.int64)
    total = values.shape[0]
    for r in range(n):
        for j in range(nprop):
            if pos >= total:
                return offs, counts, -1
            offs[r, j] = pos
            if is_list[j]:
                c = np.int64(values[pos])
                if c < 0:
                    return offs, counts, -1
                counts[r, j] = c
                pos += 1 + c
            else:
                pos += 1
    if pos > total:
        return offs, counts, -1
    return offs, counts, pos


_KERNELS: list = []


def _numba_kernels():
    """The record walkers, compiled on first use (only files with lists of varying length)."""
    if not _KERNELS:
        from numba import njit

        _KERNELS.extend([njit(cache=True)(_walk_binary), njit(cache=True)(_walk_tokens)])
    return _KERNELS


def _ply_binary_walk(buf: bytes, pos: int, el: _PlyElement, endian: str, source: str):
    """General binary element reader (lists of varying length), walking records with numba."""
    sizes = np.array(
        [np.dtype(p.count_dtype if p.is_list else p.dtype).itemsize for p in el.props], np.int64
    )
    if pos + el.count * int(sizes.sum()) > len(buf):  # each record needs at least this much
        raise MeshFormatError(
            f"{source}: truncated PLY: element '{el.name}' announces {el.count} records, more "
            f"than the {len(buf) - pos} bytes left can hold"
        )
    items = np.array([np.dtype(p.dtype).itemsize if p.is_list else 0 for p in el.props], np.int64)
    signed = np.array(
        [np.dtype(p.count_dtype).kind == "i" if p.is_list else False for p in el.props], np.bool_
    )
    arr = np.frombuffer(buf, dtype=np.uint8)
    offs, counts, end = _numba_kernels()[0](
        arr, pos, el.count, sizes, items, signed, endian == "<"
    )
    if end < 0:
        raise MeshFormatError(f"{source}: truncated PLY: element '{el.name}' runs past the end")
    out: dict[str, object] = {}
    for j, p in enumerate(el.props):
        if p.is_list:
            c = counts[:, j]
            isz = items[j]
            start = offs[:, j] + sizes[j]
            nbytes = c * isz
            tot = int(nbytes.sum())
            first = np.concatenate([[0], np.cumsum(nbytes)[:-1]])
            idx = np.repeat(start - first, nbytes) + np.arange(tot, dtype=np.int64)
            vals = arr[idx].view(endian + p.dtype)
            out[p.name] = (c.astype(np.int64), vals)
        else:
            sz = sizes[j]
            idx = offs[:, j][:, None] + np.arange(sz)[None, :]
            out[p.name] = arr[idx.reshape(-1)].view(endian + p.dtype)
    return out, end


def _ply_ascii_uniform(values: np.ndarray, pos: int, el: _PlyElement):
    """Records whose lists all have the first record's lengths, as one reshape; else None."""
    layout, q = [], pos
    for p in el.props:
        if q >= len(values):
            return None
        if p.is_list:
            c = int(values[q])
            layout.append((q - pos, c))
            q += 1 + c
        else:
            layout.append((q - pos, -1))
            q += 1
    width, n = q - pos, el.count
    if width <= 0 or pos + n * width > len(values):
        return None
    block = values[pos : pos + n * width].reshape(n, width)
    out: dict[str, object] = {}
    for p, (o, c) in zip(el.props, layout, strict=True):
        if c < 0:
            out[p.name] = block[:, o]
        else:
            if not np.all(block[:, o] == c):
                return None
            out[p.name] = (np.full(n, c, dtype=np.int64), block[:, o + 1 : o + 1 + c].ravel())
    return out, pos + n * width


def _ply_ascii_elements(body: bytes, elements: list[_PlyElement], source: str):
    toks = body.split()
    values = to_float(toks, "PLY ascii data", source)
    pos = 0
    result: dict[str, dict[str, object]] = {}
    for el in elements:
        n = el.count
        out: dict[str, object] = {}
        if not any(p.is_list for p in el.props):
            k = len(el.props)
            if pos + n * k > len(values):
                raise MeshFormatError(f"{source}: truncated PLY: element '{el.name}'")
            block = values[pos : pos + n * k].reshape(n, k)
            for j, p in enumerate(el.props):
                out[p.name] = block[:, j]
            pos += n * k
        elif pos + n * len(el.props) > len(values):
            raise MeshFormatError(f"{source}: truncated PLY: element '{el.name}'")
        elif n and (fast := _ply_ascii_uniform(values, pos, el)) is not None:
            out, pos = fast
        else:
            is_list = np.array([p.is_list for p in el.props], dtype=np.bool_)
            offs, counts, end = _numba_kernels()[1](values, pos, n, is_list)
            if end < 0:
                raise MeshFormatError(f"{source}: truncated PLY: element '{el.name}'")
            for j, p in enumerate(el.props):
                if p.is_list:
                    c = counts[:, j]
                    first = np.concatenate([[0], np.cumsum(c)[:-1]])
                    idx = np.repeat(offs[:, j] + 1 - first, c) + np.arange(int(c.sum()))
                    out[p.name] = (c, values[idx])
                else:
                    out[p.name] = values[offs[:, j]]
            pos = end
        result[el.name] = out
    return result


def read_ply(data: bytes, ctx: ReadContext) -> tuple[np.ndarray, np.ndarray]:
    """Parse PLY bytes; returns vertices (V, 3) float64 in file order and faces (F, 3) int64."""
    source = ctx.source
    fmt, elements, body_start = _parse_ply_header(data, source)
    if fmt == "ascii":
        parsed = _ply_ascii_elements(data[body_start:], elements, source)
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        parsed, pos = {}, body_start
        for el in elements:
            parsed[el.name], pos = _ply_binary_element(data, pos, el, endian, source)
    if "vertex" not in parsed:
        raise EmptyMeshError(f"{source}: the PLY file has no 'vertex' element")
    vx = parsed["vertex"]
    if not all(c in vx for c in "xyz"):
        raise MeshFormatError(f"{source}: the PLY 'vertex' element lacks x, y or z properties")
    for c in "xyz":
        if isinstance(vx[c], tuple):
            raise MeshFormatError(f"{source}: PLY vertex property {c!r} is a list")
    vertices = np.stack([np.asarray(vx[c], dtype=np.float64) for c in "xyz"], axis=1)
    _note_dropped(list(vx), ctx)

    face_blocks = []
    for name in ("face", "tristrips"):
        if name not in parsed:
            continue
        lists = {k: v for k, v in parsed[name].items() if isinstance(v, tuple)}
        key = next((k for k in ("vertex_indices", "vertex_index") if k in lists), None)
        if key is None and len(lists) == 1:
            key = next(iter(lists))
        if key is None:
            raise MeshFormatError(
                f"{source}: PLY element '{name}' has no 'vertex_indices' list property"
            )
        counts, flat = lists[key]
        flat = np.asarray(flat)
        if flat.dtype.kind == "f":
            flat = flat.astype(np.int64)
        flat = flat.astype(np.int64)
        if name == "face":
            face_blocks.append(fan_triangulate(counts, flat, source))
        else:
            # records are separate strips: join them with restart markers
            if len(counts) > 1:
                ends = np.cumsum(counts)
                flat = np.insert(flat, ends[:-1], -1)
            face_blocks.append(strip_triangles(flat, restart=-1))
    if not face_blocks:
        raise EmptyMeshError(
            f"{source}: the PLY file has {len(vertices)} vertices but no 'face' or 'tristrips' "
            "element (a point cloud?); nmc needs a triangle mesh"
        )
    faces = np.concatenate(face_blocks) if len(face_blocks) > 1 else face_blocks[0]
    return vertices, faces


def write_ply(fh, vertices, faces, opts) -> None:
    """Binary little-endian (or ascii) PLY with float64 (or float32) positions."""
    dtype, ascii = opts.dtype, opts.ascii
    if dtype not in ("float64", "float32"):
        raise MeshError(f"PLY vertex dtype must be 'float64' or 'float32', got {dtype!r}")
    if len(faces) and int(faces.max()) > np.iinfo(np.int32).max:
        raise MeshError("PLY faces are written as int32: the mesh has too many vertices")
    ptype = "double" if dtype == "float64" else "float"
    fmt = "ascii" if ascii else "binary_little_endian"
    head = (
        f"ply\nformat {fmt} 1.0\ncomment nmc\nelement vertex {len(vertices)}\n"
        f"property {ptype} x\nproperty {ptype} y\nproperty {ptype} z\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    fh.write(head.encode("ascii"))
    if ascii:
        v = vertices.astype(dtype).astype(np.float64)
        fh.write("".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in v.tolist()).encode("ascii"))
        fh.write("".join(f"3 {a} {b} {c}\n" for a, b, c in faces.tolist()).encode("ascii"))
        return
    vdt = "<f8" if dtype == "float64" else "<f4"
    fh.write(np.ascontiguousarray(vertices, dtype=vdt).tobytes())
    rec = np.zeros(len(faces), dtype=np.dtype([("n", "u1"), ("i", "<i4", (3,))]))
    rec["n"] = 3
    rec["i"] = faces
    fh.write(rec.tobytes())


PLY = register(FileFormat("ply", (".ply",), read_ply, write_ply))
