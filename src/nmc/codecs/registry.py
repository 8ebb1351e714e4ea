"""Every payload codec, keyed by its header id (:class:`nmc.bitstream.ids.CodecKind`) and name.

The decoder (:mod:`nmc.decode`) and rate control (:mod:`nmc.rate`) find codecs here only. A new
codec is one module under :mod:`nmc.codecs` and one line in :data:`BUILTIN`. Importing a codec
module is cheap (torch, the decimators and the metric are imported by the functions that use
them), so the registry is filled on first use without loading any heavy dependency.
"""

from __future__ import annotations

from nmc.bitstream.ids import CodecKind
from nmc.codecs.base import Codec
from nmc.errors import ConfigError, CorruptFileError

__all__ = ["BUILTIN", "all_codecs", "by_kind", "by_name", "names", "register", "unregister"]

#: Module of each built-in codec (each defines ``CODEC``), in ``CodecKind`` order.
BUILTIN = (
    "nmc.codecs.neural",
    "nmc.codecs.wavelet",
    "nmc.codecs.draco",
    "nmc.codecs.fullres",
)

_BY_KIND: dict[int, Codec] = {}
_BY_NAME: dict[str, Codec] = {}


def register(codec: Codec) -> Codec:
    """Add ``codec`` under its ``kind`` and ``name``; both must be new."""
    _load()
    return _add(codec)


def _add(codec: Codec) -> Codec:
    kind, name = int(codec.kind), codec.name
    if kind in _BY_KIND or name in _BY_NAME:
        raise ConfigError(f"a codec with id {kind} or name {name!r} is already registered")
    _BY_KIND[kind] = codec
    _BY_NAME[name] = codec
    return codec


def unregister(codec: Codec) -> None:
    """Remove a codec added with :func:`register`."""
    _BY_KIND.pop(int(codec.kind), None)
    _BY_NAME.pop(codec.name, None)


def _load() -> None:
    if _BY_KIND:
        return
    from importlib import import_module

    for module in BUILTIN:
        _add(import_module(module).CODEC)


def by_kind(kind: CodecKind | int) -> Codec:
    """The codec of a header's codec id (CorruptFileError when none is registered)."""
    _load()
    codec = _BY_KIND.get(int(kind))
    if codec is None:
        raise CorruptFileError(f"no decoder for codec id {int(kind)}; the file is corrupt or "
                               "was written by a newer nmc")
    return codec


def by_name(name: str) -> Codec:
    """The codec called ``name`` (ConfigError naming the choices when unknown)."""
    _load()
    codec = _BY_NAME.get(name)
    if codec is None:
        raise ConfigError(f"unknown codec {name!r}; choose one of {', '.join(names())}")
    return codec


def all_codecs() -> tuple[Codec, ...]:
    """Every registered codec, by increasing id."""
    _load()
    return tuple(_BY_KIND[k] for k in sorted(_BY_KIND))


def names() -> tuple[str, ...]:
    """Names of the registered codecs, by increasing id."""
    return tuple(c.name for c in all_codecs())
