"""The full-resolution codec (CodecKind.FULLRES, docs/format.md §12).

Checked against things the codec does not compute itself: the input's faces and positions, the
quantization bound recomputed by brute force in the gate frame, and a second decoder of the
GEOMETRY section written from docs/format.md §12 in plain Python (bit-identical positions).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import rewrite, torus
from scipy.spatial import cKDTree

from nmc.bitstream.container import read_container, read_header
from nmc.bitstream.ids import CodecKind, SectionId
from nmc.codecs.fullres import (
    AUTO_DEADZONE,
    FullresCoder,
    FullresParams,
    fullres_candidates,
    fullres_retry,
)
from nmc.decode import decompress
from nmc.errors import BitstreamError, BudgetError, ConfigError, CorruptFileError
from nmc.example import grid_faces
from nmc.mesh.core import Mesh, bbox_frame
from nmc.meshcoder import (
    KIND_GATE,
    code_positions,
    pack_residuals,
    traverse,
    unpack_residuals,
)


def grid(n: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An open height-field patch with jittered vertices (one boundary loop)."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    x = x + rng.uniform(-0.02, 0.02, x.shape)
    y = y + rng.uniform(-0.02, 0.02, y.shape)
    z = 0.1 * np.sin(4 * x) * np.cos(3 * y)
    pts = np.stack([x, y, z], -1).reshape(-1, 3)
    return pts, grid_faces(n, n)


def meshes() -> dict[str, Mesh]:
    tv, tf = torus()
    gv, gf = grid()
    two = Mesh(np.concatenate([tv, gv * 0.8 + 3.0]), np.concatenate([tf, gf + len(tv)]))
    rng = np.random.default_rng(1)
    unref = Mesh(np.concatenate([rng.uniform(-5, 5, (7, 3)), gv]), gf + 7)
    # two patches sharing one vertex, and a fin on one edge: Draco splits non-manifold vertices
    sv, sf = grid(6)
    nm_v = np.concatenate([sv, -sv[1:], [[0.1, 0.0, 0.5]]])
    nm_f = np.concatenate([sf, np.where(sf == 0, 0, sf + len(sv) - 1),
                           [[0, 1, 2 * len(sv) - 1]]])
    return {"torus": Mesh(tv, tf), "open": Mesh(gv, gf), "two-components": two,
            "unreferenced": unref, "non-manifold": Mesh(nm_v, nm_f)}


def _canon(faces: np.ndarray) -> set[tuple[int, int, int]]:
    """Faces as a set, each rotated to start at its smallest index (orientation kept)."""
    out = set()
    for f in faces.tolist():
        k = f.index(min(f))
        out.add(tuple(f[k:] + f[:k]))
    return out


def _input_normals(X: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals, face by face in plain Python (0 where they cancel)."""
    n = np.zeros_like(X)
    for f in faces.tolist():
        c = np.cross(X[f[1]] - X[f[0]], X[f[2]] - X[f[0]])
        for v in f:
            n[v] += c
    ln = np.linalg.norm(n, axis=1)
    n[ln > 0] /= ln[ln > 0, None]
    return n


@pytest.mark.parametrize("name", sorted(meshes()))
@pytest.mark.parametrize("t, snap, dz", [(1.0, False, 0.0), (4.0, False, 0.0), (4.0, True, 0.0),
                                         (4.0, False, 0.3), (4.0, True, 0.3)])
def test_round_trip_faces_and_quantization_bound(name, t, snap, dz):
    """Without snapping every gate vertex is within half a step of its input in its gate frame.
    Snapped, the normal step is chosen along the input's vertex normal n instead: the error
    along n is within half a step projected on n (``|n_gate . n| * h / 2``) where the gate normal
    is within 60° of n, and the tangent bounds are unchanged. A tangent dead zone ``dz`` widens
    the tangent bound to ``(0.5 + dz) * t * h``."""
    mesh = meshes()[name]
    h = 2.0 ** -11
    coder = FullresCoder(mesh)
    enc = coder.encode(FullresParams(h, t, snap=snap, deadzone=dz))
    out = decompress(enc.data)
    used = np.unique(mesh.faces)
    assert out.n_faces == mesh.n_faces
    # unreferenced vertices are dropped; Draco may split a non-manifold vertex into copies
    assert out.n_vertices == used.size or (name == "non-manifold" and out.n_vertices > used.size)
    # faces: decoded vertices mapped to their nearest input vertex (the error is << spacing)
    _, near = cKDTree(mesh.vertices[used]).query(out.vertices)
    assert np.unique(near).size == used.size
    assert _canon(used[near][out.faces]) == _canon(mesh.faces)
    # every vertex within half a step of its original, in its own gate frame (brute force)
    fr = bbox_frame(mesh.vertices, mesh.faces)
    P = fr.apply(out.vertices)
    X = fr.apply(mesh.vertices[used[near]])
    trav = traverse(out.faces, out.n_vertices)
    nv = _input_normals(X, out.faces)
    tol = 1e-9 * h
    snapped = widened = 0
    for i in range(out.n_vertices):
        v = trav.order[i]
        err = P[v] - X[v]
        if trav.kind[i] == KIND_GATE:
            a, b, o = P[trav.ra[i]], P[trav.rb[i]], P[trav.ro[i]]
            n = np.cross(b - a, o - a)
            n /= np.linalg.norm(n)
            tg = (b - a) - np.dot(b - a, n) * n
            tg /= np.linalg.norm(tg)
            comps = (abs(err @ n), abs(err @ tg), abs(err @ np.cross(n, tg)))
            assert max(comps[1:]) <= (0.5 + dz) * t * h + tol, (i, comps)
            widened += max(comps[1:]) > t * h / 2 + tol
            cos = abs(n @ nv[v])
            if snap and cos >= 0.5:
                assert abs(err @ nv[v]) <= cos * h / 2 + tol, (i, err @ nv[v], cos)
                snapped += comps[0] > h / 2 + tol  # off its gate-frame cell: snapping moved it
            else:
                assert comps[0] <= h / 2 + tol, (i, comps)
        else:
            assert np.abs(err).max() <= h / 2 + tol
    if snap and name == "torus":
        assert snapped > 0  # the test can tell snapping from rounding
    if name == "torus":  # and a dead zone from none
        assert (widened > 0) == (dz > 0)
    # the encoder's own reconstruction is the decoder's
    assert np.array_equal(out.vertices, enc.mesh.vertices)


def test_snapping_needs_finite_unit_normals_one_per_vertex():
    mesh = meshes()["torus"]
    trav = traverse(mesh.faces, mesh.n_vertices)
    n = np.tile([0.0, 0.0, 1.0], (mesh.n_vertices, 1))
    for bad in (n[:-1], n * 2.0, np.where(n == 1.0, np.inf, n)):
        with pytest.raises(ConfigError, match="unit"):
            code_positions(trav, 2.0 ** -10, 2.0, target=mesh.vertices, normal=bad)
    with pytest.raises(ConfigError, match="encoding"):
        code_positions(trav, 2.0 ** -10, 2.0, q=np.zeros((mesh.n_vertices, 3), np.int64),
                       normal=n)


def test_tangent_dead_zone_needs_a_share_below_half_a_step():
    mesh = meshes()["torus"]
    trav = traverse(mesh.faces, mesh.n_vertices)
    for bad in (-0.1, 0.5, float("nan"), "0.1"):
        with pytest.raises(ConfigError, match="deadzone"):
            code_positions(trav, 2.0 ** -10, 2.0, target=mesh.vertices, deadzone=bad)
        with pytest.raises(ConfigError, match="deadzone"):
            FullresParams(2.0 ** -10, 2.0, deadzone=bad)
    with pytest.raises(ConfigError, match="deadzone"):
        FullresParams(2.0 ** -10, 2.0, deadzone=True)
    with pytest.raises(ConfigError, match="xyz"):
        FullresParams(2.0 ** -10, 1.0, frame="xyz", deadzone=0.1)
    assert FullresParams(2.0 ** -10, 2.0, deadzone=np.float32(0.25)).deadzone == 0.25
    with pytest.raises(ConfigError, match="encoding"):
        code_positions(trav, 2.0 ** -10, 2.0, q=np.zeros((mesh.n_vertices, 3), np.int64),
                       deadzone=0.1)


def test_tangent_dead_zone_shrinks_the_tangent_residuals_only():
    """At one step, a dead zone leaves the free vertices and the normal components' coding
    rule alone and makes the tangent residuals smaller in sum (so the file smaller), each
    vertex still decoded exactly as encoded."""
    mesh = meshes()["torus"]
    coder = FullresCoder(mesh)
    trav = coder.traversal
    gate = trav.kind == KIND_GATE
    _, q0 = coder.residuals(FullresParams(2.0 ** -11, 4.0, snap=False))
    P1, q1 = coder.residuals(FullresParams(2.0 ** -11, 4.0, snap=False, deadzone=0.3))
    assert np.abs(q1[gate, 1:]).sum() < np.abs(q0[gate, 1:]).sum()
    assert np.array_equal(q1[~gate][:1], q0[~gate][:1])  # the first free vertex: no frame
    assert (coder.encode(FullresParams(2.0 ** -11, 4.0, snap=False, deadzone=0.3)).n_bytes
            < coder.encode(FullresParams(2.0 ** -11, 4.0, snap=False)).n_bytes)
    D, _ = code_positions(trav, 2.0 ** -11, 4.0, q=q1, predictor="multi", frame="gate")
    assert np.array_equal(D, P1)


def test_snapping_lowers_the_surface_error_at_the_same_step_and_size():
    """Snapped against rounded, at one step: the same file size within 2 % and a lower d_pm and
    d_norm against the input (the metric, not the vertex error)."""
    from nmc.example import example_mesh
    from nmc.metrics import evaluate

    mesh = example_mesh("small")
    res = {}
    for snap in (False, True):
        enc = FullresCoder(mesh).encode(FullresParams(2.0 ** -10, 8.0, snap=snap))
        res[snap] = (enc.n_bytes, evaluate(mesh, decompress(enc.data), samples=100_000, seed=0))
    (b0, m0), (b1, m1) = res[False], res[True]
    assert abs(b1 / b0 - 1) < 0.02, (b0, b1)
    assert m1.d_pm < 0.9 * m0.d_pm and m1.d_norm_deg < m0.d_norm_deg, (m0, m1)


def test_larger_tangent_factor_gives_fewer_bytes_and_is_deterministic(monkeypatch):
    import nmc.basemesh as bm
    from nmc.bitstream.ids import BaseMeshCoding
    from nmc.coding.valence import ValenceError

    mesh = meshes()["torus"]
    sizes = [FullresCoder(mesh).encode(FullresParams(2.0 ** -12, t), decode=False).n_bytes
             for t in (1.0, 2.0, 4.0, 8.0)]
    assert all(a > b for a, b in zip(sizes, sizes[1:])), sizes
    a = FullresCoder(mesh).encode(FullresParams(2.0 ** -12, 3.0), decode=False).data
    b = FullresCoder(mesh).encode(FullresParams(2.0 ** -12, 3.0), decode=False).data
    assert a == b
    # faces as a valence stream are new in 1.6; with Draco's faces, the MULTI predictor (the
    # default) is new in 1.4 and one parallelogram is still 1.3
    info = read_header(a)
    assert info.version == (1, 6) and info.header.codec == CodecKind.FULLRES
    assert info.header.base_mesh_coding == BaseMeshCoding.VALENCE

    def refuse(faces, n):
        raise ValenceError("not here")

    monkeypatch.setattr(bm.valence, "encode", refuse)
    multi = FullresCoder(mesh).encode(FullresParams(2.0 ** -12, 3.0), decode=False).data
    assert read_header(multi).version == (1, 4)
    assert read_header(multi).header.base_mesh_coding == BaseMeshCoding.DRACO
    one = FullresCoder(mesh).encode(FullresParams(2.0 ** -12, 3.0, "parallelogram"),
                                    decode=False).data
    assert read_header(one).version == (1, 3)
    assert decompress(one).n_faces == decompress(a).n_faces


@pytest.mark.parametrize("kw", [dict(predictor="midpoint"), dict(frame="xyz"),
                                dict(frame="fan", tangent=2.0)])
def test_variants_decode_to_their_bound(kw):
    mesh = meshes()["two-components"]
    p = FullresParams(2.0 ** -10, snap=False, **kw)  # rounding: the step box bounds the error
    enc = FullresCoder(mesh).encode(p)
    out = decompress(enc.data)
    used = np.unique(mesh.faces)
    _, near = cKDTree(mesh.vertices[used]).query(out.vertices)
    fr = bbox_frame(mesh.vertices, mesh.faces)
    err = np.linalg.norm(fr.apply(out.vertices) - fr.apply(mesh.vertices[used[near]]), axis=1)
    # within the half-diagonal of the step box
    assert err.max() <= 0.5 * p.step * math.sqrt(1 + 2 * p.tangent ** 2) * (1 + 1e-9)


def test_residual_coding_round_trips_every_magnitude_class():
    mesh = meshes()["torus"]
    trav = traverse(mesh.faces, mesh.n_vertices)
    rng = np.random.default_rng(3)
    mags = np.concatenate([np.arange(40), 2 ** np.arange(5, 30), 2 ** np.arange(5, 31) - 1])
    q = rng.choice(mags, size=(mesh.n_vertices, 3)) * rng.choice([-1, 1], (mesh.n_vertices, 3))
    back = unpack_residuals(trav, pack_residuals(trav, q))
    assert np.array_equal(back, q)
    q[0, 0] = 1 << 30
    with pytest.raises(ConfigError, match="exceeds"):
        pack_residuals(trav, q)


# --- a second decoder, written from docs/format.md §12 in plain Python ---------------------------


def _spec_rans(data: bytes):
    """§4.5 decoder: returns decode(freqs, P) -> symbol, and finish()."""
    st = {"x": int.from_bytes(data[:4], "little"), "pos": 4}

    def decode(freqs, prec):
        cum = [0]
        for f in freqs:
            cum.append(cum[-1] + f)
        slot = st["x"] & ((1 << prec) - 1)
        s = max(i for i in range(len(freqs)) if cum[i] <= slot)
        st["x"] = freqs[s] * (st["x"] >> prec) + slot - cum[s]
        while st["x"] < (1 << 23):
            st["x"] = (st["x"] << 8) | data[st["pos"]]
            st["pos"] += 1
        return s

    def finish():
        assert st["x"] == 1 << 23 and st["pos"] == len(data)

    return decode, finish


def _varint(b: bytes, pos: int) -> tuple[int, int]:
    v, sh = 0, 0
    while True:
        c = b[pos]
        pos += 1
        v |= (c & 127) << sh
        sh += 7
        if c < 128:
            return v, pos


def _spec_traverse(F, V):
    nb = {}
    for f, face in enumerate(F):
        for k in range(3):
            nb.setdefault(frozenset((face[k], face[(k + 1) % 3])), []).append(f)
    seen, done, parent = [False] * len(F), [False] * V, [None] * len(F)
    steps = []
    for seed in range(len(F)):
        if seen[seed]:
            continue
        seen[seed] = True
        queue = [seed]
        while queue:
            f = queue.pop(0)
            for k in range(3):
                v = F[f][k]
                if done[v]:
                    continue
                a, b, g = F[f][(k + 1) % 3], F[f][(k + 2) % 3], parent[f]
                o = None
                if done[a] and done[b] and a != b and g is not None and a in F[g] and b in F[g]:
                    o = next((x for x in F[g] if x not in (a, b)), None)
                if o is not None:
                    steps.append((v, "gate", a, b, o))
                else:
                    r = a if done[a] else (b if done[b] else (steps[-1][0] if steps else None))
                    steps.append((v, "free", r))
                done[v] = True
            for k in range(3):
                for g2 in sorted(nb[frozenset((F[f][k], F[f][(k + 1) % 3]))]):
                    if g2 != f and not seen[g2]:
                        seen[g2] = True
                        parent[g2] = f
                        queue.append(g2)
    for v in range(V):
        if not done[v]:
            steps.append((v, "free", steps[-1][0] if steps else None))
    return steps


def _spec_positions(F, V, steps, q, h, t, pred_id, frame_id):
    P = [None] * V
    step_of = {s[0]: i for i, s in enumerate(steps)}
    faces_of = {}
    for f, face in enumerate(F):
        for x in face:
            faces_of.setdefault(x, []).append(f)

    def cross(u, w):
        return [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]]

    def sq(u):
        return (u[0] * u[0] + u[1] * u[1]) + u[2] * u[2]

    for i, s in enumerate(steps):
        axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        st = [h, h, h]
        if s[1] == "free":
            pred = list(P[s[2]]) if s[2] is not None else [0.0, 0.0, 0.0]
        else:
            _, _, a, b, o = s
            A, B, O = P[a], P[b], P[o]
            pred = [(A[c] + B[c]) * 0.5 if pred_id == 1 else (A[c] + B[c]) - O[c]
                    for c in range(3)]
            if pred_id == 2:  # MULTI: the mean of the parallelograms of the decoded faces
                v = s[0]
                S, k = [0.0, 0.0, 0.0], 0
                for f in faces_of[v]:
                    j = F[f].index(v)
                    x, y = F[f][(j + 1) % 3], F[f][(j + 2) % 3]
                    if v in (x, y) or x == y or step_of[x] >= i or step_of[y] >= i:
                        continue
                    w = next((z for g in faces_of[x] if g != f and y in F[g] for z in F[g]
                              if z not in (x, y, v) and step_of[z] < i), None)
                    if w is None:
                        continue
                    S = [S[c] + ((P[x][c] + P[y][c]) - P[w][c]) for c in range(3)]
                    k += 1
                if k:
                    pred = [S[c] / float(k) for c in range(3)]
            if frame_id != 1:
                st = [h, t * h, t * h]
                e = [B[c] - A[c] for c in range(3)]
                m = cross(e, [O[c] - A[c] for c in range(3)])
                if frame_id == 2:
                    S = [0.0, 0.0, 0.0]
                    for w in (a, b):
                        for f in faces_of[w]:
                            if (w == b and a in F[f]) or any(step_of[x] >= i for x in F[f]):
                                continue
                            x, y, z = F[f]
                            n = cross([P[y][c] - P[x][c] for c in range(3)],
                                      [P[z][c] - P[x][c] for c in range(3)])
                            S = [S[c] + n[c] for c in range(3)]
                    if sq(S) > 0:
                        m = S
                if sq(m) > 0:
                    n = [m[c] / math.sqrt(sq(m)) for c in range(3)]
                    ed = (e[0] * n[0] + e[1] * n[1]) + e[2] * n[2]
                    g = [e[c] - ed * n[c] for c in range(3)]
                    if sq(g) > 0:
                        T = [g[c] / math.sqrt(sq(g)) for c in range(3)]
                        axes = [n, T, cross(n, T)]
        sig = [float(q[i][k]) * st[k] for k in range(3)]
        P[s[0]] = [((pred[c] + sig[0] * axes[0][c]) + sig[1] * axes[1][c]) + sig[2] * axes[2][c]
                   for c in range(3)]
    return P


def spec_decode(data: bytes):
    """(vertices (V, 3), faces) of a FULLRES file, from docs/format.md §12 alone (Draco aside)."""
    import DracoPy
    import spec_valence

    c = read_container(data)
    hdr = c.header
    h, t = hdr.extra["r.h"], hdr.extra["r.t"]
    if hdr.base_mesh_coding == 5:  # VALENCE (§12.5)
        F, V = spec_valence.decode(bytes(c.section(SectionId.BASE_MESH)))
    else:
        d = DracoPy.decode(c.section(SectionId.BASE_MESH))
        F = [list(map(int, f)) for f in np.asarray(d.faces)]
        V = len(np.asarray(d.points))
    steps = _spec_traverse(F, V)
    g = c.section(SectionId.GEOMETRY)
    nv, pos = _varint(g, 0)
    assert nv == V
    n_gate = sum(1 for s in steps if s[1] == "gate")
    sizes = [n_gate] * 3 + [3 * (V - n_gate)]
    models = []
    for n in sizes:
        if n == 0:
            models.append(None)
            continue
        k = g[pos]
        pos += 1
        fs = []
        for _ in range(k - 1):
            f, pos = _varint(g, pos)
            fs.append(f)
        models.append(fs + [32768 - sum(fs)])
    dec, finish = _spec_rans(g[pos:])
    classes = [[dec(m, 15) for _ in range(n)] if m else [] for n, m in zip(sizes, models)]
    vals = []
    for cl in classes:
        row = []
        for s in cl:
            if s < 16:
                row.append(s)
            else:
                e, u = (s - 16) // 2 + 5, (s - 16) % 2
                x = 0
                for _ in range(e - 2):
                    x = 2 * x + dec([32768, 32768], 16)
                row.append((2 + u) * 2 ** (e - 2) + x)
        vals.append(row)
    for row in vals:
        for j, m in enumerate(row):
            if m and dec([32768, 32768], 16):
                row[j] = -m
    finish()
    q, gi, fi = [], iter(zip(*vals[:3])), iter(vals[3])
    for s in steps:
        q.append(next(gi) if s[1] == "gate" else (next(fi), next(fi), next(fi)))
    P = _spec_positions(F, V, steps, q, h, t, hdr.extra["r.pred"], hdr.extra["r.frame"])
    verts = np.array(P) / hdr.scale + np.asarray(hdr.center)
    return verts, np.array(F, dtype=np.int64)


@pytest.mark.parametrize("kw", [dict(tangent=3.0), dict(predictor="midpoint", tangent=2.0),
                                dict(predictor="parallelogram", tangent=2.0),
                                dict(frame="fan", tangent=4.0), dict(frame="xyz")])
def test_decoder_written_from_the_spec_is_bit_identical(kw):
    mesh = meshes()["two-components"]
    data = FullresCoder(mesh).encode(FullresParams(2.0 ** -13, **kw), decode=False).data
    ref = decompress(data)
    v, f = spec_decode(data)
    assert np.array_equal(f, ref.faces)
    assert np.array_equal(v, ref.vertices)


def test_golden_file_decodes_with_the_spec_decoder():
    from pathlib import Path

    path = Path(__file__).resolve().parent / "golden" / "fullres_1_3.nmc"
    data = path.read_bytes()
    assert read_header(data).version == (1, 3)
    v, f = spec_decode(data)
    ref = decompress(data)
    assert np.array_equal(v, ref.vertices) and np.array_equal(f, ref.faces)


# --- bad files ---------------------------------------------------------------------------------


def _rewrite(data: bytes, extra=None, geometry=None, minor=None) -> bytes:
    return rewrite(data, extra, minor,
                   sections=None if geometry is None else {SectionId.GEOMETRY: geometry})


def test_bad_header_entries_and_version_are_corrupt(monkeypatch):
    import nmc.basemesh as bm
    from nmc.coding.valence import ValenceError

    data = FullresCoder(meshes()["open"]).encode(FullresParams(2.0 ** -10, 2.0),
                                                 decode=False).data
    for bad in ({"r.h": -1.0}, {"r.h": float("nan")}, {"r.t": 0.5}, {"r.frame": 7},
                {"r.pred": 5}, {"r.h": 3}, {"r.frame": 1}):
        with pytest.raises(CorruptFileError):
            decompress(_rewrite(data, extra=bad))
    with pytest.raises(CorruptFileError, match="VALENCE.*1.5 file .it needs 1.6"):
        decompress(_rewrite(data, minor=5))


    def refuse(faces, n):
        raise ValenceError("not here")

    monkeypatch.setattr(bm.valence, "encode", refuse)  # Draco's faces: FULLRES needs 1.3
    draco = FullresCoder(meshes()["open"]).encode(FullresParams(2.0 ** -10, 2.0),
                                                  decode=False).data
    with pytest.raises(CorruptFileError, match="1.3"):
        decompress(_rewrite(draco, minor=2))


def test_fuzzed_and_truncated_files_raise_bitstream_errors():
    data = FullresCoder(meshes()["torus"]).encode(FullresParams(2.0 ** -10, 2.0),
                                                  decode=False).data
    geo = read_container(data).section(SectionId.GEOMETRY)
    rng = np.random.default_rng(7)
    for _ in range(60):  # whole file: CRCs or framing catch it
        b = bytearray(data)
        for j in rng.integers(0, len(b), rng.integers(1, 4)):
            b[j] ^= int(rng.integers(1, 256))
        with pytest.raises(BitstreamError):
            decompress(bytes(b))
    for cut in rng.integers(0, len(data), 30):
        with pytest.raises(BitstreamError):
            decompress(data[:cut])
    decoded = 0
    for _ in range(150):  # GEOMETRY altered under a valid CRC: its own checks
        b = bytearray(geo)
        mode = rng.integers(0, 3)
        if mode == 0:
            for j in rng.integers(0, len(b), rng.integers(1, 4)):
                b[j] ^= int(rng.integers(1, 256))
        elif mode == 1:
            b = b[:int(rng.integers(0, len(b)))]
        else:
            b += bytes(rng.integers(0, 256, int(rng.integers(1, 5)), dtype=np.uint8))
        try:
            decompress(_rewrite(data, geometry=bytes(b)))
            decoded += 1
        except CorruptFileError:
            pass
    assert decoded < 150


def test_auto_candidates_fit_the_budget_or_stay_away():
    mesh = meshes()["torus"]
    got = fullres_candidates(mesh, 2400, tangents=(1.0, 4.0))
    assert [e.codec for e in got] == ["fullres"] * 2
    assert all(e.n_bytes <= 2400 for e in got)
    assert got[1].params["step"] < got[0].params["step"]  # t = 4 buys a finer normal step
    low = fullres_candidates(mesh, 900, tangents=(4.0,))  # < 24 bits per vertex: decimations
    assert [e.params["face_fraction"] for e in low] == [1.0, 0.7, 0.5]
    assert all(e.n_bytes <= 900 for e in low)
    assert [e.mesh.n_faces for e in low] == [mesh.n_faces, round(0.7 * mesh.n_faces),
                                             round(0.5 * mesh.n_faces)]
    assert fullres_candidates(mesh, 3000, cap=mesh.n_faces - 1) == []
    # below 10 bits per input vertex only decimations that get >= 14 bits per vertex (a
    # larger torus, so that the header and the connectivity leave room for positions)
    big = Mesh(*torus(64, 48))
    n = big.n_vertices
    assert [e.params["face_fraction"] for e in fullres_candidates(
        big, 10 * n // 8 - 1, tangents=(4.0,))] == [0.7, 0.5]  # 14.3 and 20 bits per vertex
    assert [e.params["face_fraction"] for e in fullres_candidates(
        big, 8 * n // 8, tangents=(4.0,))] == [0.5]  # 0.7: 11.4 bits per vertex
    assert fullres_candidates(big, 7 * n // 8 - 1) == []  # 0.5: under 14
    with pytest.raises(BudgetError):
        FullresCoder(mesh).fit(150, 1.0)


def test_retry_with_a_dead_zone_fits_the_same_budget_and_scores_in_the_table():
    mesh = meshes()["torus"]
    coders: dict = {}
    got = fullres_candidates(mesh, 3000, tangents=(1.0, 4.0), coders=coders)
    retry = fullres_retry(got[1], 3000, coders)
    assert retry.n_bytes <= 3000 and retry.params["deadzone"] == AUTO_DEADZONE
    assert retry.params["tangent"] == 4.0 and retry.params["face_fraction"] == 1.0
    assert got[1].params["deadzone"] == 0.0
    assert np.array_equal(decompress(retry.data).vertices, retry.mesh.vertices)
    assert fullres_retry(retry, 3000, coders) is None  # already has one
    assert fullres_retry(got[1], 3000, {}) is None  # made with other coders
    other: dict = {}
    fullres_candidates(Mesh(*torus(10, 6)), 3000, tangents=(4.0,), coders=other)
    assert fullres_retry(got[1], 3000, other) is None  # that coder codes another mesh
    for bad in (0.0, 0.5, True):
        with pytest.raises(ConfigError, match="deadzone"):
            fullres_retry(got[1], 3000, coders, deadzone=bad)


def test_codec_fullres_chooses_among_fullres_files_only():
    from nmc.decode import decompress
    from nmc.errors import BudgetError
    from nmc.example import example_mesh
    from nmc.rate import CompressConfig, compress

    mesh = example_mesh("small")
    enc = compress(mesh, CompressConfig(codec="fullres", size=12_000, progress=False,
                                        search_samples=5000))
    assert enc.codec == "fullres" and enc.n_bytes <= 12_000
    assert {r["codec"] for r in enc.candidates} == {"fullres"}
    # one row per tangent factor, then the best of them again with a dead zone
    dz = [r.get("deadzone") for r in enc.candidates]
    assert dz.count(AUTO_DEADZONE) == 1 and dz[-1] == AUTO_DEADZONE
    out = decompress(enc.data)
    assert out.n_faces == mesh.n_faces  # the input's own connectivity
    with pytest.raises(BudgetError, match="bits per input vertex"):
        compress(mesh, CompressConfig(codec="fullres", size=2_000, progress=False))


def test_multi_parallelogram_codes_fewer_bytes_and_needs_1_4(monkeypatch):
    """At a coarse tangent step one parallelogram adds three decoded vertices' errors along the
    surface to its prediction; the mean of a vertex's parallelograms averages them out."""
    import nmc.basemesh as bm
    from nmc.coding.valence import ValenceError

    def refuse(faces, n):
        raise ValenceError("not here")

    monkeypatch.setattr(bm.valence, "encode", refuse)  # Draco's faces: a 1.4 file
    mesh = meshes()["torus"]
    coder = FullresCoder(mesh)
    one, multi = (coder.encode(FullresParams(2.0 ** -11, 4.0, p), decode=False)
                  for p in ("parallelogram", "multi"))
    assert multi.sections["GEOMETRY"] < 0.97 * one.sections["GEOMETRY"]
    with pytest.raises(CorruptFileError, match="MULTI.*1.4"):
        decompress(_rewrite(multi.data, minor=3))
