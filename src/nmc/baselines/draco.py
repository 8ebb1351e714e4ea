"""Draco (google/draco via DracoPy) on the full mesh: lossless connectivity, quantized positions.

Draco quantizes each coordinate to ``quantization_bits`` over the bounding box of the points and
codes connectivity with Edgebreaker; ``compression_level`` 0-10 trades speed for size (10 is the
smallest). The decoded vertex and face order differ from the input's unless level 0 is used.
"""

from __future__ import annotations

from importlib import metadata

import DracoPy
import numpy as np

from nmc.baselines.base import Codec
from nmc.errors import BitstreamError, ConfigError, EmptyMeshError
from nmc.mesh.core import Mesh

__all__ = ["DracoCodec", "draco_encode", "draco_decode"]


def _check(quantization_bits: int, compression_level: int) -> None:
    if not (isinstance(quantization_bits, (int, np.integer)) and 1 <= quantization_bits <= 30):
        raise ConfigError(
            f"Draco quantization_bits must be an integer in [1, 30], got {quantization_bits!r}"
        )
    if not (isinstance(compression_level, (int, np.integer)) and 0 <= compression_level <= 10):
        raise ConfigError(
            f"Draco compression_level must be an integer in [0, 10], got {compression_level!r}"
        )


def draco_encode(mesh: Mesh, quantization_bits: int = 14, compression_level: int = 10) -> bytes:
    """Draco bytes of ``mesh``.

    Parameters
    ----------
    mesh : Mesh
    quantization_bits : int
        Bits per coordinate, 1-30.
    compression_level : int
        0 (fastest, keeps order) to 10 (smallest).
    """
    _check(quantization_bits, compression_level)
    if mesh.n_faces == 0 or mesh.n_vertices == 0:
        raise EmptyMeshError("cannot Draco-encode a mesh without faces")
    return bytes(
        DracoPy.encode(
            mesh.vertices,
            mesh.faces,
            quantization_bits=int(quantization_bits),
            compression_level=int(compression_level),
        )
    )


def draco_decode(data: bytes) -> Mesh:
    """The mesh in Draco bytes (float32 positions widened to float64)."""
    try:
        out = DracoPy.decode(bytes(data))
    except Exception as e:  # DracoPy raises FileTypeException and others
        raise BitstreamError(f"not a decodable Draco mesh: {e}") from e
    faces = getattr(out, "faces", None)
    if faces is None or len(faces) == 0:
        raise BitstreamError("the Draco data holds a point cloud, not a triangle mesh")
    return Mesh(np.asarray(out.points, dtype=np.float64), np.asarray(faces, dtype=np.int64))


def _dracopy_version() -> str:
    try:
        return metadata.version("DracoPy")
    except metadata.PackageNotFoundError:
        return "(unknown version)"


class DracoCodec(Codec):
    """Draco on the full mesh; ``encode(mesh, quantization_bits=14, compression_level=10)``."""

    name = "draco"

    @property
    def description(self) -> str:
        return f"Draco via DracoPy {_dracopy_version()}, full connectivity"

    def encode(
        self, mesh: Mesh, *, quantization_bits: int = 14, compression_level: int = 10
    ) -> bytes:
        return draco_encode(mesh, quantization_bits, compression_level)

    def decode(self, data: bytes) -> Mesh:
        return draco_decode(data)
