"""NGF reference points for the rate–distortion comparison (paper §4, Table 1, "NGF" columns).

Neural Geometry Fields (Sivaram et al. 2024) need CUDA to train, but their pretrained models can be
decoded on a CPU. Two of the shipped models describe meshes we have
(../shared/docs/baselines.md, "NGF"):

* ``armadillo.bin`` ↔ ``armadillo.obj`` (same axes);
* ``nefertiti.bin`` ↔ ``nefertiti.obj`` with NGF (x, y, z) = reference (−x, z, y).

Decoding follows the stream layout and recipe of ../shared/docs/baselines.md: every quad patch is
sampled on
a 16×16 (u, v) grid, corner positions and features are blended bilinearly, the blended features and
a sin/cos encoding of the blended position go through a 68→64→64→64→3 MLP (LeakyReLU 0.01), and the
output displaces the blended position. Grid quads are split along their shorter diagonal and the
coinciding patch-boundary samples are merged.

NGF normalizes its meshes its own way, so the decoded surface is first mapped onto the reference by
bounding boxes and then refined by a few closest-point iterations of an isotropic scale + offset
(4 parameters, no rotation). The metric is then :func:`nmc.metrics.evaluate` with 1,000,000
samples, exactly as ``benchmarks/rd.py`` measures every other codec. Both the bounding-box-only and
the refined numbers are recorded.

The rate is the size of the ``.bin`` file: it holds raw little-endian float32/int32 arrays with no
entropy coding or quantization, so the same parameters would fit in fewer bytes with even a
simple coder (``config.lzma9_bytes`` records what a generic compressor gets from the file as it
is, for reference only). Each model is decoded in its own child process so that ``peak_mb`` is
its own.

Usage::

    python benchmarks/ngf_reference.py                 # both models, 1M samples
    python benchmarks/ngf_reference.py --meshes armadillo --samples 200000

Writes ``benchmarks/results/rd/<mesh>__ngf.json`` in the schema of
``benchmarks/results_schema.py`` (``benchmark: "ngf"``; budget = the model's size).
"""

from __future__ import annotations

import argparse
import json
import lzma
import os
import resource
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from nmc.errors import BitstreamError, ConfigError
from nmc.mesh.core import Mesh, bbox_frame

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_schema import ResultsFile, Run  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "meshes"
NGF_DIR = SHARED / "ngf_pretrained"
RESULTS = REPO / "benchmarks" / "results" / "rd"

#: reference-mesh axis order and signs for each model: ref[:, i] = sign[i] * ngf[:, perm[i]]
AXES: dict[str, tuple[tuple[int, int, int], tuple[float, float, float]]] = {
    "armadillo": ((0, 1, 2), (1.0, 1.0, 1.0)),
    # NGF (x, y, z) = ref (-x, z, y)  =>  ref (x, y, z) = (-ngf_x, ngf_z, ngf_y)
    "nefertiti": ((0, 2, 1), (-1.0, 1.0, 1.0)),
}

#: numbers that ../shared/docs/baselines.md gives for these models (d_pm x1e4, unoriented
#: d_norm degrees)
DOC_NUMBERS = {"armadillo": (6.50, 6.1), "nefertiti": (4.14, 3.6)}


class NGFFormatError(BitstreamError):
    """An NGF ``.bin`` stream is truncated or its header announces impossible sizes."""


@dataclass(frozen=True)
class NGFModel:
    """The contents of one pretrained NGF stream.

    Attributes
    ----------
    positions : (V, 3) float32
        Control-vertex positions.
    features : (V, C) float32
        Control-vertex feature vectors.
    quads : (P, 4) int32
        Corner indices of each quad patch, in blending order c0, c1, c2, c3.
    weights : list of (out, in) float32
        The MLP's linear layers, first to last.
    biases : list of (out,) float32
    n_bytes : int
        Size of the stream in bytes.
    """

    positions: np.ndarray
    features: np.ndarray
    quads: np.ndarray
    weights: list[np.ndarray]
    biases: list[np.ndarray]
    n_bytes: int

    def byte_breakdown(self) -> dict[str, int]:
        """Bytes per part of the stream (everything is raw 4-byte values)."""
        layers = 4 * sum(w.size + b.size for w, b in zip(self.weights, self.biases)) \
            + 4 * 3 * len(self.weights)
        return {
            "header": 12,
            "positions_f32": 4 * self.positions.size,
            "features_f32": 4 * self.features.size,
            "quads_i32": 4 * self.quads.size,
            "mlp_f32_and_shapes": layers,
        }


def read_ngf(data: bytes) -> NGFModel:
    """Parse an NGF stream (layout in ../shared/docs/baselines.md, "NGF").

    Parameters
    ----------
    data : bytes

    Returns
    -------
    NGFModel
    """
    pos = 0

    def take(dtype: str, count: int) -> np.ndarray:
        nonlocal pos
        n = 4 * count
        if count < 0 or pos + n > len(data):
            raise NGFFormatError(
                f"NGF stream ends at byte {len(data)} but needs {pos + n}: the file is truncated "
                "or not an NGF model"
            )
        out = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
        pos += n
        return out

    n_patch, n_vert, n_feat = (int(x) for x in take("<i4", 3))
    if min(n_patch, n_vert, n_feat) <= 0:
        raise NGFFormatError(f"NGF header (P={n_patch}, V={n_vert}, C={n_feat}) is not positive")
    positions = take("<f4", 3 * n_vert).reshape(n_vert, 3)
    features = take("<f4", n_feat * n_vert).reshape(n_vert, n_feat)
    quads = take("<i4", 4 * n_patch).reshape(n_patch, 4)
    if quads.min() < 0 or quads.max() >= n_vert:
        raise NGFFormatError("NGF quad corner index outside the control vertices")
    weights = []
    for _ in range(4):
        rows, cols = (int(x) for x in take("<i4", 2))
        weights.append(take("<f4", rows * cols).reshape(rows, cols))
    biases = []
    for w in weights:
        (length,) = (int(x) for x in take("<i4", 1))
        if length != w.shape[0]:
            raise NGFFormatError(f"NGF bias length {length} does not match layer rows {w.shape[0]}")
        biases.append(take("<f4", length))
    if pos != len(data):
        raise NGFFormatError(f"NGF stream has {len(data) - pos} bytes after the last bias")
    return NGFModel(positions, features, quads, weights, biases, len(data))


def _encode_inputs(feat: np.ndarray, p: np.ndarray, frequencies: int) -> np.ndarray:
    """``[features, sin(2^0 p), cos(2^0 p), ..., sin(2^(K-1) p), cos(2^(K-1) p)]``, (N, C + 6K)."""
    parts = [feat]
    for k in range(frequencies):
        q = p * (2.0 ** k)
        parts += [np.sin(q), np.cos(q)]
    return np.concatenate(parts, axis=1)


def _mlp(x: np.ndarray, weights: list[np.ndarray], biases: list[np.ndarray]) -> np.ndarray:
    for i, (w, b) in enumerate(zip(weights, biases)):
        x = x @ w.T + b
        if i < len(weights) - 1:
            x = np.where(x > 0, x, np.float32(0.01) * x)
    return x


def _grid_faces(res: int) -> np.ndarray:
    """Index pattern of one patch's grid quads: (res-1)^2 rows of the 4 corners a, b, c, d."""
    i, j = np.meshgrid(np.arange(res - 1), np.arange(res - 1), indexing="ij")
    a = (i * res + j).ravel()
    return np.stack([a, a + res, a + res + 1, a + 1], axis=1)


def decode_ngf(model: NGFModel, resolution: int = 16, frequencies: int = 8,
               merge_tol: float = 1e-6, chunk: int = 200_000) -> Mesh:
    """Decode an NGF model into a triangle mesh (recipe in ../shared/docs/baselines.md, "NGF").

    Parameters
    ----------
    model : NGFModel
    resolution : int
        Samples per side of each patch's (u, v) grid.
    frequencies : int
        Octaves of the positional encoding (the input width must be C + 6 * frequencies).
    merge_tol : float
        Samples closer than ``merge_tol`` times the bounding-box diagonal are merged.
    chunk : int
        Grid samples per MLP batch.

    Returns
    -------
    Mesh
        Merged vertices (N, 3) float64 in NGF's axes and units, faces (F, 3) int64.
    """
    n_in = model.weights[0].shape[1]
    if n_in != model.features.shape[1] + 6 * frequencies:
        raise ConfigError(
            f"the network takes {n_in} inputs but features ({model.features.shape[1]}) + "
            f"6 x {frequencies} frequencies give {model.features.shape[1] + 6 * frequencies}; "
            "pass the matching `frequencies`"
        )
    t = np.linspace(0.0, 1.0, resolution, dtype=np.float32)
    u, v = (g.ravel() for g in np.meshgrid(t, t, indexing="ij"))
    blend = np.stack([(1 - u) * (1 - v), u * (1 - v), u * v, (1 - u) * v], axis=1)  # (R*R, 4)
    cp = model.positions[model.quads]  # (P, 4, 3)
    cf = model.features[model.quads]  # (P, 4, C)
    p = np.einsum("sk,pkd->psd", blend, cp).reshape(-1, 3)
    f = np.einsum("sk,pkd->psd", blend, cf).reshape(-1, cf.shape[2])
    out = np.empty_like(p)
    for s in range(0, len(p), chunk):
        x = _encode_inputs(f[s:s + chunk], p[s:s + chunk], frequencies)
        out[s:s + chunk] = _mlp(x, model.weights, model.biases)
    verts = (p + out).astype(np.float64)

    # two triangles per grid quad, split along the shorter diagonal
    quad = _grid_faces(resolution)[None, :, :] + (resolution ** 2) * np.arange(
        len(model.quads))[:, None, None]
    quad = quad.reshape(-1, 4)
    a, b, c, d = (verts[quad[:, k]] for k in range(4))
    ac = np.einsum("ij,ij->i", a - c, a - c)
    bd = np.einsum("ij,ij->i", b - d, b - d)
    use_ac = ac <= bd
    tri_ac = np.concatenate([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]])
    tri_bd = np.concatenate([quad[:, [0, 1, 3]], quad[:, [1, 2, 3]]])
    mask = np.concatenate([use_ac, use_ac])
    faces = np.where(mask[:, None], tri_ac, tri_bd)

    # merge coinciding patch-boundary samples
    diag = float(np.linalg.norm(verts.max(0) - verts.min(0)))
    pairs = cKDTree(verts).query_pairs(merge_tol * diag, output_type="ndarray")
    n = len(verts)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_comp, label = connected_components(graph, directed=False)
    merged = np.zeros((n_comp, 3))
    np.add.at(merged, label, verts)
    merged /= np.bincount(label, minlength=n_comp)[:, None]
    faces = label[faces]
    keep = ((faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
            & (faces[:, 0] != faces[:, 2]))
    return Mesh(merged, faces[keep])


def to_reference_axes(vertices: np.ndarray, name: str) -> np.ndarray:
    """Map (N, 3) NGF-axis points to the reference mesh's axes (see ``AXES``)."""
    perm, sign = AXES[name]
    return vertices[:, list(perm)] * np.asarray(sign)


def orient_like(recon: Mesh, ref: Mesh, probe: int = 20_000, seed: int = 0) -> Mesh:
    """Make ``recon``'s winding consistent and, per connected piece, agree with ``ref``'s normals.

    The faces are first oriented consistently per component (``igl.bfs_orient``); each component
    is then flipped if most of its sampled face normals point against the reference's normal at
    the closest point.
    """
    f, comp = igl.bfs_orient(recon.faces)
    f = np.asarray(f, dtype=np.int64)
    comp = np.asarray(comp).ravel()
    rv, rf = ref.vertices, ref.faces
    tree = igl.AABB()
    tree.init(rv, rf)
    rng = np.random.default_rng(seed)
    sel = rng.choice(len(f), size=min(probe, len(f)), replace=False)
    v = recon.vertices
    cen = v[f[sel]].mean(axis=1)
    n = np.cross(v[f[sel, 1]] - v[f[sel, 0]], v[f[sel, 2]] - v[f[sel, 0]])
    _sq, idx, _c = tree.squared_distance(rv, rf, cen)
    rn = np.cross(rv[rf[idx, 1]] - rv[rf[idx, 0]], rv[rf[idx, 2]] - rv[rf[idx, 0]])
    vote = np.zeros(int(comp.max()) + 1)
    np.add.at(vote, comp[sel], np.sign(np.einsum("ij,ij->i", n, rn)))
    flip = vote[comp] < 0
    f[flip] = f[flip][:, ::-1]
    return Mesh(v, f)


def align_to_reference(recon: Mesh, ref: Mesh, *, iterations: int = 12, samples: int = 200_000,
                       seed: int = 0) -> tuple[Mesh, dict, Mesh]:
    """Place ``recon`` onto ``ref``: bounding boxes first, then an isotropic scale + offset fit.

    The refinement alternates closest-point pairing in both directions (samples of each surface
    against the other) with the least-squares scale ``s`` and offset ``t`` of ``s x + t ≈ y``.

    Returns
    -------
    aligned : Mesh
        The refined placement, in the reference's units.
    info : dict
        Scale and offset of the refinement (in the reference's normalized frame) per iteration.
    bbox_only : Mesh
        The placement by bounding boxes alone.
    """
    fr = bbox_frame(ref.vertices, ref.faces)
    fx = bbox_frame(recon.vertices, recon.faces)
    x0 = fx.apply(recon.vertices)  # recon in its own normalized frame
    yv = fr.apply(ref.vertices)
    ytree = igl.AABB()
    ytree.init(yv, ref.faces)
    _b, _fi, ys = igl.random_points_on_mesh(samples, yv, ref.faces, seed)
    s_total, t_total = 1.0, np.zeros(3)
    history = []
    x = x0
    for _ in range(iterations):
        _b, _fi, xs = igl.random_points_on_mesh(samples, x, recon.faces, seed + 1)
        _sq, _i, y_of_x = ytree.squared_distance(yv, ref.faces, xs)
        xtree = igl.AABB()
        xtree.init(x, recon.faces)
        _sq, _i, x_of_y = xtree.squared_distance(x, recon.faces, ys)
        src = np.vstack([xs, x_of_y])
        dst = np.vstack([y_of_x, ys])
        ms, md = src.mean(0), dst.mean(0)
        s = float(np.sum((src - ms) * (dst - md)) / np.sum((src - ms) ** 2))
        t = md - s * ms
        x = s * x + t
        s_total, t_total = s * s_total, s * t_total + t
        history.append({"scale": s, "offset": t.tolist(),
                        "mean_pair_dist": float(np.linalg.norm(src - dst, axis=1).mean())})
    info = {"scale": s_total, "offset": t_total.tolist(), "iterations": history}
    return Mesh(fr.invert(x), recon.faces), info, Mesh(fr.invert(x0), recon.faces)


def run_one(name: str, samples: int, seed: int) -> dict:
    """Decode, align and measure one model; returns the run record of ``benchmarks/rd.py``."""
    from nmc.mesh.io import load_mesh
    from nmc.metrics import ReferenceEvaluator

    ref = load_mesh(SHARED / f"{name}.obj")
    path = NGF_DIR / f"{name}.bin"
    t0 = time.perf_counter()
    data = path.read_bytes()
    model = read_ngf(data)
    decoded = decode_ngf(model)
    dec_s = time.perf_counter() - t0
    recon = Mesh(to_reference_axes(decoded.vertices, name), decoded.faces)
    aligned, align, bbox_only = align_to_reference(recon, ref, seed=seed)
    aligned = orient_like(aligned, ref)
    bbox_only = Mesh(bbox_only.vertices, aligned.faces)
    ev = ReferenceEvaluator(ref, samples=samples, seed=seed)
    m = ev.evaluate(aligned).to_json_dict()
    m0 = ev.evaluate(bbox_only).to_json_dict()
    ev_u = ReferenceEvaluator(ref, samples=samples, seed=seed, oriented=False)
    unoriented = ev_u.evaluate(aligned).d_norm_deg
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    config = {
        "model": path.name,
        "patches": int(len(model.quads)),
        "control_vertices": int(len(model.positions)),
        "feature_size": int(model.features.shape[1]),
        "resolution": 16,
        "decoded_vertices": decoded.n_vertices,
        "decoded_faces": decoded.n_faces,
        "stream": "raw little-endian float32/int32, no quantization or entropy coding",
        "byte_breakdown": model.byte_breakdown(),
        "lzma9_bytes": len(lzma.compress(data, preset=9)),
        "encode": "not run: pretrained model (NGF trains with CUDA only)",
        "alignment": align,
        "bbox_only": m0,
        "d_norm_deg_unoriented": float(unoriented),
        "doc_numbers": {"d_pm_x1e4": DOC_NUMBERS[name][0],
                        "d_norm_deg_unoriented": DOC_NUMBERS[name][1]},
    }
    run = Run(name, "ngf", budget=model.n_bytes, bytes=model.n_bytes, metrics=m,
              timings={"encode_s": None, "decode_s": dec_s, "peak_mb": peak_mb},
              decoded_faces=decoded.n_faces, config=config)
    return {"run": run.to_dict(), "vertices": ref.n_vertices, "faces": ref.n_faces}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--meshes", default=",".join(AXES))
    ap.add_argument("--samples", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--child", metavar="MESH", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        msg = run_one(args.child, args.samples, args.seed)
        sys.stdout.write("RESULT " + json.dumps(msg) + "\n")
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.meshes.split(","):
        if name not in AXES:
            raise SystemExit(f"no NGF reference for {name!r}; choose from {', '.join(AXES)}")
        if not (NGF_DIR / f"{name}.bin").exists() or not (SHARED / f"{name}.obj").exists():
            print(f"skip {name}: {NGF_DIR / (name + '.bin')} or its reference mesh is absent")
            continue
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, __file__, "--child", name, "--samples", str(args.samples),
             "--seed", str(args.seed)], capture_output=True, text=True)
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if proc.returncode != 0 or not lines:
            print(f"{name}: FAILED\n{proc.stderr}")
            return 1
        msg = json.loads(lines[-1][len("RESULT "):])
        rec = Run.from_dict(msg["run"])
        ResultsFile("ngf", [rec], {"mesh": name, "codec": "ngf", "vertices": msg["vertices"],
                                   "faces": msg["faces"], "samples": args.samples}).save(
            args.out / f"{name}__ngf.json")
        c = rec.config
        doc_pm, doc_norm = DOC_NUMBERS[name]
        print(f"{name:>10} {rec.bytes:>7} B  d_pm {rec.d_pm:6.3f} "
              f"(bbox only {c['bbox_only']['d_pm_x1e4']:6.3f}, doc {doc_pm:.2f})  "
              f"d_norm {rec.d_norm:5.2f} (unoriented {c['d_norm_deg_unoriented']:5.2f}, "
              f"doc {doc_norm:.1f})  haus {rec.metrics['hausdorff_x1e4']:6.2f}  "
              f"decode {rec.timings['decode_s']:5.2f} s  peak {rec.timings['peak_mb']:5.0f} MB  "
              f"V {c['decoded_vertices']} F {c['decoded_faces']}  "
              f"({time.perf_counter() - t0:.0f} s, load {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
