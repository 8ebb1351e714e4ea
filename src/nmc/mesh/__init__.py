"""Mesh container, I/O, inspection and cleaning."""

from nmc.mesh.core import Frame, Mesh, bbox_frame

__all__ = ["Frame", "Mesh", "bbox_frame"]
