"""Reading ``.nmc`` files: ``decompress`` and ``info`` (paper §3.5, docs/format.md).

The container (:mod:`nmc.bitstream`) is read and checked first; the header's codec id then picks
the decoder from :mod:`nmc.codecs.registry`. The neural decoder repeats exactly what its encoder
did after the base mesh was coded (decode the base mesh, subdivide it in the same sorted-edge
order, evaluate the field and add the displacements, map back into the input's frame); because
the encoder trains on the decoded base mesh, both sides see identical inputs. Only the neural
decoder imports torch.
"""

from __future__ import annotations

from typing import Any

from nmc.bitstream.container import read_container, read_header
from nmc.bitstream.ids import CodecKind
from nmc.codecs.registry import by_kind
from nmc.errors import ConfigError
from nmc.mesh.core import Mesh

__all__ = ["decompress", "info"]


def decompress(data: bytes, level: int | None = None, *, max_faces: int | None = None,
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
        Instead of ``level``: the finest level of at most this many faces (level ``L`` has
        ``4**L`` times the base mesh's faces); ConfigError when even level 0 has more.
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
    c = read_container(data)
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
    """The finest level whose ``4**L * F0`` faces (F0: the base mesh's) are within the cap."""
    if c.header.codec == CodecKind.DRACO:
        return 0
    from nmc.codecs.surface import decode_base

    f0 = len(decode_base(c, c.header)[1])
    level = 0
    while level < c.header.subdivisions and f0 * 4 ** (level + 1) <= max_faces:
        level += 1
    if f0 > max_faces:
        raise ConfigError(f"level 0 of this file has {f0} faces, more than max_faces "
                          f"{max_faces}; give a larger max_faces")
    return level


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
