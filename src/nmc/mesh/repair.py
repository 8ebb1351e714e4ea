"""One repair entry point: clean-up and manifold split in the order the compressor needs.

The encoder's decimation (successive self-parameterization, paper Sec. 3.1) flattens one-rings,
so it needs an edge- and vertex-manifold, consistently oriented mesh; limitation 3 of Sec. 5
proposes to split a non-manifold mesh into manifold pieces, which :mod:`nmc.mesh.manifold` does.
:func:`repair` runs, in this order:

1. *merge duplicate vertices* (optional, :attr:`RepairConfig.merge_duplicate_vertices`): vertices
   with bit-identical positions become the first of them. Needed for triangle soups such as STL
   (V = 3 F); off by default because compress keeps the input's vertices apart. It runs first
   because merging can create non-manifold edges that the split below must see.
2. *drop zero-area faces* (optional, :attr:`RepairConfig.remove_zero_area_faces`, with the
   tolerance of :data:`nmc.mesh.inspect.DEGENERATE_AREA_REL_TOL`): off by default, because the
   decimation collapses such faces itself.
3. *drop repeated-index and duplicate faces* (the first of a duplicate set is kept),
4. *orient* every component consistently (the minority of faces is flipped),
5. *split* non-manifold edges and vertices (:func:`nmc.mesh.manifold.make_manifold`),
6. *drop unreferenced vertices* (the output holds only vertices that faces use).

Steps 3-6 are :func:`nmc.mesh.manifold.make_manifold`, which is what ``nmc compress`` has always
applied (to the mesh in its unit frame). With the default :class:`RepairConfig`,
``repair(mesh)[0]`` is bit-identical to ``make_manifold(mesh)[0]``, and ``report.manifold`` is
the :class:`~nmc.mesh.manifold.ManifoldInfo` it returns; the encoder's input path may call either,
and should call :func:`repair` when it wants the counts of every step (or the optional steps) in
one :class:`RepairReport`. :func:`nmc.mesh.inspect.clean_mesh` remains the lower-level tool for
steps 1-3 and 6 with index maps. After :func:`repair` the decimation (:mod:`nmc.decimate`) still
welds vertices that an edge of zero length joins; that is part of decimation, not of repair.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from nmc.errors import ConfigError
from nmc.mesh.core import Mesh
from nmc.mesh.inspect import DEGENERATE_AREA_REL_TOL, clean_mesh, size_change
from nmc.mesh.manifold import ManifoldConfig, ManifoldInfo, make_manifold

__all__ = ["RepairConfig", "RepairReport", "repair"]


@dataclass(frozen=True)
class RepairConfig:
    """Options of :func:`repair` (the defaults are what ``nmc compress`` does)."""

    merge_duplicate_vertices: bool = False
    """Step 1: merge vertices with bit-identical positions (``-0.0 == 0.0``)."""
    remove_zero_area_faces: bool = False
    """Step 2: drop faces with ``|(b - a) x (c - a)| <= area_rel_tol * bbox_diagonal**2``."""
    area_rel_tol: float = DEGENERATE_AREA_REL_TOL
    """Tolerance of step 2."""
    manifold: ManifoldConfig = field(default_factory=ManifoldConfig)
    """Options of steps 3-5."""


@dataclass
class RepairReport:
    """What :func:`repair` changed.

    Attributes
    ----------
    n_vertices_in, n_faces_in, n_vertices_out, n_faces_out : int
    n_merged_vertices : int
        Step 1: vertices merged into an earlier one with the same position.
    n_removed_zero_area : int
        Step 2: faces dropped (repeated-index faces found here are counted here too).
    n_removed_unreferenced : int
        Step 6: input vertices that no face uses after steps 1-3 (merged copies not counted).
    manifold : ManifoldInfo
        Steps 3-5 (its ``n_dropped_faces`` counts step 3).
    vertex_source : (V_out,) int64
        Input vertex of each output vertex (with merging: the first vertex at that position).
    face_source : (F_out,) int64
        Input face of each output face.
    flipped : (F_out,) bool
        Output faces whose winding is the reverse of their input face.
    """

    n_vertices_in: int
    n_faces_in: int
    n_vertices_out: int
    n_faces_out: int
    n_merged_vertices: int
    n_removed_zero_area: int
    n_removed_unreferenced: int
    manifold: ManifoldInfo = field(repr=False)
    vertex_source: np.ndarray = field(repr=False)
    face_source: np.ndarray = field(repr=False)
    flipped: np.ndarray = field(repr=False)

    @property
    def changed(self) -> bool:
        """Whether the output differs from the input in anything but unreferenced vertices."""
        m = self.manifold
        return bool(self.n_merged_vertices or self.n_removed_zero_area or m.n_dropped_faces
                    or m.n_flipped_faces or m.n_added_vertices or m.n_orientation_cuts)

    def to_dict(self) -> dict:
        """JSON-ready counts (the index maps are left out)."""
        d = {k: v for k, v in asdict(self).items()
             if k not in ("manifold", "vertex_source", "face_source", "flipped")}
        d["manifold"] = self.manifold.to_dict()
        return d


def repair(mesh: Mesh, config: RepairConfig | None = None) -> tuple[Mesh, RepairReport]:
    """Make a mesh edge- and vertex-manifold and consistently oriented (steps in module doc).

    Parameters
    ----------
    mesh : Mesh
        vertices (V, 3) float64, faces (F, 3) int64 with valid indices.
    config : RepairConfig, optional

    Returns
    -------
    Mesh
        (V_out, 3) vertices (copies of input positions), (F_out, 3) faces.
    RepairReport
        Counts of every step, and the input vertex / face of each output vertex / face.

    Raises
    ------
    InvalidFaceIndexError
        A face index outside the vertex array.
    NonManifoldError
        ``config.manifold.non_orientable == "raise"`` and a component is not orientable.
    ConfigError
        An option out of range.
    """
    cfg = config or RepairConfig()
    if not cfg.area_rel_tol >= 0:
        raise ConfigError(f"area_rel_tol must be >= 0, got {cfg.area_rel_tol!r}")
    nv_in, nf_in = mesh.n_vertices, mesh.n_faces
    vmap_in = np.arange(nv_in, dtype=np.int64)  # input vertex of each vertex entering step 3
    fmap_in = np.arange(nf_in, dtype=np.int64)
    n_merged = n_zero = 0
    work = mesh
    if cfg.merge_duplicate_vertices or cfg.remove_zero_area_faces:
        work, cr = clean_mesh(
            mesh,
            remove_unreferenced=False,
            remove_degenerate=cfg.remove_zero_area_faces,
            remove_duplicate_faces=False,
            merge_duplicate_vertices=cfg.merge_duplicate_vertices,
            area_rel_tol=cfg.area_rel_tol,
        )
        vmap_in, fmap_in = cr.kept_vertices, cr.kept_faces
        n_merged, n_zero = cr.n_merged_vertices, cr.n_removed_degenerate
    out, info = make_manifold(work, cfg.manifold)
    sm = info.split_map
    used = np.zeros(work.n_vertices, dtype=bool)
    used[work.faces[sm.face_source].ravel()] = True
    report = RepairReport(
        **size_change(mesh, out),
        n_merged_vertices=n_merged,
        n_removed_zero_area=n_zero,
        n_removed_unreferenced=int(work.n_vertices - np.count_nonzero(used)),
        manifold=info,
        vertex_source=vmap_in[sm.vertex_source],
        face_source=fmap_in[sm.face_source],
        flipped=sm.flipped.copy(),
    )
    return out, report
