"""Google Draco (``.drc``), through DracoPy.

Draco quantizes positions (``quantization_bits``) and, unless ``preserve_order`` is set,
reorders vertices and faces. Decoded positions are float32. Normals, colours and texture
coordinates in the file are reported by a :class:`~nmc.mesh.io.DroppedAttributesWarning`.
trimesh has no Draco reader. :func:`decode_draco` also serves glTF's
``KHR_draco_mesh_compression``.
"""

from __future__ import annotations

import numpy as np

from nmc.errors import MeshError, MeshFormatError
from nmc.mesh.io._common import FileFormat, ReadContext, register, require


def _draco():
    return require("DracoPy", "DracoPy", "reading or writing Draco (.drc)")


def decode_draco(data: bytes, source: str, ctx: ReadContext | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Decode a Draco blob: vertices (V, 3) float64, faces (F, 3) int64.

    Attributes other than positions are recorded in ``ctx`` (if given) as dropped.
    """
    dp = _draco()
    try:
        m = dp.decode(data)
    except Exception as exc:  # DracoPy raises several internal types
        raise MeshFormatError(
            f"{source}: cannot decode Draco data ({type(exc).__name__}: {exc})"
        ) from None
    v = np.asarray(m.points, dtype=np.float64).reshape(-1, 3)
    if ctx is not None:
        for attr, what in (("normals", "vertex normals"), ("tex_coord", "UVs"),
                           ("colors", "vertex colours")):
            a = getattr(m, attr, None)
            if a is not None and np.size(a):
                ctx.drop(what)
    faces = getattr(m, "faces", None)
    f = np.asarray(faces if faces is not None else [], dtype=np.int64).reshape(-1, 3)
    return v, f


def read_drc(data: bytes, ctx: ReadContext) -> tuple[np.ndarray, np.ndarray]:
    """Decode a ``.drc`` file."""
    return decode_draco(data, ctx.source, ctx)


def write_drc(fh, vertices, faces, opts) -> None:
    """Draco-encode with ``opts.quantization_bits``, ``compression_level``, ``preserve_order``."""
    quantization_bits = opts.quantization_bits
    compression_level = opts.compression_level
    preserve_order = opts.preserve_order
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


DRC = register(FileFormat("drc", (".drc",), read_drc, write_drc))
