"""QSlim decimation with successive self-parameterization, and its point maps (paper §3.1, §3.3).

Public API::

    decimate(vertices, faces, *, target_vertices=None, target_faces=None, cost="qslim",
             config=SSPConfig(), progress=False, callback=None) -> Decimation
    decimate_ladder(vertices, faces, counts, ...) -> {count: Decimation}   one run, every count
    coarse_to_fine(dec, coarse_face, barycentric) -> MappedPoints
    fine_to_coarse(dec, fine_face, barycentric) -> MappedPoints
    record_uv_areas(dec) -> (pre, post)       signed UV areas of every record's faces
"""

from nmc.decimate.query import (
    CLAMP_TOLERANCE,
    MappedPoints,
    coarse_points,
    coarse_to_fine,
    fine_points,
    fine_to_coarse,
    vertex_queries,
)
from nmc.decimate.ssp import (
    Decimation,
    SSPConfig,
    clean_for_decimation,
    decimate,
    decimate_ladder,
    record_uv_areas,
    split_nonmanifold_vertices,
    warmup,
)

__all__ = [
    "CLAMP_TOLERANCE",
    "Decimation",
    "MappedPoints",
    "SSPConfig",
    "clean_for_decimation",
    "coarse_points",
    "coarse_to_fine",
    "decimate",
    "decimate_ladder",
    "fine_points",
    "fine_to_coarse",
    "record_uv_areas",
    "split_nonmanifold_vertices",
    "vertex_queries",
    "warmup",
]
