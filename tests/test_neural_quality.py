"""End to end quality of the neural codec on a procedural mesh (paper §3.4–3.5, §4).

A bumpy sphere is remeshed on 40 coarse vertices, subdivided 3 times and coded with a tiny
displacement field trained for a few epochs; the decoded file is measured with nmc.metrics and
held to two bounds that do not come from the codec: the error of the same subdivided base mesh
without any displacement (what the field must improve on), and the amplitude of the relief itself
(about what a surface without it would score).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere

from nmc.codecs.neural import NeuralParams, encode_neural
from nmc.decode import decompress
from nmc.field import FieldConfig, TrainConfig
from nmc.mesh.core import Mesh
from nmc.metrics import evaluate
from nmc.remesh import Remesher

SAMPLES = 20_000


def _relief(v: np.ndarray) -> np.ndarray:
    """Radial relief of the unit sphere at directions ``v`` (N, 3): about ±0.12 of the radius."""
    return 0.08 * np.sin(5 * v[:, 0]) * np.cos(4 * v[:, 1]) + 0.04 * np.sin(9 * v[:, 2])


@pytest.mark.slow
def test_neural_codec_beats_the_undisplaced_base_and_the_relief_amplitude():
    v, f = icosphere(4)
    radius, center = 7.0, np.array([10.0, -3.0, 2.0])
    mesh = Mesh(v * (1.0 + _relief(v))[:, None] * radius + center, f)
    remesher = Remesher(mesh)
    coarse, levels = 40, 3
    field = FieldConfig(hidden_layers=3, width=16, ring_layers=2, frequencies=4)
    train = TrainConfig(epochs=40, batch_size=256, lr=3e-3, prune_epochs=(2, 4, 6, 8, 10),
                        schedule_epochs=12, plane_weight=10.0, num_threads=1)
    enc = encode_neural(remesher, NeuralParams(coarse, levels, field=field, train=train),
                        progress=False)
    out = decompress(enc.data)
    got = evaluate(mesh, out, samples=SAMPLES)

    # the same subdivided base mesh with no displacement at all
    rm = remesher.remesh(coarse, levels)
    assert out.n_faces == len(rm.subdivision.faces)
    base = evaluate(mesh, Mesh(remesher.frame.invert(rm.subdivision.vertices),
                               rm.subdivision.faces), samples=SAMPLES)
    # The field must remove a large part of the base mesh's error: measured 0.54 of it (d_pm
    # 7.0e-3 against 1.29e-2); 0.75 leaves room for other platforms' float rounding and seeds.
    assert got.d_pm < 0.75 * base.d_pm, (got.d_pm, base.d_pm)
    assert got.d_norm_deg < base.d_norm_deg, (got.d_norm_deg, base.d_norm_deg)

    # Absolute bound. d_pm is the sum of the two directed mean distances, in units of the
    # bounding box's largest side, so a surface without the relief (the plain sphere) scores
    # about 2 x the mean |relief| in those units: 3.9e-2, from the relief's definition alone. The
    # decoded mesh must reproduce the relief to within 30 % of that (measured 18 %).
    dirs = np.random.default_rng(0).normal(size=(200_000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    side = np.ptp(mesh.vertices, axis=0).max()
    no_relief = 2.0 * float(np.mean(np.abs(_relief(dirs)))) * radius / side
    assert 0.03 < no_relief < 0.05
    assert got.d_pm < 0.3 * no_relief, (got.d_pm, no_relief)
