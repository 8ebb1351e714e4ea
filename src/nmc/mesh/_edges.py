"""Half-edge grouping by undirected edge, shared by the manifold split and crack closing."""

from __future__ import annotations

import numpy as np


def edge_groups(faces: np.ndarray, nv: int):
    """Half-edges sorted by undirected edge.

    Half-edge ``h = 3 f + k`` of face ``f`` runs from corner ``k`` to corner ``k + 1``.

    Parameters
    ----------
    faces : (F, 3) int64
    nv : int
        Number of vertices (the sort key is ``min * nv + max``).

    Returns
    -------
    order : (3F,) int64
        Half-edges sorted by (undirected edge key, half-edge index).
    starts, counts : (E,) int64
        Where each edge's run starts in ``order``, and its length (faces on the edge).
    edge_of : (3F,) int64
        Edge of every half-edge, edges numbered by ascending key.
    u, w : (3F,) int64
        Start and end vertex of every half-edge.
    """
    u = faces.ravel()
    w = faces[:, [1, 2, 0]].ravel()
    key = np.minimum(u, w) * np.int64(max(nv, 1)) + np.maximum(u, w)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.ones(len(ks), dtype=bool)
    start[1:] = ks[1:] != ks[:-1]
    starts = np.flatnonzero(start)
    counts = np.diff(np.append(starts, len(ks)))
    edge_sorted = np.cumsum(start) - 1
    edge_of = np.empty(len(ks), dtype=np.int64)
    edge_of[order] = edge_sorted
    return order, starts, counts, edge_of, u, w
