"""nmc's payload codecs (paper §3.5 and beyond): one module per payload, found by the registry.

* :mod:`nmc.codecs.base`: the :class:`Codec` interface, typed header fields, :class:`Encoded`.
* :mod:`nmc.codecs.surface`: what the base-mesh + subdivision codecs share.
* :mod:`nmc.codecs.neural`, :mod:`nmc.codecs.wavelet`, :mod:`nmc.codecs.draco`: the codecs.
* :mod:`nmc.codecs.registry`: every codec by header id and by name.
"""

from __future__ import annotations

from nmc.codecs.base import Codec, Encoded, ExtraKey, HeaderFields
from nmc.codecs.registry import all_codecs, by_kind, by_name, names, register

__all__ = ["Codec", "Encoded", "ExtraKey", "HeaderFields", "all_codecs", "by_kind", "by_name",
           "names", "register"]
