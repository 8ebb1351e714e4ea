"""Write the small progressive WAVELET file the browser tests view, and what the Python decoder
makes of it.

The mesh is the procedural bumpy torus of ``tests/golden/make_golden.py``; the file is coded with
3 subdivision steps so that it has 4 levels to stream. Next to ``OUT/torus.nmc`` and the original
``OUT/torus.ply`` this writes ``OUT/expected.json``::

    {"file_bytes": n, "level_prefixes": [B_0 .. B_s],
     "levels": [{"level": L, "vertices": V_L, "faces": F_L}, ...]}

with V_L, F_L from ``nmc.decode.decompress(data, level=L)`` (the reference decoder) and B_L from
``nmc.decode.level_prefixes`` (docs/format.md §3.5).

Usage::

    PYTHONPATH=src python web/test/fixtures-for-browser/make_fixture.py OUT
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        sys.stderr.write("usage: make_fixture.py OUT_DIR\n")
        return 2
    out = Path(argv[0])
    out.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(REPO / "tests" / "golden"))
    from make_golden import bumpy_torus

    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.decode import decompress, level_prefixes
    from nmc.mesh.core import Mesh
    from nmc.mesh.io import save_mesh
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    v, f = bumpy_torus(96, 48)
    mesh = Mesh(v, f)
    params = WaveletParams(coarse_vertices=300, subdivisions=3, base_coding="draco",
                           base_bits=11, wavelet=WaveletConfig(step=1e-4, scheme="loop"))
    data = encode_wavelet(Remesher(mesh), params, decode=False).data
    (out / "torus.nmc").write_bytes(data)
    save_mesh(out / "torus.ply", mesh, overwrite=True)
    levels = []
    for lv in range(params.subdivisions + 1):
        m = decompress(data, level=lv)
        levels.append({"level": lv, "vertices": int(len(m.vertices)), "faces": int(len(m.faces))})
    expected = {"file_bytes": len(data), "level_prefixes": [int(b) for b in level_prefixes(data)],
                "levels": levels, "original_vertices": int(len(v)), "original_faces": int(len(f))}
    (out / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    sys.stdout.write(json.dumps(expected) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
