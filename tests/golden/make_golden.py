"""Write the golden ``.nmc`` files of ``tests/golden/`` and their expectations.

The golden files freeze what a decoder must produce from given bytes: ``tests/test_golden.py``
decodes each one in a fresh process and compares with ``expected.json``. Files are named after the
format version that wrote them, ``<kind>_<major>_<minor>.nmc``. This script writes the files of
the *current* version (``nmc.bitstream.FORMAT_VERSION``) and never touches existing ones: an
entry already in ``expected.json`` is kept as it is, so files of older versions stay frozen.

Kinds (all from one procedural bumpy torus, deterministic):

* ``wavelet_loop``      WAVELET, Loop subdivision (``w.sub = 1``), Draco base mesh
* ``wavelet_midpoint``  WAVELET, midpoint subdivision (``w.sub = 0``), Draco base mesh
* ``wavelet_raw``       WAVELET, midpoint, raw float32 base mesh
* ``neural``            NEURAL_FIELD, tiny network, weights coded as the encoder chose
* ``neural_huffman``    the same network with its weights re-coded by canonical Huffman, so every
  weight coder of a version stays covered
* ``draco``             DRACO (a plain Draco mesh)
* ``fullres``           FULLRES: the torus's own faces, positions at step 2^-12, tangent factor 2,
  gate frame; parallelogram prediction in the 1.3 file, multi-parallelogram (``r.pred = 2``) in
  the 1.4 one
* ``wavelet_predictive`` WAVELET, Loop subdivision, PREDICTIVE base mesh (format 1.4): step
  2^-9, the tangent factor of its mean edge length
* ``wavelet_refined``   the same with an adaptive finest level (``w.rt``, format 1.5)

Each file is named after the version it is written with, the lowest that describes it
(:func:`nmc.bitstream.container.file_version`): 1.6 for faces coded as a valence stream (the
encoder's choice for the torus's base meshes and its own faces from 1.6 on: the 1.6
``wavelet_predictive``, ``wavelet_refined`` and ``fullres`` files), 1.5 for an adaptive finest
level, 1.4 for a PREDICTIVE base mesh or the MULTI predictor, 1.3 for FULLRES, 1.2 for the
other kinds.

With format 1.1 current, the 1.0 file ``wavelet_raw_1_0.nmc`` was made as a 1.0 writer made it:
the 1.1 raw-base wavelet file without the ``w.sub`` entry and with version byte 1.0.

Format 1.2 changed before its release (the DISPLACEMENTS layout became progressive by level);
its wavelet files were then remade: remove their entries from ``expected.json`` and run with
``--only wavelet``.

Usage::

    PYTHONPATH=src python tests/golden/make_golden.py [--out tests/golden] [--only wavelet]
    PYTHONPATH=src python tests/golden/make_golden.py --only fullres
    PYTHONPATH=src python tests/golden/make_golden.py --only wavelet_predictive
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct
import sys
import zlib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def bumpy_torus(nu: int = 48, nv: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """A closed torus (R = 1, r = 0.35) with a smooth bump pattern, (V, 3) float64, (F, 3) int64.

    ``nu * nv`` vertices and ``2 nu nv`` faces; no randomness.
    """
    u = 2.0 * np.pi * np.arange(nu) / nu
    v = 2.0 * np.pi * np.arange(nv) / nv
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = 0.35 + 0.04 * np.sin(5.0 * uu) * np.cos(3.0 * vv) + 0.02 * np.cos(11.0 * uu + 2.0 * vv)
    x = (1.0 + r * np.cos(vv)) * np.cos(uu)
    y = (1.0 + r * np.cos(vv)) * np.sin(uu)
    z = r * np.sin(vv)
    verts = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    from nmc.example import grid_faces

    return verts, grid_faces(nu, nv, closed=True)


def _codec():
    """The decode module (``decompress``)."""
    from nmc import decode

    return decode


def mesh_digest(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """What a decode is compared on: hashes, counts, and exact probes of the vertices."""
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i8")
    probe = np.linspace(0, len(v) - 1, 64).round().astype(np.int64)
    return {
        "n_vertices": int(len(v)),
        "n_faces": int(len(f)),
        "vertices_sha256": hashlib.sha256(v.tobytes()).hexdigest(),
        "faces_sha256": hashlib.sha256(f.tobytes()).hexdigest(),
        "bbox_diagonal": float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))),
        "probe_index": probe.tolist(),
        "probe_vertices": v[probe].tolist(),
        "vertex_sum": v.sum(axis=0).tolist(),
        "vertex_abs_sum": np.abs(v).sum(axis=0).tolist(),
    }


def with_version(data: bytes, minor: int) -> bytes:
    """The same file with format minor ``minor`` in its preamble (header CRC recomputed)."""
    b = bytearray(data)
    b[5] = minor
    (hsize,) = struct.unpack_from("<I", b, 8)
    crc = zlib.crc32(bytes(b[18:18 + hsize]), zlib.crc32(bytes(b[:14]))) & 0xFFFFFFFF
    struct.pack_into("<I", b, 14, crc)
    return bytes(b)


def build(only: str = "") -> dict[str, bytes]:
    """The golden files of the current version (``only``: just the kinds starting with it)."""
    from nmc.bitstream.container import (
        FORMAT_VERSION,
        Header,
        file_version,
        read_container,
        write_container,
    )
    from nmc.bitstream.ids import SectionId
    from nmc.codecs.draco import encode_draco
    from nmc.codecs.wavelet import WaveletParams, encode_wavelet
    from nmc.coding.entropy import decode_symbols, encode_symbols
    from nmc.mesh.core import Mesh
    from nmc.rate import CompressConfig, compress
    from nmc.remesh import Remesher
    from nmc.wavelet import WaveletConfig

    v, f = bumpy_torus()
    mesh = Mesh(v, f)
    rem = Remesher(mesh)
    out: dict[str, bytes] = {}

    def wavelet(scheme: str, base: str, bits: int = 11, max_faces: int | None = None) -> bytes:
        p = WaveletParams(coarse_vertices=150, subdivisions=2, base_coding=base,
                          base_bits=bits, wavelet=WaveletConfig(step=2e-3, scheme=scheme),
                          max_faces=max_faces)
        return encode_wavelet(rem, p, decode=False).data

    def named(kind: str, data: bytes) -> dict[str, bytes]:
        """``{kind_<major>_<minor>.nmc: data}``, the version the writer gave the file."""
        return {"{}_{}_{}.nmc".format(kind, *file_version(read_container(data).header)): data}

    tag = "_1_2.nmc" if FORMAT_VERSION >= (1, 2) else "_{}_{}.nmc".format(*FORMAT_VERSION)
    out["wavelet_loop" + tag] = wavelet("loop", "draco")
    out["wavelet_midpoint" + tag] = wavelet("midpoint", "draco")
    def fullres() -> dict[str, bytes]:
        from nmc.codecs.fullres import FullresCoder, FullresParams

        return named("fullres", FullresCoder(mesh).encode(FullresParams(2.0 ** -12, 2.0),
                                                          decode=False).data)

    if only.startswith("fullres"):
        return fullres()
    out.update(named("wavelet_predictive", wavelet("loop", "predictive", 9)))
    # an adaptive finest level (w.rt): 1200 faces at level 1, 4800 uniform at level 2
    out.update(named("wavelet_refined", wavelet("loop", "predictive", 9, len(f))))
    if only.startswith("wavelet"):  # the wavelet kinds need no training
        out["wavelet_raw" + tag] = wavelet("midpoint", "raw")
        return {k: d for k, d in out.items() if k.startswith(only)}

    cfg = CompressConfig(codec="neural", preset="smoke", epochs=6, device="cpu", seed=0,
                         threads=1, progress=False, weight_bits=6)
    neural = compress(mesh, cfg, remesher=rem).data
    out["neural" + tag] = neural
    c = read_container(neural)
    symbols = decode_symbols(c.section(SectionId.WEIGHTS))
    secs = [(s.id, encode_symbols(symbols, "huffman") if s.id == SectionId.WEIGHTS else s.payload)
            for s in c.sections]
    out["neural_huffman" + tag] = write_container(c.header, secs)

    out["draco" + tag] = encode_draco(mesh, 6000, search_samples=5000).data
    out.update(fullres())

    raw_data = wavelet("midpoint", "raw")
    if FORMAT_VERSION != (1, 1):
        out["wavelet_raw" + tag] = raw_data
        return out
    raw = read_container(raw_data)
    h = raw.header
    extra = {k: val for k, val in h.extra.items() if k != "w.sub"}
    h10 = Header(**{**{k: getattr(h, k) for k in h.__dataclass_fields__}, "extra": extra})
    out["wavelet_raw_1_0.nmc"] = with_version(
        write_container(h10, [(s.id, s.payload) for s in raw.sections]), 0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=HERE)
    ap.add_argument("--only", default="", help="build only the kinds whose file name starts "
                    "with this (e.g. wavelet)")
    args = ap.parse_args(argv)
    from nmc.bitstream.container import read_header

    codec = _codec()
    path = args.out / "expected.json"
    expected = json.loads(path.read_text()) if path.exists() else {}
    for name, data in build(args.only).items():
        if name in expected:
            print(f"{name}: kept (already frozen)", file=sys.stderr)
            continue
        (args.out / name).write_bytes(data)
        m = codec.decompress(data)
        info = read_header(data)
        expected[name] = {
            "file_sha256": hashlib.sha256(data).hexdigest(),
            "file_bytes": len(data),
            "format_version": list(info.version),
            **mesh_digest(m.vertices, m.faces),
        }
        print(f"{name}: {len(data)} bytes, {len(m.vertices)} V, {len(m.faces)} F", file=sys.stderr)
    path.write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
