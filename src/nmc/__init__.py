"""nmc: mesh compression with quantized neural displacement fields.

``compress``, ``CompressConfig`` (:mod:`nmc.rate`), ``decompress`` and ``info``
(:mod:`nmc.decode`) are loaded on first use, so ``import nmc`` stays cheap and decoding a wavelet
or Draco file never imports torch.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

from nmc.errors import NMCError  # noqa: E402

_LAZY = {
    "CompressConfig": "nmc.rate",
    "compress": "nmc.rate",
    "decompress": "nmc.decode",
    "info": "nmc.decode",
}

__all__ = ["CompressConfig", "NMCError", "__version__", "compress", "decompress", "info"]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'nmc' has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
