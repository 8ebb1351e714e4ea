#!/usr/bin/env node
// Throughput of neuralDisplacements (web/src/neural.js) on a synthetic grid mesh with random
// networks: vertices per second for a few network shapes, activations and weight densities.
//
//   node web/test/tools/bench_neural.mjs [vertices=100000]
import { neuralDisplacements, RELU, SILU, GELU } from '../../src/neural.js';

const V = Number(process.argv[2] ?? 100000);

function rng(seed) {
  let s = seed >>> 0 || 1;
  return () => { s ^= s << 13; s >>>= 0; s ^= s >>> 17; s ^= s << 5; s >>>= 0; return s / 2 ** 31 - 1; };
}

function mesh(v) {
  const n = Math.ceil(Math.sqrt(v));
  const p = new Float64Array(3 * n * n);
  for (let i = 0; i < n; i++) {
    for (let j = 0; j < n; j++) {
      const x = -0.5 + i / (n - 1), y = -0.5 + j / (n - 1);
      p.set([x, y, 0.05 * Math.sin(9 * x) * Math.cos(7 * y)], 3 * (i * n + j));
    }
  }
  const f = new Uint32Array(6 * (n - 1) * (n - 1));
  let q = 0;
  for (let i = 0; i + 1 < n; i++) {
    for (let j = 0; j + 1 < n; j++) {
      const a = i * n + j;
      f.set([a, a + n, a + n + 1, a, a + n + 1, a + 1], q);
      q += 6;
    }
  }
  return { p, faces: f };
}

function network(Q, l, k, g, density, seed) {
  const r = rng(seed);
  const mat = (out, inp) => Float32Array.from({ length: out * inp },
    () => (Math.abs(r()) < density ? r() / Math.sqrt(inp * density) : 0));
  const vec = (n, b) => Float32Array.from({ length: n }, () => b + 0.2 * r());
  const T = [];
  for (let i = 0; i < l; i++) T.push(mat(k, i ? k : 6 * Q), vec(k, 0));
  for (let i = 0; i < l; i++) T.push(vec(k, 1), vec(k, 0));
  for (let j = 0; j < g; j++) T.push(mat(k, j ? k : 6 * Q), vec(k, 0));
  for (let j = 0; j + 1 < g; j++) T.push(vec(k, 1), vec(k, 0));
  T.push(mat(3, k), vec(3, 0));
  return T;
}

const { p, faces } = mesh(V);
const N = p.length / 3;
const extra = { 'f.cx': 0, 'f.cy': 0, 'f.cz': 0, 'f.s': 1, 'f.e': 100, 'f.o': 0.01 };
const NAMES = { [RELU]: 'relu', [SILU]: 'silu', [GELU]: 'gelu' };
console.log(`${N} vertices, ${faces.length / 3} faces`);
for (const [Q, l, k, g, act, density] of [
  [4, 3, 16, 2, SILU, 1], // the smoke preset's shape
  [10, 4, 32, 4, SILU, 1],
  [10, 4, 64, 4, SILU, 1],
  [10, 4, 64, 4, GELU, 1],
  [10, 4, 64, 4, RELU, 1],
  [10, 4, 64, 4, SILU, 0.5], // pruned to half (the fast schedule's density)
  [10, 20, 56, 4, SILU, 0.5], // the paper-85KB shape, pruned
]) {
  const T = network(Q, l, k, g, density, 5);
  const header = { peFrequencies: Q, layers: l, width: k, ringLayers: g, activation: act, extra };
  neuralDisplacements(header, T, p.subarray(0, 3 * 2000), faces.filter((_, i) => faces[i - (i % 3)] < 1900 && faces[i - (i % 3) + 1] < 1900 && faces[i - (i % 3) + 2] < 1900), 2000); // warm-up
  const t0 = performance.now();
  const c0 = process.cpuUsage();
  neuralDisplacements(header, T, p, faces, N);
  const cpu = process.cpuUsage(c0);
  const wall = (performance.now() - t0) / 1000;
  const s = (cpu.user + cpu.system) / 1e6; // CPU time: the figure that a busy machine does not inflate
  const macs = 6 * Q * k * (1 + (g > 0)) + (l - 1) * k * k + (g > 1 ? (g - 1) * k * k : 0) + 3 * k;
  console.log(`Q=${Q} l=${l} k=${k} g=${g} ${NAMES[act]} density ${density}: ${s.toFixed(2)} s CPU (${wall.toFixed(2)} s wall), ` +
    `${Math.round(N / s).toLocaleString('en')} vertices/s (${(N * macs * density / s / 1e9).toFixed(2)} G weight MAC/s)`);
}
