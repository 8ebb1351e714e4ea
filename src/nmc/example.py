"""The built-in example mesh: a deterministic, detailed procedural surface.

A torus whose surface is displaced along its normal by relief at three scales — broad lobes, medium
ridges and fine ripples — so that decimation loses detail that a displacement field has to restore.
It needs no file and is bit-identical on every run (pure float64 numpy, no random state).
"""

from __future__ import annotations

import numpy as np

from nmc.mesh.core import Mesh

#: Grid resolutions (around the ring, around the tube); faces = 2 * nu * nv.
RESOLUTIONS = {
    "small": (96, 48),  # 9,216 faces, for tests
    "default": (384, 192),  # 147,456 faces
    "huge": (1448, 724),  # 2,096,704 faces, for scale benchmarks
}


def _relief(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Normal displacement at torus parameters ``u`` (ring) and ``v`` (tube), both in [0, 2π)."""
    broad = 0.06 * np.sin(3 * u) * np.cos(2 * v) + 0.04 * np.cos(5 * u + v)
    ridges = 0.018 * np.sin(17 * u + 3 * v) * (0.5 + 0.5 * np.cos(2 * u))
    ripples = 0.006 * np.sin(53 * u - 7 * v) + 0.004 * np.sin(31 * v + 11 * u)
    # a few localized bumps at fixed places
    bumps = np.zeros_like(u)
    for cu, cv, amp in ((0.7, 1.1, 0.05), (2.9, 4.0, -0.04), (4.4, 2.2, 0.045), (5.6, 5.3, 0.035)):
        du = np.angle(np.exp(1j * (u - cu)))
        dv = np.angle(np.exp(1j * (v - cv)))
        bumps += amp * np.exp(-(du**2 + dv**2) / 0.02)
    return broad + ridges + ripples + bumps


def grid_faces(nu: int, nv: int, closed: bool = False) -> np.ndarray:
    """Triangles of an ``nu x nv`` vertex grid (vertex ``i * nv + j``), two per cell.

    ``closed``: the grid wraps in both directions (a torus, ``2 nu nv`` faces); otherwise it is
    an open patch of ``2 (nu - 1)(nv - 1)`` faces. Cell ``(i, j)`` with corners ``a = (i, j)``,
    ``b = (i+1, j)``, ``c = (i+1, j+1)``, ``d = (i, j+1)`` gives ``(a, b, c)``, listed for all cells
    first, then ``(a, c, d)``: (F, 3) int64.
    """
    cu, cv = (nu, nv) if closed else (nu - 1, nv - 1)
    i, j = np.meshgrid(np.arange(cu), np.arange(cv), indexing="ij")
    i1, j1 = (i + 1) % nu, (j + 1) % nv
    a, b, c, d = i * nv + j, i1 * nv + j, i1 * nv + j1, i * nv + j1
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)]).astype(np.int64)


def example_mesh(resolution: str = "default") -> Mesh:
    """The built-in example: a torus with multi-scale relief.

    Parameters
    ----------
    resolution : {"default", "small"}
        ``"default"`` has 73,728 vertices and 147,456 faces; ``"small"`` 4,608 and 9,216.

    Returns
    -------
    Mesh
        Closed, manifold, genus 1, consistently oriented (outward normals).
    """
    if resolution not in RESOLUTIONS:
        from nmc.errors import ConfigError

        raise ConfigError(
            f"unknown example resolution {resolution!r}; choose one of {sorted(RESOLUTIONS)}"
        )
    nu, nv = RESOLUTIONS[resolution]
    ring, tube = 1.0, 0.42
    u = np.arange(nu) * (2 * np.pi / nu)
    v = np.arange(nv) * (2 * np.pi / nv)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = tube * (1.0 + _relief(uu, vv))
    cu, su, cv, sv = np.cos(uu), np.sin(uu), np.cos(vv), np.sin(vv)
    x = (ring + r * cv) * cu
    y = (ring + r * cv) * su
    z = r * sv
    vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    return Mesh(vertices, grid_faces(nu, nv, closed=True))
