"""The ``.nmc`` file format: container, header and frozen identifiers (docs/format.md)."""

from __future__ import annotations

from nmc.bitstream.container import (
    FORMAT_VERSION,
    MAGIC,
    Container,
    ContainerInfo,
    Header,
    Section,
    SectionInfo,
    SectionSize,
    metadata_from_bytes,
    metadata_to_bytes,
    pack_raw_mesh,
    read_container,
    read_header,
    unpack_raw_mesh,
    write_container,
)
from nmc.bitstream.ids import (
    ActivationId,
    BaseMeshCoding,
    CodecKind,
    CoderId,
    SectionId,
    ValueType,
)

__all__ = [
    "FORMAT_VERSION",
    "MAGIC",
    "ActivationId",
    "BaseMeshCoding",
    "CodecKind",
    "CoderId",
    "Container",
    "ContainerInfo",
    "Header",
    "Section",
    "SectionId",
    "SectionInfo",
    "SectionSize",
    "ValueType",
    "metadata_from_bytes",
    "metadata_to_bytes",
    "pack_raw_mesh",
    "read_container",
    "read_header",
    "unpack_raw_mesh",
    "write_container",
]
