"""Tests of nmc.mesh.manifold and nmc.mesh.cracks: manifold splitting, orientation, cracks."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere, shared_path
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from nmc.decimate.qslim import check_manifold, close_boundaries, edge_flaps
from nmc.errors import ConfigError, NonManifoldError
from nmc.mesh.core import Mesh
from nmc.mesh.inspect import clean_mesh, inspect_mesh
from nmc.mesh.manifold import (
    CrackConfig,
    ManifoldConfig,
    boundary_vertices,
    close_cracks,
    crack_width,
    make_manifold,
    split_nonmanifold,
)

# --- helpers ----------------------------------------------------------------------------------


def copy_groups(vertex_source: np.ndarray) -> list[list[int]]:
    """Output vertices that copy one input vertex (2+ copies), by first copy: a plain loop."""
    by_src: dict[int, list[int]] = {}
    for i, s in enumerate(vertex_source.tolist()):
        by_src.setdefault(s, []).append(i)
    return sorted(g for g in by_src.values() if len(g) > 1)


def assert_manifold(mesh: Mesh) -> None:
    """Edge- and vertex-manifold, consistently wound, and accepted by the decimator's checks."""
    r = inspect_mesh(mesh)
    assert r.n_nonmanifold_edges == 0, r.nonmanifold_edge_sample
    assert r.n_nonmanifold_vertices == 0, r.nonmanifold_vertex_sample
    assert r.n_inconsistent_edges == 0
    check_manifold(mesh.faces, mesh.n_vertices)
    closed, _ = close_boundaries(mesh.faces, mesh.n_vertices)
    edge_flaps(closed, mesh.n_vertices + 1)  # a boundary bowtie would fail here


def assert_same_geometry(out: Mesh, smap, inp: Mesh) -> None:
    """Every output face is its input face (same corner positions, winding up to a flip)."""
    np.testing.assert_array_equal(out.vertices, inp.vertices[smap.vertex_source])
    src = smap.vertex_source[out.faces]
    orig = inp.faces[smap.face_source]
    assert np.array_equal(np.sort(src, axis=1), np.sort(orig, axis=1))
    same = np.all(src == orig, axis=1) | np.all(src == np.roll(orig, 1, axis=1), axis=1) | \
        np.all(src == np.roll(orig, 2, axis=1), axis=1)
    np.testing.assert_array_equal(same, ~smap.flipped)


def grid(nx: int, ny: int) -> np.ndarray:
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])


def cone(apex_z: float, n: int = 6):
    """A closed cone, outward: apex 0, rim 1..n at z=0, rim centre n+1."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = np.vstack([[0, 0, apex_z], np.c_[np.cos(t), np.sin(t), np.zeros(n)], [0, 0, 0]])
    i = np.arange(n)
    f = np.vstack([np.c_[np.zeros(n, int), 1 + i, 1 + (i + 1) % n],
                   np.c_[np.full(n, n + 1), 1 + (i + 1) % n, 1 + i]])
    return v, (f if apex_z > 0 else f[:, ::-1])


def smooth_field(rng, x: np.ndarray) -> np.ndarray:
    """A smooth (N,) field in [-1, 1] of (N, 3) positions (a few random plane waves)."""
    k = rng.normal(size=(4, 3)) * 6.0
    ph = rng.uniform(0, 2 * np.pi, 4)
    return np.sin(x @ k.T + ph).mean(axis=1)


def components(faces: np.ndarray, nv: int) -> np.ndarray:
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(nv, nv))
    return connected_components(g, directed=False)[1]


# --- splitting --------------------------------------------------------------------------------


def test_three_faces_on_one_edge():
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]], float)
    m = Mesh(v, [[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    assert inspect_mesh(m).n_nonmanifold_edges == 1
    out, info = make_manifold(m)
    assert_manifold(out)
    assert_same_geometry(out, info.split_map, m)
    assert (info.n_nonmanifold_edges, info.n_unpaired_faces, info.n_split_edges) == (1, 1, 1)
    assert (info.n_split_vertices, info.n_added_vertices) == (2, 2)
    assert copy_groups(info.split_map.vertex_source) == [[0, 1], [2, 3]]  # consecutive
    # The flat pair (faces 0 and 1) keeps the shared edge; the fin (face 2) is detached.
    f = out.faces
    assert len(set(f[0]) & set(f[1])) == 2 and len(set(f[2]) & set(f[0]) | set(f[2]) & set(f[1])) \
        == 0


def test_two_tetrahedra_sharing_an_edge_become_two_closed_solids():
    # Edge (0, 1) is shared; tetra A on the +y side, tetra B on the -y side.
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0.2], [0.5, 1, -0.2],
                  [0.5, -1, 0.2], [0.5, -1, -0.2]], float)
    tet = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])

    def outward(t, pts):
        c = pts[np.unique(t)].mean(axis=0)
        f = t.copy()
        for i, (a, b, d) in enumerate(t):
            n = np.cross(pts[b] - pts[a], pts[d] - pts[a])
            if np.dot(n, pts[[a, b, d]].mean(axis=0) - c) < 0:
                f[i] = [a, d, b]
        return f

    fa = outward(tet, v)
    fb = outward(np.where(tet == 2, 4, np.where(tet == 3, 5, tet)), v)
    m = Mesh(v, np.vstack([fa, fb]))
    assert inspect_mesh(m).n_nonmanifold_edges == 1
    out, info = make_manifold(m)
    assert_manifold(out)
    r = inspect_mesh(out)
    # Pairing across the solid wedges keeps both tetrahedra closed.
    assert r.n_boundary_edges == 0 and r.n_components == 2 and info.n_unpaired_faces == 0
    assert r.signed_volume > 0 and info.n_flipped_faces == 0
    assert len(copy_groups(info.split_map.vertex_source)) == 2


def test_two_cones_sharing_a_vertex():
    v1, f1 = cone(1.0)
    v2, f2 = cone(-1.0)
    f2 = np.where(f2 == 0, 0, f2 + len(v1) - 1)
    v = np.vstack([v1, v2[1:]])
    m = Mesh(v, np.vstack([f1, f2]))
    assert inspect_mesh(m).n_nonmanifold_vertices == 1
    out, info = make_manifold(m)
    assert_manifold(out)
    assert_same_geometry(out, info.split_map, m)
    assert (info.n_split_vertices, info.n_added_vertices, info.n_split_edges) == (1, 1, 0)
    assert copy_groups(info.split_map.vertex_source) == [[0, 1]]
    assert inspect_mesh(out).n_boundary_edges == 0
    # merging the copies back by their source gives exactly the input again
    np.testing.assert_array_equal(v[info.split_map.vertex_source[out.faces]], v[m.faces])


def test_bowtie():
    v = np.array([[0, 0, 0], [1, 0.5, 0], [1, -0.5, 0], [-1, 0.5, 0], [-1, -0.5, 0]], float)
    m = Mesh(v, [[0, 2, 1], [0, 3, 4]])
    with pytest.raises(NonManifoldError):  # the decimator's own check refuses the input
        edge_flaps(close_boundaries(m.faces, 5)[0], 6)
    out, info = make_manifold(m)
    assert_manifold(out)
    assert out.n_vertices == 6 and info.n_split_vertices == 1


def test_inconsistently_wound_strip():
    n = 8
    v = np.array([[i, j, 0] for i in range(n) for j in range(2)], float)
    f = []
    for i in range(n - 1):
        a, b, c, d = 2 * i, 2 * i + 2, 2 * i + 3, 2 * i + 1
        f += [[a, b, c], [a, c, d]]
    f = np.array(f)
    bad = [0, 6, 7]  # face 0 (where the search starts) is in the minority
    f[bad] = f[bad][:, ::-1]
    m = Mesh(v, f)
    assert inspect_mesh(m).n_inconsistent_edges > 0
    out, info = make_manifold(m)
    assert_manifold(out)
    assert_same_geometry(out, info.split_map, m)
    # The minority was flipped; nothing was split.
    assert info.n_flipped_faces == 3 and sorted(np.flatnonzero(info.split_map.flipped)) == bad
    assert out.n_vertices == m.n_vertices and info.n_split_edges == 0
    ref = np.cross(v[f[1, 1]] - v[f[1, 0]], v[f[1, 2]] - v[f[1, 0]])
    nrm = np.cross(out.vertices[out.faces[:, 1]] - out.vertices[out.faces[:, 0]],
                   out.vertices[out.faces[:, 2]] - out.vertices[out.faces[:, 0]])
    assert np.all(nrm @ ref > 0)


def mobius(n: int = 24) -> Mesh:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    v = []
    for a in t:
        for s in (-0.3, 0.3):
            r = 1 + s * np.cos(a / 2)
            v.append([r * np.cos(a), r * np.sin(a), s * np.sin(a / 2)])
    f = []
    for i in range(n):
        a, b = 2 * i, 2 * i + 1
        c, d = (2 * i + 2, 2 * i + 3) if i < n - 1 else (1, 0)
        f += [[a, c, b], [b, c, d]]
    return Mesh(np.array(v), np.array(f))


def test_moebius_strip_is_cut_or_refused():
    m = mobius()
    out, info = make_manifold(m)
    assert_manifold(out)
    assert info.n_orientation_cuts >= 1
    with pytest.raises(NonManifoldError, match="non-orientable"):
        split_nonmanifold(m, ManifoldConfig(non_orientable="raise"))
    with pytest.raises(ConfigError):
        split_nonmanifold(m, ManifoldConfig(non_orientable="ignore"))


def test_manifold_input_is_unchanged(sphere):
    v, f = sphere
    m = Mesh(v, f)
    out, info = make_manifold(m)
    np.testing.assert_array_equal(out.vertices, v)
    np.testing.assert_array_equal(out.faces, f)
    assert copy_groups(info.split_map.vertex_source) == []
    assert not info.split_map.flipped.any()


def test_duplicate_and_repeated_index_faces_are_dropped():
    v, f = icosphere(1)
    f2 = np.vstack([f, f[5, ::-1], [[0, 0, 1]]])
    out, info = make_manifold(Mesh(v, f2))
    assert info.n_dropped_faces == 2 and out.n_faces == len(f)
    assert_manifold(out)


@pytest.mark.parametrize("seed", range(12))
def test_random_face_soup_becomes_manifold(seed):
    rng = np.random.default_rng(seed)
    nv = 12 + seed
    v = rng.normal(size=(nv, 3))
    f = rng.integers(0, nv, size=(4 * nv, 3))
    m = Mesh(v, f)
    out, info = make_manifold(m)
    assert out.n_faces > 0
    assert_manifold(out)
    assert_same_geometry(out, info.split_map, m)


# --- crack closing ----------------------------------------------------------------------------


def fin_on_plane(n: int = 31, m: int = 12) -> Mesh:
    """A curved sheet with a curved fin standing on its y = 0 line (3 faces on each seam edge)."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(-0.5, 0.5, n), indexing="ij")
    sheet = np.c_[x.ravel(), y.ravel(), 0.1 * np.sin(3 * x.ravel()) * np.cos(2 * y.ravel())]
    seam = np.arange(n) * n + n // 2
    xs, zs = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 0.4, m), indexing="ij")
    fin = np.c_[xs.ravel(), 0.05 * np.sin(4 * xs.ravel()) * zs.ravel(),
                zs.ravel() + 0.1 * np.sin(3 * xs.ravel())].reshape(n, m, 3)
    ids = np.empty((n, m), dtype=np.int64)
    ids[:, 0] = seam
    ids[:, 1:] = (len(sheet) + np.arange(n * (m - 1))).reshape(n, m - 1)
    v = np.vstack([sheet, fin[:, 1:].reshape(-1, 3)])
    return Mesh(v, np.vstack([grid(n, n), ids.ravel()[grid(n, m)]]))


@pytest.fixture(scope="module")
def fin_remeshed():
    """The codec path up to the decoder: split, SSP remesh, map onto the original (level 2)."""
    from nmc.remesh import ssp_remesh

    m = fin_on_plane()
    assert inspect_mesh(m).n_nonmanifold_edges == 30
    out, info = make_manifold(m)
    assert_manifold(out)
    assert info.n_unpaired_faces == 30 and info.n_split_vertices == 31
    res = ssp_remesh(out, 150, 2, progress=False)
    return res.level(2)  # SSP targets: the perfect reconstruction of the two pieces


@pytest.mark.parametrize("error", ["smooth", "rough"])
def test_fin_split_then_remesh_then_close_cracks(fin_remeshed, error):
    """Each piece gets its own reconstruction error; the seam closes far below it."""
    rec = fin_remeshed
    eps = 1e-3
    lab = components(rec.faces, rec.n_vertices)
    assert lab.max() == 1
    rng = np.random.default_rng(5)
    x = rec.vertices.copy()
    if error == "smooth":  # independent smooth errors per piece, as two decodes would have
        for c in range(2):
            s = lab == c
            x[s] += eps * np.stack([smooth_field(rng, rec.vertices[s]) for _ in range(3)], axis=1)
    else:  # independent per-vertex errors: the sheet is rough at its own vertex spacing
        d = rng.normal(size=x.shape)
        x += eps * rng.uniform(-1, 1, size=(len(x), 1)) * d / np.linalg.norm(d, axis=1)[:, None]
    err = np.linalg.norm(x - rec.vertices, axis=1)
    before = crack_width(x, rec.faces, 3 * eps)
    cx, cf, rep = close_cracks(x, rec.faces, 3 * eps)
    after = crack_width(cx, cf, 3 * eps)
    assert before > 0.5 * eps
    assert after < 0.2 * eps < 0.5 * np.sqrt(np.mean(err ** 2))  # far below the error
    assert rep.n_snapped > 10 and rep.max_move <= 3 * eps and rep.n_inserted > 20
    # Without stitching, a rough sheet leaves gaps between the snapped border vertices.
    sx, sf, _ = close_cracks(x, rec.faces, 3 * eps, CrackConfig(stitch=False))
    assert np.array_equal(sf, rec.faces)
    if error == "rough":
        assert crack_width(sx, sf, 3 * eps) > 2 * after
    # Only boundary vertices moved, mostly the fin's; the output is still a valid mesh.
    moved = np.flatnonzero(np.linalg.norm(cx[: len(x)] - x, axis=1) > 0)
    assert np.all(np.isin(moved, boundary_vertices(rec.faces, rec.n_vertices)[0]))
    fin = np.argmax(np.bincount(lab, weights=rec.vertices[:, 2]) / np.bincount(lab))
    assert np.mean(lab[moved] == fin) > 0.8
    assert len(cx) == len(x) + rep.n_inserted
    assert len(cf) == len(rec.faces) + rep.n_inserted
    r = inspect_mesh(Mesh(cx, cf))
    assert r.n_nonmanifold_edges == 0 and r.n_inconsistent_edges == 0
    # No vertex ends up farther from the perfect surface than the reconstruction error allows.
    assert np.linalg.norm(cx[: len(x)] - rec.vertices, axis=1).max() <= 2 * err.max()


def two_facing_borders(eps: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """Two half-planes meeting at y = 0, sampled differently, each with its own smooth error."""
    parts, faces, off = [], [], 0
    for n, (y0, y1) in ((25, (-0.5, 0.0)), (18, (0.0, 0.5))):
        x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(y0, y1, 9), indexing="ij")
        p = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
        p += eps * np.stack([smooth_field(rng, p) for _ in range(3)], axis=1)
        parts.append(p)
        faces.append(grid(n, 9) + off)
        off += len(p)
    return np.vstack(parts), np.vstack(faces)


def test_close_cracks_between_facing_borders():
    eps = 2e-3
    v, f = two_facing_borders(eps, np.random.default_rng(1))
    before = crack_width(v, f, 4 * eps)
    closed, f2, rep = close_cracks(v, f, 4 * eps)
    assert np.array_equal(f2, f)  # both borders move: nothing to stitch
    after = crack_width(closed, f, 4 * eps)
    assert before > 0.5 * eps and after < 0.1 * eps
    one, _, _ = close_cracks(v, f, 4 * eps, CrackConfig(iterations=1))
    assert crack_width(one, f, 4 * eps) > after  # the rounds matter
    # Outer borders (far from the other piece) do not move.
    far = np.abs(v[:, 1]) > 0.1
    np.testing.assert_array_equal(closed[far], v[far])
    with pytest.raises(ConfigError):
        close_cracks(v, f, 0.0)


def test_close_cracks_leaves_a_closed_mesh_alone(sphere):
    v, f = sphere
    closed, f2, rep = close_cracks(v, f, 0.1)
    np.testing.assert_array_equal(closed, v)
    np.testing.assert_array_equal(f2, f)
    assert rep.n_boundary_vertices == 0 and crack_width(v, f, 0.1) == 0.0


# --- shared meshes ----------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "merge"), [("beast.obj", False), ("happy_buddha.obj", True)])
def test_shared_meshes_become_manifold_and_decimate(name, merge):
    from nmc.decimate import decimate
    from nmc.mesh.io import load_mesh

    m = load_mesh(shared_path("meshes", name))
    if merge:  # the file's duplicate positions hide its non-manifold edges
        m, _ = clean_mesh(m, merge_duplicate_vertices=True, remove_degenerate=False,
                          remove_duplicate_faces=False)
    r = inspect_mesh(m)
    assert r.n_nonmanifold_edges > 0
    with pytest.raises(NonManifoldError):
        decimate(m.vertices, m.faces, target_vertices=2000)
    out, info = make_manifold(m)
    assert_manifold(out)
    assert info.n_split_vertices > 0
    dec = decimate(out.vertices, out.faces, target_vertices=2000)
    assert len(dec.vertices) <= 2000 and dec.reached


# --- the repair entry point -------------------------------------------------------------------


def _messy_mesh():
    """Two cones touching at the apex, an unreferenced vertex, a repeated-index and a duplicate
    (reversed) face."""
    v1, f1 = cone(1.0)
    v2, f2 = cone(-1.0)
    f2 = np.where(f2 == 0, 0, f2 + len(v1) - 1)
    v = np.vstack([v1, v2[1:], [[9.0, 9.0, 9.0]]])
    f = np.vstack([f1, f2, f1[2, ::-1], [[3, 3, 4]]])
    return Mesh(v, f)


@pytest.mark.parametrize("which", ["messy", "soup3", "soup7"])
def test_repair_default_is_make_manifold_bit_for_bit(which):
    from nmc.mesh.repair import repair

    if which == "messy":
        m = _messy_mesh()
    else:
        rng = np.random.default_rng(int(which[-1]))
        m = Mesh(rng.normal(size=(20, 3)), rng.integers(0, 20, size=(70, 3)))
    out, rep = repair(m)
    ref, info = make_manifold(m)
    for a, b in ((out.vertices, ref.vertices), (out.faces, ref.faces),
                 (rep.vertex_source, info.split_map.vertex_source),
                 (rep.face_source, info.split_map.face_source)):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    assert rep.manifold.to_dict() == info.to_dict()


def test_repair_counts_and_maps():
    from nmc.mesh.repair import repair

    m = _messy_mesh()
    out, rep = repair(m)
    assert_manifold(out)
    assert (rep.n_vertices_in, rep.n_faces_in) == (m.n_vertices, m.n_faces)
    assert rep.n_removed_unreferenced == 1 and rep.manifold.n_dropped_faces == 2
    assert rep.manifold.n_split_vertices == 1 and rep.changed
    # every output vertex and face traced back to the input by the maps
    np.testing.assert_array_equal(out.vertices, m.vertices[rep.vertex_source])
    src = m.faces[rep.face_source]
    np.testing.assert_array_equal(np.sort(rep.vertex_source[out.faces], axis=1), np.sort(src, 1))
    assert rep.n_vertices_out == m.n_vertices - 1 + 1  # one unreferenced gone, one apex copy


def test_repair_welds_a_triangle_soup():
    from nmc.mesh.repair import RepairConfig, repair

    v, f = icosphere(2)
    soup = Mesh(v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3))  # as an STL loads
    assert inspect_mesh(soup).n_boundary_edges == 3 * len(f)
    plain, _ = repair(soup)
    assert inspect_mesh(plain).n_boundary_edges == 3 * len(f)  # compress's default: no welding
    out, rep = repair(soup, RepairConfig(merge_duplicate_vertices=True))
    r = inspect_mesh(out)
    assert r.is_watertight and not r.inconsistent_winding
    assert out.n_vertices == len(v) and rep.n_merged_vertices == 3 * len(f) - len(v)
    np.testing.assert_array_equal(out.vertices[out.faces], soup.vertices[soup.faces])


def test_repair_zero_area_faces_optional():
    from nmc.errors import ConfigError as CE
    from nmc.mesh.repair import RepairConfig, repair

    v, f = icosphere(1)
    # a sliver: vertex 0, 1 and their midpoint (collinear, distinct indices)
    v2 = np.vstack([v, (v[f[0, 0]] + v[f[0, 1]]) / 2])
    m = Mesh(v2, np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]]))
    _, keep = repair(m)
    assert keep.n_removed_zero_area == 0 and keep.n_faces_out == len(f) + 1
    out, rep = repair(m, RepairConfig(remove_zero_area_faces=True))
    assert rep.n_removed_zero_area == 1 and rep.n_faces_out == len(f)
    assert rep.n_removed_unreferenced == 1  # the midpoint no longer used
    np.testing.assert_array_equal(out.vertices, v)
    with pytest.raises(CE):
        repair(m, RepairConfig(area_rel_tol=-1.0))


def test_closest_point_on_degenerate_triangles_matches_brute_force():
    """Triangles with coincident corners (seam faces of split meshes) must not divide by zero."""
    from nmc.mesh.cracks import _closest_on_triangle

    rng = np.random.default_rng(5)
    u, v = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 1, 201))
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    for case in range(60):
        a, b, c = rng.normal(size=(3, 3))
        if case % 3 == 0:
            b = a.copy()
        elif case % 3 == 1:
            c = b.copy()
        else:
            b = a.copy()
            c = a.copy()
        p = rng.normal(size=3) * 2
        x = _closest_on_triangle(p, a, b, c)
        samples = a + u[:, None] * (b - a) + v[:, None] * (c - a)
        brute = np.linalg.norm(samples - p, axis=1).min()
        assert np.isfinite(x).all()
        assert np.linalg.norm(x - p) <= brute + 1e-9
        assert np.linalg.norm(x - p) >= brute - 0.02 * np.linalg.norm(c - a + b - a) - 1e-9
