"""Morton (Z-order) ordering of point sets, shared by the field's patch batches (paper §3.4) and
the metric's closest-point queries (paper §4).

A point's cell is ``floor((p - lo) / side * (2**bits - 1))`` per axis, clamped to
``2**bits - 1``, where ``lo`` is the corner and ``side`` the largest side of the points' bounding
box (``side = 1`` when every point is the same). The Morton code puts bit ``b`` of axis ``a``
(x = 0, y = 1, z = 2) at bit ``3 b + a``; points are sorted by code, ties by index.
"""

from __future__ import annotations

import numpy as np

from nmc.errors import ConfigError

__all__ = ["MAX_BITS", "morton_order"]

MAX_BITS = 21
"""Most bits per axis: three axes of 21 bits fill a 63-bit code."""

# (shift, mask) steps that move the low 21 bits of a uint64 to every third bit.
_SPREAD = (
    (32, 0x001F00000000FFFF),
    (16, 0x001F0000FF0000FF),
    (8, 0x100F00F00F00F00F),
    (4, 0x10C30C30C30C30C3),
    (2, 0x1249249249249249),
)


def _spread_bits(q: np.ndarray) -> np.ndarray:
    """Insert two zero bits between each of the low 21 bits of ``q`` ((N,) uint64 in and out)."""
    q = q & np.uint64(0x1FFFFF)
    for shift, mask in _SPREAD:
        q = (q | (q << np.uint64(shift))) & np.uint64(mask)
    return q


def morton_order(points: np.ndarray, bits: int = 10) -> np.ndarray:
    """Permutation that sorts points along a Z-order curve over their bounding cube.

    Parameters
    ----------
    points : (N, 3) float
    bits : int
        Bits per axis, 1 to :data:`MAX_BITS` (a grid of ``2**bits`` cells per axis).

    Returns
    -------
    order : (N,) int64
        ``points[order]`` is in Morton order (points in one cell keep their input order).
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not 1 <= bits <= MAX_BITS:
        raise ConfigError(f"morton_order takes 1 to {MAX_BITS} bits per axis, got {bits}")
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    lo = p.min(axis=0)
    side = float((p.max(axis=0) - lo).max()) or 1.0
    top = (1 << bits) - 1
    q = np.minimum(((p - lo) / side * top).astype(np.int64), top).astype(np.uint64)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) \
        | (_spread_bits(q[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable").astype(np.int64, copy=False)
