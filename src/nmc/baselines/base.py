"""The interface every baseline codec implements, and a timed run that measures it.

A :class:`Codec` turns a :class:`~nmc.mesh.Mesh` into the exact bytes that would be sent and back;
:meth:`Codec.run` times both directions and measures the decoded mesh with :mod:`nmc.metrics`, so
every baseline is compared with the same metric code as nmc itself.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

from nmc.mesh.core import Mesh
from nmc.metrics import Metrics, evaluate
from nmc.units import format_size, parse_size

__all__ = ["Codec", "CodecRun", "parse_size", "format_size"]


@dataclass(frozen=True)
class CodecRun:
    """One encode/decode/evaluate run of a codec.

    Attributes
    ----------
    name : str
        The codec's name.
    params : dict
        The keyword parameters given to ``encode``.
    n_bytes : int
        Length of the encoded bytes.
    encode_s, decode_s : float
        Wall-clock seconds of ``encode`` and ``decode``.
    metrics : Metrics
        Decoded mesh against the input.
    mesh : Mesh
        The decoded mesh.
    data : bytes
        The encoded bytes.
    """

    name: str
    params: dict[str, Any]
    n_bytes: int
    encode_s: float
    decode_s: float
    metrics: Metrics
    mesh: Mesh = field(repr=False)
    data: bytes = field(repr=False)

    def to_json_dict(self) -> dict[str, Any]:
        """``name``, ``params``, ``bytes``, ``enc_s``, ``dec_s`` and the metric numbers."""
        return {
            "name": self.name,
            "params": dict(self.params),
            "bytes": self.n_bytes,
            "enc_s": self.encode_s,
            "dec_s": self.decode_s,
            **self.metrics.to_json_dict(),
        }


class Codec(ABC):
    """A mesh codec: ``encode(mesh, **params) -> bytes`` and ``decode(bytes) -> Mesh``."""

    name: str = "codec"
    """Short identifier, used in result files and the CLI."""

    @property
    def description(self) -> str:
        """One line naming the library, its version and the fixed settings."""
        return self.name

    @abstractmethod
    def encode(self, mesh: Mesh, **params: Any) -> bytes:
        """The bytes that would be sent for ``mesh``."""

    @abstractmethod
    def decode(self, data: bytes) -> Mesh:
        """The mesh a receiver reconstructs from ``data``."""

    def run(
        self, mesh: Mesh, *, samples: int = 1_000_000, seed: int = 0, **params: Any
    ) -> CodecRun:
        """Encode, decode and evaluate ``mesh``; ``params`` go to :meth:`encode`."""
        t0 = time.perf_counter()
        data = self.encode(mesh, **params)
        t1 = time.perf_counter()
        out = self.decode(data)
        t2 = time.perf_counter()
        metrics = evaluate(mesh, out, samples=samples, seed=seed)
        return CodecRun(
            name=self.name,
            params=dict(params),
            n_bytes=len(data),
            encode_s=t1 - t0,
            decode_s=t2 - t1,
            metrics=metrics,
            mesh=out,
            data=data,
        )
