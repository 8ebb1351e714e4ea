// Unit checks of web/src/neural.js (docs/format.md §7) against values computed independently:
// erf at points evaluated with mpmath (40 digits), networks small enough to evaluate by hand, and
// a plain scalar forward pass written from §7.3 for a random pruned network.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { erf, neuralDisplacements, oneRing, RELU, SILU, GELU } from '../src/neural.js';
import { randomNetwork, wavySheet } from './tools/synthetic.mjs';

// erf(x) rounded from mpmath at 40 digits (x the binary64 value shown).
const ERF_REF = [[1e-300, 1.1283791670955126e-300], [1e-08, 1.1283791670955126e-08],
  [0.1, 0.1124629160182849], [0.25, 0.27632639016823696], [0.4999, 0.5204119951613866],
  [0.5, 0.5204998778130465], [0.75, 0.7111556336535151], [1, 0.8427007929497149],
  [1.5, 0.9661051464753108], [2, 0.9953222650189527], [2.5, 0.999593047982555],
  [3, 0.9999779095030014], [4, 0.9999999845827421], [5, 0.9999999999984626],
  [5.8, 0.9999999999999998], [5.9, 0.9999999999999999]];

test('erf matches high-precision values, is odd and saturates', () => {
  for (const [x, want] of ERF_REF) {
    const got = erf(x);
    assert.ok(Math.abs(got - want) <= 2.3e-16 * want, `erf(${x}) = ${got}, want ${want}`);
    assert.equal(erf(-x), -got);
  }
  assert.equal(erf(0), 0);
  assert.equal(erf(6), 1);
  assert.equal(erf(40), 1);
  assert.equal(erf(-Infinity), -1);
  assert.ok(Number.isNaN(erf(NaN)));
});

test('erf is monotone across the pieces of its approximation', () => {
  let prev = -1;
  for (let x = -6.5; x <= 6.5; x += 1 / 1024) {
    const y = erf(x);
    assert.ok(y >= prev, `erf not monotone at ${x}`);
    prev = y;
  }
});

test('oneRing lists the edge neighbours ascending, without repeats', () => {
  const faces = new Uint32Array([0, 1, 2, 0, 2, 3, 3, 2, 4]);
  const { ptr, idx } = oneRing(faces, 6);
  const rows = [];
  for (let i = 0; i < 6; i++) rows.push(Array.from(idx.subarray(ptr[i], ptr[i + 1])));
  assert.deepEqual(rows, [[1, 2, 3], [0, 2], [0, 1, 3, 4], [0, 2, 4], [2, 3], []]);
});

const f32 = (a) => Float32Array.from(a);
const EXTRA = { 'f.cx': 0.25, 'f.cy': -0.5, 'f.cz': 0.5, 'f.s': 0.5, 'f.e': 2, 'f.o': 0.125 };

test('a one-layer ReLU network without ring, by hand', () => {
  // Vertex 0 has u = (0, 1/2, -1/2): sin = (0, 1, -1), cos = (1, ~0, ~0).
  const p = new Float64Array([0.25, 0.5, -0.5, 0.25, -0.5, 0.5]);
  const faces = new Uint32Array([0, 1, 1]);
  const header = { peFrequencies: 1, layers: 1, width: 2, ringLayers: 0, activation: RELU, extra: EXTRA };
  const tensors = [
    f32([0, 1, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0]), f32([0, 0.25]), // W_0 (2 x 6), b_0
    f32([1, 1]), f32([0, 0]), // LN gamma, beta
    f32([1, 0, 0, 2, 0, 0]), f32([0.5, 0, -1]), // head
  ];
  const d = neuralDisplacements(header, tensors, p, faces, 1);
  assert.equal(d.length, 3);
  // z = (2, 0.25) -> LN: ±0.875 / sqrt(0.875² + 1e-5) -> ReLU (x, 0) -> out = (x + 0.5, 0, -1).
  const x = 0.875 / Math.sqrt(0.875 * 0.875 + 1e-5);
  const want = [(x + 0.5) * 0.125, 0, -0.125];
  for (let c = 0; c < 3; c++) assert.ok(Math.abs(d[c] - want[c]) < 1e-7, `d[${c}] = ${d[c]}, want ${want[c]}`);
});

test('one ring layer, by hand: z = (b + Σ_j e_ij a) / 2 over the level-s neighbours', () => {
  // A square split into two triangles; vertex 0's neighbours are 1, 2, 3 (lengths 1, √2, 1).
  const p = new Float64Array([0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0]);
  const faces = new Uint32Array([0, 1, 2, 0, 2, 3]);
  const extra = { 'f.cx': 0, 'f.cy': 0, 'f.cz': 0, 'f.s': 0.25, 'f.e': 0.5, 'f.o': 1 };
  const header = { peFrequencies: 1, layers: 1, width: 3, ringLayers: 1, activation: SILU, extra };
  const zeros = (n) => new Float32Array(n);
  const tensors = [
    zeros(18), f32([1, -1, 0]), // W_0, b_0
    f32([1, 1, 1]), f32([0, 0, 0]), // LN
    zeros(18), f32([1, 0, 0]), // A_0, a_0: α_j = (1, 0, 0) for every vertex
    f32([1, 0, 0, 0, 1, 0, 0, 0, 1]), f32([0, 0, 0]), // head: identity
  ];
  const d = neuralDisplacements(header, tensors, p, faces, 2);
  assert.equal(d.length, 6);
  const ringSum = [(1 + Math.SQRT2 + 1) * 0.5, (1 + 1) * 0.5]; // Σ_j e_ij for vertices 0 and 1
  for (let i = 0; i < 2; i++) {
    const z = [(1 + ringSum[i]) / 2, -0.5, 0];
    const mu = (z[0] + z[1] + z[2]) / 3;
    const v = ((z[0] - mu) ** 2 + (z[1] - mu) ** 2 + (z[2] - mu) ** 2) / 3;
    for (let c = 0; c < 3; c++) {
      const y = (z[c] - mu) / Math.sqrt(v + 1e-5);
      const want = y / (1 + Math.exp(-y));
      assert.ok(Math.abs(d[3 * i + c] - want) < 2e-6, `vertex ${i} c ${c}: ${d[3 * i + c]} vs ${want}`);
    }
  }
});

// --- a plain forward pass written from §7.3 (one vertex at a time, no blocking, no sparsity) --

function plainField(header, T, p, faces, N) {
  const { peFrequencies: Q, layers: l, width: k, ringLayers: g, activation: act, extra } = header;
  const V = p.length / 3;
  const nb = Array.from({ length: V }, () => new Set());
  for (let t = 0; t < faces.length; t += 3) {
    for (let a = 0; a < 3; a++) {
      const i = faces[t + a], j = faces[t + (a + 1) % 3];
      nb[i].add(j); nb[j].add(i);
    }
  }
  const c = [extra['f.cx'], extra['f.cy'], extra['f.cz']];
  const gammaOf = (i) => {
    const out = [];
    for (let q = 0; q < Q; q++) {
      const w = Math.PI * 2 ** q;
      for (const fn of [Math.sin, Math.cos]) {
        for (let j = 0; j < 3; j++) out.push(Math.fround(fn(w * ((p[3 * i + j] - c[j]) * extra['f.s']))));
      }
    }
    return out;
  };
  const lin = (W, b, x) => Array.from(b, (bo, o) => {
    let s = bo;
    for (let j = 0; j < x.length; j++) s += W[o * x.length + j] * x[j];
    return Math.fround(s);
  });
  const actf = (y) => (act === RELU ? Math.max(y, 0) : act === SILU ? y / (1 + Math.exp(-y))
    : 0.5 * y * (1 + erf(y / Math.SQRT2)));
  const ln = (gm, bt, z) => {
    const mu = z.reduce((s, v) => s + v, 0) / z.length;
    const v = z.reduce((s, x) => s + (x - mu) ** 2, 0) / z.length;
    return z.map((x, o) => Math.fround(actf(Math.fround((x - mu) / Math.sqrt(v + 1e-5) * gm[o] + bt[o]))));
  };
  const main = (i) => T[2 * i], norm = (i) => T[2 * l + 2 * i], aux = (j) => T[4 * l + 2 * j];
  const auxNorm = (j) => T[4 * l + 2 * g + 2 * j];
  const head = 4 * l + 2 * g + 2 * Math.max(0, g - 1);
  let xa = Array.from({ length: V }, (_, j) => gammaOf(j));
  let h = Array.from({ length: N }, (_, i) => gammaOf(i));
  for (let t = 0; t < l; t++) {
    let alpha = null;
    if (t < g) alpha = xa.map((x) => lin(aux(t), T[4 * l + 2 * t + 1], x));
    h = h.map((hi, i) => {
      let z = lin(main(t), T[2 * t + 1], hi);
      if (t < g) {
        z = z.map((zo, o) => {
          let s = 0;
          for (const j of [...nb[i]].sort((a, b) => a - b)) {
            const dx = p[3 * i] - p[3 * j], dy = p[3 * i + 1] - p[3 * j + 1], dz = p[3 * i + 2] - p[3 * j + 2];
            s += Math.fround(Math.sqrt(dx * dx + dy * dy + dz * dz) * extra['f.e']) * alpha[j][o];
          }
          return Math.fround((zo + s) * 0.5);
        });
      }
      return ln(norm(t), T[2 * l + 2 * t + 1], z);
    });
    if (t + 1 < g) xa = alpha.map((a) => ln(auxNorm(t), T[4 * l + 2 * g + 2 * t + 1], a));
  }
  return h.flatMap((hi) => lin(T[head], T[head + 1], hi).map((o) => o * extra['f.o']));
}

for (const [name, act, Q, l, k, g, zeros] of [
  ['GELU, pruned (sparse rows), 2 ring layers', GELU, 3, 3, 12, 2, 0.8],
  ['SILU, dense, every layer a ring layer', SILU, 2, 2, 9, 2, 0],
  ['RELU, dense, no ring', RELU, 4, 2, 5, 0, 0.1],
]) {
  test(`matches a plain forward pass: ${name}`, () => {
    const { p, faces } = wavySheet(9);
    const T = randomNetwork(Q, l, k, g, zeros, 7 + Q);
    const header = { peFrequencies: Q, layers: l, width: k, ringLayers: g, activation: act, extra: { ...EXTRA, 'f.cx': 0, 'f.cy': 0, 'f.cz': 0, 'f.s': 1 } };
    const N = 70; // fewer rows than vertices: the ring still reads every neighbour
    const d = neuralDisplacements(header, T, p, faces, N);
    const want = plainField(header, T, p, faces, N);
    assert.equal(d.length, 3 * N);
    let scale = 0;
    for (const v of want) scale = Math.max(scale, Math.abs(v));
    assert.ok(scale > 1e-3, 'the test network is not trivially zero');
    for (let i = 0; i < d.length; i++) {
      assert.ok(Math.abs(d[i] - want[i]) <= 1e-6 * scale, `row ${(i / 3) | 0}: ${d[i]} vs ${want[i]}`);
    }
  });
}

test('bad headers and tensors give errors that say what is wrong', () => {
  const { p, faces } = wavySheet(3);
  const T = randomNetwork(1, 1, 2, 0, 0, 3);
  const header = { peFrequencies: 1, layers: 1, width: 2, ringLayers: 0, activation: RELU, extra: EXTRA };
  assert.throws(() => neuralDisplacements({ ...header, activation: 4 }, T, p, faces, 9),
    (e) => e.name === 'UnsupportedError' && /SINE/.test(e.message));
  assert.throws(() => neuralDisplacements(header, T.slice(1), p, faces, 9),
    (e) => e.name === 'CorruptFileError' && /tensors/.test(e.message));
  assert.throws(() => neuralDisplacements({ ...header, width: 3 }, T, p, faces, 9),
    (e) => e.name === 'CorruptFileError' && /main layer 0/.test(e.message));
  assert.throws(() => neuralDisplacements({ ...header, ringLayers: 2 }, T, p, faces, 9),
    (e) => e.name === 'CorruptFileError' && /ring_layers/.test(e.message));
  const { 'f.o': _, ...noOut } = EXTRA;
  assert.throws(() => neuralDisplacements({ ...header, extra: noOut }, T, p, faces, 9),
    (e) => e.name === 'CorruptFileError' && /f\.o/.test(e.message));
  assert.throws(() => neuralDisplacements({ ...header, extra: { ...EXTRA, 'f.s': 1e300 } }, T, p, faces, 9),
    (e) => e.name === 'CorruptFileError' && /overflow float32/.test(e.message));
});
