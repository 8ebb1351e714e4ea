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
    from nmc.mesh.inspect import format_report, inspect_mesh
    from nmc.mesh.io import load_mesh

    report = inspect_mesh(load_mesh(args.mesh))
    if args.json:
        _print_json(report.to_dict())
    else:
        sys.stdout.write(format_report(report) + "\n")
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
        args.codec, mesh, budget_bytes=parse_size(args.size), bits=args.bits, seed=args.seed,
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
    sp.add_argument("--resolution", default="default", choices=["default", "small"],
                    help="default: 147,456 faces; small: 9,216 faces (default: default)")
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
