"""The ``nmc`` command line: a thin layer over the library.

Each command checks all of its arguments first (with the option names the user typed), claims its
outputs (:mod:`nmc.cli_files`: temporary file next to the output, exclusive final name unless
``--force``), then calls one library function and prints the result. Every
:class:`~nmc.errors.NMCError` becomes a one-line message on stderr and exit status 2; anything
else is an internal error, one line and exit status 1 (``-v`` shows the traceback). ``-q``
prints nothing but errors and the data asked for; ``-v`` turns on debug logging. When stderr is
not a terminal there are no progress bars, one log line per stage instead (:mod:`nmc.progress`).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import traceback
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from nmc import __version__
from nmc.cli_files import (
    READ_EXT,
    STDIO,
    WRITE_EXT,
    Outputs,
    decode_named,
    load_input,
    read_input,
)
from nmc.errors import ConfigError, NMCError, OutputError

EXIT_USAGE = 2
EXIT_INTERNAL = 1

#: Neural presets (:data:`nmc.field.PRESETS`), named here so that ``--help`` needs no torch.
PRESET_NAMES = ("paper-85KB", "paper-130KB", "paper-187KB", "paper-260KB", "fast", "smoke")
MAX_PIXELS = 8192
MAX_REMESH_FACES = 200_000_000

log = logging.getLogger("nmc.cli")


# --- argument checks --------------------------------------------------------------------------


def _check(value, option: str, lo=None, hi=None):
    """``value`` if ``lo <= value <= hi`` (either bound optional), else a ConfigError."""
    if value is None:
        return None
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        if hi is None:
            want = f"at least {lo}"
        elif lo is None:
            want = f"at most {hi}"
        else:
            want = f"between {lo} and {hi}"
        raise ConfigError(f"{option} must be {want}, got {value}")
    return value


def _size(text: str | None, option: str = "--size", minimum: int = 1) -> int | None:
    """Bytes of a ``--size`` value, with the option's name in the message."""
    from nmc.units import parse_size

    if text is None:
        return None
    try:
        n = parse_size(text)
    except ConfigError as e:
        raise ConfigError(f"{option}: {e}") from None
    if n < minimum:
        raise ConfigError(f"{option} {text} is too small: give at least {minimum} bytes")
    return n


def _max_faces(text: str | None, option: str = "--max-faces", none_ok: bool = True) -> int | None:
    """Faces of a ``--max-faces`` value: a count >= 1, or ``0``/``none`` (no cap) when allowed."""
    if text is None:
        return None
    t = text.strip().lower().replace("_", "").replace(",", "")
    if none_ok and t in ("none", "0"):
        return 0
    try:
        n = int(t)
    except ValueError:
        n = -1
    if n < 1:
        raise ConfigError(f"{option} must be a face count of at least 1"
                          + (" or 0/none for no cap" if none_ok else "") + f", got {text!r}")
    return n


def _check_cuda(device: str) -> None:
    if device != "cuda":
        return
    import torch

    if not torch.cuda.is_available():
        raise ConfigError("--device cuda: no CUDA device is available here; use --device cpu "
                          "or --device auto")


def _compress_config(args: argparse.Namespace, progress: bool):
    """The :class:`~nmc.rate.CompressConfig` of ``compress`` and ``compress-batch``."""
    from nmc.rate import CompressConfig

    sizes = _sizes(args.size)
    if len(sizes) > 1 and not getattr(args, "multi_size", False):
        raise ConfigError(f"--size {args.size}: compress-batch takes one budget; run it once per "
                          "budget, or use nmc compress with several sizes and -o NAME_{size}.nmc")
    size = sizes[0] if sizes else None
    if size is None and args.preset is None:
        raise ConfigError("give a byte budget (--size, e.g. 32KB) or a --preset")
    if args.preset is not None:
        if args.preset not in PRESET_NAMES:
            raise ConfigError(f"--preset {args.preset!r} is unknown; choose one of "
                              f"{', '.join(PRESET_NAMES)}")
        if args.codec not in ("auto", "neural"):
            raise ConfigError(f"--preset selects a neural configuration, but --codec is "
                              f"{args.codec}; drop --preset or use --codec neural")
    _check(args.epochs, "--epochs", 1)
    _check(args.weight_bits, "--weight-bits", 4, 8)
    _check(args.threads, "--threads", 1)
    _check(args.base_bits, "--base-bits", 4, 24)
    _check_cuda(args.device)
    codec = args.codec
    if args.preset is not None and codec == "auto":
        log.info("--preset %s: using the neural codec (a preset is a neural configuration)",
                 args.preset)
        codec = "neural"
    return CompressConfig(codec=codec, size=size, preset=args.preset, epochs=args.epochs,
                          device=args.device, seed=args.seed,
                          neural_in_auto=True if args.with_neural else None,
                          base_coding=args.base_coding, base_bits=args.base_bits,
                          weight_bits=args.weight_bits,
                          threads=args.threads, max_faces=_max_faces(args.max_faces),
                          progress=progress, effort=args.effort)


def _sizes(text: str | None) -> list[int]:
    """The budgets of ``--size`` (one, or several separated by commas)."""
    if text is None:
        return []
    return [_size(t.strip(), minimum=256) for t in text.split(",")]


def _print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=False) + "\n")


def _say(args: argparse.Namespace, text: str, to_stderr: bool = False) -> None:
    """A status line (``wrote ...``); nothing with -q, stderr when stdout carries data."""
    if not args.quiet:
        (sys.stderr if to_stderr else sys.stdout).write(text + "\n")


# --- commands -----------------------------------------------------------------------------------


def cmd_example(args: argparse.Namespace) -> int:
    from nmc.example import example_mesh

    out = args.outs.claim(args.output, force=args.force, mesh=True, stdout_format=args.format)
    mesh = example_mesh(args.resolution)
    name = args.outs.write_mesh(out, mesh, args.format)
    _say(args, f"wrote {name} ({mesh.n_vertices} vertices, {mesh.n_faces} faces)",
         out.path is None)
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from nmc.mesh.inspect import describe_file

    sys.stdout.write(describe_file(args.mesh, as_json=args.json) + "\n")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from nmc.metrics import evaluate

    _check(args.samples, "--samples", 1)
    original = load_input(args.original, args.outs, args.input_format, nmc_ok=True)
    recon = load_input(args.recon, args.outs, args.input_format, nmc_ok=True)
    d = evaluate(original, recon, samples=args.samples, seed=args.seed).to_json_dict()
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

    size = _size(args.size)
    if args.codec == "qsdrc" and size is None:
        raise ConfigError("the qsdrc baseline needs a byte budget: give --size, e.g. 85KB")
    _check(args.bits, "--bits", 1, 30)
    _check(args.samples, "--samples", 1)
    if args.output == STDIO and args.json:
        raise ConfigError("-o - and --json both write to standard output; choose one")
    out = (args.outs.claim(args.output, force=args.force, inputs=[args.mesh], ext=".drc")
           if args.output else None)
    mesh = load_input(args.mesh, args.outs, args.input_format)
    result = run_baseline(args.codec, mesh, budget_bytes=size, bits=args.bits, seed=args.seed,
                          samples=args.samples, progress=not args.json)
    name = args.outs.write_bytes(out, result.data) if out is not None else None
    d = result.to_json_dict()
    if args.json:
        _print_json(d)
    else:
        _say(args, f"{args.codec}: {d['bytes']} bytes, {d['faces']} faces, {d['bits']} bits, "
             f"d_pm x1e4 = {d['d_pm_x1e4']:.4f}, d_norm = {d['d_norm_deg']:.3f} deg"
             + (f" -> {name}" if name else ""), out is not None and out.path is None)
    return 0


def cmd_compress(args: argparse.Namespace) -> int:
    from nmc.rate import compress
    from nmc.units import format_size

    args.multi_size = True
    cfg = _compress_config(args, progress=not args.json)
    sizes = _sizes(args.size)
    if len(sizes) > 1 or "{size}" in args.output:
        return _compress_sizes(args, cfg, sizes)
    if args.output == STDIO and args.json:
        raise ConfigError("-o - and --json both write to standard output; choose one")
    out = args.outs.claim(args.output, force=args.force, inputs=[args.mesh])
    if Path(args.output).suffix.lower() in (*READ_EXT.values(), ".gltf"):
        raise ConfigError(f"-o {args.output}: compress writes an .nmc file, not a mesh; give a "
                          f"name ending in .nmc, e.g. {Path(args.output).with_suffix('.nmc')}")
    mesh = load_input(args.mesh, args.outs, args.input_format)
    enc = compress(mesh, cfg)
    name = args.outs.write_bytes(out, enc.data)
    if args.json:
        _print_json({"output": name, "budget": cfg.size, "input_faces": mesh.n_faces,
                     "bytes": enc.n_bytes, "codec": enc.codec,
                     "decoded_faces": enc.mesh.n_faces, "seconds": enc.seconds,
                     "sections": enc.sections, "params": enc.params,
                     "candidates": enc.candidates})
    else:
        sections = ", ".join(f"{k} {v}" for k, v in enc.sections.items())
        _say(args, f"wrote {name}: {format_size(enc.n_bytes)} ({enc.n_bytes} bytes; "
             f"{sections}), codec {enc.codec}, decodes to {enc.mesh.n_faces} faces, "
             f"{enc.seconds:.1f} s", out.path is None)
    return 0


def _compress_sizes(args: argparse.Namespace, cfg, sizes: list[int]) -> int:
    """``compress`` at several budgets, one file each (``{size}`` in ``-o``), work shared."""
    from nmc.rate import compress_sizes
    from nmc.units import format_size

    if "{size}" not in args.output or not sizes:
        raise ConfigError(f"--size {args.size} gives {len(sizes)} budgets: -o needs the {{size}} "
                          f"placeholder, one file per budget, e.g. -o out_{{size}}.nmc"
                          if sizes else "-o {size}: give --size with one or more budgets")
    if len(set(sizes)) < len(sizes):
        raise ConfigError(f"--size {args.size} names a budget twice; give each once")
    names = [args.output.replace("{size}", t.strip().replace(" ", ""))
             for t in args.size.split(",")]
    outs = [args.outs.claim(n, force=args.force, inputs=[args.mesh]) for n in names]
    mesh = load_input(args.mesh, args.outs, args.input_format)
    rows = []
    for out, n, enc in zip(outs, sizes, compress_sizes(mesh, cfg, sizes)):
        name = args.outs.write_bytes(out, enc.data)
        rows.append({"output": name, "budget": n, "input_faces": mesh.n_faces,
                     "bytes": enc.n_bytes,
                     "codec": enc.codec, "decoded_faces": enc.mesh.n_faces,
                     "seconds": enc.seconds, "params": enc.params, "candidates": enc.candidates})
        _say(args, f"wrote {name}: {format_size(enc.n_bytes)} ({enc.n_bytes} bytes), codec "
             f"{enc.codec}, {enc.seconds:.1f} s", args.json)
    if args.json:
        _print_json(rows)
    return 0


def cmd_compress_batch(args: argparse.Namespace) -> int:
    from nmc.batch import compress_batch

    cfg = _compress_config(args, progress=False)
    _check(args.workers, "--workers", 1)
    if Path(args.output).exists() and not Path(args.output).is_dir():
        raise OutputError(f"-o {args.output} is a file; give an output folder")
    args.outs.make_dirs(Path(args.output), "-o")
    inputs = args.inputs[0] if len(args.inputs) == 1 else args.inputs
    quiet = args.json or args.quiet
    results = compress_batch(inputs, args.output, cfg, workers=args.workers,
                             executor=args.executor, resume=not args.no_resume,
                             force=args.force, stream=None if quiet else sys.stdout)
    if args.json:
        _print_json([r.to_dict() for r in results])
    return 0 if all(r.ok for r in results) else 1


def cmd_decompress(args: argparse.Namespace) -> int:
    from nmc import kernels

    with kernels.backend("auto"):  # one file per process: small ones skip numba's start-up
        return _decompress(args)


def _decompress(args: argparse.Namespace) -> int:
    from nmc.decode import decompress

    _check(args.level, "--level", 0)
    _check(args.activation_bits, "--activation-bits", 2, 16)
    max_faces = _max_faces(args.max_faces, none_ok=False)
    if max_faces is not None and args.level is not None:
        raise ConfigError("--level and --max-faces both choose the level; give one of them")
    out = args.outs.claim(args.output, force=args.force, inputs=[args.input], mesh=True,
                          stdout_format=args.format)
    name, data = read_input(args.input, args.outs)
    if args.level is not None and not args.partial:  # (decompress_partial checks it itself)
        from nmc.decode import info

        d = decode_named(name, data, info)
        top = 0 if d["codec"] == "draco" else d["subdivisions"]
        if args.level > top:
            raise ConfigError(f"--level must be between 0 and {top} for {name} ({d['codec']}, "
                              f"{d['subdivisions']} subdivisions), got {args.level}")
    if args.partial:  # a truncated progressive file decodes to its finest complete level
        from nmc.decode import decompress_partial

        if max_faces is not None:
            raise ConfigError("--partial decodes the finest complete level; give --level, "
                              "not --max-faces, with it")
        res = decode_named(name, data, decompress_partial, level=args.level,
                           activation_bits=args.activation_bits)
        mesh = res.mesh
        if not res.complete:
            sys.stderr.write(f"{name}: truncated ({res.file_bytes} bytes); decoded level "
                             f"{res.level} of 0..{res.levels}\n")
    else:
        mesh = decode_named(name, data, decompress, level=args.level, max_faces=max_faces,
                            activation_bits=args.activation_bits)
    where = args.outs.write_mesh(out, mesh, args.format)
    _say(args, f"wrote {where} ({mesh.n_vertices} vertices, {mesh.n_faces} faces)",
         out.path is None)
    return 0


def _info_lines(name: str, d: dict) -> list[str]:
    lines = [f"{name}: nmc format {d['format_version']}, {d['file_bytes']} bytes, "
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
    if "refine" in d:
        lines.append(f"  adaptive finest level: w.rt {d['refine']:.3g} (a last-level vertex is "
                     f"kept farther than {d['refine'] ** 0.5:.3g} from its edge's midpoint, in "
                     "the unit frame)")
    lines.append("  bytes: " + ", ".join(f"{k} {v}" for k, v in d["parts"].items())
                 + f" (sum {sum(d['parts'].values())})")
    return lines


def cmd_info(args: argparse.Namespace) -> int:
    from nmc.bitstream import read_container
    from nmc.decode import info

    name, data = read_input(args.input, args.outs)
    decode_named(name, data, read_container)  # every section's CRC32, not only the header's
    d = decode_named(name, data, info)
    if args.json:
        _print_json(d)
    else:
        sys.stdout.write("\n".join(_info_lines(name, d)) + "\n")
    return 0


def cmd_remesh(args: argparse.Namespace) -> int:
    from nmc.mesh.core import Mesh
    from nmc.remesh import Remesher

    _check(args.coarse_vertices, "--coarse-vertices", 4)
    _check(args.subdivisions, "--subdivisions", 0)
    faces = 2 * args.coarse_vertices * 4 ** args.subdivisions
    if faces > MAX_REMESH_FACES:
        raise ConfigError(f"--coarse-vertices {args.coarse_vertices} with --subdivisions "
                          f"{args.subdivisions} makes about {faces:.2e} faces; lower either")
    out = args.outs.claim(args.output, force=args.force, inputs=[args.mesh], mesh=True,
                          stdout_format=args.format)
    coarse_out = (args.outs.claim(args.coarse_out, force=args.force, inputs=[args.mesh],
                                  option="--coarse-out", mesh=True, stdout_format=args.format)
                  if args.coarse_out else None)
    mesh = load_input(args.mesh, args.outs, args.input_format)
    remesher = Remesher(mesh, progress=True, cost=args.cost)
    res = remesher.remesh(args.coarse_vertices, args.subdivisions, base_coding=None)
    log.debug("SSP map: largest barycentric coordinate clamped to the triangle: %.1e",
              res.worst_clamp)
    fine = res.level(args.subdivisions)
    frame = remesher.frame
    name = args.outs.write_mesh(out, Mesh(frame.invert(fine.vertices), fine.faces), args.format)
    msg = f"wrote {name} ({fine.n_vertices} vertices, {fine.n_faces} faces)"
    if coarse_out is not None:
        cname = args.outs.write_mesh(
            coarse_out, Mesh(frame.invert(res.coarse.vertices), res.coarse.faces), args.format)
        msg += f"; coarse mesh {cname} ({res.coarse.n_vertices} vertices)"
    _say(args, msg, out.path is None or (coarse_out is not None and coarse_out.path is None))
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from nmc.render import render_side_by_side, save_png

    pixels, option = args.pixels, "--pixels"
    if args.size_alias is not None:
        log.warning("render --size is deprecated (it is not a byte size here); use --pixels")
        pixels, option = args.size_alias, "--size"
    _check(pixels, option, 16, MAX_PIXELS)
    labels = args.labels.split(",") if args.labels else [Path(m).name for m in args.meshes]
    if len(labels) != len(args.meshes):
        raise ConfigError(f"--labels has {len(labels)} entries for {len(args.meshes)} meshes")
    out = args.outs.claim(args.output, force=args.force, inputs=args.meshes, ext=".png")
    meshes = [load_input(m, args.outs, args.input_format, nmc_ok=True) for m in args.meshes]
    image = render_side_by_side(meshes, labels, size=pixels, azimuth=args.azimuth,
                                elevation=args.elevation)
    name = args.outs.commit(out, lambda p: save_png(p, image))
    _say(args, f"wrote {name}", out.path is None)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from nmc.demo import run_demo

    run_demo(quick=args.quick, output_dir=Path(args.output_dir), seed=args.seed)
    return 0


# --- parser -------------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _add_verbosity(p: argparse.ArgumentParser, default) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("-q", "--quiet", action="store_true", default=default,
                   help="print nothing but errors and the data asked for (--json, info, eval)")
    g.add_argument("-v", "--verbose", action="store_true", default=default,
                   help="debug logging (and the traceback of an internal error)")


def _add_input_format(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--input-format", default=None, choices=list(READ_EXT),
                    help="format of the input mesh; needed when it is - (standard input)")


def _add_output_format(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--format", default=None, choices=list(WRITE_EXT),
                    help="format of the output mesh (default: from its extension); needed "
                         "with -o - (standard output)")


def _add_mesh_input(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("mesh", help="input mesh (- reads standard input, with --input-format)")


def _add_nmc_input(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("input", help=".nmc file (- reads standard input)")


def _add_json(sp: argparse.ArgumentParser, what: str = "the result") -> None:
    sp.add_argument("--json", action="store_true", help=f"print {what} as JSON")


def _add_force(sp: argparse.ArgumentParser, what: str = "the output") -> None:
    sp.add_argument("--force", action="store_true", help=f"overwrite {what} if it exists")


def _add_compress_options(sp: argparse.ArgumentParser, per_file: str = "") -> None:
    sp.add_argument("--size", default=None,
                    help=f"byte budget{per_file}, e.g. 32KB (1 KB = 1000 bytes, at least 256 "
                         "bytes); required unless --preset is given (default: none)"
                         + ("" if per_file else "; several, e.g. 8KB,16KB,32KB, write one file "
                            "each: -o then needs {size}, e.g. out_{size}.nmc"))
    sp.add_argument("--effort", default="default", choices=["fast", "default", "best"],
                    help="search effort: fast (three configurations, seconds), default (the "
                         "configurations a model ranks first), best (the whole search) "
                         "(default: default)")
    sp.add_argument("--preset", default=None, metavar="NAME",
                    help="a fixed neural configuration: " + ", ".join(PRESET_NAMES)
                         + ". It selects the neural codec: with --codec auto the neural field "
                           "is trained (minutes on a CPU); with --size its pruning fits the "
                           "budget (default: none)")
    sp.add_argument("--codec", default="auto",
                    choices=["auto", "neural", "wavelet", "draco", "fullres"],
                    help="coder (default: auto; neural when --preset is given; fullres: the "
                         "input's own faces, from 10 bits per input vertex)")
    sp.add_argument("--with-neural", action="store_true",
                    help="auto: also train the neural field (minutes on a CPU)")
    sp.add_argument("--epochs", type=int, default=None,
                    help="neural training epochs (default: the preset's, or chosen from --size)")
    sp.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"],
                    help="neural training device (default: auto)")
    sp.add_argument("--base-coding", default=None, choices=["predictive", "draco", "raw"],
                    help="base mesh coding (predictive: the faces as nmc's valence stream "
                         "or Draco's, whichever is smaller, and nmc's local-frame positions; "
                         "raw: the paper's float32 layout; default: predictive for the "
                         "wavelet coder, draco for the neural field)")
    sp.add_argument("--base-bits", type=int, default=None,
                    help="base mesh position bits, 4 to 24 (default: 9 for the wavelet coder's "
                         "predictive base mesh; 10 for a Draco one, more where base vertices "
                         "would collide; 11 for the neural field)")
    sp.add_argument("--weight-bits", type=int, default=8,
                    help="neural weight bits, 4 to 8 (default: 8)")
    sp.add_argument("--threads", type=int, default=None,
                    help="neural training CPU threads, at least 1 (default: the free cores)")
    sp.add_argument("--max-faces", default=None, metavar="N",
                    help="most faces the file may decode to; 0 or none: no cap (default: twice "
                         "the input's faces; a --preset is held to an explicit cap only)")
    sp.add_argument("--seed", type=int, default=0, help="seed (default: 0)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="nmc", description="Mesh compression with quantized neural displacement "
                "fields. - as an input reads standard input, -o - writes standard output.")
    p.add_argument("--version", action="version", version=f"nmc {__version__}")
    _add_verbosity(p, False)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name: str, func: Callable, help_: str, epilog: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, help=help_, description=help_, epilog=epilog,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
        sp.set_defaults(func=func)
        _add_verbosity(sp, argparse.SUPPRESS)
        return sp

    sp = add("example", cmd_example, "write the built-in example mesh to a file",
             "example:\n  nmc example -o torus.ply")
    sp.add_argument("-o", "--output", required=True, help="output mesh (.obj .ply .glb .drc ...)")
    sp.add_argument("--resolution", default="default", choices=["default", "small", "huge"],
                    help="default: 147,456 faces; small: 9,216; huge: 2,096,704 (default: default)")
    _add_output_format(sp)
    _add_force(sp)

    sp = add("inspect", cmd_inspect, "report a mesh's counts, defects and topology",
             "example:\n  nmc inspect bunny.obj --json")
    sp.add_argument("mesh", help="mesh file (.obj .ply .off .stl .glb .gltf .drc)")
    _add_json(sp, "the report")

    sp = add("eval", cmd_eval, "distortion of a reconstruction against the original (d_pm, "
             "d_norm, Hausdorff; original's bounding box scaled to largest side 1)",
             "examples:\n  nmc eval armadillo.obj recon.ply --json\n"
             "  nmc eval armadillo.obj arm.nmc      (the .nmc file is decoded first)")
    sp.add_argument("original", help="original mesh")
    sp.add_argument("recon", help="reconstructed mesh, or the .nmc file to decode")
    sp.add_argument("--samples", type=int, default=1_000_000,
                    help="area-uniform samples per direction (default: 1000000)")
    sp.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    _add_input_format(sp)
    _add_json(sp, "{d_pm_x1e4, d_norm_deg, hausdorff_x1e4}")

    sp = add("baseline", cmd_baseline, "compress with a classical baseline (qsdrc: QSlim + Draco "
             "with a grid search for the lowest d_pm within the budget; draco: Draco alone)",
             "example:\n  nmc baseline qsdrc armadillo.obj --size 85KB -o arm.drc --json")
    sp.add_argument("codec", choices=["qsdrc", "draco"], help="baseline codec")
    _add_mesh_input(sp)
    sp.add_argument("--size", default=None,
                    help="byte budget, e.g. 85KB (1 KB = 1000 bytes); required for qsdrc "
                         "(default: none)")
    sp.add_argument("--bits", type=int, default=None,
                    help="draco: quantization bits 1-30 (default: 14, or the largest that fits "
                         "--size)")
    sp.add_argument("-o", "--output", default=None, help="write the compressed .drc here")
    sp.add_argument("--samples", type=int, default=1_000_000,
                    help="samples per direction for the reported metric (default: 1000000)")
    sp.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    _add_input_format(sp)
    _add_force(sp)
    _add_json(sp)

    sp = add("compress", cmd_compress, "compress a mesh to an .nmc file",
             "examples:\n  nmc compress armadillo.obj -o arm.nmc --size 32KB\n"
             "  nmc compress armadillo.obj -o arm.nmc --codec neural --preset paper-85KB\n"
             "  cat arm.ply | nmc compress - --input-format ply -o - --size 32KB > arm.nmc\n\n"
             "--codec auto (default) tries the explicit wavelet coder and QSlim + Draco within\n"
             "the budget (and the neural field with --with-neural, or when CUDA is present)\n"
             "and keeps the lowest d_pm x d_norm (each error by its relative change).\n"
             "A --preset always means the neural codec.\n"
             "1 KB = 1000 bytes.")
    _add_mesh_input(sp)
    sp.add_argument("-o", "--output", required=True, help="output .nmc file (- : standard output)")
    _add_compress_options(sp)
    _add_input_format(sp)
    _add_force(sp)
    _add_json(sp)

    sp = add("compress-batch", cmd_compress_batch, "compress many meshes (a folder, a glob or "
             "files) to OUTDIR/<name>.nmc; resumable, one line per file, a summary at the end",
             "examples:\n  nmc compress-batch meshes/ -o out/ --size 85KB --workers 2\n"
             "  nmc compress-batch 'scans/**/*.ply' -o out/ --size 32KB --executor dask\n\n"
             "OUTDIR/nmc-batch.json records the settings and input of every file; a rerun\n"
             "skips files made with the same settings from the same input and redoes the\n"
             "others. Exit status 1 if any file failed (the others are still written).")
    sp.add_argument("inputs", nargs="+", help="a folder, a glob pattern, or mesh files")
    sp.add_argument("-o", "--output", required=True, help="output folder")
    _add_compress_options(sp, per_file=" per file")
    sp.add_argument("--workers", type=int, default=1, help="processes at once (default: 1)")
    sp.add_argument("--executor", default="local", choices=["local", "dask"],
                    help="local process pool, or dask (pip install 'nmc[cluster]') "
                         "(default: local)")
    sp.add_argument("--no-resume", action="store_true",
                    help="recompress files whose output is already done")
    _add_force(sp, "outputs that this batch's manifest does not record")
    _add_json(sp, "the per-file results")

    sp = add("decompress", cmd_decompress, "reconstruct a mesh from an .nmc file",
             "examples:\n  nmc decompress arm.nmc -o arm.ply [--level 1]\n"
             "  nmc decompress - -o - --format ply < arm.nmc > arm.ply")
    _add_nmc_input(sp)
    sp.add_argument("-o", "--output", required=True,
                    help="output mesh (.ply .obj .off .stl .glb .drc; - : standard output, "
                         "with --format)")
    sp.add_argument("--level", type=int, default=None,
                    help="subdivision level to decode, 0..s (default: s, the finest)")
    sp.add_argument("--max-faces", default=None, metavar="N",
                    help="decode the finest level of at most N faces (instead of --level)")
    sp.add_argument("--partial", action="store_true",
                    help="accept a truncated wavelet file: decode the finest level it holds "
                         "completely (at most --level) and name it on stderr")
    sp.add_argument("--activation-bits", type=int, default=None,
                    help="neural: quantize activations to this many bits (2-16) at decode "
                         "(default: off, float32 activations)")
    _add_output_format(sp)
    _add_force(sp)

    sp = add("info", cmd_info, "show an .nmc file's header and bytes per section (every "
             "section's checksum is verified; nothing is decoded)",
             "example:\n  nmc info arm.nmc --json")
    _add_nmc_input(sp)
    _add_json(sp, "the header and sections")

    sp = add("remesh", cmd_remesh, "write the SSP ground-truth remesh (subdivided coarse mesh "
             "with every vertex at its SSP image on the original)",
             "example:\n  nmc remesh armadillo.obj --coarse-vertices 2000 --subdivisions 2 "
             "-o gt.ply")
    _add_mesh_input(sp)
    sp.add_argument("--coarse-vertices", type=int, required=True,
                    help="coarse vertex count, at least 4")
    sp.add_argument("--subdivisions", type=int, required=True,
                    help="midpoint subdivisions s, at least 0")
    sp.add_argument("-o", "--output", required=True, help="output remesh (.ply .obj ...)")
    sp.add_argument("--coarse-out", default=None, help="also write the coarse mesh here")
    sp.add_argument("--cost", default="qslim", choices=["qslim", "midpoint"],
                    help="qslim (quadric, optimal placement) or midpoint (shortest edge) "
                         "(default: qslim)")
    _add_input_format(sp)
    _add_output_format(sp)
    _add_force(sp, "the outputs")

    sp = add("render", cmd_render, "render meshes side by side from the same view to a PNG "
             "(headless; the first mesh defines the view frame)",
             "example:\n  nmc render orig.obj recon.ply -o compare.png --labels original,nmc")
    sp.add_argument("meshes", nargs="+", help="mesh or .nmc files, rendered left to right")
    sp.add_argument("-o", "--output", required=True, help="output .png")
    sp.add_argument("--labels", default=None, help="comma-separated labels (default: file names)")
    sp.add_argument("--pixels", type=int, default=600,
                    help=f"panel width and height in pixels, 16 to {MAX_PIXELS} (default: 600)")
    sp.add_argument("--size", dest="size_alias", type=int, default=None,
                    help=argparse.SUPPRESS)
    sp.add_argument("--azimuth", type=float, default=30.0,
                    help="view azimuth, degrees (default: 30)")
    sp.add_argument("--elevation", type=float, default=-60.0,
                    help="view elevation, degrees (default: -60)")
    _add_input_format(sp)
    _add_force(sp)

    from nmc.view import add_view_arguments, cmd_view  # (standard library only: cheap)

    sp = add("view", cmd_view, "view an .nmc file in the browser, decoded there level by level "
             "as it streams in, beside its original mesh if given (local server, Ctrl-C stops)",
             "examples:\n  nmc view arm.nmc armadillo.obj\n"
             "  nmc view arm.nmc --port 8000 --no-open")
    add_view_arguments(sp)

    sp = add("demo", cmd_demo, "run nmc end to end on the built-in example and print the table",
             "example:\n  nmc demo")
    sp.add_argument("--quick", action="store_true", help="smaller example and budgets (seconds)")
    sp.add_argument("--output-dir", default="demo-output",
                    help="where the demo writes its files (default: demo-output)")
    sp.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    return p


def _setup_logging(quiet: bool, verbose: bool) -> logging.Handler:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(
        "nmc: %(name)s: %(message)s" if verbose else "nmc: %(message)s"))
    root = logging.getLogger("nmc")
    root.addHandler(handler)
    root.setLevel(logging.ERROR if quiet else logging.DEBUG if verbose else logging.INFO)
    root.propagate = False
    return handler


def _log_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings (numpy, torch) as one debug line instead of raw text on stderr."""
    text = str(message).strip().splitlines()
    log.debug("%s: %s (%s:%d)", category.__name__, text[0] if text else "", filename, lineno)


def _set_quiet(quiet: bool) -> None:
    """:func:`nmc.progress.set_quiet`, importing the module (and tqdm) only when it matters."""
    if quiet or "nmc.progress" in sys.modules:
        from nmc.progress import set_quiet

        set_quiet(quiet)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    args.outs = Outputs()
    handler = _setup_logging(args.quiet, args.verbose)
    _set_quiet(args.quiet)
    code = EXIT_INTERNAL
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _log_warning
            if args.quiet:
                warnings.simplefilter("ignore")
            code = int(args.func(args) or 0)
    except NMCError as exc:
        sys.stderr.write(f"nmc: error: {exc}\n")
        code = EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("nmc: interrupted\n")
        code = 130
    except (Exception, MemoryError) as exc:  # noqa: BLE001 - one line unless -v
        if args.verbose:
            traceback.print_exc()
        sys.stderr.write(f"nmc: internal error: {type(exc).__name__}: {exc} (rerun with -v for "
                         "the traceback)\n")
        code = EXIT_INTERNAL
    finally:
        args.outs.cleanup(failed=code != 0)
        _set_quiet(False)
        logging.getLogger("nmc").removeHandler(handler)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
