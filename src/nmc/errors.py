"""Exception hierarchy of nmc.

Every error that nmc raises on purpose derives from :class:`NMCError`, so a caller (and the CLI)
can catch one type and show its message. Messages say what is wrong and what to do about it.
"""

from __future__ import annotations


class NMCError(Exception):
    """Base class of every error nmc raises on purpose."""


# --- mesh input -------------------------------------------------------------------------------


class MeshError(NMCError):
    """A mesh could not be used as given."""


class MeshFormatError(MeshError):
    """The file's format is unknown, or the file cannot be parsed as that format."""


class EmptyMeshError(MeshError):
    """The mesh has no vertices or no faces."""


class InvalidCoordinatesError(MeshError):
    """Vertex coordinates contain NaN or infinity."""


class InvalidFaceIndexError(MeshError):
    """A face refers to a vertex that does not exist."""


class NonManifoldError(MeshError):
    """The mesh has non-manifold edges or vertices where a manifold mesh is required."""


# --- options ----------------------------------------------------------------------------------


class ConfigError(NMCError):
    """An option or configuration value is out of range or inconsistent."""


class OutputExistsError(NMCError):
    """Refusing to overwrite an existing file (or the input) without --force."""


class OutputError(NMCError):
    """An output cannot be written where it was asked for (a folder, no permission, ...)."""


class MissingDependencyError(NMCError):
    """An optional dependency that this feature needs is not installed."""


class BudgetError(NMCError):
    """No configuration fits the requested byte budget."""


# --- bitstream --------------------------------------------------------------------------------


class BitstreamError(NMCError):
    """A compressed file cannot be decoded."""


class NotAnNMCFileError(BitstreamError):
    """The file does not start with the nmc magic bytes."""


class UnsupportedVersionError(BitstreamError):
    """The file's format version is newer than this decoder understands."""


class TruncatedFileError(BitstreamError):
    """The file ends before all the data its header announces."""


class ChecksumError(BitstreamError):
    """A section's CRC32 does not match its contents: the file is corrupt."""


class CorruptFileError(BitstreamError):
    """The file parses, but a field holds an impossible value."""


# --- geometry algorithms ----------------------------------------------------------------------


class GeometryError(NMCError):
    """A geometric algorithm could not proceed (e.g. a mapping left its tolerance)."""
