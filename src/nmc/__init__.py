"""nmc: mesh compression with quantized neural displacement fields."""

from __future__ import annotations

__version__ = "0.1.0"

from nmc.errors import NMCError  # noqa: E402

__all__ = ["NMCError", "__version__"]
