"""The interface every baseline codec implements, and a timed run that measures it.

A :class:`Codec` turns a :class:`~nmc.mesh.Mesh` into the exact bytes that would be sent and back;
:meth:`Codec.run` times both directions and measures the decoded mesh with :mod:`nmc.metrics`, so
every baseline is compared with the same metric code as nmc itself.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from typing import Any

from nmc.mesh.core import Mesh
from nmc.metrics import Metrics, evaluate
from nmc.units import format_size, parse_size

__all__ = ["Codec", "CodecRun", "MeasuredMesh", "parse_size", "format_size"]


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


@dataclass(frozen=True)
class MeasuredMesh:
    """Bytes that would be sent and their decoded mesh, measured against the input.

    The fields every baseline result shares (:class:`~nmc.baselines.QSDRCResult`,
    :class:`~nmc.baselines.BaselineResult`).

    Attributes
    ----------
    bytes : int
        ``len(data)``.
    faces, vertices : int
        Of the coded mesh.
    bits : int
        Draco quantization bits.
    budget_bytes : int or None
        The budget that was asked for, if any.
    d_pm_x1e4, d_norm_deg, hausdorff_x1e4 : float
        Metric of the decoded mesh against the input (``metrics``, as
        :meth:`nmc.metrics.Metrics.to_json_dict` gives them).
    seconds : float
        Wall-clock time of the run.
    metrics : Metrics
    data : bytes
        The encoded bytes (plain Draco).
    mesh : Mesh
        The decoded mesh.
    """

    bytes: int
    faces: int
    vertices: int
    bits: int
    budget_bytes: int | None
    d_pm_x1e4: float
    d_norm_deg: float
    hausdorff_x1e4: float
    seconds: float
    metrics: Metrics = field(repr=False)
    data: bytes = field(repr=False)
    mesh: Mesh = field(repr=False)

    @staticmethod
    def measured(data: bytes, mesh: Mesh, metrics: Metrics, **kw: Any) -> dict[str, Any]:
        """Keywords of the shared fields from the bytes, the decoded mesh and its metric
        (``kw``: ``faces``, ``vertices``, ``bits``, ``budget_bytes``, ``seconds``, ...)."""
        return {"bytes": len(data), "faces": mesh.n_faces, "vertices": mesh.n_vertices,
                **metrics.to_json_dict(), "metrics": metrics, "data": data, "mesh": mesh, **kw}

    def shared(self) -> dict[str, Any]:
        """The shared fields of this result, as keywords (to build another result kind)."""
        return {f.name: getattr(self, f.name) for f in fields(MeasuredMesh)}

    def to_json_dict(self) -> dict[str, Any]:
        """The scalar shared fields: ``bytes``, ``faces``, ``vertices``, ``bits``,
        ``budget_bytes``, the three metric numbers and ``seconds``."""
        return {f.name: getattr(self, f.name) for f in fields(MeasuredMesh) if f.repr}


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
