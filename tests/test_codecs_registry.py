"""The codec registry, typed header fields, lazy imports and the layering of the modules."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import pytest
from conftest import REPO, icosphere

import nmc.bitstream.container as container_module
from nmc.basemesh import decode_raw, encode_raw
from nmc.bitstream.container import Header, read_header
from nmc.bitstream.ids import BaseMeshCoding, CodecKind, SectionId
from nmc.codecs import registry
from nmc.codecs.base import Codec, ExtraKey, HeaderFields
from nmc.codecs.wavelet import WaveletFields
from nmc.decode import decompress, info
from nmc.errors import ConfigError, CorruptFileError
from nmc.mesh.core import Frame, Mesh
from nmc.remesh import Remesher
from nmc.wavelet import WaveletConfig

SRC = REPO / "src" / "nmc"


def test_every_codec_kind_has_exactly_one_codec():
    kinds = [int(c.kind) for c in registry.all_codecs()]
    assert sorted(kinds) == sorted(int(k) for k in CodecKind)
    assert registry.names() == ("neural", "wavelet", "draco", "fullres")
    for k in CodecKind:
        codec = registry.by_kind(k)
        assert codec.kind == k and registry.by_name(codec.name) is codec
        assert issubclass(codec.fields, HeaderFields)
    with pytest.raises(CorruptFileError, match="no decoder for codec id 99"):
        registry.by_kind(99)
    with pytest.raises(ConfigError, match="choose one of neural, wavelet, draco, fullres"):
        registry.by_name("zip")


def test_wavelet_fields_round_trip_and_keys_are_the_format():
    w = WaveletConfig(step=3e-4, frame="local", scheme="midpoint", deadzone=0.25)
    extra = WaveletFields.of(w, seams=1).to_extra()
    # the frozen key names and value types of docs/format.md
    assert extra == {"seams": 1, "w.step": 3e-4, "w.lf": 2.0, "w.tf": 4.0, "w.frame": 1,
                     "w.p": 0.5, "w.u": 0.125, "w.dz": 0.25, "w.sub": 0}
    assert all(type(v) in (int, float) for v in extra.values())
    back = WaveletFields.from_extra(extra)
    assert back.config() == w and back.seams == 1
    assert "seams" not in WaveletFields.of(w).to_extra()
    with pytest.raises(CorruptFileError, match="lacks the float entry 'w.step'"):
        WaveletFields.from_extra({k: v for k, v in extra.items() if k != "w.step"})
    with pytest.raises(CorruptFileError, match="unknown wavelet frame id 9"):
        WaveletFields.from_extra({**extra, "w.frame": 9})
    with pytest.raises(CorruptFileError, match="not finite"):
        WaveletFields.from_extra({**extra, "w.p": float("nan")})


# --- a fourth codec, registered by a test -------------------------------------------------------


class _Kind(IntEnum):
    """CodecKind plus one id, as a new codec would add it to nmc.bitstream.ids."""

    NEURAL_FIELD = 1
    WAVELET = 2
    DRACO = 3
    FULLRES = 4
    RAW_TEST = 200


@dataclass(frozen=True, kw_only=True)
class _RawFields(HeaderFields):
    gain: float
    KEYS = (ExtraKey("gain", "t.gain", float),)


class _RawCodec(Codec):
    """Stores the unit-frame input as float32 (the raw base-mesh layout), scaled by ``gain``."""

    kind = _Kind.RAW_TEST
    name = "raw-test"
    fields = _RawFields

    def encode(self, remesher, params, **options):
        import time

        gain = float(params)
        u = remesher.unit
        frame = remesher.frame
        header = Header(codec=self.kind, center=tuple(frame.center), scale=frame.scale,
                        base_mesh_coding=BaseMeshCoding.RAW_F32,
                        extra=_RawFields(gain=gain).to_extra())
        sections = [(SectionId.BASE_MESH, encode_raw(u.vertices * gain, u.faces))]
        return self.finish(header, sections, {"codec": self.name, "gain": gain},
                           time.perf_counter())

    def decode(self, container, level, *, activation_bits=None):
        if level not in (None, 0):
            raise ConfigError("one level")
        h = container.header
        v, f = decode_raw(container.section(SectionId.BASE_MESH))
        v = v / self.header_fields(h).gain
        return Mesh(Frame(np.asarray(h.center), h.scale).invert(v), f)

    def info(self, header):
        return {"gain": self.header_fields(header).gain}


def test_a_fourth_codec_registered_in_a_test_goes_through_encode_and_decode(monkeypatch):
    monkeypatch.setattr(container_module, "CodecKind", _Kind)
    v, f = icosphere(2)
    mesh = Mesh(v * 3.0 + 1.0, f)
    codec = registry.register(_RawCodec())
    try:
        assert registry.by_kind(200) is codec and "raw-test" in registry.names()
        enc = codec.encode(Remesher(mesh), 2.0)
        assert enc.codec == "raw-test" and read_header(enc.data).header.codec == 200
        out = decompress(enc.data)  # through the registry, like every file
        assert np.array_equal(out.faces, f)
        assert np.abs(out.vertices - mesh.vertices).max() < 1e-6 * 6  # float32 of a box of 6
        d = info(enc.data)
        assert d["codec"] == "raw-test" and d["gain"] == 2.0
        with pytest.raises(ConfigError, match="already registered"):
            registry.register(_RawCodec())
    finally:
        registry.unregister(codec)
    assert "raw-test" not in registry.names()
    with pytest.raises(CorruptFileError, match="no decoder"):
        decompress(enc.data)


# --- decoding a wavelet or Draco file never loads torch -----------------------------------------


_CHILD = """
import json, sys
from nmc import decompress, info
seen = {}
for path in sys.argv[1:]:
    data = open(path, "rb").read()
    info(data)
    decompress(data)
    seen[path] = "torch" in sys.modules
print(json.dumps(seen))
"""


def test_wavelet_and_draco_decodes_do_not_import_torch(tmp_path):
    from nmc.codecs.draco import encode_draco
    from nmc.codecs.wavelet import WaveletParams, encode_wavelet

    v, f = icosphere(3)
    mesh = Mesh(v * (1 + 0.05 * np.sin(5 * v[:, :1])), f)
    files = {
        "w.nmc": encode_wavelet(Remesher(mesh), WaveletParams(60, 1, wavelet=WaveletConfig(
            step=1e-3))).data,
        "d.nmc": encode_draco(mesh, 3000, search_samples=2000).data,
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "OMP_NUM_THREADS": "1"}
    paths = [str(tmp_path / n) for n in files]
    proc = subprocess.run([sys.executable, "-c", _CHILD, *paths], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == dict.fromkeys(paths, False)
    lazy = subprocess.run([sys.executable, "-c", "import sys, nmc; print(sorted(m for m in "
                           "sys.modules if m.startswith('nmc.')))"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert json.loads(lazy.stdout.replace("'", '"')) == ["nmc.errors"]


# --- the import graph ----------------------------------------------------------------------------

#: Stages: the pieces the codecs are built from. They import no codec, no rate control, no
#: decoder front end and no command line.
STAGES = ("nmc.basemesh", "nmc.baselines", "nmc.bitstream", "nmc.coding", "nmc.decimate",
          "nmc.field", "nmc.mesh", "nmc.metrics", "nmc.prepare", "nmc.remesh", "nmc.subdivide",
          "nmc.targets", "nmc.wavelet")
UPPER = ("nmc.rate", "nmc.codecs", "nmc.decode", "nmc.cli", "nmc.batch", "nmc.demo")


def _module_of(path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports() -> dict[str, set[str]]:
    """Every nmc module and the nmc modules it imports (also inside functions)."""
    out = {}
    for path in sorted(SRC.rglob("*.py")):
        name = _module_of(path)
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names if a.name.startswith("nmc")}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.startswith("nmc"):
                    found.add(node.module)
                    found |= {f"{node.module}.{a.name}" for a in node.names}
        out[name] = found
    return out


def _within(module: str, packages: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def test_the_layers_import_downwards_only():
    """cli/batch/demo -> rate -> codecs -> stages; decode -> codecs; the container knows no
    payload."""
    graph = _imports()
    assert "nmc.codecs.registry" in graph and "nmc.codec" not in graph
    bad = []
    for mod, deps in graph.items():
        for dep in deps:
            if _within(mod, STAGES) and _within(dep, UPPER):
                bad.append(f"stage {mod} imports {dep}")
            if _within(mod, ("nmc.codecs",)) and _within(dep, ("nmc.rate", "nmc.decode",
                                                              "nmc.cli", "nmc.batch")):
                bad.append(f"codec module {mod} imports {dep}")
            if _within(mod, ("nmc.bitstream",)) and not _within(dep, ("nmc.bitstream",
                                                                      "nmc.errors")):
                bad.append(f"container {mod} imports {dep}")
            if mod in ("nmc.rate", "nmc.decode") and _within(dep, ("nmc.cli", "nmc.batch")):
                bad.append(f"{mod} imports {dep}")
            if mod == "nmc.rate" and _within(dep, ("nmc.bitstream",)):
                bad.append("rate control reads the bitstream")
    assert not bad, "\n".join(sorted(bad))
