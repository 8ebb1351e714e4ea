"""Coding of the coarse (base) mesh, and the correspondence between its coded and original forms.

The paper (§3.2) stores the coarse mesh as raw floats; nmc codes it with Draco by default, which
costs a fraction of the bytes. Draco's edgebreaker permutes vertices and faces and moves every
vertex onto its quantization grid, so the encoder decodes the base mesh right away and works on the
*decoded* mesh from then on — exactly what the decoder will see. :func:`code_base_mesh` returns the
decoded mesh together with the map from its faces (and face corners) back to the original coarse
faces, which is what relates decoded surface points to the SSP parameterization.

Methods:

- ``draco``: Draco edgebreaker at compression level 10 with ``bits``-bit position quantization.
- ``raw``: the paper's layout, little-endian uint32 counts, float32 positions and uint32 indices.
  Order is kept exactly.
- ``predictive``: the faces alone (:func:`encode_connectivity`: nmc's valence stream of
  :mod:`nmc.coding.valence` or a Draco bitstream, whichever is smaller) and the
  positions coded by :mod:`nmc.meshcoder` with step ``2^-bits`` along each gate triangle's normal
  and ``tangent`` times that along the surface (docs/format.md §3.7). A base vertex's error along
  the surface moves where the subdivided surface is sampled, not the surface itself, and the
  displacements along the normal correct the rest, so the tangent step can be coarser than
  Draco's single grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmc.bitstream.container import pack_raw_mesh, unpack_raw_mesh
from nmc.bitstream.ids import BaseMeshCoding
from nmc.bitstream.primitives import ByteReader, ByteWriter
from nmc.coding import valence
from nmc.errors import ConfigError, CorruptFileError, GeometryError

METHODS = ("draco", "raw", "predictive")

TANGENT_EDGE_SHARE = 0.2
"""The ``predictive`` step along the surface, as a share of the base mesh's mean edge length
(:func:`predictive_tangent`; ``benchmarks/bm_base_coding.py``)."""
TANGENT_MAX = 4
"""The largest tangent factor :func:`predictive_tangent` gives. An error along the surface only
moves where a smooth surface is sampled; on a mesh so coarse that its corners are the shape
(a cube: t = 117 by the edge rule) it moves the corners."""
SNAP = False
"""Whether the ``predictive`` positions snap their normal steps to the base mesh's tangent
planes (:func:`nmc.meshcoder.code_positions`, as FULLRES does). Off: the wavelet displacements
correct the base mesh's errors anyway, and snapped bases coded slightly worse
(``benchmarks/bm_base_coding.py``)."""
MAX_PREDICTIVE_VERTICES = 1 << 26
"""Most vertices a ``predictive`` base mesh may have (docs/format.md §3.7)."""
CONNECTIVITY_BITS = 1
"""Draco quantization bits of a faces-only bitstream (:func:`encode_connectivity`)."""
_COLLAPSE_RANGE = 4096.0
_LABEL_BITS = 11
_LABEL_RANGE = 2047.0


class BaseMeshBitsError(GeometryError):
    """The Draco grid is too coarse for this base mesh: vertices collide on it, or Draco changed
    the mesh in a way that cannot be related to the coarse mesh. More base-mesh bits may help."""

#: Draco compression level used for base meshes with positions (10 = smallest).
DRACO_LEVEL = 10
CONNECTIVITY_LEVELS = (8, 10)
"""Draco compression levels :func:`encode_connectivity` tries, keeping the smaller stream. For
faces alone the standard edgebreaker (level 8) is smaller than the valence one (level 10):
13,988 against 14,083 bytes on armadillo's 99,976 faces, 950 against 978 on lucy decimated to
2,419 vertices (with positions, level 10 stays the smaller)."""


@dataclass(frozen=True)
class CodedBaseMesh:
    """A base mesh after coding and decoding.

    Attributes
    ----------
    data : bytes
        The coded base mesh, as stored in the file.
    method : str
        ``"draco"``, ``"raw"`` or ``"predictive"``.
    bits : int
        Draco quantization bits, or the predictive step's ``-log2`` (0 for raw).
    vertices : (V, 3) float64
        Decoded positions, in decoded order.
    faces : (F, 3) int64
        Decoded faces, in decoded order.
    vertex_map : (V,) int64
        Original coarse vertex of each decoded vertex (several decoded vertices may share one
        when Draco split a vertex; faces Draco dropped as degenerate have no decoded face).
    face_map : (F,) int64
        Original coarse face of each decoded face.
    face_rotation : (F,) int64
        Decoded corner ``c`` of face ``j`` is original corner ``(c + face_rotation[j]) % 3`` of
        ``face_map[j]``.
    """

    data: bytes
    method: str
    bits: int
    vertices: np.ndarray
    faces: np.ndarray
    vertex_map: np.ndarray
    face_map: np.ndarray
    face_rotation: np.ndarray

    @property
    def coding(self) -> BaseMeshCoding:
        """The header's ``base_mesh_coding`` of this base mesh (VALENCE: a ``predictive`` one
        whose faces are a valence stream)."""
        if self.method == "raw":
            return BaseMeshCoding.RAW_F32
        if self.method == "draco":
            return BaseMeshCoding.DRACO
        return (BaseMeshCoding.VALENCE if connectivity_coding(self.data[5:])
                == BaseMeshCoding.VALENCE else BaseMeshCoding.PREDICTIVE)

    def to_original_barycentric(self, face: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray,
                                                                                   np.ndarray]:
        """Express points given in decoded faces in the original coarse faces.

        Parameters
        ----------
        face : (N,) int
            Decoded face indices.
        bary : (N, 3) float
            Barycentric coordinates in the decoded corner order.

        Returns
        -------
        original_face : (N,) int64
        original_bary : (N, 3) float64
        """
        rot = self.face_rotation[face]
        out = np.empty_like(np.asarray(bary, dtype=np.float64))
        rows = np.arange(len(face))
        for c in range(3):
            out[rows, (c + rot) % 3] = bary[:, c]
        return self.face_map[face], out


def encode_raw(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Raw layout: ``uint32 V, uint32 F, float32[V*3], uint32[F*3]`` (docs/format.md §3.1)."""
    return pack_raw_mesh(vertices, faces, BaseMeshCoding.RAW_F32)


def decode_raw(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`encode_raw`; raises CorruptFileError on inconsistent lengths."""
    return unpack_raw_mesh(data, BaseMeshCoding.RAW_F32)


def encode_draco(vertices: np.ndarray, faces: np.ndarray, bits: int,
                 quantization_range: float | None = None, level: int = DRACO_LEVEL) -> bytes:
    """Draco edgebreaker bytes of a mesh at ``bits``-bit quantization and compression ``level``
    (``quantization_range``: a fixed grid of that range from the origin instead of the mesh's
    bounding box)."""
    import DracoPy

    if not 1 <= bits <= 30:
        raise ConfigError(f"Draco quantization bits must be in 1..30, got {bits}")
    grid = {} if quantization_range is None else {
        "quantization_range": quantization_range,
        "quantization_origin": np.zeros(3, np.float32)}
    return bytes(DracoPy.encode(
        np.ascontiguousarray(vertices, dtype=np.float32),
        np.ascontiguousarray(faces, dtype=np.uint32),
        quantization_bits=int(bits),
        compression_level=int(level),
        **grid,
    ))


def decode_draco(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Decode Draco mesh bytes to float64 vertices and int64 faces; CorruptFileError if invalid."""
    import DracoPy

    try:
        mesh = DracoPy.decode(bytes(data))
    except Exception as exc:  # DracoPy raises its own types on junk
        raise CorruptFileError(f"the base mesh is not valid Draco data ({exc})") from None
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    points = np.asarray(mesh.points, dtype=np.float64).reshape(-1, 3)
    if len(faces) == 0 or len(points) == 0:
        raise CorruptFileError("the Draco base mesh has no faces")
    return points, faces


def _index_coords(n: int) -> np.ndarray:
    """(n, 3) float32: vertex ``i`` at ``(i mod 2^10, (i >> 10) mod 2^10, i >> 20)``."""
    i = np.arange(n, dtype=np.int64)
    return np.stack([i & 1023, (i >> 10) & 1023, i >> 20], axis=1).astype(np.float32)


def encode_connectivity(faces: np.ndarray, n_vertices: int) -> tuple[bytes, np.ndarray,
                                                                       np.ndarray]:
    """The faces alone as the smallest of a valence stream (docs/format.md §12.5) and Draco
    bitstreams (§12.1).

    The valence stream (:func:`nmc.coding.valence.encode`) takes oriented manifold meshes; it
    is decoded once and must give the encoder's faces.
    For the Draco streams every position is quantized onto one grid point
    (:data:`CONNECTIVITY_BITS` bit over a range of 2^12, vertex ``i`` placed at its index spread
    over three axes so that Draco merges no two vertices); the decoded order of the vertices
    comes from a second encoding of the same faces at the same compression level with the index
    coordinates kept exactly (11 bits over a range of 2047), and both must decode to the same
    faces. Each level of :data:`CONNECTIVITY_LEVELS` is tried. The smallest stream is kept (the
    valence stream on a tie); :func:`connectivity_coding` tells which it is.

    Parameters
    ----------
    faces : (F, 3) int
    n_vertices : int

    Returns
    -------
    data : bytes
        The stored bitstream.
    faces : (F', 3) int64
        The faces in the order (and corner rotation) the decoder gives them.
    source : (V',) int64
        The input vertex of each decoded vertex (unreferenced vertices are not coded).

    Raises
    ------
    GeometryError
        When no coder takes the faces: not manifold for the valence stream, and at every level
        Draco refuses them or its order depends on the positions.
    """
    f = np.asarray(faces, dtype=np.int64)
    best, refused = None, None
    try:
        coded = valence.encode(f, int(n_vertices))
        if np.array_equal(valence.decode(coded[0])[0], coded[1]):  # as Draco's are checked
            best = coded
    except valence.ValenceError:
        pass
    pts = _index_coords(int(n_vertices))
    for level in CONNECTIVITY_LEVELS:
        try:
            data = encode_draco(pts, f, CONNECTIVITY_BITS, _COLLAPSE_RANGE, level)
            if best is not None and len(data) >= len(best[0]):
                continue
            labelled = encode_draco(pts, f, _LABEL_BITS, _LABEL_RANGE, level)
        except Exception as e:  # noqa: BLE001 - DracoPy rejects some meshes
            refused = e
            continue
        pts1, df = decode_draco(data)
        lab, df2 = decode_draco(labelled)
        if len(pts1) != len(lab) or not np.array_equal(df, df2):
            continue
        li = np.rint(lab).astype(np.int64)
        best = (data, df, li[:, 0] + (li[:, 1] << 10) + (li[:, 2] << 20))
    if best is None and refused is not None:
        raise GeometryError(f"Draco cannot code this mesh's faces: {refused}") from refused
    if best is None:
        raise GeometryError("Draco's connectivity order depends on the positions here; "
                            "these faces cannot be coded apart from their positions")
    return best


def connectivity_coding(data: bytes) -> BaseMeshCoding:
    """VALENCE for a valence stream (it starts with :data:`nmc.coding.valence.MAGIC`), else
    DRACO."""
    return (BaseMeshCoding.VALENCE if bytes(data[:len(valence.MAGIC)]) == valence.MAGIC
            else BaseMeshCoding.DRACO)


def decode_connectivity(data: bytes | memoryview, coding: BaseMeshCoding
                        ) -> tuple[np.ndarray, int]:
    """The faces ``(F, 3)`` int64 and the vertex count of a connectivity stream: a valence
    stream for ``coding`` VALENCE, a Draco bitstream otherwise (its positions ignored)."""
    if coding == BaseMeshCoding.VALENCE:
        return valence.decode(data)
    pts, faces = decode_draco(bytes(data))
    return faces, len(pts)


def predictive_tangent(vertices: np.ndarray, faces: np.ndarray, bits: int) -> int:
    """The tangent factor ``t`` (1..:data:`TANGENT_MAX`) that makes the step along the surface,
    ``t * 2^-bits``, :data:`TANGENT_EDGE_SHARE` of the mean edge length of the faces ``(F, 3)``
    over ``vertices (V, 3)``: a coarser mesh takes a coarser step."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    edge = np.linalg.norm(v[np.roll(f, -1, axis=1)] - v[f], axis=2)
    t = round(TANGENT_EDGE_SHARE * float(edge.mean()) * 2.0 ** bits) if edge.size else 1
    return int(min(max(t, 1), TANGENT_MAX))


def encode_predictive(vertices: np.ndarray, faces: np.ndarray, bits: int,
                      tangent: int | None = None) -> tuple[bytes, np.ndarray, np.ndarray,
                                                           np.ndarray]:
    """The ``predictive`` BASE_MESH payload (docs/format.md §3.7).

    Layout: ``u8 tangent``, ``u32`` connectivity length, the connectivity
    (:func:`encode_connectivity`), then the positions as a GEOMETRY payload of
    :func:`nmc.meshcoder.pack_residuals` (multi-parallelogram prediction, gate frame, step
    ``h = 2^-bits``, ``tangent * h`` along the surface; None: :func:`predictive_tangent`).

    Returns ``(data, decoded vertices (V', 3) float64, decoded faces (F', 3) int64,
    source (V',) int64)``; the decoded vertices are those :func:`decode_base_mesh` gives.
    """
    from nmc.mesh.core import unit_normals
    from nmc.meshcoder import code_positions, pack_residuals, traverse

    if not 1 <= bits <= 30:
        raise ConfigError(f"predictive base-mesh bits must be in 1..30, got {bits}")
    if tangent is None:
        tangent = predictive_tangent(vertices, faces, bits)
    if not 1 <= tangent <= 255:
        raise ConfigError(f"the base-mesh tangent factor must be in 1..255, got {tangent}")
    conn, df, source = encode_connectivity(faces, len(vertices))
    trav = traverse(df, len(source))
    target = np.asarray(vertices, dtype=np.float64)[source]
    pos, q = code_positions(trav, 2.0 ** -bits, float(tangent), target=target, frame="gate",
                            predictor="multi",
                            normal=unit_normals(target, df) if SNAP else None)
    w = ByteWriter()
    w.u8(int(tangent))
    w.u32(len(conn))
    w.raw(conn)
    w.raw(pack_residuals(trav, q))
    return w.getvalue(), pos, df, source


def decode_predictive(data: bytes, bits: int, coding: BaseMeshCoding = BaseMeshCoding.PREDICTIVE
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`encode_predictive`: (V, 3) float64 and (F, 3) int64 (``coding``
    VALENCE: the connectivity is a valence stream)."""
    from nmc.meshcoder import decode_positions

    if not 1 <= bits <= 30:
        raise CorruptFileError(f"predictive base mesh with {bits} bits (1..30)")
    r = ByteReader(data, "BASE_MESH")
    tangent = r.u8()
    if tangent < 1:
        raise CorruptFileError("BASE_MESH: tangent factor 0")
    faces, nv = decode_connectivity(r.raw(r.u32()), coding)
    if nv > MAX_PREDICTIVE_VERTICES:
        raise CorruptFileError(f"BASE_MESH: {nv} vertices; the format allows "
                               f"{MAX_PREDICTIVE_VERTICES}")
    if faces.min() < 0 or faces.max() >= nv:
        raise CorruptFileError("BASE_MESH face indices out of range")
    pos = decode_positions(faces, nv, r.rest(), 2.0 ** -bits, float(tangent),
                           predictor="multi", frame="gate")
    return pos, faces


def decode_base_mesh(data: bytes, method: str, bits: int = 0,
                     coding: BaseMeshCoding = BaseMeshCoding.PREDICTIVE
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Decode a stored base mesh: (V, 3) float64 and (F, 3) int64 in stored order (``bits``: the
    header's ``base_mesh_bits``, and ``coding``: PREDICTIVE or VALENCE, used by ``predictive``)."""
    if method == "draco":
        return decode_draco(data)
    if method == "raw":
        return decode_raw(data)
    if method == "predictive":
        return decode_predictive(data, bits, coding)
    raise CorruptFileError(f"unknown base-mesh method {method!r}")


def code_base_mesh(vertices: np.ndarray, faces: np.ndarray, method: str = "draco",
                   bits: int = 12) -> CodedBaseMesh:
    """Code a coarse mesh, decode it, and relate the decoded mesh to the original.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (F, 3) int
    method : {"draco", "raw", "predictive"}
    bits : int
        Draco quantization bits, or the predictive step's ``-log2`` (ignored for raw).

    Returns
    -------
    CodedBaseMesh
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if method == "raw":
        data = encode_raw(v, f)
        dv, df = decode_raw(data)
        ident_v, ident_f = np.arange(len(v)), np.arange(len(f))
        return CodedBaseMesh(data, "raw", 0, dv, df, ident_v, ident_f, np.zeros(len(f), np.int64))
    if method == "predictive":
        data, dv, df, vmap = encode_predictive(v, f, bits)
        fmap, frot = _match_faces(f, df, vmap)
        return CodedBaseMesh(data, "predictive", int(bits), dv, df, vmap, fmap, frot)
    if method != "draco":
        raise ConfigError(f"base-mesh method must be one of {METHODS}, got {method!r}")
    v = separate_coincident(v, f, bits)
    data = encode_draco(v, f, bits)
    dv, df = decode_draco(data)
    if len(dv) == len(v) and len(df) == len(f):
        vmap = _match_vertices(v, f, dv, df, bits)
    elif len(dv) >= len(v) and len(df) <= len(f):
        # Draco split some vertices (non-manifold fans) and dropped faces that became
        # degenerate on its grid: every decoded vertex still sits on its original's grid cell
        # and every decoded face is an original face, which is all the SSP map needs.
        from scipy.spatial import cKDTree  # encoder only: a decode never needs scipy

        vmap = cKDTree(v).query(dv)[1].astype(np.int64)
    else:
        raise BaseMeshBitsError(
            f"Draco changed the base mesh size ({len(v)}->{len(dv)} vertices, "
            f"{len(f)}->{len(df)} faces) in a way nmc cannot relate to the coarse mesh; "
            "use more base-mesh bits"
        )
    fmap, frot = _match_faces(f, df, vmap)
    return CodedBaseMesh(data, "draco", int(bits), dv, df, vmap, fmap, frot)


def separate_coincident(vertices: np.ndarray, faces: np.ndarray, bits: int) -> np.ndarray:
    """Move vertices that share a Draco grid cell apart, so Draco keeps every vertex.

    Copies of a split non-manifold vertex (nmc.mesh.manifold) start at one position, and two
    vertices that quantize to the same grid point may be merged by Draco's encoder. Every vertex
    but the first of such a group is moved two grid steps towards the centroid of its faces (a
    change far below the base mesh's own quantization error elsewhere, and one that the encoder
    sees, since it works on the decoded base mesh).

    Returns (V, 3) float64 (the input itself when nothing coincides).
    """
    v = np.asarray(vertices, dtype=np.float64)
    lo = v.min(axis=0)
    span = float((v.max(axis=0) - lo).max())
    if not span > 0:
        return v
    step = span / ((1 << int(bits)) - 1)
    cells = np.rint((v - lo) / step).astype(np.int64)
    _, inv, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    if counts.max() <= 1:
        return v
    order = np.argsort(inv, kind="stable")
    first = np.ones(len(v), dtype=bool)
    first[order[1:]] = inv[order[1:]] != inv[order[:-1]]
    move = np.flatnonzero((counts[inv] > 1) & ~first)
    f = np.asarray(faces, dtype=np.int64)
    centroid = v[f].mean(axis=1)
    acc = np.zeros_like(v)
    cnt = np.zeros(len(v))
    for k in range(3):
        np.add.at(acc, f[:, k], centroid)
        np.add.at(cnt, f[:, k], 1.0)
    target = np.divide(acc, cnt[:, None], out=v.copy(), where=cnt[:, None] > 0)
    out = v.copy()
    d = target[move] - v[move]
    length = np.linalg.norm(d, axis=1, keepdims=True)
    unit = np.divide(d, length, out=np.zeros_like(d), where=length > 0)
    # Copies whose faces have no area (their centroid is the vertex itself) move along a fixed
    # axis, a different one and a larger step for each further copy in the group.
    flat = length[:, 0] <= 0.5 * step
    rank = np.empty(len(v), dtype=np.int64)
    rank[order] = np.arange(len(v)) - np.searchsorted(inv[order], inv[order])
    r = rank[move]
    axes = np.eye(3)[r % 3] * (1 + r // 3)[:, None]
    unit[flat] = axes[flat]
    out[move] += unit * 2.0 * step
    return out


def _face_keys(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotation-invariant oriented face keys and the rotation that puts the smallest id first."""
    rot = np.argmin(faces, axis=1)
    rows = np.arange(len(faces))
    a = faces[rows, rot]
    b = faces[rows, (rot + 1) % 3]
    c = faces[rows, (rot + 2) % 3]
    n = np.int64(n)
    return (a * n + b) * n + c, rot


def _match_faces(f: np.ndarray, df: np.ndarray, vmap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = int(max(f.max(), vmap.max())) + 1
    key_o, rot_o = _face_keys(f, n)
    key_d, rot_d = _face_keys(vmap[df], n)
    order = np.argsort(key_o)
    pos = np.searchsorted(key_o[order], key_d)
    pos = np.minimum(pos, len(order) - 1)
    ok = key_o[order][pos] == key_d
    if not ok.all():
        raise BaseMeshBitsError(
            f"{int((~ok).sum())} decoded base-mesh faces have no counterpart in the coarse mesh; "
            "use more base-mesh bits"
        )
    fmap = order[pos]
    # decoded corner rot_d <-> original corner rot_o[fmap]
    return fmap, (rot_o[fmap] - rot_d) % 3


def _match_vertices(v: np.ndarray, f: np.ndarray, dv: np.ndarray, df: np.ndarray,
                    bits: int) -> np.ndarray:
    """Original vertex of each decoded vertex (Draco moves each by at most half a grid step)."""
    extent = float((v.max(axis=0) - v.min(axis=0)).max()) or 1.0
    # The right original lies within half a grid-cell diagonal of its decoded copy; any other
    # original that close makes the match ambiguous.
    radius = 0.5 * np.sqrt(3.0) * extent / (2**bits - 1) * 1.01 + 1e-12 * extent
    from scipy.spatial import cKDTree  # encoder only: a decode never needs scipy

    dist, idx = cKDTree(v).query(dv, k=2)
    vmap = idx[:, 0].copy()
    ambiguous = dist[:, 1] <= radius
    counts = np.bincount(vmap, minlength=len(v))
    ambiguous |= counts[vmap] != 1
    if ambiguous.any():
        vmap = _resolve_by_faces(v, f, dv, df, vmap, ambiguous)
    if len(np.unique(vmap)) != len(v):
        raise BaseMeshBitsError(
            "could not relate the Draco-decoded base mesh to the coarse mesh (vertices collide on "
            "the quantization grid); use more base-mesh bits"
        )
    return vmap


def _resolve_by_faces(v, f, dv, df, vmap, ambiguous):  # noqa: ANN001 - rare path
    """Resolve vertices whose nearest original is not unique by face consistency.

    A decoded face with two resolved corners determines its third corner: the original face
    holding the two resolved originals in the same orientation. Runs only over the (rare)
    ambiguous vertices.
    """
    vmap = vmap.copy()
    vmap[ambiguous] = -1
    edge_to_third: dict[tuple[int, int], int] = {}
    for a, b, c in f.tolist():
        edge_to_third[(a, b)] = c
        edge_to_third[(b, c)] = a
        edge_to_third[(c, a)] = b
    pending = set(np.flatnonzero(ambiguous).tolist())
    bad_faces = df[np.any(ambiguous[df], axis=1)]
    progress = True
    while pending and progress:
        progress = False
        for face in bad_faces.tolist():
            for k in range(3):
                x, y, z = face[k], face[(k + 1) % 3], face[(k + 2) % 3]
                if x in pending and vmap[y] >= 0 and vmap[z] >= 0:
                    third = edge_to_third.get((int(vmap[y]), int(vmap[z])))
                    if third is not None:
                        vmap[x] = third
                        pending.discard(x)
                        progress = True
    if pending:
        raise BaseMeshBitsError(
            f"{len(pending)} base-mesh vertices collide on the Draco grid and cannot be told "
            "apart; use more base-mesh bits"
        )
    return vmap
