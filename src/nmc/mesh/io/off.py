"""Object File Format (OFF), ascii (own parser; trimesh reorders and re-splits polygons).

Read: ``OFF`` (also ``COFF``, ``NOFF``, ``CNOFF``, ``STOFF`` headers; extra columns such as
colours are ignored), counts on the header line or the next, ``#`` comments, polygons
fan-triangulated in file order. OFF counts vertices from 0. Binary OFF and 4-D / n-D variants are
refused with a message.

Write: ``OFF`` with the shortest repr of each float64 (an exact round trip).

trimesh 5.2.4 emits an OFF file's triangles before its quads, which changes the face order
``tests/test_io.py`` (``test_trimesh_off_reorders_faces``) pins.
"""

from __future__ import annotations

import re

import numpy as np

from nmc.errors import EmptyMeshError, MeshFormatError
from nmc.mesh.io._common import FileFormat, ReadContext, fan_triangulate, register, to_float, to_int


def read_off(data: bytes, ctx: ReadContext) -> tuple[np.ndarray, np.ndarray]:
    """Parse ascii OFF bytes; returns vertices (V, 3) float64 and faces (F, 3) int64."""
    source = ctx.source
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
    vertices = to_float([t for p in vparts for t in p], "OFF vertices", source).reshape(-1, 3)
    fparts = [ln.split() for ln in lines[li + nv : li + nv + nf]]
    try:
        counts = np.array([int(p[0]) for p in fparts], dtype=np.int64)
    except ValueError:
        raise MeshFormatError(f"{source}: bad OFF face line (first token is not a count)") from None
    short = [j for j, p in enumerate(fparts) if len(p) < 1 + counts[j]]
    if short:
        raise MeshFormatError(f"{source}: OFF face {short[0]} has fewer indices than its count")
    flat = to_int([t for j, p in enumerate(fparts) for t in p[1 : 1 + counts[j]]],
                   "OFF face indices", source)
    return vertices, fan_triangulate(counts, flat, source)


def write_off(fh, vertices, faces, opts) -> None:
    """Ascii OFF with exact float64 coordinates."""
    fh.write(f"OFF\n{len(vertices)} {len(faces)} 0\n".encode("ascii"))
    fh.write("".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in vertices.tolist()).encode("ascii"))
    fh.write("".join(f"3 {a} {b} {c}\n" for a, b, c in faces.tolist()).encode("ascii"))


OFF = register(FileFormat("off", (".off",), read_off, write_off))
