"""The lifting-wavelet codec (CodecKind.WAVELET): explicit displacements, beyond the paper.

Encoder::

    remesh (decoded base mesh, Loop or midpoint subdivision, normal or SSP targets; nmc.remesh)
      --lifting transform + RD-optimized quantizer + range coder (nmc.wavelet)--> DISPLACEMENTS,
      BASE_MESH

Every parameter of :class:`nmc.wavelet.WaveletConfig` but the encoder's ``rdo`` goes in the
header (:class:`WaveletFields`); the decoder inverts the transform on the subdivided decoded base
mesh.

Format-1.2 files are progressive by prefix (docs/format.md §3.5, §6.5): BASE_MESH comes first and
DISPLACEMENTS last, its coefficients one CRC-checked segment per level, coarse to fine, so a
file cut after the segment of level L decodes to level L (:meth:`WaveletCodec.prefix_level`).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from nmc.bitstream.container import Container, Header
from nmc.bitstream.ids import CodecKind, SectionId, WaveletFrameId, WaveletSchemeId
from nmc.codecs import surface
from nmc.codecs.base import Encoded, ExtraKey
from nmc.errors import ConfigError, CorruptFileError, GeometryError, TruncatedFileError
from nmc.subdivide import Subdivision
from nmc.wavelet import WaveletConfig

__all__ = ["StepSizer", "WaveletCodec", "WaveletFields", "WaveletParams", "encode_wavelet"]


@dataclass(frozen=True)
class WaveletParams(surface.RemeshParams):
    """One explicit-coder configuration."""

    wavelet: WaveletConfig = field(default_factory=WaveletConfig)
    targets: str = "normal"
    """``"normal"``: along the base normal (nmc.targets; measured better for the normal frame,
    benchmarks/bm_wavelet_ablation.py) or ``"ssp"`` (the paper's targets)."""
    max_faces: int | None = None
    """Faces the decoded mesh may have. Where the uniform level ``s`` has more (and level
    ``s - 1`` fits), the file gets an adaptive finest level (:mod:`nmc.refine`, format 1.5) with
    the most faces within it; None: always uniform. The encoder checks the count on its decode
    (closed seams can add faces); with ``decode=False`` it is not checked."""


@dataclass(frozen=True, kw_only=True)
class WaveletFields(surface.SurfaceFields):
    """A :class:`~nmc.wavelet.WaveletConfig` in the header."""

    step: float
    level_factor: float
    tangent_factor: float
    frame: WaveletFrameId
    predict: float
    update: float
    deadzone: float
    scheme: WaveletSchemeId = WaveletSchemeId.MIDPOINT
    refine: float | None = None
    """``w.rt`` (format 1.5, §6.6): squared chord deviation above which a finest-level vertex is
    kept; None (absent): the uniform finest level."""
    KEYS = (surface.SEAMS, ExtraKey("step", "w.step", float),
            ExtraKey("level_factor", "w.lf", float), ExtraKey("tangent_factor", "w.tf", float),
            ExtraKey("frame", "w.frame", WaveletFrameId, what="wavelet frame"),
            ExtraKey("predict", "w.p", float), ExtraKey("update", "w.u", float),
            ExtraKey("deadzone", "w.dz", float),
            # format 1.1; a file without the entry is midpoint, as every 1.0 file
            ExtraKey("scheme", "w.sub", WaveletSchemeId, default=WaveletSchemeId.MIDPOINT,
                     what="wavelet subdivision scheme"),
            # format 1.5; absent: the uniform finest level
            ExtraKey("refine", "w.rt", float, default=None, omit_default=True))

    @classmethod
    def of(cls, w: WaveletConfig, seams: int = 0, refine: float | None = None) -> WaveletFields:
        return cls(seams=seams, step=w.step, level_factor=w.level_factor,
                   tangent_factor=w.tangent_factor, frame=WaveletFrameId[w.frame.upper()],
                   predict=w.predict, update=w.update, deadzone=w.deadzone,
                   scheme=WaveletSchemeId[w.scheme.upper()], refine=refine)

    def config(self) -> WaveletConfig:
        """The coder configuration (CorruptFileError when the values are impossible)."""
        try:
            return WaveletConfig(step=self.step, level_factor=self.level_factor,
                                 tangent_factor=self.tangent_factor,
                                 frame=self.frame.name.lower(), predict=self.predict,
                                 update=self.update, deadzone=self.deadzone,
                                 scheme=self.scheme.name.lower())
        except ConfigError as e:
            raise CorruptFileError(
                f"header holds an impossible wavelet configuration: {e}") from e


class WaveletCodec(surface.SurfaceCodec):
    """Base mesh + subdivision + lifting-wavelet coded displacements."""

    numpy_kernels = True
    kind = CodecKind.WAVELET
    name = "wavelet"
    fields = WaveletFields

    def encode(self, remesher: Any, params: WaveletParams, *, decode: bool = True) -> Encoded:
        """Code the displacements of a remesh with the lifting-wavelet coder.

        ``decode=False`` skips decoding the file (``Encoded.mesh`` is then empty): rate control
        uses it to measure sizes.
        """
        from nmc.wavelet import encode_displacements

        t0 = time.perf_counter()
        w = params.wavelet
        rm = remesher.remesh(params.coarse_vertices, params.subdivisions, params.base_coding,
                             params.base_bits, params.targets, w.scheme)
        stream, decoded = encode_displacements(rm.displacements, rm.subdivision, w)
        sections = [(SectionId.BASE_MESH, rm.coded.data), (SectionId.DISPLACEMENTS, stream)]
        desc = {
            **surface.remesh_params(self.name, params, rm),
            "wavelet": asdict(w),
            "targets": params.targets,
            "decimate_seconds": rm.decimate_seconds,
        }
        sub, cap = rm.subdivision, params.max_faces

        def write(refine: float | None) -> Encoded:
            header = Header(**surface.base_header(rm, remesher, self.kind),
                            extra=WaveletFields.of(w, int(remesher.split), refine).to_extra())
            return self.finish(header, sections, {**desc, "refine": refine}, t0, decode)

        if not refines(sub, cap):
            if cap is not None and len(sub.faces) > cap:
                coarser = (f", and even its level {sub.levels - 1} to {len(sub.faces) // 4}"
                           if sub.levels else "")
                raise ConfigError(
                    f"this remesh decodes to {len(sub.faces)} faces{coarser}: more than "
                    f"max_faces {cap}; give fewer subdivisions, a smaller base mesh or a larger "
                    "max_faces")
            return write(None)
        from nmc.refine import threshold_for

        target = cap
        for _ in range(REFINE_TRIES):
            enc = write(threshold_for(sub.vertices + decoded, sub.faces, sub.level_sizes,
                                      sub.parents, max(target, len(sub.faces) // 4)))
            over = enc.mesh.n_faces - cap if decode else 0
            if over <= 0:
                return enc
            target -= over  # closed seams add faces after the refinement: aim lower
        raise GeometryError(f"with its seams closed this file decodes to {enc.mesh.n_faces} "
                            f"faces, more than max_faces {cap}, at every refinement threshold "
                            "tried; give a larger max_faces or another configuration")

    def sizer(self, remesher: Any, params: WaveletParams) -> StepSizer:
        """A :class:`StepSizer` of ``params``' remesh: file bytes at any step, transform once."""
        return StepSizer(remesher, params)

    def header_fields(self, header: Header) -> WaveletFields:
        fields = super().header_fields(header)
        fields.config()  # impossible values are a corrupt header, before any payload is read
        return fields

    def scheme(self, fields: WaveletFields) -> str:
        return fields.scheme.name.lower()

    def refine_threshold(self, container: Container, fields: WaveletFields) -> float | None:
        """``w.rt`` of the file (None: uniform), checked against its version and depth."""
        if fields.refine is None:
            return None
        v = container.version
        if v < (1, 5):
            raise CorruptFileError(f"header entry 'w.rt' (adaptive finest level) in a format "
                                   f"{v[0]}.{v[1]} file (it needs 1.5)")
        if container.header.subdivisions < 1 or not fields.refine >= 0.0:
            raise CorruptFileError(f"header entry 'w.rt' = {fields.refine} needs at least one "
                                   "subdivision and a value >= 0")
        return fields.refine

    def displacements(self, container: Container, fields: WaveletFields, sub: Subdivision,
                      n: int, activation_bits: int | None) -> np.ndarray:
        from nmc.wavelet import decode_displacements, decode_displacements_prefix

        if container.complete:
            return decode_displacements(container.section(SectionId.DISPLACEMENTS), sub,
                                        fields.config(), container.version)[:n]
        d, top = decode_displacements_prefix(self._prefix(container), sub, fields.config())
        if top < 0:
            raise TruncatedFileError("the truncated file does not hold the coefficients of "
                                     "level 0: no level can be decoded; get more of the file")
        return d[:n]  # vertices of levels > top: predicted from coarser ones, details 0

    def _prefix(self, container: Container) -> bytes:
        """The DISPLACEMENTS bytes present in a truncated container (TruncatedFileError if none)."""
        n = container.info.file_size
        if container.version <= (1, 1):
            raise TruncatedFileError(
                f"the file is truncated ({n} bytes) and is of format "
                f"{'.'.join(map(str, container.version))}, whose wavelet coefficients have no "
                "partial levels (format 1.2 files have); get the whole file")
        if not container.has(SectionId.BASE_MESH):
            raise TruncatedFileError(f"the file is truncated ({n} bytes) before its base mesh "
                                     "ends: no level can be decoded; get more of the file")
        if container.has(SectionId.DISPLACEMENTS):  # the cut lies in a later section
            return container.section(SectionId.DISPLACEMENTS)
        cut = container.truncated
        if cut is None or cut.id != SectionId.DISPLACEMENTS:
            raise TruncatedFileError(f"the file is truncated ({n} bytes) before its wavelet "
                                     "coefficients begin: no level can be decoded; get more of "
                                     "the file")
        return cut.payload

    def prefix_level(self, container: Container) -> int:
        """The finest level whose coefficients a truncated container holds completely.

        Reads the level table only (the segments' CRCs are checked when they are decoded).
        Raises TruncatedFileError when not even level 0 is complete.
        """
        from nmc.wavelet import level_table

        data = self._prefix(container)
        s = container.header.subdivisions
        try:
            table = level_table(data, s + 1)
        except CorruptFileError:
            table = []
        top = sum(1 for pos, size, _ in table if pos + size <= len(data)) - 1
        if top < 0:
            raise TruncatedFileError(
                f"the file is truncated ({container.info.file_size} bytes) before the "
                "coefficients of level 0 end: no level can be decoded; get more of the file")
        return top

    def level_extents(self, container: Container, offset: int) -> list[int]:
        """File bytes up to the end of each level's segment, levels 0..s.

        ``offset``: where the DISPLACEMENTS payload starts in the file. A prefix of that many
        bytes decodes to the level with :func:`nmc.decode.decompress` (``partial=True``).
        """
        from nmc.wavelet import level_table

        data = (container.section(SectionId.DISPLACEMENTS) if container.complete
                else self._prefix(container))
        table = level_table(data, container.header.subdivisions + 1)
        return [offset + pos + size for pos, size, _ in table]

    def info(self, header: Header) -> dict[str, Any]:
        """The header's coder configuration (``rdo``, the encoder's, is not in the file)."""
        fields = self.header_fields(header)
        w = asdict(fields.config())
        del w["rdo"]
        out = {"wavelet": w}
        if fields.refine is not None:
            out["refine"] = fields.refine
        return out


class StepSizer:
    """The size of the wavelet file of one configuration as a function of the quantization step.

    Rate control sizes many steps of one remesh; the frame, the lifting transform, the header
    and the base mesh do not depend on the step, so they are computed once here and each call
    only quantizes and range-codes. ``sizer(step)`` equals ``encode(remesher, params with that
    step, decode=False).n_bytes`` byte for byte.

    Attributes
    ----------
    coefficients : (N, C) float64
        Lifted coefficients of the remesh's displacements.
    fixed_bytes : int
        Bytes of the file with an empty DISPLACEMENTS payload (header, base mesh, framing).
    calls : int
        Steps sized so far.
    """

    def __init__(self, remesher: Any, params: WaveletParams) -> None:
        from nmc.wavelet import forward_coefficients

        w = params.wavelet
        self.params = params
        rm = remesher.remesh(params.coarse_vertices, params.subdivisions, params.base_coding,
                             params.base_bits, params.targets, w.scheme)
        self._sub = rm.subdivision
        self.coefficients = forward_coefficients(rm.displacements, rm.subdivision, w)
        self._head = surface.base_header(rm, remesher, CODEC.kind)
        self._split = int(remesher.split)
        self._base = rm.coded.data
        # the header entry 'w.rt' takes the same bytes whatever its value
        self._refine = 0.0 if refines(rm.subdivision, params.max_faces) else None
        self.fixed_bytes = self._size(w, b"")
        self.calls = 0

    def _size(self, w: WaveletConfig, stream: bytes) -> int:
        from nmc.bitstream.container import write_container

        header = Header(**self._head,
                        extra=WaveletFields.of(w, self._split, self._refine).to_extra())
        return len(write_container(header, [(SectionId.BASE_MESH, self._base),
                                            (SectionId.DISPLACEMENTS, stream)]))

    def __call__(self, step: float) -> int:
        """File bytes at ``step`` (ConfigError when a coefficient overflows the coder)."""
        from dataclasses import replace

        from nmc.wavelet import encode_coefficients, quantize_levels

        self.calls += 1
        w = replace(self.params.wavelet, step=float(step))
        q = quantize_levels(self.coefficients, self._sub, w)
        return self._size(w, encode_coefficients(q, self._sub.level_sizes))


#: Encodes of one file at most: the refinement's face target is lowered by the excess while the
#: decoded mesh (seams closed) has more faces than the budget.
REFINE_TRIES = 4


def refines(sub: Subdivision, max_faces: int | None) -> bool:
    """Whether a file of ``sub`` with a face budget ``max_faces`` gets an adaptive finest level:
    the uniform level ``s`` has more faces and level ``s - 1`` fits."""
    return (max_faces is not None and sub.levels >= 1 and len(sub.faces) > max_faces
            and len(sub.faces) // 4 <= max_faces)


#: The codec instance (also in :mod:`nmc.codecs.registry`).
CODEC = WaveletCodec()


def encode_wavelet(remesher: Any, params: WaveletParams, decode: bool = True) -> Encoded:
    """:meth:`WaveletCodec.encode` (see there)."""
    return CODEC.encode(remesher, params, decode=decode)
