"""The light mesh container and the normalization frame shared by every stage.

A :class:`Mesh` is only two arrays; algorithms live in their own modules and take and return plain
arrays, so they can be tested and reused without this class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices : (V, 3) float64
        Vertex positions, in the order of the source (nothing merged or dropped).
    faces : (F, 3) int64
        Vertex indices of each triangle, counter-clockwise seen from outside.
    """

    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        f = np.ascontiguousarray(self.faces, dtype=np.int64).reshape(-1, 3)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def __repr__(self) -> str:
        return f"Mesh(V={self.n_vertices}, F={self.n_faces})"


@dataclass(frozen=True)
class Frame:
    """An affine frame ``x_normalized = (x - center) * scale``.

    Attributes
    ----------
    center : (3,) float64
        Centre of the bounding box of the vertices the faces use.
    scale : float
        1 / (largest side of that bounding box).
    """

    center: np.ndarray
    scale: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 3) points into the frame."""
        return (np.asarray(points, dtype=np.float64) - self.center) * self.scale

    def invert(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 3) points out of the frame back to the original units."""
        return np.asarray(points, dtype=np.float64) / self.scale + self.center


def bbox_frame(vertices: np.ndarray, faces: np.ndarray | None = None) -> Frame:
    """The frame in which the bounding box of the used vertices has largest side 1.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int, optional
        If given, only vertices referenced by a face define the box (unreferenced vertices are
        ignored, as in the paper's metric).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if faces is not None and len(faces):
        v = v[np.unique(np.asarray(faces).ravel())]
    lo, hi = v.min(axis=0), v.max(axis=0)
    side = float((hi - lo).max())
    scale = 1.0 / side if side > 0 else 1.0
    return Frame(center=(lo + hi) * 0.5, scale=scale)


def unit_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, (V, 3) float64; a vertex whose face normals sum to zero
    (or that no face uses) gets 0.

    The faces' cross products ``(v1 - v0) x (v2 - v0)`` are summed at their first corners, then
    their second, then their third, each in face order. Not :func:`nmc.wavelet.vertex_normals`:
    that one (bit-identical across decoders) gives such a vertex +z, a normal the decoder needs
    defined; here the vertex drops out instead (an image's shading, FULLRES snapping).

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int, indices ``< V``
    """
    p = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    idx = f.T.reshape(-1)  # corner 0 of every face, then corner 1, then corner 2
    n = np.stack([np.bincount(idx, np.tile(fn[:, c], 3), minlength=len(p)) for c in range(3)],
                 axis=1)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
