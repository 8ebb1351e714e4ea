"""The ``nmc`` command line: a thin layer over the library.

Each command parses its arguments, calls one library function and prints the result. Every
:class:`~nmc.errors.NMCError` becomes a one-line message on stderr and exit status 2; nothing the
user gave is overwritten unless ``--force`` says so.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from nmc import __version__
from nmc.errors import NMCError, OutputExistsError

EXIT_USAGE = 2


def _out_path(path: str, force: bool, inputs: Sequence[str] = ()) -> Path:
    """Validate an output path: never an input, never an existing file without --force."""
    out = Path(path)
    for p in inputs:
        if Path(p).exists() and out.exists() and out.resolve() == Path(p).resolve():
            raise OutputExistsError(f"output {out} is the input file; choose another output path")
    if out.exists() and not force:
        raise OutputExistsError(f"{out} exists; pass --force to overwrite it")
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    return out


def _print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=False) + "\n")


# --- commands -----------------------------------------------------------------------------------


def cmd_example(args: argparse.Namespace) -> int:
    from nmc.example import example_mesh
    from nmc.mesh.io import save_mesh

    out = _out_path(args.output, args.force)
    mesh = example_mesh(args.resolution)
    save_mesh(out, mesh, overwrite=True)
    sys.stdout.write(f"wrote {out} ({mesh.n_vertices} vertices, {mesh.n_faces} faces)\n")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from nmc.mesh.inspect import describe_file

    sys.stdout.write(describe_file(args.mesh, as_json=args.json) + "\n")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from nmc.mesh.io import load_mesh
    from nmc.metrics import evaluate

    original, recon = load_mesh(args.original), load_mesh(args.recon)
    m = evaluate(original, recon, samples=args.samples, seed=args.seed)
    d = m.to_json_dict()
    if args.json:
        _print_json(d)
    else:
        sys.stdout.write(
            f"d_pm x1e4 = {d['d_pm_x1e4']:.4f}   d_norm = {d['d_norm_deg']:.3f} deg   "
            f"Hausdorff x1e4 = {d['hausdorff_x1e4']:.3f}\n"
        )
    return 0


def cmd_baseline(args: argparse.Namespace) -> int:
    from nmc.baselines import run_baseline
    from nmc.mesh.io import load_mesh
    from nmc.units import parse_size

    out = _out_path(args.output, args.force, [args.mesh]) if args.output else None
    mesh = load_mesh(args.mesh)
    result = run_baseline(
        args.codec, mesh, budget_bytes=parse_size(args.size) if args.size else None,
        bits=args.bits, seed=args.seed,
        samples=args.samples, progress=not args.json,
    )
    if out is not None:
        out.write_bytes(result.data)
    d = result.to_json_dict()
    if args.json:
        _print_json(d)
    else:
        sys.stdout.write(
            f"{args.codec}: {d['bytes']} bytes, {d['faces']} faces, {d['bits']} bits, "
            f"d_pm x1e4 = {d['d_pm_x1e4']:.4f}, d_norm = {d['d_norm_deg']:.3f} deg"
            + (f" -> {out}" if out else "")
            + "\n"
        )
    return 0


def _write_atomic(out: Path, data: bytes) -> None:
    """Write ``data`` to ``out`` through a temporary file, so a failure leaves no partial file."""
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(out)


def cmd_compress(args: argparse.Namespace) -> int:
    from nmc.mesh.io import load_mesh
    from nmc.rate import CompressConfig, compress
    from nmc.units import format_size, parse_size

    out = _out_path(args.output, args.force, [args.mesh])
    cfg = CompressConfig(
        codec=args.codec,
        size=parse_size(args.size) if args.size else None,
        preset=args.preset,
        epochs=args.epochs,
        device=args.device,
        seed=args.seed,
        neural_in_auto=True if args.with_neural else None,
        base_coding=args.base_coding,
        weight_bits=args.weight_bits,
        threads=args.threads,
        progress=not args.json,
    )
    mesh = load_mesh(args.mesh)
    enc = compress(mesh, cfg)
    _write_atomic(out, enc.data)
    if args.json:
        _print_json({"output": str(out), "bytes": enc.n_bytes, "codec": enc.codec,
                     "seconds": enc.seconds, "sections": enc.sections, "params": enc.params,
                     "candidates": enc.candidates})
    else:
        sections = ", ".join(f"{k} {v}" for k, v in enc.sections.items())
        sys.stdout.write(
            f"wrote {out}: {format_size(enc.n_bytes)} ({enc.n_bytes} bytes; {sections}), "
            f"codec {enc.codec}, {enc.seconds:.1f} s\n"
        )
    return 0


def cmd_compress_batch(args: argparse.Namespace) -> int:
    from nmc.batch import compress_batch
    from nmc.rate import CompressConfig
    from nmc.units import parse_size

    cfg = CompressConfig(
        codec=args.codec,
        size=parse_size(args.size) if args.size else None,
        preset=args.preset,
        seed=args.seed,
        progress=False,
    )
    inputs = args.inputs[0] if len(args.inputs) == 1 else args.inputs
    results = compress_batch(inputs, args.output, cfg, workers=args.workers,
                             executor=args.executor, resume=not args.no_resume,
                             stream=None if args.json else sys.stdout)
    if args.json:
        _print_json([r.to_dict() for r in results])
    return 0 if all(r.ok for r in results) else 1


def cmd_decompress(args: argparse.Namespace) -> int:
    from nmc.decode import decompress
    from nmc.mesh.io import MeshFileNotFoundError, save_mesh

    src = Path(args.input)
    if not src.is_file():
        raise MeshFileNotFoundError(f"{src} does not exist or is not a file")
    out = _out_path(args.output, args.force, [args.input])
    mesh = decompress(src.read_bytes(), level=args.level, activation_bits=args.activation_bits)
    save_mesh(out, mesh, overwrite=True)
    sys.stdout.write(f"wrote {out} ({mesh.n_vertices} vertices, {mesh.n_faces} faces)\n")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from nmc.decode import info
    from nmc.mesh.io import MeshFileNotFoundError

    src = Path(args.input)
    if not src.is_file():
        raise MeshFileNotFoundError(f"{src} does not exist or is not a file")
    d = info(src.read_bytes())
    if args.json:
        _print_json(d)
        return 0
    lines = [f"{src}: nmc format {d['format_version']}, {d['file_bytes']} bytes, "
             f"codec {d['codec']}, {d['subdivisions']} subdivisions",
             f"  base mesh: {d['base_mesh_coding']} ({d['base_mesh_bits']} bits), "
             f"{d['base_mesh_bytes']} bytes; displacements: {d['displacement_bytes']} bytes"]
    if "network" in d:
        n = d["network"]
        lines.append(f"  network: {n['hidden_layers']} x {n['width']}, {n['ring_layers']} ring "
                     f"layers, Q = {n['pe_frequencies']}, {n['activation']}, "
                     f"{n['weight_bits']}-bit weights")
    if "wavelet" in d:
        lines.append("  wavelet: " + ", ".join(f"{k} {v:g}" if isinstance(v, float) else
                                               f"{k} {v}" for k, v in d["wavelet"].items()))
    lines.append("  bytes: " + ", ".join(f"{k} {v}" for k, v in d["parts"].items())
                 + f" (sum {sum(d['parts'].values())})")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


def cmd_remesh(args: argparse.Namespace) -> int:
    from nmc.mesh.core import Mesh
    from nmc.mesh.io import load_mesh, save_mesh
    from nmc.remesh import Remesher

    out = _out_path(args.output, args.force, [args.mesh])
    coarse_out = _out_path(args.coarse_out, args.force, [args.mesh]) if args.coarse_out else None
    remesher = Remesher(load_mesh(args.mesh), progress=True, cost=args.cost)
    res = remesher.remesh(args.coarse_vertices, args.subdivisions, base_coding=None)
    fine = res.level(args.subdivisions)
    frame = remesher.frame
    save_mesh(out, Mesh(frame.invert(fine.vertices), fine.faces), overwrite=True)
    msg = f"wrote {out} ({fine.n_vertices} vertices, {fine.n_faces} faces; worst clamp " \
          f"{res.worst_clamp:.1e})"
    if coarse_out is not None:
        save_mesh(coarse_out, Mesh(frame.invert(res.coarse.vertices), res.coarse.faces),
                  overwrite=True)
        msg += f"; coarse mesh {coarse_out} ({res.coarse.n_vertices} vertices)"
    sys.stdout.write(msg + "\n")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from nmc.mesh.io import load_mesh
    from nmc.render import render_side_by_side, save_png

    out = _out_path(args.output, args.force, args.meshes)
    meshes = [load_mesh(m) for m in args.meshes]
    labels = args.labels.split(",") if args.labels else [Path(m).name for m in args.meshes]
    if len(labels) != len(meshes):
        from nmc.errors import ConfigError

        raise ConfigError(f"--labels has {len(labels)} entries for {len(meshes)} meshes")
    image = render_side_by_side(meshes, labels, size=args.size, azimuth=args.azimuth,
                                elevation=args.elevation)
    save_png(out, image)
    sys.stdout.write(f"wrote {out}\n")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from nmc.demo import run_demo

    run_demo(quick=args.quick, output_dir=Path(args.output_dir), seed=args.seed)
    return 0


# --- parser -------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="nmc",
        description="Mesh compression with quantized neural displacement fields.",
    )
    p.add_argument("--version", action="version", version=f"nmc {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name: str, func: Callable, help_: str, epilog: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=help_, epilog=epilog,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
        sp.set_defaults(func=func)
        return sp

    sp = add("example", cmd_example, "write the built-in example mesh to a file",
             "example:\n  nmc example -o torus.ply")
    sp.add_argument("-o", "--output", required=True, help="output mesh (.obj .ply .glb .drc ...)")
    sp.add_argument("--resolution", default="default", choices=["default", "small", "huge"],
                    help="default: 147,456 faces; small: 9,216; huge: 2,096,704 (default: default)")
    sp.add_argument("--force", action="store_true", help="overwrite the output if it exists")

    sp = add("inspect", cmd_inspect, "report a mesh's counts, defects and topology",
             "example:\n  nmc inspect bunny.obj --json")
    sp.add_argument("mesh", help="mesh file (.obj .ply .off .stl .glb .gltf .drc)")
    sp.add_argument("--json", action="store_true", help="print JSON instead of text")

    sp = add("eval", cmd_eval, "distortion of a reconstruction against the original (d_pm, "
             "d_norm, Hausdorff; original's bounding box scaled to largest side 1)",
             "example:\n  nmc eval armadillo.obj recon.ply --json")
    sp.add_argument("original", help="original mesh")
    sp.add_argument("recon", help="reconstructed mesh")
    sp.add_argument("--samples", type=int, default=1_000_000,
                    help="area-uniform samples per direction (default: 1000000)")
    sp.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    sp.add_argument("--json", action="store_true",
                    help="print {d_pm_x1e4, d_norm_deg, hausdorff_x1e4} as JSON")

    sp = add("baseline", cmd_baseline, "compress with a classical baseline (qsdrc: QSlim + Draco "
             "with a grid search for the lowest d_pm within the budget; draco: Draco alone)",
             "example:\n  nmc baseline qsdrc armadillo.obj --size 85KB -o arm.drc --json")
    sp.add_argument("codec", choices=["qsdrc", "draco"], help="baseline codec")
    sp.add_argument("mesh", help="input mesh")
    sp.add_argument("--size", default=None,
                    help="byte budget, e.g. 85KB (1 KB = 1000 bytes); required for qsdrc")
    sp.add_argument("--bits", type=int, default=None,
                    help="draco: quantization bits 1-30 (default: 14, or the largest that fits "
                         "--size)")
    sp.add_argument("-o", "--output", default=None, help="write the compressed .drc here")
    sp.add_argument("--samples", type=int, default=1_000_000,
                    help="samples per direction for the reported metric (default: 1000000)")
    sp.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    sp.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    sp.add_argument("--json", action="store_true", help="print the result as JSON")

    sp = add("compress", cmd_compress, "compress a mesh to an .nmc file",
             "examples:\n  nmc compress armadillo.obj -o arm.nmc --size 32KB\n"
             "  nmc compress armadillo.obj -o arm.nmc --codec neural --preset paper-85KB\n\n"
             "--codec auto (default) tries the explicit wavelet coder and QSlim + Draco within\n"
             "the budget (and the neural field with --with-neural, or when CUDA is present)\n"
             "and keeps the lowest d_pm x d_norm (each error by its relative change).\n"
             "1 KB = 1000 bytes.")
    sp.add_argument("mesh", help="input mesh")
    sp.add_argument("-o", "--output", required=True, help="output .nmc file")
    sp.add_argument("--size", default=None, help="byte budget of the file, e.g. 32KB")
    sp.add_argument("--preset", default=None,
                    help="neural preset: paper-85KB, paper-130KB, paper-187KB, paper-260KB, "
                         "fast, smoke")
    sp.add_argument("--codec", default="auto", choices=["auto", "neural", "wavelet", "draco"],
                    help="displacement coder (default: auto)")
    sp.add_argument("--with-neural", action="store_true",
                    help="auto: also train the neural field (minutes on a CPU)")
    sp.add_argument("--epochs", type=int, default=None, help="neural training epochs")
    sp.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"],
                    help="neural training device (default: auto)")
    sp.add_argument("--base-coding", default="draco", choices=["draco", "raw"],
                    help="base mesh coding (raw: the paper's float32 layout; default: draco)")
    sp.add_argument("--weight-bits", type=int, default=8, help="neural weight bits 4-8 (8)")
    sp.add_argument("--threads", type=int, default=None,
                    help="neural training CPU threads (default: all cores; 1 is faster on a "
                         "busy machine)")
    sp.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    sp.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    sp.add_argument("--json", action="store_true", help="print the result as JSON")

    sp = add("compress-batch", cmd_compress_batch, "compress many meshes (a folder, a glob or "
             "files) to OUTDIR/<name>.nmc; resumable, one line per file, a summary at the end",
             "examples:\n  nmc compress-batch meshes/ -o out/ --size 85KB --workers 2\n"
             "  nmc compress-batch 'scans/**/*.ply' -o out/ --size 32KB --executor dask\n\n"
             "Exit status 1 if any file failed (the others are still written).")
    sp.add_argument("inputs", nargs="+", help="a folder, a glob pattern, or mesh files")
    sp.add_argument("-o", "--output", required=True, help="output folder")
    sp.add_argument("--size", default=None, help="byte budget per file, e.g. 85KB")
    sp.add_argument("--preset", default=None, help="neural preset (see nmc compress)")
    sp.add_argument("--codec", default="auto", choices=["auto", "neural", "wavelet", "draco"],
                    help="displacement coder (default: auto)")
    sp.add_argument("--workers", type=int, default=1, help="processes at once (default: 1)")
    sp.add_argument("--executor", default="local", choices=["local", "dask"],
                    help="local process pool, or dask (pip install 'nmc[cluster]')")
    sp.add_argument("--no-resume", action="store_true",
                    help="recompress files whose output already exists")
    sp.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    sp.add_argument("--json", action="store_true", help="print the per-file results as JSON")

    sp = add("decompress", cmd_decompress, "reconstruct a mesh from an .nmc file",
             "example:\n  nmc decompress arm.nmc -o arm.ply [--level 1]")
    sp.add_argument("input", help=".nmc file")
    sp.add_argument("-o", "--output", required=True, help="output mesh (.ply .obj .glb .drc)")
    sp.add_argument("--level", type=int, default=None,
                    help="subdivision level to decode, 0..s (default: s, the finest)")
    sp.add_argument("--activation-bits", type=int, default=None,
                    help="neural: quantize activations to this many bits at decode")
    sp.add_argument("--force", action="store_true", help="overwrite the output if it exists")

    sp = add("info", cmd_info, "show an .nmc file's header and bytes per section (no decoding)",
             "example:\n  nmc info arm.nmc --json")
    sp.add_argument("input", help=".nmc file")
    sp.add_argument("--json", action="store_true", help="print JSON")

    sp = add("remesh", cmd_remesh, "write the SSP ground-truth remesh (subdivided coarse mesh "
             "with every vertex at its SSP image on the original)",
             "example:\n  nmc remesh armadillo.obj --coarse-vertices 2000 --subdivisions 2 "
             "-o gt.ply")
    sp.add_argument("mesh", help="input mesh")
    sp.add_argument("--coarse-vertices", type=int, required=True, help="coarse vertex count")
    sp.add_argument("--subdivisions", type=int, required=True, help="midpoint subdivisions s")
    sp.add_argument("-o", "--output", required=True, help="output remesh (.ply .obj ...)")
    sp.add_argument("--coarse-out", default=None, help="also write the coarse mesh here")
    sp.add_argument("--cost", default="qslim", choices=["qslim", "midpoint"],
                    help="qslim (quadric, optimal placement) or midpoint (shortest edge)")
    sp.add_argument("--force", action="store_true", help="overwrite the outputs if they exist")

    sp = add("render", cmd_render, "render meshes side by side from the same view to a PNG "
             "(headless; the first mesh defines the view frame)",
             "example:\n  nmc render orig.obj recon.ply -o compare.png --labels original,nmc")
    sp.add_argument("meshes", nargs="+", help="mesh files, rendered left to right")
    sp.add_argument("-o", "--output", required=True, help="output .png")
    sp.add_argument("--labels", default=None, help="comma-separated labels (default: file names)")
    sp.add_argument("--size", type=int, default=600, help="panel size in pixels (default: 600)")
    sp.add_argument("--azimuth", type=float, default=30.0,
                    help="view azimuth, degrees (default: 30)")
    sp.add_argument("--elevation", type=float, default=-60.0,
                    help="view elevation, degrees (default: -60)")
    sp.add_argument("--force", action="store_true", help="overwrite the output if it exists")

    sp = add("demo", cmd_demo, "run nmc end to end on the built-in example and print the table",
             "example:\n  nmc demo")
    sp.add_argument("--quick", action="store_true", help="smaller example and budgets (seconds)")
    sp.add_argument("--output-dir", default="demo-output",
                    help="where the demo writes its files (default: demo-output)")
    sp.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except NMCError as exc:
        sys.stderr.write(f"nmc: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("nmc: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
