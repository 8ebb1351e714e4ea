"""Conformance of the JavaScript decoder (web/) with the reference decoder (docs/format.md §9).

A corpus of >= 50 ``.nmc`` files: WAVELET with Loop and midpoint subdivision in every frame,
Draco and raw base meshes, 1–4 subdivisions, the smallest and largest rate-controlled budgets;
the Draco codec; meshes with boundaries, many components and non-manifold input that the encoder
splits (``seams = 1``); procedural meshes and meshes of ../shared/meshes; neural files; FULLRES
files (format 1.3: every predictor and frame on meshes with boundaries, many components and
non-manifold vertices, and armadillo at a budget where ``--codec auto`` offers FULLRES). Each file
is decoded at every level (``level``) and, for progressive files, from every level prefix
(``partial``), by :func:`nmc.decode.decompress` and by one node process (``web/bin/nmc-batch.mjs``).
Per case: faces equal, max vertex error / bounding-box diagonal (0 = bit-identical for WAVELET,
DRACO and FULLRES; docs/format.md §9 allows 1e-9, and 1e-6 for NEURAL_FIELD), or the JavaScript
error (neural files and ``seams = 1`` files need web/src/neural.js and web/src/seams.js).

The corpus is cached in benchmarks/results/web_corpus/ (not in git), so reruns only decode.

Usage::

    .venv/bin/python benchmarks/bm_web_conformance.py [--rebuild] [--no-shared] [--no-neural]

Writes benchmarks/results/web_conformance.json and prints a summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

CORPUS = ROOT / "benchmarks" / "results" / "web_corpus"
RESULTS = ROOT / "benchmarks" / "results" / "web_conformance.json"
SHARED = ROOT.parent / "shared" / "meshes"


# --- procedural meshes ---------------------------------------------------------------------------


def bumpy_sphere(level: int = 3, seed: float = 0.0):
    from conftest import icosphere

    v, f = icosphere(level)
    v = v * (1.0 + 0.08 * np.sin(5 * v[:, :1] + seed) * np.cos(3 * v[:, 1:2]))
    return v, f


def torus(nu: int = 40, nv: int = 24):
    from conftest import torus as rippled_torus

    return rippled_torus(nu, nv, twist=0)


def wavy_sheet(n: int = 30):
    """An open height field: a mesh with one boundary loop."""
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n), indexing="ij")
    z = 0.15 * np.sin(3 * x) * np.cos(2 * y)
    v = np.stack([x, y, z], -1).reshape(-1, 3)
    from nmc.example import grid_faces

    return v, grid_faces(n, n)


def hemisphere():
    v, f = bumpy_sphere(3)
    keep = v[f].mean(axis=1)[:, 2] > -0.2
    return v, f[keep]


def components(k: int = 12):
    """k separate small bumpy spheres."""
    vs, fs, off = [], [], 0
    for i in range(k):
        v, f = bumpy_sphere(2, seed=float(i))
        vs.append(v * 0.3 + [i % 4, (i // 4) % 3, 0.2 * i])
        fs.append(f + off)
        off += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def fin_sphere():
    """A sphere with a fin on one edge: that edge has three faces (non-manifold)."""
    v, f = bumpy_sphere(3)
    a, b = f[0, 0], f[0, 1]
    tip = (v[a] + v[b]) * 0.8
    v = np.vstack([v, tip])
    return v, np.vstack([f, [[a, b, len(v) - 1]]])


def touching_spheres():
    """Two spheres sharing one vertex (a non-manifold vertex)."""
    v, f = bumpy_sphere(2)
    top = int(np.argmax(v[:, 2]))
    v2 = v.copy()
    v2[:, 2] = -v2[:, 2] + 2 * v[top, 2]
    f2 = f[:, ::-1] + len(v)
    bottom2 = top + len(v)
    f2[f2 == bottom2] = top
    return np.vstack([v, v2]), np.concatenate([f, f2])


# --- corpus --------------------------------------------------------------------------------------


def corpus_specs(shared: bool, neural: bool) -> list[dict]:
    """(name, mesh, how) of every file; names are the cache keys."""
    specs = []
    w = lambda **k: {"kind": "wavelet", **k}  # noqa: E731
    procedural = {"sphere": bumpy_sphere, "torus": torus, "sheet": wavy_sheet,
                  "hemisphere": hemisphere, "components": components, "fin": fin_sphere,
                  "touching": touching_spheres}
    grid = [
        w(scheme="loop", frame="normal", base="draco", s=2),
        w(scheme="midpoint", frame="normal", base="draco", s=3),
        w(scheme="loop", frame="local", base="raw", s=2),
        w(scheme="midpoint", frame="xyz", base="draco", s=2, update=0.0),
        w(scheme="loop", frame="xyz", base="draco", s=1, step=4e-3),
        w(scheme="loop", frame="normal", base="raw", s=3, lf=1.7, update=0.25),
    ]
    for mname in procedural:
        for i, g in enumerate(grid):
            if mname in ("fin", "touching", "components") and i >= 3:
                continue
            specs.append({"name": f"{mname}-{g['scheme']}-{g['frame']}-{g['base']}-s{g['s']}-{i}",
                          "mesh": mname, **g})
        specs.append({"name": f"{mname}-draco", "mesh": mname, "kind": "draco", "bits": 11})
    specs.append({"name": "sphere-draco-bits7", "mesh": "sphere", "kind": "draco", "bits": 7})
    specs.append({"name": "sphere-wavelet-s0", "mesh": "sphere", **w(scheme="loop", frame="normal",
                                                                     base="draco", s=0)})
    for size, cap in ((600, None), (40_000, 0)):  # the smallest and a large budget (no face cap)
        specs.append({"name": f"sphere-rate-{size}", "mesh": "sphere", "kind": "rate",
                      "size": size, "max_faces": cap})
    fr = lambda **k: {"kind": "fullres", **k}  # noqa: E731
    for mname, g in (("sheet", fr(step=2.0 ** -11, tangent=1.0)),
                     ("hemisphere", fr(step=2.0 ** -12, tangent=4.0)),
                     ("components", fr(step=2.0 ** -10, tangent=2.0, frame="fan")),
                     ("touching", fr(step=2.0 ** -12, tangent=3.0, predictor="midpoint")),
                     ("fin", fr(step=2.0 ** -13, tangent=1.0, frame="xyz")),
                     ("torus", fr(step=2.0 ** -14, tangent=8.0, frame="fan"))):
        specs.append({"name": f"{mname}-fullres-{g.get('predictor', 'parallelogram')}-"
                              f"{g.get('frame', 'gate')}-t{g['tangent']:g}", "mesh": mname, **g})
    if shared:
        # 130 KB: about 21 bits per vertex, where --codec auto offers FULLRES (t = 4)
        specs.append({"name": "armadillo-fullres-130000", "mesh": "armadillo.obj",
                      "kind": "fullres", "size": 130_000, "tangent": 4.0})
        for mname, sizes in (("fandisk.obj", (1500, 16_000)), ("rocker-arm.obj", (16_000,)),
                             ("stanford-bunny.obj", (16_000,)), ("armadillo.obj", (16_000,))):
            for size in sizes:
                specs.append({"name": f"{Path(mname).stem}-rate-{size}", "mesh": mname,
                              "kind": "rate", "size": size})
        specs.append({"name": "armadillo-rate-64000-nocap", "mesh": "armadillo.obj",
                      "kind": "rate", "size": 64_000, "max_faces": 0})
        specs.append({"name": "fandisk-draco", "mesh": "fandisk.obj", "kind": "draco", "bits": 12})
    if neural:
        specs.append({"name": "sphere-neural", "mesh": "sphere", "kind": "neural"})
        specs.append({"name": "fin-neural", "mesh": "fin", "kind": "neural"})
    return specs, procedural


def build(spec: dict, procedural: dict, remeshers: dict) -> bytes:
    from nmc.bitstream import BaseMeshCoding, CodecKind, Header, SectionId, write_container
    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.mesh.core import Mesh
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    key = spec["mesh"]
    if key not in remeshers:
        if key in procedural:
            v, f = procedural[key]()
            mesh = Mesh(v * 1.5 + [0.2, -0.4, 1.0], f)
        else:
            from nmc.mesh.io import load_mesh

            mesh = load_mesh(SHARED / key)
        remeshers[key] = Remesher(mesh)
    r = remeshers[key]
    kind = spec["kind"]
    if kind == "wavelet":
        cfg = WaveletConfig(step=spec.get("step", 1.5e-3), scheme=spec["scheme"],
                            frame=spec["frame"], update=spec.get("update", 0.125),
                            level_factor=spec.get("lf", 2.0))
        nv = 40 if key in ("components",) else 60
        p = WaveletParams(coarse_vertices=nv if key != "components" else 300,
                          subdivisions=spec["s"], base_coding=spec["base"], wavelet=cfg)
        return encode_wavelet(r, p, decode=False).data
    if kind == "draco":
        from nmc.baselines.draco import draco_encode

        data = draco_encode(r.mesh, quantization_bits=spec["bits"])
        h = Header(codec=CodecKind.DRACO, base_mesh_coding=BaseMeshCoding.DRACO,
                   base_mesh_bits=spec["bits"])
        return write_container(h, [(SectionId.BASE_MESH, data)])
    if kind == "fullres":
        from nmc.codecs.fullres import FullresCoder, FullresParams

        coder = FullresCoder(r.mesh)
        if "size" in spec:
            return coder.fit(spec["size"], spec["tangent"], decode=False).data
        return coder.encode(FullresParams(spec["step"], spec["tangent"],
                                          spec.get("predictor", "parallelogram"),
                                          spec.get("frame", "gate")), decode=False).data
    if kind == "rate":
        from nmc.rate import CompressConfig, compress

        cfg = CompressConfig(codec="wavelet", size=spec["size"], search_samples=5000,
                             max_faces=spec.get("max_faces"))
        return compress(r.mesh, cfg, remesher=r).data
    if kind == "neural":
        from nmc.codecs.neural import NeuralParams, encode_neural
        from nmc.field import PRESETS, TrainConfig

        train = TrainConfig(epochs=2, batch_size=256, prune_epochs=(1,), schedule_epochs=2)
        return encode_neural(r, NeuralParams(40, 1, field=PRESETS["smoke"].field, train=train),
                             progress=False, seed=0).data
    raise ValueError(kind)


def cases_of(name: str, data: bytes) -> list[dict]:
    """Decode cases of one file: every level, and every level prefix of a progressive file."""
    from nmc.decode import info, level_prefixes

    inf = info(data)
    s = 0 if inf["codec"] in ("draco", "fullres") else inf["subdivisions"]
    cases = [{"file": name, "level": lev} for lev in range(s + 1)]
    if inf["codec"] == "wavelet":
        for lev, cut in enumerate(level_prefixes(data)[:-1]):
            cases.append({"file": name, "prefix": cut, "prefix_level": lev})
    return cases


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rebuild", action="store_true", help="re-encode the cached corpus")
    ap.add_argument("--no-shared", action="store_true", help="leave out ../shared meshes")
    ap.add_argument("--no-neural", action="store_true", help="leave out neural files")
    args = ap.parse_args(argv)

    from test_web_decoder import js_decode_batch, node_available, relative_error

    from nmc.bitstream import read_header
    from nmc.decode import decompress, info
    from nmc.errors import NMCError

    why = node_available()
    if why:
        print(f"cannot run: {why}")
        return 1
    specs, procedural = corpus_specs(shared=SHARED.is_dir() and not args.no_shared,
                                     neural=not args.no_neural)
    CORPUS.mkdir(parents=True, exist_ok=True)
    remeshers: dict = {}
    files: dict[str, bytes] = {}
    t0 = time.perf_counter()
    for spec in specs:
        path = CORPUS / f"{spec['name']}.nmc"
        if args.rebuild or not path.exists():
            ts = time.perf_counter()
            try:
                path.write_bytes(build(spec, procedural, remeshers))
            except NMCError as e:
                print(f"  {spec['name']}: not built ({type(e).__name__}: {e})")
                continue
            print(f"  built {spec['name']} ({path.stat().st_size} B, "
                  f"{time.perf_counter() - ts:.1f} s)")
        files[spec["name"]] = path.read_bytes()
    build_s = time.perf_counter() - t0

    cases = []
    for name, data in files.items():
        cases += cases_of(name, data)
    prefix_dir = CORPUS / "prefixes"
    prefix_dir.mkdir(exist_ok=True)
    jobs = []
    for c in cases:
        if "prefix" in c:
            p = prefix_dir / f"{c['file']}-{c['prefix']}.nmc"
            p.write_bytes(files[c["file"]][:c["prefix"]])
            jobs.append({"path": p, "partial": True})
        else:
            jobs.append({"path": CORPUS / f"{c['file']}.nmc", "level": c["level"]})
    t1 = time.perf_counter()
    got = js_decode_batch(jobs, CORPUS / "js", timeout_ms=120_000)
    js_s = time.perf_counter() - t1
    rows = []
    t2 = time.perf_counter()
    for c, r in zip(cases, got, strict=True):
        data = files[c["file"]]

        inf = info(data)
        row = {**c, "codec": inf["codec"],
               "seams": int(read_header(data).header.extra.get("seams", 0) == 1),
               "js_ms": r.get("ms")}
        try:
            ref = (decompress(data[:c["prefix"]], partial=True) if "prefix" in c
                   else decompress(data, level=c["level"]))
        except NMCError as e:
            row["python_error"] = type(e).__name__
            ref = None
        if not r["ok"]:
            row.update(js_error=r["error"], js_message=r["message"][:200], js_nmc_error=r["nmc"])
        elif ref is not None:
            row["faces_equal"] = bool(r["faces"].shape == ref.faces.shape
                                      and np.array_equal(r["faces"], ref.faces))
            row["vertex_error"] = relative_error(r["vertices"], ref.vertices)
            row["bit_identical"] = (r["vertices"].tobytes()
                                    == np.ascontiguousarray(ref.vertices).tobytes())
            row["faces"] = int(len(ref.faces))
        rows.append(row)
    py_s = time.perf_counter() - t2

    decoded = [r for r in rows if "vertex_error" in r]
    tol = {"neural": 1e-6}
    summary = {
        "files": len(files),
        "cases": len(rows),
        "decoded_by_both": len(decoded),
        "faces_equal": sum(r["faces_equal"] for r in decoded),
        "bit_identical": sum(r["bit_identical"] for r in decoded),
        "max_vertex_error": max((r["vertex_error"] for r in decoded), default=None),
        "max_vertex_error_by_codec": {
            k: max((r["vertex_error"] for r in decoded if r["codec"] == k), default=None)
            for k in ("wavelet", "draco", "neural", "fullres")},
        "within_tolerance": sum(r["faces_equal"] and r["vertex_error"] <= tol.get(r["codec"], 1e-9)
                                for r in decoded),
        "js_errors": {},
        "python_errors": sum("python_error" in r for r in rows),
        "build_seconds": build_s,
        "js_seconds": js_s,
        "python_seconds": py_s,
    }
    for r in rows:
        if "js_error" in r:
            summary["js_errors"][r["js_error"]] = summary["js_errors"].get(r["js_error"], 0) + 1
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"summary": summary, "cases": rows}, indent=1))
    print(json.dumps(summary, indent=1))
    for r in rows:
        if "js_error" in r:
            print(f"  JS {r['js_error']}: {r['file']} {r.get('level', r.get('prefix'))}: "
                  f"{r['js_message'][:120]}")
        elif "vertex_error" in r and not (r["faces_equal"] and r["bit_identical"]):
            print(f"  DIFF {r['file']} {r.get('level', r.get('prefix'))}: faces_equal "
                  f"{r['faces_equal']}, error {r['vertex_error']:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
