"""The QS-DRC codec (CodecKind.DRACO): the tuned QSlim + Draco baseline inside an ``.nmc`` file.

The grid search of :mod:`nmc.baselines.qsdrc` (paper §4, "Baselines") runs on the input as it is,
with the budget minus the container's own overhead, so the whole file fits. The file holds the
Draco mesh in BASE_MESH and nothing else; it has a single level.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from nmc.bitstream.container import Container, Header, write_container
from nmc.bitstream.ids import BaseMeshCoding, CodecKind, SectionId
from nmc.codecs.base import Codec, Encoded
from nmc.errors import ConfigError, CorruptFileError
from nmc.mesh.core import Mesh

__all__ = ["DracoCodec", "DracoParams", "encode_draco", "qsdrc_search"]


@dataclass(frozen=True)
class DracoParams:
    """What the QS-DRC codec is asked for."""

    budget_bytes: int
    """Bytes of the whole ``.nmc`` file."""
    seed: int = 0
    """Seed of the search metric's samples."""
    search_samples: int = 100_000
    """Samples per direction of the metric that ranks grid configurations."""


def qsdrc_search(mesh: Mesh, *, seed: int = 0, search_samples: int = 100_000,
                 progress: bool = False):
    """A :class:`~nmc.baselines.QSDRCSearch` for ``mesh`` (reusable across budgets)."""
    from nmc.baselines import QSDRCConfig, QSDRCSearch

    cfg = QSDRCConfig(seed=seed, search_samples=search_samples, samples=search_samples)
    return QSDRCSearch(mesh, cfg, progress=progress)


def _header(bits: int) -> Header:
    return Header(codec=CodecKind.DRACO, base_mesh_coding=BaseMeshCoding.DRACO,
                  base_mesh_bits=bits)


class DracoCodec(Codec):
    """A plain Draco mesh (QSlim-decimated, grid-searched bits) in the BASE_MESH section."""

    kind = CodecKind.DRACO
    name = "draco"

    def encode(self, remesher: Any, params: DracoParams, *, progress: bool = False,
               search: Any = None, grid: str = "full") -> Encoded:
        """Run the QS-DRC grid on ``remesher.mesh`` (the input in its units) for the budget.

        ``search`` (from :func:`qsdrc_search`) reuses decimations and scores across budgets.
        Raises :class:`~nmc.errors.BudgetError` when no configuration fits. ``grid="top"``: the
        reduced grid of :meth:`~nmc.baselines.QSDRCSearch.run`.
        """
        return self.encode_mesh(remesher.mesh, params, progress=progress, search=search,
                                grid=grid)

    def encode_mesh(self, mesh: Mesh, params: DracoParams, *, progress: bool = False,
                    search: Any = None, grid: str = "full") -> Encoded:
        """:meth:`encode` on a mesh given directly (no remesher needed)."""
        t0 = time.perf_counter()
        overhead = len(write_container(_header(0), [(SectionId.BASE_MESH, b"")]))
        if search is None:
            search = qsdrc_search(mesh, seed=params.seed, search_samples=params.search_samples,
                                  progress=progress)
        res = search.run(params.budget_bytes - overhead, grid=grid)
        sections = [(SectionId.BASE_MESH, res.data)]
        desc = {"codec": self.name, "faces": res.faces, "vertices": res.vertices,
                "bits": res.bits, "target_fraction": res.target_fraction,
                "decimator": res.decimator}
        return self.finish(_header(res.bits), sections, desc, t0)

    def decode(self, container: Container, level: int | None, *,
               activation_bits: int | None = None) -> Mesh:
        from nmc.baselines.draco import draco_decode

        if level not in (None, 0):
            raise ConfigError("a DRACO-coded file has a single level (0)")
        try:
            return draco_decode(container.section(SectionId.BASE_MESH))
        except Exception as e:  # noqa: BLE001 - third-party decoder on untrusted bytes
            raise CorruptFileError(f"BASE_MESH does not decode: {e}") from e


#: The codec instance (also in :mod:`nmc.codecs.registry`).
CODEC = DracoCodec()


def encode_draco(mesh: Mesh, budget_bytes: int, *, seed: int = 0, search_samples: int = 100_000,
                 progress: bool = False, search: Any = None) -> Encoded:
    """The QS-DRC codec on ``mesh`` for a ``budget_bytes`` file (see :class:`DracoCodec`)."""
    return CODEC.encode_mesh(mesh, DracoParams(budget_bytes, seed, search_samples),
                             progress=progress, search=search)
