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
from nmc.codecs.registry import by_kind
from nmc.mesh.core import Mesh

__all__ = ["decompress", "info"]


def decompress(data: bytes, level: int | None = None, *,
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
        ``ChecksumError`` or ``CorruptFileError`` for bad input; ``ConfigError`` for a bad level.
    """
    c = read_container(data)
    return by_kind(c.header.codec).decode(c, level, activation_bits=activation_bits)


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
