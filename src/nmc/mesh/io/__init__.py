"""Reading and writing triangle meshes: OBJ, PLY, OFF, STL, glTF/GLB and Draco.

Every reader returns a :class:`~nmc.mesh.core.Mesh` whose vertex array is the file's vertex list,
in file order, with nothing merged or dropped (unreferenced vertices are kept), and whose faces are
triangles: polygons are fan-triangulated ``(v0, v1, v2), (v0, v2, v3), ...``. The compression
pipeline (paper, Sec. 3.2) takes its input mesh from here, and the decoded mesh goes back out
through :func:`save_mesh`. Per-vertex attributes (normals, UVs, colours) are not compressed: a
reader that meets them says so with one :class:`DroppedAttributesWarning` per file.

One module per format, each registering a :class:`~nmc.mesh.io._common.FileFormat` keyed by file
extension (:data:`FORMATS`):

========  ===========  ===============================================================
format    module       notes
========  ===========  ===============================================================
OBJ       :mod:`.obj`  own parser. Written with the shortest repr of each float64 (exact).
PLY       :mod:`.ply`  own parser: ascii and binary, ``face`` and ``tristrips`` lists.
                       Written as binary little-endian, float64 (exact) or float32.
OFF       :mod:`.off`  own parser, ascii only. Written exactly.
STL       :mod:`.stl`  trimesh. V = 3 F on load (no shared corners).
glTF/GLB  :mod:`.gltf` own reader (all primitives, strips, fans, Draco extension) and writer
                       (``.glb``, or ``.gltf`` with an embedded or a ``.bin`` buffer);
                       positions are float32.
Draco     :mod:`.drc`  DracoPy; quantizes and (unless ``preserve_order``) reorders.
========  ===========  ===============================================================

Why a format keeps its own parser instead of trimesh (a declared dependency) is written in its
module and checked by the ``test_trimesh_*`` tests of ``tests/test_io.py``: trimesh 5.2.4 is
exact only for STL.

The format is chosen by the file extension; the strong magic numbers ``ply``, ``glTF`` and
``DRACO`` override the extension. Problems are reported as :class:`~nmc.errors.NMCError` subclasses
with a message that says what is wrong and what to do; third-party parser exceptions are wrapped.
"""

from __future__ import annotations

import os
import re
import struct
from importlib import import_module
from pathlib import Path

import numpy as np

from nmc.errors import EmptyMeshError, MeshError, MeshFormatError, OutputExistsError
from nmc.mesh.core import Mesh
from nmc.mesh.io._common import (
    BY_EXTENSION,
    FORMATS,
    DroppedAttributesWarning,
    FileFormat,
    MeshFileNotFoundError,
    ReadContext,
    WriteOptions,
    atomic_write,
    validate_mesh,
    warn_dropped,
)

__all__ = [
    "FORMATS",
    "READ_FORMATS",
    "WRITE_FORMATS",
    "DroppedAttributesWarning",
    "FileFormat",
    "MeshFileNotFoundError",
    "detect_format",
    "load_mesh",
    "save_mesh",
    "validate_mesh",
]

#: Order in which formats are listed (docs, messages): the common ones first, then the rest.
_LISTING_ORDER = ("obj", "ply", "off", "stl", "gltf", "drc")
#: The built-in format modules (each registers its format on import) and their extensions.
#: A module is imported when a file of its extension is read or written, or when the whole
#: list is needed (:data:`READ_FORMATS`): writing a PLY loads no other format.
BUILTIN_FORMATS = {"obj": (".obj",), "ply": (".ply",), "off": (".off",), "stl": (".stl",),
                   "gltf": (".glb", ".gltf"), "drc": (".drc",)}
#: Other names accepted by ``format=``: "glb" is glTF written as binary.
_ALIASES = {"glb": "gltf"}


def _load_format(name: str) -> None:
    """Import the built-in module of format ``name`` (nothing for other names)."""
    if name in BUILTIN_FORMATS and name not in FORMATS:
        import_module(f"nmc.mesh.io.{name}")


def _load_extension(ext: str) -> None:
    for name, exts in BUILTIN_FORMATS.items():
        if ext in exts:
            _load_format(name)


def _listed() -> list[FileFormat]:
    """Every format, built-ins loaded, in :data:`_LISTING_ORDER` then by name."""
    for name in BUILTIN_FORMATS:
        _load_format(name)
    return [FORMATS[k] for k in _LISTING_ORDER] + [
        f for k, f in sorted(FORMATS.items()) if k not in _LISTING_ORDER]


def _read_formats() -> dict[str, tuple[str, ...]]:
    return {f.name: f.extensions for f in _listed() if f.read is not None}


def _write_formats() -> dict[str, tuple[str, ...]]:
    return {f.name: f.extensions for f in _listed() if f.write is not None}


def __getattr__(name: str):
    """``READ_FORMATS`` and ``WRITE_FORMATS``: formats :func:`load_mesh` reads and
    :func:`save_mesh` writes, by name, with the file extensions that select each."""
    if name == "READ_FORMATS":
        return _read_formats()
    if name == "WRITE_FORMATS":
        return _write_formats()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _supported(table: dict[str, tuple[str, ...]]) -> str:
    return ", ".join(ext for exts in table.values() for ext in exts)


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
    _load_extension(ext)
    fmt = BY_EXTENSION.get(ext)
    if fmt is not None and fmt.read is not None:
        return fmt.name
    if head is not None:
        s = head.lstrip()
        if re.match(rb"(ST)?C?N?OFF\b", s[:8]):
            return "off"
        if re.match(rb"(v|f|o|g|vn|vt|mtllib|#)[ \t]", s[:8]):
            return "obj"
    raise MeshFormatError(
        f"{path}: unknown mesh format {ext!r}; supported: {_supported(_read_formats())}"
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

    Warns
    -----
    DroppedAttributesWarning
        Once, naming the vertex normals, UVs, colours (or other per-vertex data) the file holds
        and the mesh does not.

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
    name = _ALIASES.get(format, format) if format else detect_format(p, data[:64])
    _load_format(name)
    fmt = FORMATS.get(name)
    if fmt is None or fmt.read is None:
        raise MeshFormatError(f"unknown format {name!r}; supported: "
                              f"{', '.join(_read_formats())}")
    ctx = ReadContext(source=src, path=p, apply_transforms=apply_transforms)
    try:
        with np.errstate(all="ignore"):  # bad values are reported by validate_mesh instead
            v, f = fmt.read(data, ctx)
    except MeshError:
        raise
    except (ValueError, IndexError, TypeError, KeyError, struct.error, MemoryError) as exc:
        up = fmt.name.upper()
        raise MeshFormatError(
            f"{src}: cannot parse as {up} ({type(exc).__name__}: {exc}); check that the "
            f"file is complete and really {up} (supported: {_supported(_read_formats())})"
        ) from None
    mesh = validate_mesh(v, f, src)
    warn_dropped(ctx, stacklevel=2)
    return mesh


def save_mesh(path: str | os.PathLike, mesh: Mesh | tuple[np.ndarray, np.ndarray], *,
              format: str | None = None, overwrite: bool = False, dtype: str = "float64",
              ascii: bool = False, quantization_bits: int = 14, compression_level: int = 7,
              preserve_order: bool = False, gltf_bin: bool = False) -> Path:
    """Write a triangle mesh.

    The file is written to a temporary name in the same folder and then renamed, so a failed
    write never leaves a partial file.

    Parameters
    ----------
    path : path-like
        Target; its extension picks the format (``.obj .ply .off .stl .glb .gltf .drc``).
    mesh : Mesh or (vertices (V, 3) float, faces (F, 3) int)
    format : str, optional
        Force a writer (a key of :data:`WRITE_FORMATS`, or ``"glb"`` for binary glTF).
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
    gltf_bin : bool
        ``.gltf`` only: write the buffer to ``<name>.bin`` beside it instead of embedding it as
        base64 in the JSON.

    Returns
    -------
    Path
        The written path.

    Notes
    -----
    OBJ, OFF and float64 PLY round-trip exactly. glTF/GLB and STL store float32 positions; STL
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
    ext = p.suffix.lower()
    if format is None:
        _load_extension(ext)
        fmt = BY_EXTENSION.get(ext)
        if fmt is None or fmt.write is None:
            raise MeshFormatError(
                f"{p}: cannot write {ext or 'files without an extension'!r}; "
                f"supported: {_supported(_write_formats())}"
            )
    else:
        _load_format(_ALIASES.get(format, format))
        fmt = FORMATS.get(_ALIASES.get(format, format))
        if fmt is None or fmt.write is None:
            raise MeshFormatError(
                f"unknown format {format!r}; writable: {', '.join(_write_formats())}, glb"
            )
    binary = format == "glb" or (format in (None, "gltf") and ext == ".glb")
    extra = [p.with_suffix(".bin")] if fmt.name == "gltf" and gltf_bin and not binary else []
    for q in [p, *extra]:
        if q.exists() and not overwrite:
            raise OutputExistsError(
                f"{q} exists; pass overwrite=True (CLI: --force) to replace it"
            )
    if p.is_dir():
        raise MeshError(f"{p}: is a directory")
    if not p.parent.exists():
        raise MeshError(f"{p.parent}: output folder does not exist; create it first")
    opts = WriteOptions(path=p, dtype=dtype, ascii=ascii, quantization_bits=quantization_bits,
                        compression_level=compression_level, preserve_order=preserve_order,
                        gltf_bin=gltf_bin, binary=binary)
    return atomic_write(p, lambda fh: fmt.write(fh, m.vertices, m.faces, opts))
