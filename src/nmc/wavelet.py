"""Explicit displacement coding: a lifting wavelet over the subdivision hierarchy.

An alternative to the neural field for the same data, in the manner of MPEG V-DMC: the per-vertex
displacements of the subdivided base mesh are transformed with linear lifting (predict each new
vertex from the mean of its two parents, update the parents with a fraction of the detail),
quantized with a step that grows towards the finer levels (rate-distortion optimized: each
coefficient takes the integer of least squared error plus weighted bits, :func:`quantize_rdo`),
and range coded with a two-parameter model per (level, component) context.

The subdivision the displacements are relative to is midpoint (flat inside each coarse face, as for
the neural field) or Loop (smooth, the default: coefficients that quantize to zero then leave a
smooth surface; :mod:`nmc.subdivide`).

Components are taken in a frame: ``"normal"`` codes only the component along the base normal,
``"local"`` codes (normal, tangent, bitangent) with coarser tangential steps, ``"xyz"`` codes the
global axes. Frames are computed from the decoded base mesh only, so encoder and decoder agree.

Coefficient stream (docs/format.md §3.5; all little-endian). Format 1.2 is progressive: a table of
one ``(u32 size, u32 crc32)`` entry per level 0..s, then one independently terminated segment per
level, coarse to fine, so any prefix that ends at a segment boundary decodes to that level
(:func:`decode_coefficient_levels`; the missing finer coefficients are zero). A segment holds
the level's context headers, component 0..C-1::

    u8   flags            bit 0: context is all zero (nothing of it is coded)
    u16  p0               P(q = 0) * 65536
    u16  ratio            geometric tail ratio r * 65536 for |q| >= 1
    u16  max_magnitude    largest |q| in the context

followed by one rANS stream of :mod:`nmc.coding.rangecoder` to the end of the segment holding,
context by context, the magnitudes under the context's integer model (:func:`model_frequencies`,
precision 16) and then the signs of its non-zero coefficients in vertex order (1 = negative)
under the model (2^15, 2^15). Formats 1.0/1.1 have instead all context headers first, then ``u32
n_words`` and that many u32 words of constriction 0.5's queue range coder under the float model
of :func:`_model_probs` (p0 and ratio then in units of 1/65535); they are still decoded, and
have no partial levels.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

from nmc.errors import ChecksumError, ConfigError, CorruptFileError, MeshError
from nmc.kernels import numba_kernel
from nmc.subdivide import SCHEMES, Subdivision

FRAMES = ("normal", "local", "xyz")

#: Largest quantized magnitude a context may hold.
MAX_MAGNITUDE = 65535
#: Rate weight of the RD-optimized quantizer (:func:`quantize_rdo`; squared error in units of
#: the step against bits). Measured with ``benchmarks/bm_quantizer.py``
#: (``benchmarks/results/ablation/quantizer.json``): 0.05-0.15 are within 1 % of each other on
#: d_pm x d_norm, and all beat the dead-zone quantizer (offset 1/3 or plain rounding).
RDO_WEIGHT = 0.1
#: Passes of :func:`quantize_rdo`, each with the context models of the previous one.
RDO_ROUNDS = 3


@dataclass(frozen=True)
class WaveletConfig:
    """Parameters of the explicit coder (all but ``rdo`` stored in the file)."""

    step: float = 1e-3
    """Quantization step of the level-0 normal component, in the unit frame (box side 1)."""
    level_factor: float = 2.0
    """Step multiplier per finer level (``step_l = step * level_factor ** l``)."""
    tangent_factor: float = 4.0
    """Step multiplier of the tangential components in the ``"local"`` frame."""
    frame: str = "normal"
    """``"normal"``, ``"local"`` or ``"xyz"``."""
    predict: float = 0.5
    """Lifting prediction weight."""
    update: float = 0.125
    """Lifting update weight (0 disables the update step)."""
    deadzone: float = 1.0 / 3.0
    """Rounding offset of the dead-zone quantizer (0.5 = plain rounding), used when ``rdo`` is
    0."""
    rdo: float = RDO_WEIGHT
    """Rate weight of the RD-optimized quantizer (:func:`quantize_rdo`); 0: the dead-zone
    quantizer. Encoder only: the decoder needs the integers, not how they were chosen."""
    scheme: str = "loop"
    """Subdivision position rule the displacements are taken from (:data:`nmc.subdivide.SCHEMES`):
    ``"loop"`` (smooth; measured better, ``benchmarks/bm_wavelet_ablation.py``) or ``"midpoint"``
    (the paper's, flat inside each coarse face)."""

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ConfigError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        if self.scheme not in SCHEMES:
            raise ConfigError(f"scheme must be one of {SCHEMES}, got {self.scheme!r}")
        if not self.step > 0 or not self.level_factor > 0 or not self.tangent_factor > 0:
            raise ConfigError("step, level_factor and tangent_factor must be > 0")
        if not 0 <= self.deadzone <= 0.5:
            raise ConfigError(f"deadzone must be in [0, 0.5], got {self.deadzone}")
        if not 0 <= self.rdo < 10:
            raise ConfigError(f"rdo must be in [0, 10), got {self.rdo}")

    @property
    def components(self) -> int:
        return 1 if self.frame == "normal" else 3


# --- frames ---------------------------------------------------------------------------------------


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, (N, 3) float64 (zero-area neighbourhoods give +z).

    Parameters
    ----------
    vertices : (N, 3) float
    faces : (F, 3) int
        Indices in ``0..N - 1``.

    Returns
    -------
    (N, 3) float64
        The sum of the incident faces' cross products ``(v1 - v0) x (v2 - v0)`` (summed over the
        faces' first corners, then their second, then their third, each in face order), divided
        by its length ``sqrt((x^2 + y^2) + z^2)``.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"vertex_normals needs (N, 3) vertices and (F, 3) faces, got {v.shape} "
                        f"and {f.shape}")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise MeshError(f"face indices must lie in 0..{len(v) - 1}, found {f.min()}..{f.max()}")
    return _normals_kernel(v, f)


def local_frames(normals: np.ndarray) -> np.ndarray:
    """Orthonormal frames (normal, tangent, bitangent) per vertex, (N, 3, 3) float64.

    The tangent is the world axis least aligned with the normal (the first on ties), made
    orthogonal to it and normalized; the bitangent is ``normal x tangent``.
    """
    n = np.ascontiguousarray(normals, dtype=np.float64)
    if n.ndim != 2 or n.shape[1] != 3:
        raise ConfigError(f"local_frames needs (N, 3) normals, got shape {n.shape}")
    return _frames_kernel(n)


def frame_basis(sub: Subdivision, frame: str) -> np.ndarray:
    """Per-vertex basis rows for the coded components, (N, C, 3) float64."""
    if frame == "xyz":
        return np.broadcast_to(np.eye(3), (len(sub.vertices), 3, 3))
    normals = vertex_normals(sub.vertices, sub.faces)
    if frame == "normal":  # the frames' first row is the normal itself
        return normals[:, None, :]
    return local_frames(normals)


# --- lifting --------------------------------------------------------------------------------------


def _lift(signal: np.ndarray, sub: Subdivision, predict: float, update: float,
          inverse: bool) -> np.ndarray:
    d = np.array(signal, dtype=np.float64, copy=True, order="C")
    if len(d) != len(sub.vertices):
        raise ConfigError(f"lifting needs one value per subdivided vertex ({len(sub.vertices)}), "
                          f"got {len(d)}")
    flat = d.reshape(len(d), -1)
    _lift_kernel(flat, np.ascontiguousarray(sub.parents, dtype=np.int64),
                 np.asarray(sub.level_sizes, dtype=np.int64), float(predict), float(update),
                 inverse)
    return d


def lifting_forward(signal: np.ndarray, sub: Subdivision, predict: float = 0.5,
                    update: float = 0.125) -> np.ndarray:
    """Forward linear lifting, finest level first.

    Per level ``l`` (new vertices ``i`` with parents ``p0, p1``): ``d[i] -= predict * (d[p0] +
    d[p1])`` for all ``i``, then ``d[p0] += update * d[i]`` for all ``i`` in order, then the same
    for ``p1`` (the update is skipped when ``update == 0``).

    Parameters
    ----------
    signal : (N, C) float
        One value per subdivided vertex (nested vertex order of :func:`nmc.subdivide.subdivide`).
    sub : Subdivision

    Returns
    -------
    (N, C) float64
        Level 0 holds the low-pass coefficients, level ``l >= 1`` its detail coefficients.
    """
    return _lift(signal, sub, predict, update, False)


def lifting_inverse(coeffs: np.ndarray, sub: Subdivision, predict: float = 0.5,
                    update: float = 0.125) -> np.ndarray:
    """Inverse of :func:`lifting_forward` (coarsest level first, each step undone in reverse)."""
    return _lift(coeffs, sub, predict, update, True)


# --- quantization ---------------------------------------------------------------------------------


def steps(cfg: WaveletConfig, levels: int) -> np.ndarray:
    """Quantization step per (level, component), (levels + 1, C) float64."""
    lev = cfg.level_factor ** np.arange(levels + 1, dtype=np.float64)
    comp = np.ones(cfg.components)
    if cfg.frame == "local":
        comp[1:] = cfg.tangent_factor
    return cfg.step * lev[:, None] * comp[None, :]


def quantize(x: np.ndarray, step: float | np.ndarray, deadzone: float) -> np.ndarray:
    """Dead-zone quantizer ``sign(x) * floor(|x| / step + deadzone)`` (int64)."""
    return (np.sign(x) * np.floor(np.abs(x) / step + deadzone)).astype(np.int64)


def rate_bits(k: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Estimated bits of magnitudes ``k`` under the geometric model fitted to integers ``q``.

    ``P(0) = p0``, ``P(m) = (1 - p0) (1 - r) r^(m - 1)`` for ``m >= 1`` with ``p0`` and ``r``
    as :func:`_context_params` fits them (without the fixed-point rounding and the truncation at
    the largest magnitude), plus one bit of sign for ``m >= 1``.
    """
    return _model_bits(k, *_rate_model(q))


def _rate_model(q: np.ndarray) -> tuple[float, float]:
    """``(p0, r)`` of :func:`rate_bits` fitted to the integers ``q``."""
    mag = np.abs(q)
    p0 = float(np.clip(np.mean(mag == 0), 1e-6, 1.0 - 1e-6)) if len(q) else 0.5
    nz = mag[mag > 0]
    excess = float(np.mean(nz - 1)) if len(nz) else 0.0
    return p0, min(max(excess / (1.0 + excess), 1e-6), 1.0 - 1e-6)


def _model_bits(k: np.ndarray, p0: float, r: float) -> np.ndarray:
    """Bits of magnitudes ``k`` under the model ``(p0, r)`` of :func:`rate_bits`."""
    one = 1.0 - np.log2(1.0 - p0) - np.log2(1.0 - r)
    return np.where(k == 0, -np.log2(p0), one - (k - 1) * np.log2(r))


def quantize_rdo(x: np.ndarray, level_sizes: tuple[int, ...], weight: float,
                 rounds: int = RDO_ROUNDS) -> np.ndarray:
    """Rate-distortion optimized integers (N, C) int64 of coefficients ``x`` (N, C) given in
    units of their step.

    Every coefficient takes the magnitude ``k >= 0`` of least ``(|x| - k)^2 + weight *
    bits(k)``, with :func:`rate_bits` of its context (level, component, as coded), and the sign
    of ``x``. For ``k >= 1`` the bits grow by ``g = -log2 r`` per step, so the cost is a convex
    quadratic with its real minimum at ``|x| - weight * g / 2``: the best ``k >= 1`` is the floor
    of that (at least 1) or the next integer, and ``k = 0`` is the third candidate. The first
    pass takes the models of plain rounding, each later pass those of the previous pass.
    Isolated small coefficients, whose ones cost many bits in a context of zeros, go to zero; in
    busy contexts rounding stays near plain.
    """
    x = np.asarray(x, dtype=np.float64)
    if not np.isfinite(x).all():
        raise ConfigError("a wavelet coefficient is not finite (NaN or infinite displacement)")
    u = np.abs(x)
    q = np.floor(u + 0.5)
    if not len(x) or q.max() >= MAX_MAGNITUDE:  # too fine for the coder: it reports that
        return (np.sign(x) * q).astype(np.int64)
    q = q.astype(np.int64)
    bounds = (0, *level_sizes)
    for lev in range(len(level_sizes)):
        for c in range(x.shape[1]):
            sl = slice(bounds[lev], bounds[lev + 1])
            uu = u[sl, c]
            for _ in range(rounds):
                p0, r = _rate_model(q[sl, c])  # the bits grow by -log2 r per magnitude step
                f = np.floor(np.maximum(uu + 0.5 * weight * np.log2(r), 0.0)).astype(np.int64)
                cands = np.stack([np.zeros_like(f), np.maximum(f, 1), f + 1])
                cost = (uu[None, :] - cands) ** 2 + weight * _model_bits(cands, p0, r)
                q[sl, c] = np.take_along_axis(cands, np.argmin(cost, axis=0)[None, :], 0)[0]
    return np.where(x < 0, -q, q)


# --- entropy coding -------------------------------------------------------------------------------

_CTX = struct.Struct("<BHHH")
#: Precision P of the coefficient models of format 1.2 (frequencies sum to 2^16).
COEFF_PRECISION = 16
_SIGN_FREQ = np.array([1 << 15, 1 << 15], dtype=np.int64)


def _model_probs(p0: int, ratio: int, max_mag: int) -> np.ndarray:
    """Magnitude probabilities 0..max_mag of formats 1.0/1.1 (float model for constriction)."""
    pz = max(p0, 1) / 65536.0
    r = min(max(ratio, 1), 65534) / 65535.0
    tail = np.empty(max_mag, dtype=np.float64)
    acc = 1.0
    for m in range(max_mag):  # repeated multiplication: identical on every IEEE machine
        tail[m] = acc
        acc *= r
        if acc < 1e-12:
            acc = 1e-12
    tail *= (1.0 - pz) / tail.sum()
    return np.concatenate([[pz], tail])


@numba_kernel
def _geometric_weights(ratio, n):  # pragma: no cover - numba
    g = np.zeros(n, np.int64)
    acc = np.int64(65536)
    for m in range(n):
        g[m] = acc
        acc = (acc * ratio) >> 16
    return g


def model_frequencies(p0: int, ratio: int, max_mag: int) -> np.ndarray:
    """Integer magnitude model of format 1.2: (max_mag + 1,) frequencies summing to 2^16.

    ``f_0 = 1 + floor(p0 (M - K) / 65536)`` with ``M = 2^16``, ``K = max_mag + 1``; the tail
    ``1..max_mag`` is :func:`nmc.coding.rangecoder.quantize_counts` of the integer geometric
    weights ``g_1 = 65536``, ``g_{m+1} = floor(g_m * ratio / 65536)`` to the total ``M - f_0``.
    """
    m, k = 1 << COEFF_PRECISION, max_mag + 1
    if not 1 <= max_mag <= MAX_MAGNITUDE:
        raise ConfigError(f"max magnitude {max_mag} is outside 1..{MAX_MAGNITUDE}")
    f0 = 1 + (p0 * (m - k)) // 65536
    from nmc.coding.rangecoder import quantize_counts  # numba: imported on first coding

    tail = quantize_counts(_geometric_weights(np.int64(ratio), max_mag), m - f0)
    return np.concatenate([[f0], tail])


def _context_params(x: np.ndarray, one: int) -> tuple[int, int, int, int]:
    """(flags, p0, ratio, max_mag) of one context; ``one`` is the fixed-point unit of p0, ratio."""
    mag = np.abs(x)
    max_mag = int(mag.max()) if len(x) else 0
    if max_mag > MAX_MAGNITUDE:
        raise ConfigError(
            f"a coefficient needs magnitude {max_mag} > {MAX_MAGNITUDE}; use a larger step"
        )
    if max_mag == 0:
        return 1, 0, 0, 0
    p0 = int(np.clip(round(np.mean(mag == 0) * one), 1, 65534))
    mean_excess = float(np.mean(mag[mag > 0] - 1))
    ratio = int(np.clip(round(mean_excess / (1.0 + mean_excess) * one), 1, 65534))
    return 0, p0, ratio, max_mag


def _contexts(q: np.ndarray, level_sizes: tuple[int, ...]):
    """(level, component, coefficients) of every context, in stream order."""
    bounds = (0, *level_sizes)
    for lev in range(len(level_sizes)):
        for c in range(q.shape[1]):
            yield lev, c, q[bounds[lev]:bounds[lev + 1], c]


#: One entry of the level table of format 1.2: segment size, CRC32 of the segment.
_LEVEL = struct.Struct("<II")


def code_contexts(enc, x: np.ndarray) -> bytes:
    """Code the columns of ``x`` (n, C) int64, one context each, into the rANS encoder ``enc``
    (each column's magnitudes, then the signs of its non-zeros); return their context headers."""
    header = bytearray()
    for c in range(x.shape[1]):
        flags, p0, ratio, max_mag = _context_params(x[:, c], 65536)
        header += _CTX.pack(flags, p0, ratio, max_mag)
        if flags & 1:
            continue
        enc.encode(np.abs(x[:, c]), model_frequencies(p0, ratio, max_mag), COEFF_PRECISION)
        enc.encode((x[x[:, c] != 0, c] < 0).astype(np.int64), _SIGN_FREQ, COEFF_PRECISION)
    return bytes(header)


def _encode_level(x: np.ndarray) -> bytes:
    """One level's segment: context headers, then its rANS stream; ``x`` is (n, C) int64."""
    from nmc.coding.rangecoder import RansEncoder

    enc = RansEncoder()
    header = code_contexts(enc, x)
    return header + enc.finish()


def encode_coefficients(q: np.ndarray, level_sizes: tuple[int, ...]) -> bytes:
    """Range-code quantized coefficients (N, C) int, context per (level, component).

    The format-1.2 stream of the module docstring: the level table, then one segment per level.
    """
    q = np.asarray(q, dtype=np.int64)
    bounds = (0, *level_sizes)
    segments = [_encode_level(q[bounds[lev]:bounds[lev + 1]]) for lev in range(len(level_sizes))]
    table = b"".join(_LEVEL.pack(len(seg), zlib.crc32(seg) & 0xFFFFFFFF) for seg in segments)
    return table + b"".join(segments)


def level_table(data: bytes | memoryview, levels: int) -> list[tuple[int, int, int]]:
    """(offset, size, crc32) of each level's segment in a format-1.2 stream (or a prefix of one).

    ``levels`` is s + 1; offsets count from the start of ``data``. Raises CorruptFileError when
    ``data`` is shorter than the table.
    """
    head = _LEVEL.size * levels
    if len(data) < head:
        raise CorruptFileError(f"the wavelet coefficient stream ends inside its level table "
                               f"({len(data)} of {head} bytes)")
    out, pos = [], head
    for lev in range(levels):
        size, crc = _LEVEL.unpack_from(data, _LEVEL.size * lev)
        out.append((pos, size, crc))
        pos += size
    return out


def _decode_level(seg: bytes, n: int, components: int, lev: int) -> np.ndarray:
    """The (n, C) coefficients of one verified level segment."""
    what = f"the wavelet coefficients of level {lev}"
    head = _CTX.size * components
    if len(seg) < head:
        raise CorruptFileError(f"{what}: the segment is shorter than its context headers")
    from nmc.coding.rangecoder import RansDecoder

    dec = RansDecoder(memoryview(seg)[head:], what)
    x = np.zeros((n, components), dtype=np.int64)
    for c in range(components):
        flags, p0, ratio, max_mag = _CTX.unpack_from(seg, c * _CTX.size)
        if flags & 1:
            continue
        if max_mag == 0:
            raise CorruptFileError("a wavelet context claims data but has magnitude 0")
        mag = dec.decode(n, model_frequencies(p0, ratio, max_mag), COEFF_PRECISION)
        nz = np.flatnonzero(mag)
        neg = dec.decode(len(nz), _SIGN_FREQ, COEFF_PRECISION).astype(bool)
        val = mag.astype(np.int64)
        val[nz[neg]] *= -1
        x[:, c] = val
    dec.finish()
    return x


def decode_coefficient_levels(data: bytes | memoryview, level_sizes: tuple[int, ...],
                              components: int) -> tuple[np.ndarray, int]:
    """Decode the complete level segments of a format-1.2 stream or of a prefix of one.

    Returns
    -------
    q : (N, C) int64
        Coefficients of levels ``0..top``; those of the finer levels are 0.
    top : int
        The last level whose segment is wholly present (-1: none is).

    Raises CorruptFileError (ChecksumError for a segment whose CRC32 does not match) for a
    segment that is present but bad, and when ``data`` extends past the last segment.
    """

    table = level_table(data, len(level_sizes))
    q = np.zeros((level_sizes[-1], components), dtype=np.int64)
    bounds = (0, *level_sizes)
    top = -1
    for lev, (pos, size, crc) in enumerate(table):
        if pos + size > len(data):
            return q, top
        seg = bytes(data[pos:pos + size])
        got = zlib.crc32(seg) & 0xFFFFFFFF
        if got != crc:
            raise ChecksumError(f"the wavelet coefficients of level {lev} fail their CRC32 "
                                f"(stored {crc:#010x}, computed {got:#010x}): the file is corrupt")
        q[bounds[lev]:bounds[lev + 1]] = _decode_level(seg, bounds[lev + 1] - bounds[lev],
                                                       components, lev)
        top = lev
    end = table[-1][0] + table[-1][1]
    if len(data) != end:
        raise CorruptFileError(f"the wavelet coefficient stream has {len(data) - end} bytes "
                               "after its last level")
    return q, top


def encode_coefficients_constriction(q: np.ndarray, level_sizes: tuple[int, ...]) -> bytes:
    """The coefficient stream of formats 1.0/1.1 (constriction 0.5's queue range coder).

    Not written by the encoder any more; kept to measure against and to make old streams in tests.
    """
    import constriction

    q = np.asarray(q, dtype=np.int64)
    header = bytearray()
    enc = constriction.stream.queue.RangeEncoder()
    half = constriction.stream.model.Categorical(np.array([0.5, 0.5]), perfect=False)
    for _, _, x in _contexts(q, level_sizes):
        flags, p0, ratio, max_mag = _context_params(x, 65535)
        header += _CTX.pack(flags, p0, ratio, max_mag)
        if flags & 1:
            continue
        model = constriction.stream.model.Categorical(_model_probs(p0, ratio, max_mag),
                                                      perfect=False)
        enc.encode(np.abs(x).astype(np.int32), model)
        signs = (x[x != 0] < 0).astype(np.int32)
        if len(signs):
            enc.encode(signs, half)
    words = enc.get_compressed()
    return bytes(header) + struct.pack("<I", len(words)) + words.astype("<u4").tobytes()


def decode_coefficients(data: bytes, level_sizes: tuple[int, ...], components: int,
                        version: tuple[int, int] = (1, 2)) -> np.ndarray:
    """Inverse of :func:`encode_coefficients`; raises CorruptFileError on malformed data.

    Every level must be present (a prefix is :func:`decode_coefficient_levels`'s). ``version``
    is the file's format version: up to 1.1 the stream is constriction's.
    """
    if tuple(version) <= (1, 1):
        n_ctx = len(level_sizes) * components
        head = _CTX.size * n_ctx
        if len(data) < head:
            raise CorruptFileError("the wavelet coefficient stream is shorter than its header")
        ctx = [_CTX.unpack_from(data, i * _CTX.size) for i in range(n_ctx)]
        return _decode_coefficients_constriction(data, head, ctx, level_sizes, components)
    q, top = decode_coefficient_levels(data, level_sizes, components)
    if top != len(level_sizes) - 1:
        raise CorruptFileError(f"the wavelet coefficient stream is truncated: level {top + 1} "
                               f"of 0..{len(level_sizes) - 1} is incomplete")
    return q


def _decode_coefficients_constriction(data: bytes, head: int, ctx: list, level_sizes, components):
    """Formats 1.0/1.1: ``u32 n_words`` and constriction range-coder words after the contexts."""
    import constriction

    if len(data) < head + 4:
        raise CorruptFileError("the wavelet coefficient stream is shorter than its header")
    (n_words,) = struct.unpack_from("<I", data, head)
    if head + 4 + 4 * n_words != len(data):
        raise CorruptFileError("the wavelet coefficient stream's length field is inconsistent")
    words = np.frombuffer(data, dtype="<u4", offset=head + 4, count=n_words).astype(np.uint32)
    dec = constriction.stream.queue.RangeDecoder(words)
    q = np.zeros((level_sizes[-1], components), dtype=np.int64)
    bounds = (0, *level_sizes)
    half = constriction.stream.model.Categorical(np.array([0.5, 0.5]), perfect=False)
    try:
        for lev in range(len(level_sizes)):
            n = bounds[lev + 1] - bounds[lev]
            for c in range(components):
                flags, p0, ratio, max_mag = ctx[lev * components + c]
                if flags & 1 or n == 0:
                    continue
                if max_mag == 0:
                    raise CorruptFileError("a wavelet context claims data but has magnitude 0")
                model = constriction.stream.model.Categorical(_model_probs(p0, ratio, max_mag),
                                                              perfect=False)
                mag = dec.decode(model, n).astype(np.int64)
                nnz = int(np.count_nonzero(mag))
                signs = dec.decode(half, nnz).astype(bool) if nnz else np.zeros(0, bool)
                val = mag.copy()
                val[mag > 0] = np.where(signs, -mag[mag > 0], mag[mag > 0])
                q[bounds[lev]:bounds[lev + 1], c] = val
    except CorruptFileError:
        raise
    except Exception as exc:  # the range decoder ran out of data or met garbage
        raise CorruptFileError(f"the wavelet coefficient stream is corrupt ({exc})") from None
    return q


# --- the coder ------------------------------------------------------------------------------------


def encode_displacements(displacements: np.ndarray, sub: Subdivision,
                         cfg: WaveletConfig) -> tuple[bytes, np.ndarray]:
    """Code per-vertex displacements of a subdivided base mesh.

    Parameters
    ----------
    displacements : (N, 3) float
        Target minus subdivided position, in the unit frame.
    sub : Subdivision
        Subdivision of the *decoded* base mesh.
    cfg : WaveletConfig

    Returns
    -------
    data : bytes
        The coefficient stream.
    decoded : (N, 3) float64
        The displacements the decoder will reconstruct from ``data``.
    """
    basis = frame_basis(sub, cfg.frame)  # (N, C, 3)
    q = quantize_levels(forward_coefficients(displacements, sub, cfg, basis), sub, cfg)
    data = encode_coefficients(q, sub.level_sizes)
    return data, reconstruct(q, sub, cfg, basis)


def forward_coefficients(displacements: np.ndarray, sub: Subdivision, cfg: WaveletConfig,
                         basis: np.ndarray | None = None) -> np.ndarray:
    """Lifted coefficients (N, C) of displacements (N, 3) in the frame of ``cfg`` (``basis``
    (N, C, 3): :func:`frame_basis`, computed when not given); they do not depend on the step."""
    if basis is None:
        basis = frame_basis(sub, cfg.frame)
    comp = np.einsum("ncd,nd->nc", basis, np.asarray(displacements, dtype=np.float64))
    return lifting_forward(comp, sub, cfg.predict, cfg.update)


def quantize_levels(coeffs: np.ndarray, sub: Subdivision, cfg: WaveletConfig) -> np.ndarray:
    """Integer coefficients (N, C) of ``coeffs`` (N, C) at each level's step (:func:`steps`):
    :func:`quantize_rdo` with ``cfg.rdo``, or the dead zone where ``cfg.rdo`` is 0."""
    st = np.repeat(steps(cfg, sub.levels), np.diff((0, *sub.level_sizes)), axis=0)
    if cfg.rdo == 0:
        return quantize(coeffs, st, cfg.deadzone)
    return quantize_rdo(coeffs / st, sub.level_sizes, cfg.rdo)


def reconstruct(q: np.ndarray, sub: Subdivision, cfg: WaveletConfig,
                basis: np.ndarray | None = None) -> np.ndarray:
    """Displacements (N, 3) from quantized coefficients (N, C).

    ``sum_c basis[n, c] * lifting_inverse(q * step)[n, c]``, each sum taken from 0.0.
    """
    normals = None
    if basis is None and cfg.frame == "normal":  # made here, so it may be overwritten
        normals = vertex_normals(sub.vertices, sub.faces)
        basis = normals[:, None, :]
    elif basis is None:
        basis = frame_basis(sub, cfg.frame)
    q = np.asarray(q)
    if q.shape != (len(sub.vertices), cfg.components):
        raise ConfigError(f"reconstruct needs ({len(sub.vertices)}, {cfg.components}) "
                          f"coefficients, got {q.shape}")
    comp = np.empty(q.shape)
    bounds = (0, *sub.level_sizes)
    for lev, st in enumerate(steps(cfg, sub.levels)):  # q * step, level by level
        np.multiply(q[bounds[lev]:bounds[lev + 1]], st, out=comp[bounds[lev]:bounds[lev + 1]])
    _lift_kernel(comp, np.ascontiguousarray(sub.parents, dtype=np.int64),
                 np.asarray(sub.level_sizes, dtype=np.int64), float(cfg.predict),
                 float(cfg.update), True)
    if cfg.components == 1:  # one product per entry (the einsum below, without its overhead)
        if normals is not None:
            disp = normals
            disp *= comp
        else:
            disp = basis[:, 0, :] * comp
        disp += 0.0  # the sum from 0.0: -0.0 becomes 0.0 as in the einsum
        return disp
    return np.einsum("ncd,nc->nd", basis, comp)


def decode_displacements(data: bytes, sub: Subdivision, cfg: WaveletConfig,
                         version: tuple[int, int] = (1, 2)) -> np.ndarray:
    """Displacements (N, 3) from a coefficient stream made by :func:`encode_displacements`.

    ``version``: the file's format version (the coefficient coder changed in 1.2).
    """
    q = decode_coefficients(data, sub.level_sizes, cfg.components, version)
    return reconstruct(q, sub, cfg)


def decode_displacements_prefix(data: bytes | memoryview, sub: Subdivision,
                                cfg: WaveletConfig) -> tuple[np.ndarray, int]:
    """Displacements (N, 3) from a format-1.2 stream or a prefix of one, and its top level.

    The coefficients of the levels whose segments are missing are taken as 0; the inverse
    lifting then leaves the coarser vertices unchanged, so the first ``level_sizes[top]`` rows
    are the level-``top`` reconstruction (docs/format.md §6.5). ``top`` is -1 when not even
    level 0 is complete (the displacements are then meaningless).
    """
    q, top = decode_coefficient_levels(data, sub.level_sizes, cfg.components)
    return reconstruct(q, sub, cfg), top


# --- numba kernels (compiled on first use; float expressions in the numpy formulation's order) ----


@numba_kernel
def _normals_kernel(v, f):  # pragma: no cover - numba
    """Unit normals (N, 3): face cross products added corner 0, 1, 2 in turn, faces in order.

    Each pass recomputes the cross products rather than storing them (less memory traffic).
    """
    acc = np.zeros((v.shape[0], 3))
    for k in range(3):
        for i in range(f.shape[0]):
            a, b, c = f[i, 0], f[i, 1], f[i, 2]
            x0, x1, x2 = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
            y0, y1, y2 = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
            j = f[i, k]
            acc[j, 0] += x1 * y2 - x2 * y1
            acc[j, 1] += x2 * y0 - x0 * y2
            acc[j, 2] += x0 * y1 - x1 * y0
    for j in range(v.shape[0]):
        length = np.sqrt((acc[j, 0] * acc[j, 0] + acc[j, 1] * acc[j, 1]) + acc[j, 2] * acc[j, 2])
        if length > 0:
            acc[j, 0], acc[j, 1], acc[j, 2] = acc[j, 0] / length, acc[j, 1] / length, \
                acc[j, 2] / length
        else:  # zero length gives +z; NaN gives 0
            acc[j, 0], acc[j, 1], acc[j, 2] = 0.0, 0.0, 1.0 if length == 0 else 0.0
    return acc


@numba_kernel
def _frames_kernel(n):  # pragma: no cover - numba
    out = np.empty((n.shape[0], 3, 3))
    for i in range(n.shape[0]):
        axis, best = 0, abs(n[i, 0])
        if not np.isnan(best):
            for k in (1, 2):
                x = abs(n[i, k])
                if np.isnan(x) or x < best:
                    axis, best = k, x
                    if np.isnan(x):
                        break
        dot = n[i, axis]  # n . e with e the one-hot axis
        t0, t1, t2 = 0.0 - dot * n[i, 0], 0.0 - dot * n[i, 1], 0.0 - dot * n[i, 2]
        if axis == 0:
            t0 = 1.0 - dot * n[i, 0]
        elif axis == 1:
            t1 = 1.0 - dot * n[i, 1]
        else:
            t2 = 1.0 - dot * n[i, 2]
        length = np.sqrt((t0 * t0 + t1 * t1) + t2 * t2)
        t0, t1, t2 = t0 / length, t1 / length, t2 / length
        a0, a1, a2 = n[i, 0], n[i, 1], n[i, 2]
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = a0, a1, a2
        out[i, 1, 0], out[i, 1, 1], out[i, 1, 2] = t0, t1, t2
        out[i, 2, 0] = a1 * t2 - a2 * t1
        out[i, 2, 1] = a2 * t0 - a0 * t2
        out[i, 2, 2] = a0 * t1 - a1 * t0
    return out


@numba_kernel
def _lift_kernel(d, parents, sizes, predict, update, inverse):  # pragma: no cover - numba
    """In-place lifting of ``d`` (N, C) over the levels ``sizes`` with ``parents`` (N - n0, 2)."""
    n0, nc, nlev = sizes[0], d.shape[1], sizes.shape[0] - 1
    for step in range(nlev):
        lev = step if inverse else nlev - 1 - step
        lo, hi = sizes[lev], sizes[lev + 1]
        if inverse and update != 0.0:
            for side in range(2):
                for i in range(lo, hi):
                    p = parents[i - n0, side]
                    for c in range(nc):
                        d[p, c] += -update * d[i, c]
        for i in range(lo, hi):
            p0, p1 = parents[i - n0, 0], parents[i - n0, 1]
            for c in range(nc):
                if inverse:
                    d[i, c] += predict * (d[p0, c] + d[p1, c])
                else:
                    d[i, c] -= predict * (d[p0, c] + d[p1, c])
        if not inverse and update != 0.0:
            for side in range(2):
                for i in range(lo, hi):
                    p = parents[i - n0, side]
                    for c in range(nc):
                        d[p, c] += update * d[i, c]
