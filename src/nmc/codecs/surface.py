"""What the neural and wavelet codecs share: base mesh + subdivision + displacements (§3.2, §3.5).

Encoder side: the fixed header fields of a remesh (subdivisions, unit frame, base-mesh coding).
Decoder side (:class:`SurfaceCodec`), after the payload-specific displacements::

    BASE_MESH --decode (nmc.basemesh)--> base mesh --subdivide s times, same rule--> points p
             --codec's displacements d(p)--> p + d --close seams if split--> input frame

The decoder checks every size a header asks for against the file's length before building
anything (a corrupt header must not allocate a memory bomb).
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmc import kernels
from nmc.basemesh import decode_base_mesh
from nmc.bitstream.container import Container, Header
from nmc.bitstream.ids import BaseMeshCoding, CodecKind, SectionId
from nmc.codecs.base import Codec, ExtraKey, HeaderFields
from nmc.errors import ConfigError, CorruptFileError, NMCError
from nmc.mesh.core import Frame, Mesh
from nmc.subdivide import Subdivision, level_faces, subdivide

__all__ = [
    "MAX_DECODED_VERTICES",
    "MAX_VERTICES_PER_BYTE",
    "RemeshParams",
    "SEAMS",
    "SEAM_TOLERANCE",
    "SurfaceCodec",
    "SurfaceFields",
    "base_header",
    "remesh_params",
    "close_seams",
    "decode_base",
    "subdivide_checked",
    "subdivided_vertex_count",
]

#: Largest subdivided vertex count a file may ask the decoder to build.
MAX_DECODED_VERTICES = 1 << 23
#: ... and at most this many per byte of the file (real files need under 20; a larger ratio is a
#: corrupt header asking for a memory bomb).
MAX_VERTICES_PER_BYTE = 256
#: Seam gaps the decoder closes, as a fraction of the mean edge of the decoded mesh.
SEAM_TOLERANCE = 0.25

#: ``seams = 1``: the encoder split non-manifold edges or vertices; the decoder closes the cracks.
SEAMS = ExtraKey("seams", "seams", int, default=0, omit_default=True)

_BASE_METHOD = {BaseMeshCoding.DRACO: "draco", BaseMeshCoding.RAW_F32: "raw",
                BaseMeshCoding.PREDICTIVE: "predictive", BaseMeshCoding.VALENCE: "predictive"}


@dataclass(frozen=True)
class RemeshParams:
    """The remesh part of a codec configuration (shared by the neural and wavelet codecs)."""

    coarse_vertices: int = 1000
    subdivisions: int = 3
    base_coding: str = "draco"
    """``"draco"``, ``"raw"`` (the paper's float32 layout) or ``"predictive"`` (docs/format.md
    §3.7). The rate search gives the wavelet coder ``"predictive"`` at 9 bits
    (:data:`nmc.rate.SEARCH_BASE_CODING`) and the neural field this default."""
    base_bits: int = 11
    """Draco position bits of the base mesh, or the predictive normal step's ``-log2``."""


@dataclass(frozen=True, kw_only=True)
class SurfaceFields(HeaderFields):
    """Key/value entries every base-mesh + subdivision codec writes (subclasses add theirs)."""

    seams: int = 0
    KEYS = (SEAMS,)


def base_header(rm: Any, remesher: Any, codec: CodecKind) -> dict[str, Any]:
    """The fixed header fields of a remesh ``rm`` of ``remesher``'s input (keywords of Header)."""
    frame = remesher.frame
    return dict(
        codec=codec,
        subdivisions=rm.subdivisions,
        center=tuple(frame.center),
        scale=frame.scale,
        base_mesh_coding=rm.coded.coding,
        base_mesh_bits=rm.coded.bits,
    )


def remesh_params(name: str, params: Any, rm: Any) -> dict[str, Any]:
    """The leading entries of ``Encoded.params`` of a remesh codec (codec name, V, s, base)."""
    return {"codec": name, "coarse_vertices": params.coarse_vertices,
            "subdivisions": params.subdivisions, "base_coding": params.base_coding,
            "base_bits": rm.coded.bits}


def decode_base(container: Container, header: Header) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float64 vertices and (F, 3) int64 faces of the BASE_MESH section, checked."""
    method = _BASE_METHOD.get(header.base_mesh_coding)
    if method is None:
        raise CorruptFileError(f"unsupported base-mesh coding {header.base_mesh_coding.name}")
    try:
        with kernels.backend(kernels.choose(0)):  # a predictive base mesh: numba only if loaded
            v, f = decode_base_mesh(container.section(SectionId.BASE_MESH), method,
                                    header.base_mesh_bits, header.base_mesh_coding)
    except NMCError:
        raise
    except Exception as e:  # noqa: BLE001 - third-party decoder on untrusted bytes
        raise CorruptFileError(f"BASE_MESH does not decode: {e}") from e
    if len(f) == 0:
        raise CorruptFileError("BASE_MESH holds no faces")
    if not np.isfinite(v).all():
        raise CorruptFileError("BASE_MESH holds non-finite coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise CorruptFileError("BASE_MESH face indices out of range")
    return v, f


def subdivided_vertex_count(faces: np.ndarray, n_vertices: int, levels: int) -> int:
    """Vertices after ``levels`` midpoint subdivisions, from the base mesh's counts alone.

    Every level adds one vertex per edge; each edge splits in two and each face adds three
    interior edges: ``V' = V + E``, ``E' = 2 E + 3 F``, ``F' = 4 F``.
    """
    from nmc.subdivide import unique_edges

    v, f = int(n_vertices), len(faces)
    e = len(unique_edges(np.asarray(faces, dtype=np.int64), n_vertices)[0])
    for _ in range(levels):
        v, e, f = v + e, 2 * e + 3 * f, 4 * f
    return v


def subdivide_checked(v: np.ndarray, f: np.ndarray, s: int, file_bytes: int,
                      scheme: str = "midpoint") -> Subdivision:
    """:func:`nmc.subdivide.subdivide`, refused when a ``file_bytes`` file cannot need it."""
    if s > 8:
        raise CorruptFileError(f"header asks for {s} subdivisions; at most 8 are supported")
    n = subdivided_vertex_count(f, len(v), s)
    limit = min(MAX_DECODED_VERTICES, MAX_VERTICES_PER_BYTE * file_bytes)
    if n > limit:
        raise CorruptFileError(
            f"{len(f)} base faces subdivided {s} times give {n} vertices, more than this "
            f"{file_bytes}-byte file can describe (limit {limit}); the header is corrupt"
        )
    return subdivide(v, f, s, scheme)


def close_seams(pts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weld the cracks the encoder's manifold split opened ((N, 3) points, (F, 3) faces)."""
    from nmc.mesh.manifold import close_cracks

    h = float(np.mean(np.linalg.norm(pts[faces[:, 0]] - pts[faces[:, 1]], axis=1)))
    if not h > 0:
        return pts, faces
    v, f, _ = close_cracks(pts, faces, SEAM_TOLERANCE * h)
    return v, f


class SurfaceCodec(Codec):
    """A codec whose file is a base mesh, a subdivision depth and coded displacements."""

    numpy_kernels: bool = False
    """Its decoder may run on the numpy kernels (:mod:`nmc.kernels`) for a fast start."""

    @abstractmethod
    def displacements(self, container: Container, fields: Any, sub: Subdivision, n: int,
                      activation_bits: int | None) -> np.ndarray:
        """(n, 3) displacements of the first ``n`` subdivided vertices, in the unit frame."""

    def scheme(self, fields: Any) -> str:
        """Subdivision rule of the file (the neural field's is midpoint)."""
        return "midpoint"

    def refine_threshold(self, container: Container, fields: Any) -> float | None:
        """Threshold of the file's adaptive finest level (:mod:`nmc.refine`); None: uniform."""
        return None

    def decode(self, container: Container, level: int | None, *,
               activation_bits: int | None = None) -> Mesh:
        h = container.header
        s = h.subdivisions
        if level is None:
            level = s
        if not 0 <= level <= s:
            raise ConfigError(f"level must be in 0..{s} for this file, got {level}")
        v, f = decode_base(container, h)
        fields = self.header_fields(h)
        chosen = kernels.choose(len(v) * 4 ** s) if self.numpy_kernels else "numba"
        with kernels.backend(chosen):  # the same result either way
            sub = subdivide_checked(v, f, s, container.info.file_size, self.scheme(fields))
            n = sub.level_sizes[level]
            pts = sub.vertices[:n] + self.displacements(container, fields, sub, n,
                                                        activation_bits)
            if not np.isfinite(pts).all():
                raise CorruptFileError("the decoded vertices are not finite")
            faces = level_faces(sub)[level]  # the finest faces' corners, level by level
            threshold = self.refine_threshold(container, fields)
            if threshold is not None and level == s:
                from nmc.refine import refine

                pts, faces = refine(pts, faces, sub.level_sizes, sub.parents, threshold)
        if fields.seams == 1:
            pts, faces = close_seams(pts, faces)
        frame = Frame(center=np.asarray(h.center, dtype=np.float64), scale=h.scale)
        return Mesh(frame.invert(pts), faces)
