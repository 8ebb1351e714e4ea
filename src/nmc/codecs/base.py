"""The interface of an nmc payload codec, its typed header fields and the encoded result.

A codec (paper §3.5 for the neural one) turns what :class:`~nmc.remesh.Remesher` prepared into
the sections of one ``.nmc`` file and back. The container (:mod:`nmc.bitstream`) only frames a
header and sections; everything a codec stores beyond the fixed header fields goes in the header's
key/value area through one :class:`HeaderFields` dataclass per codec, whose keys are declared once
(:class:`ExtraKey`) and read back with type and range checks.

Adding a codec: one module with a :class:`Codec` subclass (its id from
:class:`nmc.bitstream.ids.CodecKind`, its name, its fields, ``encode`` and ``decode``) and one
line in :mod:`nmc.codecs.registry`.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, ClassVar

import numpy as np

from nmc.bitstream.container import Container, Header, read_container, write_container
from nmc.bitstream.ids import CodecKind, SectionId
from nmc.errors import CorruptFileError, GeometryError, NMCError
from nmc.mesh.core import Mesh

__all__ = ["Codec", "Encoded", "ExtraKey", "HeaderFields", "NoFields"]

_REQUIRED = object()


@dataclass(frozen=True)
class ExtraKey:
    """One entry of the header's key/value area, bound to an attribute of a fields dataclass.

    Attributes
    ----------
    attr : str
        Attribute of the :class:`HeaderFields` dataclass.
    key : str
        Key in :attr:`nmc.bitstream.Header.extra` (frozen: part of the format).
    kind : type
        ``float``, ``int`` or an :class:`~enum.IntEnum` of :mod:`nmc.bitstream.ids` (stored as
        int).
    default : object
        Value when the key is absent (files of an older minor version); absent means required.
    omit_default : bool
        Do not write the key when the value equals ``default``.
    what : str
        Name used in error messages.
    """

    attr: str
    key: str
    kind: type
    default: Any = _REQUIRED
    omit_default: bool = False
    what: str = ""

    def write(self, value: Any) -> tuple[str, int | float] | None:
        if self.omit_default and value == self.default:
            return None
        return self.key, (float(value) if self.kind is float else int(value))

    def read(self, extra: dict[str, Any]) -> Any:
        v = extra.get(self.key)
        if v is None:
            if self.default is _REQUIRED:
                name = "float" if self.kind is float else "int"
                raise CorruptFileError(f"header lacks the {name} entry {self.key!r}")
            return self.default
        want = float if self.kind is float else int
        if not isinstance(v, want) or isinstance(v, bool):
            raise CorruptFileError(f"header entry {self.key!r} is not a {want.__name__}")
        if want is float and not math.isfinite(v):
            raise CorruptFileError(f"header entry {self.key!r} is not finite")
        if issubclass(self.kind, IntEnum):
            try:
                return self.kind(v)
            except ValueError:
                raise CorruptFileError(f"unknown {self.what or self.key} id {v}") from None
        return v


class HeaderFields:
    """Base of a codec's typed header fields: a dataclass listing its keys once in ``KEYS``."""

    KEYS: ClassVar[tuple[ExtraKey, ...]] = ()

    def to_extra(self) -> dict[str, int | float]:
        """The key/value entries of these fields (as written to the header)."""
        out = {}
        for k in self.KEYS:
            kv = k.write(getattr(self, k.attr))
            if kv is not None:
                out[kv[0]] = kv[1]
        return out

    @classmethod
    def from_extra(cls, extra: dict[str, Any]):
        """Read the fields back; raise :class:`~nmc.errors.CorruptFileError` if any is bad."""
        return cls(**{k.attr: k.read(extra) for k in cls.KEYS})


@dataclass(frozen=True)
class NoFields(HeaderFields):
    """Header fields of a codec that stores none."""


@dataclass
class Encoded:
    """A compressed mesh and what the decoder makes of it.

    Attributes
    ----------
    data : bytes
        The ``.nmc`` file.
    codec : str
        The codec's name (``"neural"``, ``"wavelet"``, ``"draco"``).
    params : dict
        The configuration that produced ``data`` (JSON-serializable).
    mesh : Mesh
        What a decoder reconstructs from ``data``, in the input's units (empty when the encoder
        was asked not to decode).
    seconds : float
        Encoder wall-clock time for this configuration.
    sections : dict[str, int]
        Payload bytes per section.
    candidates : list of dict
        Configurations tried by rate control / ``--codec auto`` (size, search error, choice).
    fitted : object, optional
        Codec state worth keeping for re-coding at another rate (the neural codec's trained
        field, :class:`nmc.field.FitResult`); None otherwise.
    """

    data: bytes
    codec: str
    params: dict[str, Any]
    mesh: Mesh
    seconds: float = 0.0
    sections: dict[str, int] = field(default_factory=dict)
    candidates: list[dict[str, Any]] = field(default_factory=list)
    fitted: Any = field(default=None, repr=False)

    @property
    def n_bytes(self) -> int:
        return len(self.data)


class Codec(ABC):
    """One payload codec: its id, name, header fields, encoder and decoder.

    Subclasses set ``kind``, ``name`` and ``fields`` and implement :meth:`encode` and
    :meth:`decode`; :meth:`info` may add codec-specific entries to ``nmc info``.
    """

    kind: ClassVar[CodecKind]
    """The header's codec byte (:class:`nmc.bitstream.ids.CodecKind`)."""
    name: ClassVar[str]
    """The name ``nmc compress --codec`` and ``nmc info`` use."""
    fields: ClassVar[type[HeaderFields]] = NoFields
    """The dataclass of this codec's key/value header entries."""

    @abstractmethod
    def encode(self, remesher: Any, params: Any, **options: Any) -> Encoded:
        """Code the input held by ``remesher`` (a :class:`nmc.remesh.Remesher`) under ``params``.

        The encoder entry rate control calls; ``params`` is the codec's own configuration.
        """

    @abstractmethod
    def decode(self, container: Container, level: int | None, *,
               activation_bits: int | None = None) -> Mesh:
        """The mesh in ``container`` (at subdivision ``level``; None: the finest).

        Raises :class:`~nmc.errors.CorruptFileError` for bad payloads and
        :class:`~nmc.errors.ConfigError` for a level the file does not have.
        """

    def header_fields(self, header: Header) -> HeaderFields:
        """This codec's typed fields, read from ``header``."""
        return self.fields.from_extra(header.extra)

    def info(self, header: Header) -> dict[str, Any]:
        """Codec-specific entries of ``nmc info`` (JSON-serializable), from the header alone."""
        return {}

    def decode_bytes(self, data: bytes, level: int | None = None, **kw: Any) -> Mesh:
        """Decode a whole file written by this codec."""
        return self.decode(read_container(data), level, **kw)

    def finish(self, header: Header, sections: list[tuple[SectionId, bytes]],
               params: dict[str, Any], t0: float, decode: bool = True) -> Encoded:
        """Write the file, decode it once (``decode``) and wrap both in an :class:`Encoded`.

        A file whose decode fails with anything but an :class:`~nmc.errors.NMCError` raises
        :class:`~nmc.errors.GeometryError`: this configuration is unusable (rate control moves on).
        """
        data = write_container(header, sections)
        mesh = Mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
        if decode:
            try:
                mesh = self.decode_bytes(data)
            except NMCError:
                raise
            except Exception as e:  # noqa: BLE001 - never hand out a file that does not decode
                raise GeometryError(
                    f"the {self.name} file of this configuration does not decode "
                    f"({type(e).__name__}: {e}); try another configuration") from e
        return Encoded(data=data, codec=self.name, params=params, mesh=mesh,
                       seconds=time.perf_counter() - t0,
                       sections={SectionId(sid).name: len(p) for sid, p in sections})

