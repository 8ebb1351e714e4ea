"""What every mesh-file reader and writer shares: the format registry, validation, triangulation.

A format registers a :class:`FileFormat` (name, file extensions, reader and / or writer) with
:func:`register`; :func:`nmc.mesh.io.load_mesh` and :func:`nmc.mesh.io.save_mesh` pick it by the
file's extension (or by a magic number, see :func:`nmc.mesh.io.detect_format`).

Reader contract: ``read(data: bytes, ctx: ReadContext) -> (vertices (V, 3), faces (F, 3))`` with
the file's vertex list in file order, nothing merged or dropped, and polygons fan-triangulated.
A reader that skips per-vertex attributes (normals, UVs, colours) names them with
:meth:`ReadContext.drop`; ``load_mesh`` then emits one :class:`DroppedAttributesWarning`.

Writer contract: ``write(fh, vertices (V, 3) float64, faces (F, 3) int64, opts: WriteOptions)``
writes to the open binary file ``fh`` (a temporary file renamed into place afterwards).
"""

from __future__ import annotations

import logging
import os
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from nmc.errors import (
    EmptyMeshError,
    InvalidCoordinatesError,
    InvalidFaceIndexError,
    MeshError,
    MeshFormatError,
    MissingDependencyError,
)
from nmc.mesh.core import Mesh

logger = logging.getLogger("nmc.mesh.io")


class MeshFileNotFoundError(MeshError, FileNotFoundError):
    """The mesh file does not exist (also a :class:`FileNotFoundError`)."""


class DroppedAttributesWarning(UserWarning):
    """The input file has per-vertex attributes (normals, UVs, colours) that nmc does not keep."""


@dataclass
class ReadContext:
    """What a reader gets besides the file's bytes.

    Attributes
    ----------
    source : str
        The path as given, for messages.
    path : Path
        The file (glTF reads ``.bin`` buffers next to it).
    apply_transforms : bool
        glTF only, see :func:`nmc.mesh.io.load_mesh`.
    dropped : list of str
        Attributes the reader skipped, in the order first met (filled by :meth:`drop`).
    """

    source: str
    path: Path
    apply_transforms: bool = False
    dropped: list[str] = field(default_factory=list)

    def drop(self, *what: str) -> None:
        """Record skipped attributes, e.g. ``ctx.drop("vertex normals", "UVs")``."""
        for w in what:
            if w not in self.dropped:
                self.dropped.append(w)


@dataclass(frozen=True)
class WriteOptions:
    """Writer options of :func:`nmc.mesh.io.save_mesh` (each writer reads the ones it knows)."""

    path: Path
    dtype: str = "float64"
    ascii: bool = False
    quantization_bits: int = 14
    compression_level: int = 7
    preserve_order: bool = False
    gltf_bin: bool = False
    binary: bool = False


Reader = Callable[[bytes, ReadContext], tuple[np.ndarray, np.ndarray]]
Writer = Callable[[BinaryIO, np.ndarray, np.ndarray, WriteOptions], None]


@dataclass(frozen=True)
class FileFormat:
    """One mesh file format.

    Attributes
    ----------
    name : str
        Key used by ``load_mesh(format=...)`` and ``save_mesh(format=...)``.
    extensions : tuple of str
        Lower-case suffixes with the dot, e.g. ``(".glb", ".gltf")``.
    read, write : callable or None
        See the module docstring; None where the format is read-only or write-only.
    """

    name: str
    extensions: tuple[str, ...]
    read: Reader | None = None
    write: Writer | None = None


#: Registered formats by name, in registration order (the order of the docs and messages).
FORMATS: dict[str, FileFormat] = {}
#: Registered formats by file extension.
BY_EXTENSION: dict[str, FileFormat] = {}


def register(fmt: FileFormat) -> FileFormat:
    """Add a format to :data:`FORMATS` and :data:`BY_EXTENSION` (an extension maps to one)."""
    for ext in fmt.extensions:
        if ext in BY_EXTENSION and BY_EXTENSION[ext].name != fmt.name:
            raise ValueError(f"extension {ext} is already taken by {BY_EXTENSION[ext].name}")
    FORMATS[fmt.name] = fmt
    for ext in fmt.extensions:
        BY_EXTENSION[ext] = fmt
    return fmt


def require(module: str, pip_name: str, purpose: str):
    """Import a third-party module, or raise MissingDependencyError naming what needs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:  # pragma: no cover - both users are declared dependencies
        raise MissingDependencyError(
            f"{purpose} needs {pip_name}: pip install {pip_name}"
        ) from None


def atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write(fh)`` on a temporary file in ``path``'s folder, then rename it to ``path``.

    A failed write removes the temporary file and leaves ``path`` as it was.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def warn_dropped(ctx: ReadContext, stacklevel: int) -> None:
    """One :class:`DroppedAttributesWarning` naming ``ctx.dropped`` (nothing if it is empty)."""
    d = ctx.dropped
    if not d:
        return
    what = d[0] if len(d) == 1 else ", ".join(d[:-1]) + " and " + d[-1]
    verb = "is" if len(d) == 1 and not d[0].endswith("s") else "are"
    warnings.warn(
        f"{ctx.source}: {what} {verb} not compressed and will be dropped (nmc keeps vertex "
        "positions and triangles only)",
        DroppedAttributesWarning,
        stacklevel=stacklevel + 1,
    )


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
            f"{int(bad[0])}, counting from 0, = {v[bad[0]].tolist()}); repair or remove them "
            "before compressing"
        )
    nv = len(v)
    bad_f = (f < 0) | (f >= nv)
    if bad_f.any():
        rows = np.flatnonzero(bad_f.any(axis=1))
        r = int(rows[0])
        raise InvalidFaceIndexError(
            f"{source}: {len(rows)} faces refer to vertices outside 0..{nv - 1} (first: face {r}, "
            f"counting from 0, = {f[r].tolist()}); the file is corrupt or truncated"
        )
    return Mesh(v, f)


def fan_triangulate(counts: np.ndarray, flat: np.ndarray, source: str) -> np.ndarray:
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


def strip_triangles(strip: np.ndarray, restart: int | None = -1) -> np.ndarray:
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


def to_float(tokens: list[bytes], what: str, source: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.float64)
    except ValueError as exc:
        raise MeshFormatError(f"{source}: cannot parse {what} as numbers ({exc})") from None


def to_int(tokens: list[bytes], what: str, source: str) -> np.ndarray:
    try:
        return np.array(tokens, dtype=np.int64)
    except (ValueError, OverflowError) as exc:
        raise MeshFormatError(f"{source}: cannot parse {what} as integers ({exc})") from None

