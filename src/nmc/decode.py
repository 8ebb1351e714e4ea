"""Reading ``.nmc`` files: ``decompress`` and ``info`` (paper §3.5, docs/format.md).

The container (:mod:`nmc.bitstream`) is read and checked first; the header's codec id then picks
the decoder from :mod:`nmc.codecs.registry`. The neural decoder repeats exactly what its encoder
did after the base mesh was coded (decode the base mesh, subdivide it in the same sorted-edge
order, evaluate the field and add the displacements, map back into the input's frame); because
the encoder trains on the decoded base mesh, both sides see identical inputs. Only the neural
decoder imports torch.

Wavelet files of format 1.2 are progressive by prefix (docs/format.md §3.5, §6.5, §8.1):
:func:`level_prefixes` gives the byte count that decodes each level, and
:func:`decompress_partial` (``decompress(..., partial=True)``) decodes a truncated file to the
finest level it holds completely.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from nmc.bitstream.container import read_container, read_container_prefix, read_header
from nmc.bitstream.ids import CodecKind, SectionId
from nmc.codecs.registry import by_kind
from nmc.errors import ConfigError, TruncatedFileError
from nmc.mesh.core import Mesh

__all__ = ["PartialDecode", "decompress", "decompress_partial", "info", "level_prefixes"]


@dataclass(frozen=True)
class PartialDecode:
    """What :func:`decompress_partial` made of a file or of a prefix of one."""

    mesh: Mesh
    level: int
    """The subdivision level of ``mesh``."""
    levels: int
    """The file's finest level ``s`` (0 for Draco)."""
    complete: bool
    """False when the data was a truncated file."""
    file_bytes: int
    """Bytes given."""
    coded_level: int
    """The finest level whose coefficients were present (``levels`` for a complete file);
    ``level`` exceeds it only with ``fill``."""


def decompress(data: bytes, level: int | None = None, *, max_faces: int | None = None,
               partial: bool = False,
               activation_bits: int | None = None) -> Mesh:
    """Reconstruct the mesh stored in ``data``.

    Parameters
    ----------
    data : bytes
        An ``.nmc`` file.
    level : int, optional
        Subdivision level to reconstruct, ``0 <= level <= s`` (default ``s``). A lower level gives
        the coarser mesh of the same hierarchy (progressive level of detail): its vertices are the
        first vertices of the full mesh, at the same displaced positions.
    max_faces : int, optional
        Instead of ``level``: the finest level of at most this many faces (a uniform level
        ``L`` has ``4**L`` times the base mesh's faces; a file's adaptive finest level, format
        1.5, is decoded and kept when it fits); ConfigError when even level 0 has more.
    partial : bool
        Accept a truncated file (a prefix of a progressive wavelet file, docs/format.md §3.5):
        it decodes to the finest level whose coefficients are wholly present (at most
        ``level``), see :func:`decompress_partial`. A complete file decodes as without it.
        Without ``partial`` a truncated file is a ``TruncatedFileError``.
    activation_bits : int, optional
        Neural field only: quantize hidden activations dynamically to this many bits at decode
        (the paper's §3.5 option); None keeps float32 activations.

    Returns
    -------
    Mesh
        In the input mesh's units (float64 vertices, int64 faces).

    Raises
    ------
    NMCError
        ``NotAnNMCFileError``, ``UnsupportedVersionError``, ``TruncatedFileError``,
        ``ChecksumError`` or ``CorruptFileError`` for bad input; ``ConfigError`` for a bad level
        or a ``max_faces`` below level 0.
    """
    if partial:
        if max_faces is not None:
            raise ConfigError("give partial or max_faces, not both")
        return decompress_partial(data, level, activation_bits=activation_bits).mesh
    try:
        c = read_container(data)
    except TruncatedFileError as e:
        raise TruncatedFileError(f"{e} (a truncated wavelet file of format 1.2 decodes to its "
                                 "complete levels with partial=True, nmc decompress --partial)"
                                 ) from None
    codec = by_kind(c.header.codec)
    if max_faces is None:
        return codec.decode(c, level, activation_bits=activation_bits)
    if level is not None:
        raise ConfigError("give level or max_faces, not both")
    if max_faces < 1:
        raise ConfigError(f"max_faces must be at least 1, got {max_faces}")
    level = _finest_level_within(c, max_faces)
    mesh = codec.decode(c, level, activation_bits=activation_bits)
    while mesh.n_faces > max_faces and level > 0:  # closed seams may add a few faces
        level -= 1
        mesh = codec.decode(c, level, activation_bits=activation_bits)
    if mesh.n_faces > max_faces:
        raise ConfigError(f"the coarsest level of this file has {mesh.n_faces} faces, more "
                          f"than max_faces {max_faces}")
    return mesh


def _finest_level_within(c, max_faces: int) -> int:
    """The finest level whose ``4**L * F0`` faces (F0: the base mesh's) are within the cap;
    level ``s`` of a file with an adaptive finest level (its ``refine`` field, ``w.rt``) when
    level ``s - 1`` is (the caller decodes it and falls back a level if it has more)."""
    if c.header.codec == CodecKind.DRACO:
        return 0
    from nmc.codecs.surface import decode_base

    f0 = len(decode_base(c, c.header)[1])
    s = c.header.subdivisions
    level = 0
    while level < s and f0 * 4 ** (level + 1) <= max_faces:
        level += 1
    if (level == s - 1 and c.header.codec == CodecKind.WAVELET
            and by_kind(CodecKind.WAVELET).header_fields(c.header).refine is not None):
        level = s
    if f0 > max_faces:
        raise ConfigError(f"level 0 of this file has {f0} faces, more than max_faces "
                          f"{max_faces}; give a larger max_faces")
    return level


def decompress_partial(data: bytes, level: int | None = None, *, fill: bool = False,
                       activation_bits: int | None = None) -> PartialDecode:
    """Decode a file or a prefix of one to the finest level it holds (progressive decoding).

    Preamble, header and every complete section are CRC-checked as usual; of the section the
    data ends inside (DISPLACEMENTS of a format-1.2 wavelet file) each level segment that is
    wholly present is checked against its own CRC32 and decoded, and the finer levels'
    coefficients are taken as 0 (docs/format.md §6.5). The level decoded is ``min(level, top)``
    with ``top`` the finest complete level (``level`` None: ``top``). With ``fill`` it is
    ``level`` itself (None: ``s``) whatever ``top`` is: the vertices of the missing levels then
    come from the inverse lifting with zero details (a smooth refinement of level ``top``).

    Raises
    ------
    TruncatedFileError
        The data is truncated and is not a format-1.2 wavelet file (neural and Draco files
        have no partial levels), or it ends before the level-0 coefficients do.
    ConfigError
        ``level`` outside ``0..s``.
    NMCError
        As :func:`decompress` for anything corrupt.
    """
    c = read_container_prefix(data)
    codec = by_kind(c.header.codec)
    s = 0 if c.header.codec == CodecKind.DRACO else c.header.subdivisions
    if level is not None and not 0 <= level <= s:
        raise ConfigError(f"level must be in 0..{s} for this file, got {level}")
    want = s if level is None else level
    if c.complete:
        mesh = codec.decode(c, want, activation_bits=activation_bits)
        return PartialDecode(mesh, want, s, True, len(data), s)
    if c.header.codec != CodecKind.WAVELET:
        raise TruncatedFileError(
            f"the file is truncated ({len(data)} bytes) and {codec.name} files have no partial "
            "levels (only wavelet files decode from a prefix); get the whole file")
    top = codec.prefix_level(c)
    got = want if fill else min(want, top)
    mesh = codec.decode(c, got, activation_bits=activation_bits)
    return PartialDecode(mesh, got, s, False, len(data), top)


def level_prefixes(data: bytes) -> list[int]:
    """Bytes of the shortest prefix of a progressive file that decodes to each level 0..s.

    ``data`` is a format-1.2 wavelet file, or a prefix of one that reaches past the level table
    at the start of DISPLACEMENTS (a streaming viewer can read it from the first bytes and ask
    for the rest level by level). The last entry is the file size.

    Raises ConfigError for a file that is not progressive (another codec, format 1.0/1.1, or
    DISPLACEMENTS stored before BASE_MESH).
    """
    c = read_container_prefix(data)
    if c.header.codec != CodecKind.WAVELET or c.version <= (1, 1):
        raise ConfigError("only wavelet files of format 1.2 have levels that decode from a prefix")
    ids = [sec.id for sec in c.info.sections]
    if SectionId.DISPLACEMENTS in ids:
        i = ids.index(SectionId.DISPLACEMENTS)
        offset = c.info.sections[i].offset
        ok = SectionId.BASE_MESH in ids[:i]
    else:
        cut = c.truncated
        if cut is None or cut.id != SectionId.DISPLACEMENTS:
            raise ConfigError("the data ends before the wavelet coefficients begin; give more of "
                              "the file")
        offset = len(data) - len(cut.payload)
        ok = SectionId.BASE_MESH in ids
    if not ok:
        raise ConfigError("this file stores DISPLACEMENTS before BASE_MESH: no prefix decodes")
    return by_kind(CodecKind.WAVELET).level_extents(c, offset)


def info(data: bytes) -> dict[str, Any]:
    """Header fields and bytes per section, read without decoding any payload.

    Returns a JSON-serializable dict: ``format_version``, ``file_bytes``, ``codec``, the header
    fields, ``parts`` (``header`` and each section, framing included: they add up to
    ``file_bytes``), ``sections`` (payload bytes), the split ``base_mesh_bytes`` /
    ``displacement_bytes`` (neural weights and their parameters, or wavelet coefficients) and the
    codec's own entries (``network`` or ``wavelet``).
    """
    ci = read_header(data)
    h = ci.header
    codec = by_kind(h.codec)
    sections = {s.name: s.size for s in ci.sections}
    return {
        "format_version": ".".join(map(str, ci.version)),
        "file_bytes": len(data),
        "codec": codec.name,
        "subdivisions": h.subdivisions,
        "base_mesh_coding": h.base_mesh_coding.name.lower(),
        "base_mesh_bits": h.base_mesh_bits,
        "center": list(h.center),
        "scale": h.scale,
        "parts": {row.name: row.total for row in ci.section_sizes()},
        "sections": sections,
        "base_mesh_bytes": sections.get("BASE_MESH", 0),
        "displacement_bytes": sum(v for k, v in sections.items()
                                  if k in ("WEIGHTS", "QUANT_PARAMS", "DISPLACEMENTS")),
        **codec.info(h),
    }
