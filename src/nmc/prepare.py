"""The one input path of every encoder: validate, normalize, make manifold (paper §3.3, §3.5).

Every mesh that nmc codes or remeshes goes through :func:`prepare_input` exactly once::

    mesh --validate--> (faces present, indices in range, referenced coordinates finite)
         --normalize--> unit frame: largest bounding-box side 1, stored as (center, scale)
         --make manifold (nmc.mesh.manifold)--> split non-manifold edges and vertices

The frame is the one written to the file header; the manifold mesh in that frame is what the SSP
decimation, the targets and the neural field's plane term see. ``split`` tells the decoder to
close the seams the split opened. Baselines that code the input as it is (QS-DRC, Draco) ask for
the validation and the frame only (``manifold=False``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from nmc.errors import EmptyMeshError, InvalidCoordinatesError, InvalidFaceIndexError
from nmc.mesh.core import Frame, Mesh, bbox_frame

__all__ = ["Prepared", "prepare_input", "validate_mesh"]


@dataclass(frozen=True)
class Prepared:
    """A validated input, its unit frame and its manifold form.

    Attributes
    ----------
    mesh : Mesh
        The input, in its own units (what metrics and the Draco baseline compare against).
    frame : Frame
        ``unit = frame.apply(mesh.vertices)`` has its largest bounding-box side 1.
    unit : Mesh
        The input in the unit frame, made manifold (with ``manifold=False``: only normalized).
    split : bool
        Whether non-manifold edges or vertices were split (the decoder closes the seams).
    manifold_info : ManifoldInfo or None
        What :func:`nmc.mesh.manifold.make_manifold` changed (None with ``manifold=False``).
    """

    mesh: Mesh
    frame: Frame
    unit: Mesh
    split: bool
    manifold_info: Any = None


def validate_mesh(mesh: Mesh) -> None:
    """Raise a clear :class:`~nmc.errors.MeshError` if ``mesh`` cannot be coded.

    Checks that there are faces, that every face index is a vertex, and that every vertex a face
    uses has finite coordinates.
    """
    if mesh.n_faces == 0:
        raise EmptyMeshError("the mesh has no faces; nothing to compress")
    if mesh.faces.min() < 0 or mesh.faces.max() >= mesh.n_vertices:
        raise InvalidFaceIndexError(
            f"face indices must lie in [0, {mesh.n_vertices}); fix the mesh's faces")
    if not np.isfinite(mesh.vertices[np.unique(mesh.faces)]).all():
        raise InvalidCoordinatesError(
            "the mesh has NaN or infinite vertex coordinates; remove or fix those vertices")


def prepare_input(mesh: Mesh | Prepared, *, manifold: bool = True) -> Prepared:
    """Validate ``mesh``, compute its unit frame and (``manifold``) make it manifold, once.

    A :class:`Prepared` given back is returned as it is (when it already holds what is asked).

    Parameters
    ----------
    mesh : Mesh or Prepared
        (V, 3) vertices and (F, 3) faces in the input's units.
    manifold : bool
        Split non-manifold edges and vertices (every encoder on a remesh needs it).

    Returns
    -------
    Prepared
    """
    if isinstance(mesh, Prepared):
        if mesh.manifold_info is not None or not manifold:
            return mesh
        mesh = mesh.mesh
    validate_mesh(mesh)
    frame = bbox_frame(mesh.vertices, mesh.faces)
    unit = Mesh(frame.apply(mesh.vertices), mesh.faces)
    if not manifold:
        return Prepared(mesh, frame, unit, False, None)
    from nmc.mesh.manifold import make_manifold

    unit, info = make_manifold(unit)
    return Prepared(mesh, frame, unit, info.n_added_vertices > 0, info)
