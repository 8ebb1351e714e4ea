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
