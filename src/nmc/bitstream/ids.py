"""Frozen numeric identifiers of the ``.nmc`` format (docs/format.md).

Every enum here is written into files. **The values must never change and must never be reused:**
a file written today has to mean the same thing to every later decoder. Add new members with new
values at the end; mark a retired member as such in its comment instead of deleting it.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = [
    "ActivationId",
    "BaseMeshCoding",
    "CodecKind",
    "CoderId",
    "FullresFrameId",
    "FullresPredictorId",
    "SectionId",
    "ValueType",
    "WaveletFrameId",
    "WaveletSchemeId",
]


class SectionId(IntEnum):
    """Section identifiers (u16 in the section framing). Values are frozen."""

    BASE_MESH = 1
    """The coarse base mesh: a Draco bitstream or the raw layout (see BaseMeshCoding)."""
    WEIGHTS = 2
    """Entropy-coded integer weight symbols of all tensors, concatenated (entropy stream)."""
    QUANT_PARAMS = 3
    """Per-tensor quantization parameters: bits, shape, zero point, scale."""
    METADATA = 4
    """Optional UTF-8 JSON (encoder version, seed, config). Never needed for decoding."""
    DISPLACEMENTS = 5
    """Explicitly coded displacements: the wavelet coefficient stream (CodecKind.WAVELET)."""
    GEOMETRY = 6
    """Vertex positions coded over the decoded connectivity (CodecKind.FULLRES, format 1.3)."""


class CodecKind(IntEnum):
    """What the file holds, i.e. which decoder reconstructs it (header byte). Values are frozen."""

    NEURAL_FIELD = 1
    """Base mesh + subdivision + neural displacement field (the paper's codec)."""
    WAVELET = 2
    """Base mesh + subdivision + explicitly coded displacements."""
    DRACO = 3
    """A plain Draco mesh in the BASE_MESH section and nothing else."""
    FULLRES = 4
    """The input's own connectivity (Draco, BASE_MESH) and its positions coded by a local-frame
    predictive coder (GEOMETRY). Format 1.3."""


class ActivationId(IntEnum):
    """Activation function of the displacement MLP (header byte). Values are frozen."""

    NONE = 0
    """No network (codecs other than NEURAL_FIELD)."""
    RELU = 1
    SILU = 2
    GELU = 3
    SINE = 4
    TANH = 5
    LEAKY_RELU = 6


class BaseMeshCoding(IntEnum):
    """How the BASE_MESH section is coded (header byte). Values are frozen."""

    NONE = 0
    """No base mesh section."""
    DRACO = 1
    """A Draco bitstream (positions quantized to ``base_mesh_bits`` bits)."""
    RAW_F32 = 2
    """The raw layout of docs/format.md with float32 positions."""
    RAW_F64 = 3
    """The raw layout of docs/format.md with float64 positions."""
    PREDICTIVE = 4
    """Draco faces and nmc's predictive local-frame positions (docs/format.md §3.7; since 1.4)."""
    VALENCE = 5
    """The faces as nmc's valence stream (docs/format.md §12.5): the PREDICTIVE layout with that
    stream for Draco's, or, in a FULLRES file, the stream alone (since 1.6)."""


class CoderId(IntEnum):
    """Entropy coder of an entropy stream (its first byte). Values are frozen."""

    HUFFMAN = 1
    """Canonical Huffman, code lengths at most 15 bits, MSB-first bit packing."""
    RANGE = 2
    """constriction 0.5 queue range coder, categorical model from transmitted counts. Written by
    formats 1.0 and 1.1 only (its model approximation is the library's); still decoded."""
    RANGE32 = 3
    """32-bit rANS with an integer frequency table from transmitted counts (format 1.2,
    docs/format.md §4.3–§4.5)."""


class ValueType(IntEnum):
    """Type tag of a value in the header's key/value area. Values are frozen."""

    INT = 0
    """Signed 64-bit integer, zigzag varint."""
    FLOAT = 1
    """IEEE-754 binary64, little-endian."""
    STR = 2
    """UTF-8 text: varint byte length, then the bytes."""
    BYTES = 3
    """Opaque bytes: varint length, then the bytes."""


class WaveletFrameId(IntEnum):
    """Frame of the wavelet coefficients (``w.frame`` entry of a WAVELET header). Values are frozen.
    """

    NORMAL = 0
    """One component per vertex, along the subdivided surface's vertex normal."""
    LOCAL = 1
    """Three components: the vertex normal, a tangent from the least-aligned axis, the
    bitangent (docs/format.md §6.1)."""
    XYZ = 2
    """Three components along the unit frame's axes."""


class WaveletSchemeId(IntEnum):
    """Subdivision rule of a WAVELET file (``w.sub`` entry). Values are frozen.

    Format 1.0 files have no ``w.sub`` entry: they are MIDPOINT.
    """

    MIDPOINT = 0
    LOOP = 1


class FullresPredictorId(IntEnum):
    """Gate prediction of a FULLRES file (``r.pred`` entry). Values are frozen."""

    PARALLELOGRAM = 0
    """``a + b - o``: the parent triangle mirrored across the gate edge."""
    MIDPOINT = 1
    """``(a + b) / 2``: the middle of the gate edge."""
    MULTI = 2
    """The mean of the parallelograms of every decoded face of the vertex (since 1.4)."""


class FullresFrameId(IntEnum):
    """Residual frame of a FULLRES file's gate vertices (``r.frame`` entry). Values are frozen."""

    GATE = 0
    """The parent triangle's normal, the gate edge's direction and their cross product."""
    XYZ = 1
    """The unit frame's axes, one step for all three."""
    FAN = 2
    """The normal summed over the decoded faces around the gate edge's ends, the gate edge
    projected off it, and their cross product."""
