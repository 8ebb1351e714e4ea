"""The ``.nmc`` file format: container, header and frozen identifiers (docs/format.md)."""

from __future__ import annotations

from nmc.bitstream import container, ids
from nmc.bitstream.container import *  # noqa: F403  (the container's __all__)
from nmc.bitstream.ids import *  # noqa: F403  (every frozen identifier)

__all__ = [*container.__all__, *ids.__all__]
