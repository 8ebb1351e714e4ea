"""``nmc demo``: the whole job on the built-in example, with no input files.

Generates the procedural example mesh, compresses it at two byte budgets with nmc (``--codec
auto``: rate control picks the configuration and the coder) and with the tuned QS-DRC baseline,
decodes the ``.nmc`` files as a receiver would, scores every reconstruction against the original
with the same :mod:`nmc.metrics` code, prints one table and renders original | nmc | QS-DRC.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from nmc.example import example_mesh
from nmc.mesh.io import save_mesh

log = logging.getLogger(__name__)

#: (example resolution, budgets in bytes, metric samples per direction)
DEMO_SETTINGS = {
    "full": ("default", (16_000, 32_000), 1_000_000),
    "quick": ("small", (4_000, 8_000), 200_000),
}


@dataclass
class DemoRow:
    """One line of the demo table."""

    codec: str
    budget: int
    bytes: int
    config: str
    d_pm_x1e4: float
    d_norm_deg: float
    hausdorff_x1e4: float
    encode_s: float


def format_table(rows: list[DemoRow]) -> str:
    """Render demo rows as a fixed-width text table."""
    head = (
        f"{'codec':<8} {'budget':>8} {'bytes':>8}  {'configuration':<28} "
        f"{'d_pm x1e4':>10} {'d_norm deg':>10} {'Haus. x1e4':>10} {'encode s':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.codec:<8} {r.budget:>8} {r.bytes:>8}  {r.config:<28} "
            f"{r.d_pm_x1e4:>10.3f} {r.d_norm_deg:>10.3f} {r.hausdorff_x1e4:>10.2f} "
            f"{r.encode_s:>9.1f}"
        )
    return "\n".join(lines)


def run_demo(quick: bool = False, output_dir: Path = Path("demo-output"), seed: int = 0,
             stream=sys.stdout) -> list[DemoRow]:
    """Run the demo and print its table to ``stream``; returns the rows."""
    from nmc.codecs.draco import qsdrc_search
    from nmc.decode import decompress
    from nmc.metrics import ReferenceEvaluator
    from nmc.rate import CompressConfig, compress
    from nmc.remesh import Remesher
    from nmc.render import render_side_by_side, save_png

    resolution, budgets, samples = DEMO_SETTINGS["quick" if quick else "full"]
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    mesh = example_mesh(resolution)
    original_path = output_dir / "example.ply"
    save_mesh(original_path, mesh, overwrite=True)
    stream.write(
        f"built-in example: {mesh.n_vertices} vertices, {mesh.n_faces} faces -> {original_path}\n"
    )
    rows: list[DemoRow] = []
    recon: dict[tuple[str, int], tuple] = {}
    ev = ReferenceEvaluator(mesh, samples=samples, seed=seed)
    remesher = Remesher(mesh, progress=True)
    search = qsdrc_search(mesh, seed=seed, progress=True)  # shared by nmc's auto and QS-DRC
    for budget in budgets:
        kb = budget // 1000
        t0 = time.perf_counter()
        enc = compress(mesh, CompressConfig(codec="auto", size=budget, seed=seed),
                       remesher=remesher, qsdrc=search)
        dt = time.perf_counter() - t0
        path = output_dir / f"nmc_{kb}KB.nmc"
        path.write_bytes(enc.data)
        dec = decompress(path.read_bytes())
        save_mesh(output_dir / f"nmc_{kb}KB.ply", dec, overwrite=True)
        m = ev.evaluate(dec).to_json_dict()
        rows.append(DemoRow("nmc", budget, enc.n_bytes, _describe(enc), m["d_pm_x1e4"],
                            m["d_norm_deg"], m["hausdorff_x1e4"], dt))
        recon[("nmc", budget)] = (dec, enc.n_bytes, m["d_pm_x1e4"])

        t0 = time.perf_counter()
        res = search.run(budget)
        dt = time.perf_counter() - t0
        (output_dir / f"qsdrc_{kb}KB.drc").write_bytes(res.data)
        save_mesh(output_dir / f"qsdrc_{kb}KB.ply", res.mesh, overwrite=True)
        m = ev.evaluate(res.mesh).to_json_dict()
        rows.append(
            DemoRow("qs-drc", budget, res.bytes, f"{res.faces} faces, {res.bits} bits",
                    m["d_pm_x1e4"], m["d_norm_deg"], m["hausdorff_x1e4"], dt)
        )
        recon[("qs-drc", budget)] = (res.mesh, res.bytes, m["d_pm_x1e4"])
    stream.write("\n" + format_table(rows) + "\n")
    budget = budgets[0]
    png = output_dir / f"compare_{budget // 1000}KB.png"
    panels = [mesh] + [recon[(c, budget)][0] for c in ("nmc", "qs-drc")]
    labels = ["original"] + [f"{c} {recon[(c, budget)][1]} B, d_pm {recon[(c, budget)][2]:.2f}"
                             for c in ("nmc", "qs-drc")]
    save_png(png, render_side_by_side(panels, labels, size=400))
    stream.write("\nencode s: nmc's search at the default effort (it tries QS-DRC itself only "
                 "from 1 byte per input vertex), and the QS-DRC grid search on its own.\n")
    stream.write(f"files in {output_dir}/ (render: {png.name}); 1 KB = 1000 bytes; "
                 f"metric: {samples} samples each way, d_pm and Hausdorff x1e4 of the "
                 "bounding-box side\n")
    return rows


def _describe(enc) -> str:
    p = enc.params
    if enc.codec == "draco":
        return f"draco {p['faces']} faces, {p['bits']} bits"
    return (f"{enc.codec} V={p['coarse_vertices']} s={p['subdivisions']} "
            f"base {p['base_bits']}b")
