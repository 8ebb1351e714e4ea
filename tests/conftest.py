"""Shared fixtures: small procedural meshes, and access to ../shared (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nmc.example import grid_faces

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def shared_path(*parts: str) -> Path:
    """Path under ../shared, or skip the test with a clear reason if it is not there."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"needs {p} (the project's ../shared data folder), which is absent here")
    return p


@pytest.fixture
def shared():
    return shared_path


def rewrite(data: bytes, extra: dict | None = None, minor: int | None = None,
            drop: tuple[str, ...] = (), sections: dict | None = None) -> bytes:
    """``data`` rewritten: header entries ``extra`` set and those named in ``drop`` removed,
    section payloads replaced by ``sections`` ({SectionId: bytes}), and format minor ``minor``
    written into the preamble (its header CRC recomputed)."""
    import struct
    import zlib

    from nmc.bitstream.container import read_container, write_container

    c = read_container(data)
    h = c.header
    kv = {k: v for k, v in {**h.extra, **(extra or {})}.items() if k not in drop}
    h = type(h)(**{**{k: getattr(h, k) for k in h.__dataclass_fields__}, "extra": kv})
    new = sections or {}
    out = bytearray(write_container(h, [(x.id, new.get(x.id, x.payload)) for x in c.sections]))
    if minor is not None:
        out[5] = minor
        hsize = struct.unpack_from("<I", out, 8)[0]
        struct.pack_into("<I", out, 14,
                         zlib.crc32(bytes(out[18:18 + hsize]), zlib.crc32(bytes(out[:14]))))
    return bytes(out)


def torus(nu: int = 24, nv: int = 16, twist: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A closed rippled torus: (nu * nv, 3) float64 vertices, (2 nu nv, 3) int64 faces.

    The tube radius is ``0.35 + 0.05 sin(5 u) cos(twist v)`` (``twist = 0``: rings only).
    """
    u = 2 * np.pi * np.arange(nu) / nu
    v = 2 * np.pi * np.arange(nv) / nv
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = 0.35 + 0.05 * np.sin(5 * uu) * np.cos(twist * vv)
    pts = np.stack([(1 + r * np.cos(vv)) * np.cos(uu), (1 + r * np.cos(vv)) * np.sin(uu),
                    r * np.sin(vv)], -1).reshape(-1, 3)
    return pts, grid_faces(nu, nv, closed=True)


def icosphere(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A closed unit icosphere, (V, 3) float64 and (F, 3) int64, built without any library."""
    t = (1.0 + 5 ** 0.5) / 2.0
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
        dtype=np.float64,
    )
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
        dtype=np.int64,
    )
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = v[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inv.reshape(3, -1).T + len(v)
        v = np.vstack([v, mid])
        a, b, c = f.T
        f = np.concatenate(
            [np.c_[a, m[:, 0], m[:, 2]], np.c_[b, m[:, 1], m[:, 0]],
             np.c_[c, m[:, 2], m[:, 1]], m]
        )
    return v, f


@pytest.fixture
def sphere():
    return icosphere(2)
