"""``nmc demo``: the whole job on the built-in example, with no input files.

Generates the procedural example mesh, compresses it at two byte budgets with every codec that
is available, decodes, scores each reconstruction against the original with :mod:`nmc.metrics`,
and prints one table.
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
    from nmc.baselines.qsdrc import run_qsdrc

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
    for budget in budgets:
        t0 = time.perf_counter()
        res = run_qsdrc(mesh, budget, seed=seed, samples=samples, progress=True)
        dt = time.perf_counter() - t0
        (output_dir / f"qsdrc_{budget // 1000}KB.drc").write_bytes(res.data)
        save_mesh(output_dir / f"qsdrc_{budget // 1000}KB.ply", res.mesh, overwrite=True)
        rows.append(
            DemoRow("qs-drc", budget, res.bytes, f"{res.faces} faces, {res.bits} bits",
                    res.d_pm_x1e4, res.d_norm_deg, res.hausdorff_x1e4, dt)
        )
    stream.write("\n" + format_table(rows) + "\n")
    stream.write(f"\nfiles in {output_dir}/; 1 KB = 1000 bytes; "
                 f"metric: {samples} samples each way\n")
    return rows
