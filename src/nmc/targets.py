"""Displacement targets along the base normal (a displacement parametrization beyond the paper).

The paper's targets are the SSP images f(p) (§3.3): a general 3-vector per subdivided vertex. A
coder that sends one scalar per vertex, the offset along the normal of the decoded base mesh,
throws away the tangential part of ``f(p) - p``, and the reconstructed point ``p + (n . d) n``
then misses the surface wherever it is tilted against ``n``. Moving each target to where the
normal line through ``p`` meets the original surface removes that loss: the displacement becomes
exactly ``t n``.

The intersection is found by Newton steps on the signed distance along the line, starting from
the SSP image's normal offset ``t0 = n . (f(p) - p)``::

    q = p + t n,  c = closest point of q on the original (libigl AABB), m = face normal at c
    t <- t - (m . (q - c)) / (m . n)

A vertex whose line is nearly tangent to the surface (``|m . n| < 0.2``), or that does not
converge within a tolerance, or that moves further from its SSP image than its own offset
(``|t - t0| > max(|f(p) - p|, 2 h)``, h = mean base edge of the subdivision) keeps the SSP
image's normal projection ``t0``, i.e. falls back to the plain normal-only coding of the paper's
target. The decoder never sees the targets, so this changes no bit of the format.
"""

from __future__ import annotations

import numpy as np

from nmc.errors import MissingDependencyError
from nmc.mesh.core import Mesh
from nmc.metrics import face_normals
from nmc.subdivide import Subdivision
from nmc.wavelet import vertex_normals

__all__ = ["normal_targets"]


class _Surface:
    """The original mesh with one libigl AABB tree, built once for every Newton step."""

    def __init__(self, mesh: Mesh) -> None:
        try:
            import igl
        except ImportError as e:  # pragma: no cover - libigl is a core dependency
            raise MissingDependencyError(
                "libigl is needed for closest points: pip install libigl") from e
        self.v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        self.f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
        self.tree = igl.AABB()
        self.tree.init(self.v, self.f)

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest points (N, 3) and their face indices (N,)."""
        _, idx, c = self.tree.squared_distance(self.v, self.f, np.ascontiguousarray(points))
        return np.asarray(c, dtype=np.float64), np.asarray(idx, dtype=np.int64).ravel()


def normal_targets(sub: Subdivision, ssp_targets: np.ndarray, original: Mesh,
                   iterations: int = 4, tolerance: float = 1e-7) -> tuple[np.ndarray, float]:
    """Targets on the original surface along each subdivided vertex's normal.

    Parameters
    ----------
    sub : Subdivision
        Subdivision of the decoded base mesh (positions p and faces define the normals).
    ssp_targets : (N, 3) float64
        SSP images f(p), the starting points and the fallback.
    original : Mesh
        The original surface, in the same frame as ``sub``.
    iterations : int
        Newton steps.
    tolerance : float
        Largest distance from the surface, in the frame's units, counted as a hit.

    Returns
    -------
    targets : (N, 3) float64
        ``p + t n``.
    hit_fraction : float
        Share of vertices whose normal line met the surface (the rest use ``t0``).
    """
    p = sub.vertices
    n = vertex_normals(p, sub.faces)
    d = np.asarray(ssp_targets, dtype=np.float64) - p
    t0 = np.einsum("ij,ij->i", d, n)
    fn, _ = face_normals(original.vertices, original.faces)
    surface = _Surface(original)
    h = float(np.mean(np.linalg.norm(p[sub.faces[:, 0]] - p[sub.faces[:, 1]], axis=1)))
    limit = np.maximum(np.linalg.norm(d, axis=1), 2.0 * h)
    t = t0.copy()
    ok = np.ones(len(p), dtype=bool)
    for _ in range(iterations):
        q = p + t[:, None] * n
        c, idx = surface.closest(q)
        m = fn[idx]
        mn = np.einsum("ij,ij->i", m, n)
        sd = np.einsum("ij,ij->i", m, q - c)
        good = np.abs(mn) >= 0.2
        step = np.where(good, sd / np.where(good, mn, 1.0), 0.0)
        t = t - step
        ok &= good
    q = p + t[:, None] * n
    c, _ = surface.closest(q)
    ok &= np.linalg.norm(q - c, axis=1) <= tolerance
    ok &= np.abs(t - t0) <= limit
    t = np.where(ok, t, t0)
    return p + t[:, None] * n, float(ok.mean()) if len(ok) else 1.0
