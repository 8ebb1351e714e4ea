"""Reading and writing triangle meshes: OBJ, PLY, OFF, STL, glTF/GLB and Draco.

Every reader returns a :class:`~nmc.mesh.core.Mesh` whose vertex array is the file's vertex list,
in file order, with nothing merged or dropped (unreferenced vertices are kept), and whose faces are
triangles: polygons are fan-triangulated ``(v0, v1, v2), (v0, v2, v3), ...``. The compression
pipeline (paper, Sec. 3.2) takes its input mesh from here, and the decoded mesh goes back out
through :func:`save_mesh`.

Format notes
------------
========  =====  =====  ==========================================================================
format    read   write  notes
========  =====  =====  ==========================================================================
OBJ       yes    yes    ``v`` and ``f`` only; ``v/vt/vn`` forms and negative (relative) indices.
                        Written with the shortest repr of each float64, so it round-trips exactly.
PLY       yes    yes    ascii, binary little- and big-endian; ``face`` lists of any size and
                        ``tristrips`` lists (-1 restarts the strip; every second triangle has its
                        winding flipped; triangles with a repeated index are dropped). Written as
                        binary little-endian, float64 (exact) or float32.
OFF       yes    yes    ascii only (also COFF/NOFF/CNOFF headers; extra columns are ignored).
STL       yes    yes    ascii and binary. STL has no shared vertices: each triangle brings its
                        own 3 corners, so V = 3 F on load; weld them with
                        ``clean_mesh(..., merge_duplicate_vertices=True)``.
glTF/GLB  yes    GLB    every primitive of every mesh (modes triangles, strip, fan; points and
                        lines are skipped), including ``KHR_draco_mesh_compression``. By default
                        node transforms are NOT applied: each entry of ``meshes`` is taken once, in
                        file order, in its own coordinates. ``apply_transforms=True`` instead walks
                        the default scene and places one transformed copy per node that uses a
                        mesh. GLB positions are float32 by the glTF specification.
Draco     yes    yes    via DracoPy. Draco quantizes positions and, unless ``preserve_order`` is
                        set, reorders vertices and faces.
========  =====  =====  ==========================================================================

The format is chosen by the file extension; the strong magic numbers ``ply``, ``glTF`` and
``DRACO`` override the extension. Problems are reported as :class:`~nmc.errors.NMCError` subclasses
with a message that says what is wrong and what to do; third-party parser exceptions are wrapped.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import re
import struct
import tempfile
from pathlib import Path

import numpy as np

from nmc.errors import (
    EmptyMeshError,
    InvalidCoordinatesError,
    InvalidFaceIndexError,
    MeshError,
    MeshFormatError,
    MissingDependencyError,
    OutputExistsError,
)
from nmc.mesh.core import Mesh

__all__ = [
    "READ_FORMATS",
    "WRITE_FORMATS",
    "MeshFileNotFoundError",
    "detect_format",
    "load_mesh",
    "save_mesh",
    "validate_mesh",
]

logger = logging.getLogger(__name__)

#: Formats :func:`load_mesh` reads, by name, with the file extensions that select each.
READ_FORMATS: dict[str, tuple[str, ...]] = {
    "obj": (".obj",),
    "ply": (".ply",),
    "off": (".off",),
    "stl": (".stl",),
    "gltf": (".glb", ".gltf"),
    "drc": (".drc",),
}
#: Formats :func:`save_mesh` writes, by name, with the file extensions that select each.
WRITE_FORMATS: dict[str, tuple[str, ...]] = {
    "obj": (".obj",),
    "ply": (".ply",),
    "off": (".off",),
    "stl": (".stl",),
    "glb": (".glb",),
    "drc": (".drc",),
}


class MeshFileNotFoundError(MeshError, FileNotFoundError):
    """The mesh file does not exist (also a :class:`FileNotFoundError`)."""


def _supported(table: dict[str, tuple[str, ...]]) -> str:
    return ", ".join(ext for exts in table.values() for ext in exts)


# ---------------------------------------------------------------------------------------------
# validation and small helpers
# ---------------------------------------------------------------------------------------------


def validate_mesh(vertices: np.ndarray, faces: np.ndarray, source: str = "mesh") -> Mesh:
    """Check arrays and wrap them in a :class:`Mesh`.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    source : str
        Name used in error messages (usually the file path).

    Returns
    -------
    Mesh
        With float64 vertices and int64 faces.

    Raises
    ------
    EmptyMeshError
        No vertices or no faces.
    InvalidCoordinatesError
        A coordinate is NaN or infinite (the message gives the count and the first vertex).
    InvalidFaceIndexError
        A face index is negative or not below V (the message gives the first such face).
    MeshError
        The arrays do not have shape (V, 3) and (F, 3).
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{source}: vertices must have shape (V, 3), got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"{source}: faces must have shape (F, 3) (triangles), got {f.shape}")
    if len(v) == 0:
        raise EmptyMeshError(f"{source}: the mesh has no vertices; give a file with a surface")
    if len(f) == 0:
        raise EmptyMeshError(
            f"{source}: the mesh has {len(v)} vertices but no faces (a point cloud?); "
            "nmc needs a triangle mesh"
        )
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.isfinite(f)) or np.any(f != np.round(f)):
            raise InvalidFaceIndexError(f"{source}: face indices must be integers")
    v = np.ascontiguousarray(v, dtype=np.float64)
    f = np.ascontiguousarray(f, dtype=np.int64)
    finite = np.isfinite(v).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise InvalidCoordinatesError(
            f"{source}: {len(bad)} vertices have NaN or infinite coordinates (first: vertex "
            f"{int(bad[0])} = {v[bad[0]].tolist()}); repair or remove them before compressing"
        )
    nv = len(v)
    bad_f = (f < 0) | (f >= nv)
    if bad_f.any():
        rows = np.flatnonzero(bad_f.any(axis=1))
        r = int(rows[0])
        raise InvalidFaceIndexError(
            f"{source}: {len(rows)} faces refer to vertices outside 0..{nv - 1} (first: face {r} "
            f"= {f[r].tolist()}); the file is corrupt or truncated"
        )
    return Mesh(v, f)


def _fan(counts: np.ndarray, flat: np.ndarray, source: str) -> np.ndarray:
    """Fan-triangulate polygons given as per-polygon sizes and the flat index list.

    Parameters
    ----------
    counts : (P,) int
        Number of corners of each polygon.
    flat : (sum(counts),) int
        Corner indices, polygon after polygon.

    Returns
    -------
    (T, 3) int64, with T = sum(max(counts - 2, 0)).
    """
    counts = np.asarray(counts, dtype=np.int64)
    flat = np.asarray(flat, dtype=np.int64)
    if len(counts) and counts.min() < 3:
        n_bad = int((counts < 3).sum())
        logger.warning("%s: skipped %d polygons with fewer than 3 corners", source, n_bad)
    if len(counts) and np.all(counts == 3):
        return flat.reshape(-1, 3)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else counts
    ntri = np.maximum(counts - 2, 0)
    total = int(ntri.sum())
    s = np.repeat(starts, ntri)
    # k = 0 .. n-3 inside each polygon
    first_tri = np.concatenate([[0], np.cumsum(ntri)[:-1]]) if len(ntri) else ntri
    k = np.arange(total, dtype=np.int64) - np.repeat(first_tri, ntri)
    return np.stack([flat[s], flat[s + 1 + k], flat[s + 2 + k]], axis=1)


def _strip_triangles(strip: np.ndarray, restart: int | None = -1) -> np.ndarray:
    """Triangles of a triangle strip, with optional restart marker.

    Triangle ``i`` of a strip (counted from the strip's start) is ``(s[i], s[i+1], s[i+2])`` for
    even ``i`` and ``(s[i+1], s[i], s[i+2])`` for odd ``i``, so that all have the same winding.
    Triangles with a repeated index (the usual strip-joining trick) are dropped.

    Parameters
    ----------
    strip : (N,) int
        Indices; ``restart`` values start a new strip.

    Returns
    -------
    (T, 3) int64
    """
    a = np.asarray(strip, dtype=np.int64).ravel()
    n = len(a)
    if n < 3:
        return np.zeros((0, 3), dtype=np.int64)
    pos = np.arange(n, dtype=np.int64)
    if restart is not None:
        is_r = a == restart
        # start of the strip containing each position = 1 + position of the last restart before it
        last_r = np.maximum.accumulate(np.where(is_r, pos, -1))
        start = last_r + 1
    else:
        is_r = np.zeros(n, dtype=bool)
        start = np.zeros(n, dtype=np.int64)
    i = pos[: n - 2]
    ok = ~(is_r[:-2] | is_r[1:-1] | is_r[2:])
    i = i[ok]
    odd = ((i - start[i]) & 1).astype(bool)
    t0, t1, t2 = a[i], a[i + 1], a[i + 2]
    f = np.stack([np.where(odd, t1, t0), np.where(odd, t0, t1), t2], axis=1)
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return f[keep]


def _to_float(tokens: list[bytes], what: str, source: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError as exc:
        raise MeshFormatError(f"{source}: cannot parse {what} as numbers ({exc})") from None


def _to_int(tokens: list[bytes], what: str, source: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.int64)
    except (ValueError, OverflowError) as exc:
        raise MeshFormatError(f"{source}: cannot parse {what} as integers ({exc})") from None


# ---------------------------------------------------------------------------------------------
# OBJ
# ---------------------------------------------------------------------------------------------

_SLASH_TAIL = re.compile(rb"/\S*")


def _read_obj(data: bytes, source: str) -> tuple[np.ndarray, np.ndarray]:
    if b"\\" in data:
        data = re.sub(rb"\\\r?\n", b" ", data)  # line continuations
    if b"#" in data:
        data = re.sub(rb"#[^\n]*", b"", data)
    lines = data.splitlines()
    if any(ln[:1] in (b" ", b"\t") for ln in lines):
        lines = [ln.lstrip() for ln in lines]
    v_idx = [i for i, ln in enumerate(lines) if ln[:2] in (b"v ", b"v\t")]
    f_idx = [i for i, ln in enumerate(lines) if ln[:2] in (b"f ", b"f\t")]
    if not v_idx:
        raise EmptyMeshError(f"{source}: no vertex ('v') lines; is this really an OBJ file?")
    if not f_idx:
        raise EmptyMeshError(f"{source}: {len(v_idx)} vertices but no face ('f') lines")

    # vertices: x y z [w | r g b]; keep the first three
    vtext = b"\n".join([lines[i][2:] for i in v_idx])
    vcounts = _tokens_per_line(vtext, len(v_idx))
    if vcounts.min() < 3:
        bad = int(np.argmax(vcounts < 3))
        raise MeshFormatError(
            f"{source}: line {v_idx[bad] + 1}: a 'v' line needs 3 coordinates, got "
            f"{lines[v_idx[bad]][:60]!r}"
        )
    k = int(vcounts[0])
    if np.all(vcounts == k):
        vals = _to_float(vtext.split(), "vertex coordinates", source).reshape(-1, k)
        vertices = np.ascontiguousarray(vals[:, :3])
    else:  # mixed 'v x y z' and 'v x y z w' (or colours): take the first three of each line
        toks = [t for ln in vtext.split(b"\n") for t in ln.split()[:3]]
        vertices = _to_float(toks, "vertex coordinates", source).reshape(-1, 3)

    # faces: f a b c ...  with a = i | i/t | i//n | i/t/n
    ftext = b"\n".join([lines[i][2:] for i in f_idx])
    if b"/" in ftext:
        ftext = _SLASH_TAIL.sub(b"", ftext)
    counts = _tokens_per_line(ftext, len(f_idx))
    flat = _to_int(ftext.split(), "face indices", source)
    if (flat == 0).any():
        j = int(np.searchsorted(np.cumsum(counts), np.flatnonzero(flat == 0)[0], side="right"))
        raise InvalidFaceIndexError(
            f"{source}: line {f_idx[j] + 1}: OBJ indices start at 1, found 0; the file is corrupt"
        )
    neg = flat < 0
    if neg.any():
        # relative index: -1 is the last vertex defined before this face line
        nv_before = np.searchsorted(np.asarray(v_idx), np.asarray(f_idx))
        per_corner = np.repeat(nv_before, counts)
        flat = np.where(neg, per_corner + flat, flat - 1)
    else:
        flat = flat - 1
    faces = _fan(counts, flat, source)
    return vertices, faces


def _tokens_per_line(text: bytes, n_lines: int) -> np.ndarray:
    """Number of whitespace-separated tokens on each of the n_lines lines of text, (n_lines,)."""
    a = np.frombuffer(text, dtype=np.uint8)
    if len(a) == 0:
        return np.zeros(n_lines, dtype=np.int64)
    ws = (a == 32) | (a == 9) | (a == 10) | (a == 13) | (a == 11) | (a == 12)
    start = ~ws
    start[1:] &= ws[:-1]
    line = np.cumsum(a == 10)
    return np.bincount(line[start], minlength=n_lines).astype(np.int64)


def _write_obj(fh, vertices: np.ndarray, faces: np.ndarray) -> None:
    fh.write(b"# nmc\n")
    fh.write(
        "\n".join(f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()).encode("ascii")
    )
    fh.write(b"\n")
    fh.write("\n".join(f"f {a} {b} {c}" for a, b, c in (faces + 1).tolist()).encode("ascii"))
    fh.write(b"\n")


# ---------------------------------------------------------------------------------------------
# PLY
# ---------------------------------------------------------------------------------------------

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
    values = _to_float(toks, "PLY ascii data", source)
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


def _read_ply(data: bytes, source: str) -> tuple[np.ndarray, np.ndarray]:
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
            face_blocks.append(_fan(counts, flat, source))
        else:
            # records are separate strips: join them with restart markers
            if len(counts) > 1:
                ends = np.cumsum(counts)
                flat = np.insert(flat, ends[:-1], -1)
            face_blocks.append(_strip_triangles(flat, restart=-1))
    if not face_blocks:
        raise EmptyMeshError(
            f"{source}: the PLY file has {len(vertices)} vertices but no 'face' or 'tristrips' "
            "element (a point cloud?); nmc needs a triangle mesh"
        )
    faces = np.concatenate(face_blocks) if len(face_blocks) > 1 else face_blocks[0]
    return vertices, faces


def _write_ply(fh, vertices, faces, *, dtype="float64", ascii=False) -> None:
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


# ---------------------------------------------------------------------------------------------
# OFF
# ---------------------------------------------------------------------------------------------


def _read_off(data: bytes, source: str) -> tuple[np.ndarray, np.ndarray]:
    if b"#" in data:
        data = re.sub(rb"#[^\n]*", b"", data)
    lines = [ln for ln in (x.strip() for x in data.splitlines()) if ln]
    if not lines:
        raise EmptyMeshError(f"{source}: the OFF file is empty")
    head = lines[0].split()
    kw = head[0].decode("ascii", "replace")
    m = re.fullmatch(r"(ST)?(C)?(N)?(4)?(n)?OFF", kw)
    if m is None:
        raise MeshFormatError(f"{source}: an OFF file must start with 'OFF', got {kw!r}")
    if m.group(4) or m.group(5):
        raise MeshFormatError(f"{source}: {kw} (not 3-D) OFF files are not supported")
    if "BINARY" in lines[0].decode("ascii", "replace").upper():
        raise MeshFormatError(f"{source}: binary OFF is not supported; convert it to ascii/PLY")
    rest = head[1:]
    li = 1
    if len(rest) < 2:
        if len(lines) < 2:
            raise MeshFormatError(f"{source}: the OFF file has no counts line")
        rest = lines[1].split()
        li = 2
    try:
        nv, nf = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise MeshFormatError(f"{source}: bad OFF counts line {rest!r}") from None
    if len(lines) < li + nv + nf:
        raise MeshFormatError(
            f"{source}: truncated OFF: header announces {nv} vertices and {nf} faces, "
            f"the file has {len(lines) - li} data lines"
        )
    vparts = [ln.split()[:3] for ln in lines[li : li + nv]]
    if nv and min(len(p) for p in vparts) < 3:
        raise MeshFormatError(f"{source}: an OFF vertex line has fewer than 3 coordinates")
    vertices = _to_float([t for p in vparts for t in p], "OFF vertices", source).reshape(-1, 3)
    fparts = [ln.split() for ln in lines[li + nv : li + nv + nf]]
    try:
        counts = np.array([int(p[0]) for p in fparts], dtype=np.int64)
    except ValueError:
        raise MeshFormatError(f"{source}: bad OFF face line (first token is not a count)") from None
    short = [j for j, p in enumerate(fparts) if len(p) < 1 + counts[j]]
    if short:
        raise MeshFormatError(f"{source}: OFF face {short[0]} has fewer indices than its count")
    flat = _to_int([t for j, p in enumerate(fparts) for t in p[1 : 1 + counts[j]]],
                   "OFF face indices", source)
    return vertices, _fan(counts, flat, source)


def _write_off(fh, vertices, faces) -> None:
    fh.write(f"OFF\n{len(vertices)} {len(faces)} 0\n".encode("ascii"))
    fh.write("".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in vertices.tolist()).encode("ascii"))
    fh.write("".join(f"3 {a} {b} {c}\n" for a, b, c in faces.tolist()).encode("ascii"))


# ---------------------------------------------------------------------------------------------
# STL
# ---------------------------------------------------------------------------------------------

_STL_DT = np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")])
_STL_VERTEX = re.compile(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)")


def _read_stl(data: bytes, source: str) -> tuple[np.ndarray, np.ndarray]:
    if len(data) >= 84:
        n = struct.unpack_from("<I", data, 80)[0]
        if len(data) == 84 + 50 * n:
            rec = np.frombuffer(data, dtype=_STL_DT, count=n, offset=84)
            v = rec["v"].reshape(-1, 3).astype(np.float64)
            return v, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
    if data.lstrip()[:5].lower() == b"solid":
        coords = _STL_VERTEX.findall(data)
        if len(coords) % 3:
            raise MeshFormatError(
                f"{source}: ascii STL has {len(coords)} 'vertex' lines, not a multiple of 3"
            )
        v = _to_float([t for c in coords for t in c], "STL vertices", source).reshape(-1, 3)
        return v, np.arange(len(v), dtype=np.int64).reshape(-1, 3)
    if len(data) >= 84:
        n = struct.unpack_from("<I", data, 80)[0]
        raise MeshFormatError(
            f"{source}: binary STL header announces {n} triangles ({84 + 50 * n} bytes) but the "
            f"file has {len(data)} bytes: it is truncated or not an STL file"
        )
    raise MeshFormatError(f"{source}: too short for a binary STL and not an ascii STL")


def _write_stl(fh, vertices, faces) -> None:
    tri = vertices[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = np.divide(nrm, ln, out=np.zeros_like(nrm), where=ln > 0)
    rec = np.zeros(len(faces), dtype=_STL_DT)
    rec["n"] = nrm
    rec["v"] = tri
    fh.write(b"nmc binary STL".ljust(80, b" "))
    fh.write(struct.pack("<I", len(faces)))
    fh.write(rec.tobytes())


# ---------------------------------------------------------------------------------------------
# glTF / GLB
# ---------------------------------------------------------------------------------------------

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


def _gltf_primitive(gl, buffers, prim, source):
    """(vertices (n, 3), faces (m, 3) local to the primitive, vertex-source key) or None."""
    mode = prim.get("mode", 4)
    if mode not in (4, 5, 6):
        return None
    ext = prim.get("extensions", {}).get("KHR_draco_mesh_compression")
    if ext is not None:
        buf, off, _ = _gltf_view_bytes(gl, buffers, ext["bufferView"])
        length = gl["bufferViews"][ext["bufferView"]]["byteLength"]
        v, f = _decode_draco(bytes(buf[off : off + length]), source)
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
        f = _strip_triangles(idx, restart=None)
    else:
        if len(idx) < 3:
            f = np.zeros((0, 3), np.int64)
        else:
            f = np.stack([idx[1:-1], idx[2:], np.full(len(idx) - 2, idx[0])], axis=1)
    return v, f, ("acc", pos_idx)


def _read_gltf(data: bytes, source: str, base: Path, apply_transforms: bool):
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
                got = _gltf_primitive(gl, buffers, prim, source)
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


def _write_glb(fh, vertices, faces) -> None:
    v32 = np.ascontiguousarray(vertices, dtype="<f4")
    if len(faces) and int(faces.max()) > np.iinfo(np.uint32).max:
        raise MeshError("GLB indices are uint32: the mesh has too many vertices")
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
    js = json.dumps(gl, separators=(",", ":")).encode("utf-8")
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    fh.write(struct.pack("<4sII", b"glTF", 2, total))
    fh.write(struct.pack("<II", len(js), _GLB_JSON) + js)
    fh.write(struct.pack("<II", len(binary), _GLB_BIN) + binary)


# ---------------------------------------------------------------------------------------------
# Draco
# ---------------------------------------------------------------------------------------------


def _draco():
    try:
        import DracoPy
    except ImportError:  # pragma: no cover - DracoPy is a declared dependency
        raise MissingDependencyError(
            "reading or writing Draco (.drc) needs DracoPy: pip install DracoPy"
        ) from None
    return DracoPy


def _decode_draco(data: bytes, source: str) -> tuple[np.ndarray, np.ndarray]:
    dp = _draco()
    try:
        m = dp.decode(data)
    except Exception as exc:  # DracoPy raises several internal types
        raise MeshFormatError(
            f"{source}: cannot decode Draco data ({type(exc).__name__}: {exc})"
        ) from None
    v = np.asarray(m.points, dtype=np.float64).reshape(-1, 3)
    faces = getattr(m, "faces", None)
    f = np.asarray(faces if faces is not None else [], dtype=np.int64).reshape(-1, 3)
    return v, f


def _write_drc(fh, vertices, faces, *, quantization_bits=14, compression_level=7,
               preserve_order=False) -> None:
    if not 1 <= int(quantization_bits) <= 30:
        raise MeshError(f"Draco quantization_bits must be in [1, 30], got {quantization_bits}")
    if not 0 <= int(compression_level) <= 10:
        raise MeshError(f"Draco compression_level must be in [0, 10], got {compression_level}")
    dp = _draco()
    try:
        blob = dp.encode(
            np.ascontiguousarray(vertices, dtype=np.float32),
            np.ascontiguousarray(faces, dtype=np.uint32),
            quantization_bits=int(quantization_bits),
            compression_level=int(compression_level),
            preserve_order=bool(preserve_order),
        )
    except Exception as exc:
        raise MeshError(f"Draco encoding failed ({type(exc).__name__}: {exc})") from None
    fh.write(blob)


# ---------------------------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------------------------


def detect_format(path: str | os.PathLike, head: bytes | None = None) -> str:
    """The reader name (a key of :data:`READ_FORMATS`) for a file.

    Parameters
    ----------
    path : path-like
        Its extension selects the format.
    head : bytes, optional
        The first bytes of the file; the magic numbers ``ply``, ``glTF`` and ``DRACO`` take
        precedence over the extension.

    Raises
    ------
    MeshFormatError
        Neither the extension nor the content is recognised.
    """
    if head is not None:
        if head.startswith(b"ply") and head[3:4] in (b"\n", b"\r", b" "):
            return "ply"
        if head.startswith(b"glTF"):
            return "gltf"
        if head.startswith(b"DRACO"):
            return "drc"
    ext = Path(path).suffix.lower()
    for name, exts in READ_FORMATS.items():
        if ext in exts:
            return name
    if head is not None:
        s = head.lstrip()
        if re.match(rb"(ST)?C?N?OFF\b", s[:8]):
            return "off"
        if re.match(rb"(v|f|o|g|vn|vt|mtllib|#)[ \t]", s[:8]):
            return "obj"
    raise MeshFormatError(
        f"{path}: unknown mesh format {ext!r}; supported: {_supported(READ_FORMATS)}"
    )


def load_mesh(path: str | os.PathLike, *, format: str | None = None,
              apply_transforms: bool = False) -> Mesh:
    """Read a triangle mesh, keeping the file's vertex list exactly.

    Parameters
    ----------
    path : path-like
        A ``.obj``, ``.ply``, ``.off``, ``.stl``, ``.glb``, ``.gltf`` or ``.drc`` file.
    format : str, optional
        Force a reader (a key of :data:`READ_FORMATS`) instead of detecting it.
    apply_transforms : bool
        glTF only: place each mesh by its nodes' world transforms (one copy per node) instead of
        taking each mesh once in its own coordinates (the default).

    Returns
    -------
    Mesh
        vertices : (V, 3) float64, in file order, none merged or dropped;
        faces : (F, 3) int64, polygons fan-triangulated.

    Raises
    ------
    MeshFileNotFoundError
        The path does not exist.
    MeshFormatError
        Unknown format, or content that cannot be parsed.
    EmptyMeshError, InvalidCoordinatesError, InvalidFaceIndexError
        See :func:`validate_mesh`.
    """
    p = Path(path)
    if not p.exists():
        raise MeshFileNotFoundError(f"{p}: no such file; check the path")
    if p.is_dir():
        raise MeshError(f"{p}: is a directory, not a mesh file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MeshError(f"{p}: cannot read ({exc.strerror or exc})") from None
    src = str(p)
    if not data.strip():
        raise EmptyMeshError(f"{src}: the file is empty")
    fmt = format or detect_format(p, data[:64])
    if fmt not in READ_FORMATS:
        raise MeshFormatError(f"unknown format {fmt!r}; supported: {', '.join(READ_FORMATS)}")
    try:
        with np.errstate(all="ignore"):  # bad values are reported by validate_mesh instead
            v, f = _read(fmt, data, src, p, apply_transforms)
    except MeshError:
        raise
    except (ValueError, IndexError, TypeError, KeyError, struct.error, MemoryError) as exc:
        raise MeshFormatError(
            f"{src}: cannot parse as {fmt.upper()} ({type(exc).__name__}: {exc}); check that the "
            f"file is complete and really {fmt.upper()} (supported: {_supported(READ_FORMATS)})"
        ) from None
    return validate_mesh(v, f, src)


def _read(fmt: str, data: bytes, src: str, p: Path, apply_transforms: bool):
    if fmt == "obj":
        return _read_obj(data, src)
    if fmt == "ply":
        return _read_ply(data, src)
    if fmt == "off":
        return _read_off(data, src)
    if fmt == "stl":
        return _read_stl(data, src)
    if fmt == "gltf":
        return _read_gltf(data, src, p.parent, apply_transforms)
    return _decode_draco(data, src)


def save_mesh(path: str | os.PathLike, mesh: Mesh | tuple[np.ndarray, np.ndarray], *,
              format: str | None = None, overwrite: bool = False, dtype: str = "float64",
              ascii: bool = False, quantization_bits: int = 14, compression_level: int = 7,
              preserve_order: bool = False) -> Path:
    """Write a triangle mesh.

    The file is written to a temporary name in the same folder and then renamed, so a failed
    write never leaves a partial file.

    Parameters
    ----------
    path : path-like
        Target; its extension picks the format (``.obj .ply .off .stl .glb .drc``).
    mesh : Mesh or (vertices (V, 3) float, faces (F, 3) int)
    format : str, optional
        Force a writer (a key of :data:`WRITE_FORMATS`).
    overwrite : bool
        Replace an existing file; otherwise :class:`~nmc.errors.OutputExistsError` is raised.
    dtype : {"float64", "float32"}
        PLY only: vertex precision. float64 (the default) keeps the coordinates exactly.
    ascii : bool
        PLY only: write ascii instead of binary little-endian.
    quantization_bits : int
        Draco only: position quantization, 1..30 (default 14).
    compression_level : int
        Draco only: 0 (fastest) .. 10 (smallest), default 7.
    preserve_order : bool
        Draco only: keep vertex and face order (much larger files).

    Returns
    -------
    Path
        The written path.

    Notes
    -----
    OBJ, OFF and float64 PLY round-trip exactly. GLB and STL store float32 positions; STL
    duplicates the corners of every triangle; Draco quantizes and (by default) reorders.
    """
    p = Path(path)
    if isinstance(mesh, Mesh):
        v, f = mesh.vertices, mesh.faces
    else:
        try:
            v, f = mesh
        except (TypeError, ValueError):
            raise MeshError("save_mesh needs a Mesh or a (vertices, faces) pair") from None
    m = validate_mesh(v, f, "mesh to save")
    fmt = format
    if fmt is None:
        ext = p.suffix.lower()
        fmt = next((k for k, exts in WRITE_FORMATS.items() if ext in exts), None)
        if fmt is None:
            raise MeshFormatError(
                f"{p}: cannot write {ext or 'files without an extension'!r}; "
                f"supported: {_supported(WRITE_FORMATS)}"
            )
    elif fmt not in WRITE_FORMATS:
        raise MeshFormatError(f"unknown format {fmt!r}; writable: {', '.join(WRITE_FORMATS)}")
    if p.exists() and not overwrite:
        raise OutputExistsError(f"{p} exists; pass overwrite=True (CLI: --force) to replace it")
    if p.is_dir():
        raise MeshError(f"{p}: is a directory")
    if not p.parent.exists():
        raise MeshError(f"{p.parent}: output folder does not exist; create it first")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            if fmt == "obj":
                _write_obj(fh, m.vertices, m.faces)
            elif fmt == "ply":
                _write_ply(fh, m.vertices, m.faces, dtype=dtype, ascii=ascii)
            elif fmt == "off":
                _write_off(fh, m.vertices, m.faces)
            elif fmt == "stl":
                _write_stl(fh, m.vertices, m.faces)
            elif fmt == "glb":
                _write_glb(fh, m.vertices, m.faces)
            else:
                _write_drc(fh, m.vertices, m.faces, quantization_bits=quantization_bits,
                           compression_level=compression_level, preserve_order=preserve_order)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p
