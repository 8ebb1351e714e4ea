"""STL, ascii and binary, read and written with trimesh (``trimesh.exchange.stl``).

STL has no shared vertices: each triangle brings its own three corners, so a loaded mesh has
``V = 3 F`` and faces ``[[0, 1, 2], [3, 4, 5], ...]``, in file order; positions are float32 in a
binary file. Nothing is merged (weld coincident corners with
``nmc.mesh.repair.repair(mesh, RepairConfig(merge_duplicate_vertices=True))``). Facet normals
are recomputed from the corners on writing and ignored on reading.

trimesh reads both kinds exactly as the file holds them (checked against hand-written files in
``tests/test_io.py``: ascii, and binary whose 80-byte header starts with ``solid``), so no parser
of our own is kept for STL. Any exception trimesh raises on a damaged file becomes a
:class:`~nmc.errors.MeshFormatError`.
"""

from __future__ import annotations

import io

import numpy as np

from nmc.errors import MeshFormatError
from nmc.mesh.io._common import FileFormat, ReadContext, register, require


def _trimesh():
    return require("trimesh", "trimesh", "reading or writing STL")


def read_stl(data: bytes, ctx: ReadContext) -> tuple[np.ndarray, np.ndarray]:
    """Parse STL bytes; returns corners (3 F, 3) float64 and faces (F, 3) int64."""
    tm = _trimesh()
    try:
        got = tm.exchange.stl.load_stl(io.BytesIO(data))
        v = np.asarray(got["vertices"], dtype=np.float64).reshape(-1, 3)
        f = np.asarray(got["faces"], dtype=np.int64).reshape(-1, 3)
    except Exception as exc:  # trimesh raises many types on damaged files
        size = len(data)
        raise MeshFormatError(
            f"{ctx.source}: cannot parse as STL ({type(exc).__name__}: {exc}); a binary STL of "
            f"{size} bytes should hold (size - 84) / 50 triangles, an ascii one 'vertex' lines in "
            "threes; the file is truncated or not an STL file"
        ) from None
    return v, f


def write_stl(fh, vertices: np.ndarray, faces: np.ndarray, opts) -> None:
    """Binary STL (float32 corners, unit facet normals; zero for a zero-area face)."""
    tm = _trimesh()
    mesh = tm.Trimesh(vertices=vertices, faces=faces, process=False, validate=False)
    fh.write(tm.exchange.stl.export_stl(mesh))


STL = register(FileFormat("stl", (".stl",), read_stl, write_stl))
