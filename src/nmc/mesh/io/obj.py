"""Wavefront OBJ: ``v`` and ``f`` lines (own parser; trimesh reorders and re-splits polygons).

Read: ``v x y z [w | r g b]`` (the first three numbers), ``f`` with ``i``, ``i/t``, ``i//n`` or
``i/t/n`` corners, negative (relative) indices, ``\\`` line continuations and ``#`` comments.
Polygons are fan-triangulated in file order, ``(v0, v1, v2), (v0, v2, v3), ...``. OBJ counts
vertices and faces from 1, and so do the error messages (with the file's line number).
Normals (``vn``), UVs (``vt``) and vertex colours are not kept (see
:class:`~nmc.mesh.io.DroppedAttributesWarning`).

Write: ``v`` lines with the shortest repr of each float64 (an exact round trip) and ``f`` lines.

trimesh 5.2.4 (``process=False, maintain_order=True``) is not used here: it emits a quad's
triangles after all the file's triangles and splits it as ``(v0, v1, v2), (v2, v3, v0)``, so
beast.obj's faces come out in another order; it reads ``f -4/1 -2/1/1 -1/1`` (relative
indices, mixed corner forms) as a degenerate face; and it takes the invalid index 0 as a
vertex. ``tests/test_io.py`` (``test_trimesh_obj_*``) records these.
"""

from __future__ import annotations

import re

import numpy as np

from nmc.errors import (
    EmptyMeshError,
    InvalidCoordinatesError,
    InvalidFaceIndexError,
    MeshFormatError,
)
from nmc.mesh.io._common import FileFormat, ReadContext, fan_triangulate, register, to_float, to_int

_SLASH_TAIL = re.compile(rb"/\S*")
_VT = re.compile(rb"(?m)^[ \t]*vt[ \t]")
_VN = re.compile(rb"(?m)^[ \t]*vn[ \t]")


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


def read_obj(data: bytes, ctx: ReadContext) -> tuple[np.ndarray, np.ndarray]:
    """Parse OBJ bytes; returns vertices (V, 3) float64 in file order and faces (F, 3) int64."""
    source = ctx.source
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
        vals = to_float(vtext.split(), "vertex coordinates", source).reshape(-1, k)
        vertices = np.ascontiguousarray(vals[:, :3])
    else:  # mixed 'v x y z' and 'v x y z w' (or colours): take the first three of each line
        toks = [t for ln in vtext.split(b"\n") for t in ln.split()[:3]]
        vertices = to_float(toks, "vertex coordinates", source).reshape(-1, 3)
    finite = np.isfinite(vertices).all(axis=1)
    if not finite.all():
        bad_v = np.flatnonzero(~finite)
        b = int(bad_v[0])
        raise InvalidCoordinatesError(
            f"{source}: {len(bad_v)} vertices have NaN or infinite coordinates (first: line "
            f"{v_idx[b] + 1}, vertex {b + 1} = {vertices[b].tolist()}); repair or remove them "
            "before compressing"
        )
    if _VN.search(data):
        ctx.drop("vertex normals")
    if _VT.search(data):
        ctx.drop("UVs")
    if vcounts.max() >= 6:
        ctx.drop("vertex colours")

    # faces: f a b c ...  with a = i | i/t | i//n | i/t/n
    ftext = b"\n".join([lines[i][2:] for i in f_idx])
    if b"/" in ftext:
        ftext = _SLASH_TAIL.sub(b"", ftext)
    counts = _tokens_per_line(ftext, len(f_idx))
    raw = to_int(ftext.split(), "face indices", source)

    def where(corner: int) -> str:
        j = int(np.searchsorted(np.cumsum(counts), corner, side="right"))
        return f"line {f_idx[j] + 1}, face {j + 1}"

    if (raw == 0).any():
        raise InvalidFaceIndexError(
            f"{source}: {where(int(np.flatnonzero(raw == 0)[0]))}: OBJ indices start at 1, found "
            "0; the file is corrupt"
        )
    neg = raw < 0
    if neg.any():
        # relative index: -1 is the last vertex defined before this face line
        nv_before = np.searchsorted(np.asarray(v_idx), np.asarray(f_idx))
        per_corner = np.repeat(nv_before, counts)
        flat = np.where(neg, per_corner + raw, raw - 1)
    else:
        flat = raw - 1
    nv = len(vertices)
    out = (flat < 0) | (flat >= nv)
    if out.any():
        c = int(np.flatnonzero(out)[0])
        n_bad = int(np.count_nonzero(out))
        raise InvalidFaceIndexError(
            f"{source}: {where(c)}: refers to vertex {int(raw[c])}, but the file has vertices "
            f"1..{nv} (OBJ counts from 1; {n_bad} such indices in all); the file is corrupt or "
            "truncated"
        )
    return vertices, fan_triangulate(counts, flat, source)


def write_obj(fh, vertices: np.ndarray, faces: np.ndarray, opts) -> None:
    """``v`` lines (shortest float64 repr) and 1-based ``f`` lines."""
    fh.write(b"# nmc\n")
    fh.write(
        "\n".join(f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()).encode("ascii")
    )
    fh.write(b"\n")
    fh.write("\n".join(f"f {a} {b} {c}" for a, b, c in (faces + 1).tolist()).encode("ascii"))
    fh.write(b"\n")


OBJ = register(FileFormat("obj", (".obj",), read_obj, write_obj))
