// Unit checks of web/src/seams.js (docs/format.md §8.2) against values known independently:
// closest points against brute-force sampling of the triangle, and hand-built cracked meshes
// whose closed form is known (a fin hovering over a flat sheet, two facing borders).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { closeSeams, closestOnTriangle } from '../src/seams.js';
import { rng } from './tools/synthetic.mjs';

const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

test('closest point on a triangle matches brute-force sampling', () => {
  const r = rng(11);
  const out = new Float64Array(3);
  const S = 160;
  for (let trial = 0; trial < 40; trial++) {
    const A = [r(), r(), r()], B = [r(), r(), r()];
    // Every fifth triangle is degenerate: C on the line AB, or C = A.
    const C = trial % 10 === 5 ? [0.5 * (A[0] + B[0]), 0.5 * (A[1] + B[1]), 0.5 * (A[2] + B[2])]
      : trial % 10 === 0 ? A.slice() : [r(), r(), r()];
    const P = [2 * r(), 2 * r(), 2 * r()];
    closestOnTriangle(...P, ...A, ...B, ...C, out);
    let best = Infinity;
    for (let i = 0; i <= S; i++) {
      for (let j = 0; i + j <= S; j++) {
        const u = i / S, v = j / S, w = 1 - u - v;
        const q = [0, 1, 2].map((c) => w * A[c] + u * B[c] + v * C[c]);
        best = Math.min(best, dist(P, q));
      }
    }
    const d = dist(P, out);
    const edge = Math.max(dist(A, B), dist(B, C), dist(C, A));
    assert.ok(d <= best + 1e-12, `trial ${trial}: ${d} is farther than a sample at ${best}`);
    assert.ok(d >= best - 2 * edge / S, `trial ${trial}: ${d} beats every sample (${best})`);
    // The point lies on the triangle: its distance to the triangle (by the same sampling) is ~0.
    let on = Infinity;
    for (let i = 0; i <= S; i++) {
      for (let j = 0; i + j <= S; j++) {
        const u = i / S, v = j / S, w = 1 - u - v;
        on = Math.min(on, dist(out, [0, 1, 2].map((c) => w * A[c] + u * B[c] + v * C[c])));
      }
    }
    assert.ok(on <= 2 * edge / S, `trial ${trial}: the point is ${on} off the triangle`);
  }
});

/** Grid of nx x ny vertices at (x0 + i, y0 + j, z(i, j)), squares split along (i, j)-(i+1, j+1). */
function grid(nx, ny, at) {
  const p = [];
  for (let i = 0; i < nx; i++) for (let j = 0; j < ny; j++) p.push(...at(i, j));
  const f = [];
  for (let i = 0; i + 1 < nx; i++) {
    for (let j = 0; j + 1 < ny; j++) {
      const a = i * ny + j;
      f.push(a, a + ny, a + ny + 1, a, a + ny + 1, a + 1);
    }
  }
  return { p, f };
}

function join(...meshes) {
  const p = [], f = [];
  for (const m of meshes) {
    const off = p.length / 3;
    p.push(...m.p);
    f.push(...m.f.map((v) => v + off));
  }
  return { positions: Float64Array.from(p), faces: Uint32Array.from(f) };
}

test('a fin hovering over a flat sheet snaps onto it and is stitched at every sheet edge', () => {
  const delta = 1e-3, y0 = 4.37;
  const sheet = grid(10, 10, (i, j) => [i, j, 0]);
  // Fin: 4 columns at x = 2.3, 3.45, 4.6, 5.75 (the bottom row hovers at z = delta), 2 rows.
  const xs = [2.3, 3.45, 4.6, 5.75];
  const fin = grid(4, 2, (i, j) => [xs[i], y0, j === 0 ? delta : 1.5]);
  const { positions, faces } = join(sheet, fin);
  const nv = positions.length / 3, nf = faces.length / 3;
  const out = closeSeams(positions, faces);
  const base = 100; // first fin vertex
  const bottom = [0, 2, 4, 6].map((k) => base + k);
  // Snapped: the bottom row lands on z = 0 exactly; nothing else of the input moves.
  for (let v = 0; v < nv; v++) {
    const want = bottom.includes(v) ? [positions[3 * v], positions[3 * v + 1], 0]
      : [positions[3 * v], positions[3 * v + 1], positions[3 * v + 2]];
    assert.deepEqual(Array.from(out.positions.subarray(3 * v, 3 * v + 3)), want, `vertex ${v}`);
  }
  // Stitched: each bottom edge (x_a, x_b) crosses the sheet's lines x = n and its diagonals
  // y - x = n (x = y0 - n); a new vertex is inserted at each crossing, in order along the edge.
  const expected = [];
  for (let e = 0; e < 3; e++) {
    const xa = xs[e], xb = xs[e + 1];
    const cross = [];
    for (let n = -10; n <= 20; n++) {
      if (n > xa && n < xb) cross.push(n);
      if (y0 - n > xa && y0 - n < xb) cross.push(y0 - n);
    }
    cross.sort((a, b) => a - b);
    expected.push(cross);
  }
  const added = expected.flat();
  assert.equal(out.positions.length / 3, nv + added.length);
  for (let q = 0; q < added.length; q++) {
    const v = out.positions.subarray(3 * (nv + q), 3 * (nv + q) + 3);
    assert.ok(Math.abs(v[0] - added[q]) < 1e-8 && Math.abs(v[1] - y0) < 1e-12 && v[2] === 0,
      `new vertex ${q}: (${Array.from(v)}), want x = ${added[q]}`);
  }
  // Faces: every face but the three that own a bottom edge, in order, then one fan per edge
  // (border-edge order: ascending vertex pairs), each (chain_i, chain_i+1, opposite corner).
  const F = Array.from({ length: nf }, (_, t) => Array.from(faces.subarray(3 * t, 3 * t + 3)));
  const owner = (a, b) => F.findIndex((g) => [0, 1, 2].some((k) => g[k] === a && g[(k + 1) % 3] === b));
  const edges = [];
  for (let e = 0; e < 3; e++) {
    const a = bottom[e], b = bottom[e + 1];
    edges.push(owner(a, b) >= 0 ? [a, b] : [b, a]);
  }
  const want = F.filter((_, t) => !edges.some(([a, b]) => owner(a, b) === t));
  let next = nv;
  edges.sort((u, w) => Math.min(...u) - Math.min(...w));
  for (const [e, [a, b]] of edges.entries()) {
    const g = F[owner(a, b)];
    const c = g.find((v) => v !== a && v !== b);
    const chain = [a, ...expected[bottom.indexOf(Math.min(a, b))].map(() => next++), b];
    assert.ok(chain.length > 2, `edge ${e} crosses the sheet`);
    for (let i = 0; i + 1 < chain.length; i++) want.push([chain[i], chain[i + 1], c]);
  }
  assert.deepEqual(Array.from(out.faces), want.flat());
});

test('two facing borders meet halfway and are not stitched', () => {
  const delta = 0.05;
  const xs = [0, 1.1, 2.3, 3.2, 4.4];
  const lower = grid(5, 3, (i, j) => [xs[i], -delta - (2 - j), 0]);
  const upper = grid(5, 3, (i, j) => [xs[i], delta + j, 0]);
  const { positions, faces } = join(lower, upper);
  const out = closeSeams(positions, faces);
  assert.deepEqual(Array.from(out.faces), Array.from(faces));
  assert.equal(out.positions.length, positions.length);
  for (let v = 0; v < positions.length / 3; v++) {
    const y = positions[3 * v + 1];
    const want = Math.abs(Math.abs(y) - delta) < 1e-12 ? 0 : y;
    assert.equal(out.positions[3 * v + 1], want, `vertex ${v} y`);
    assert.equal(out.positions[3 * v], positions[3 * v]);
    assert.equal(out.positions[3 * v + 2], 0);
  }
});

test('a closed mesh, a mesh of one point and no faces come back unchanged', () => {
  // Tetrahedron: no border edge.
  const tp = Float64Array.from([0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]);
  const tf = Uint32Array.from([0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3]);
  let out = closeSeams(tp, tf);
  assert.deepEqual(Array.from(out.positions), Array.from(tp));
  assert.deepEqual(Array.from(out.faces), Array.from(tf));
  assert.notEqual(out.positions, tp); // a copy, the input untouched
  out = closeSeams(Float64Array.from([1, 2, 3, 1, 2, 3, 1, 2, 3]), Uint32Array.from([0, 1, 2]));
  assert.deepEqual(Array.from(out.faces), [0, 1, 2]); // h = 0: nothing to do
  out = closeSeams(new Float64Array(6), new Uint32Array(0));
  assert.equal(out.faces.length, 0);
  assert.throws(() => closeSeams(tp, Uint32Array.from([0, 1, 4])), RangeError);
});
