#!/usr/bin/env node
// Throughput of neuralDisplacements (web/src/neural.js) on a synthetic grid mesh with random
// networks: vertices per second for a few network shapes, activations and weight densities.
//
//   node web/test/tools/bench_neural.mjs [vertices=100000]
//
// Each configuration runs in its own node process, as one decode would (no JIT state shared
// between configurations); the times are CPU seconds of the call, which a busy machine inflates
// less than wall time.
import { execFileSync } from 'node:child_process';
import { fileURLToPath } from 'node:url';
import { neuralDisplacements, RELU, SILU, GELU } from '../../src/neural.js';
import { randomNetwork, wavySheet } from './synthetic.mjs';

// `node --test test/` loads every file under test/: this tool is not a test.
if (process.env.NODE_TEST_CONTEXT) process.exit(0);

const CONFIGS = [ // Q, l, k, g, activation, weight density
  [4, 3, 16, 2, SILU, 1], // the smoke preset's shape
  [10, 4, 32, 4, SILU, 1],
  [10, 4, 64, 4, SILU, 1],
  [10, 4, 64, 4, GELU, 1],
  [10, 4, 64, 4, RELU, 1],
  [10, 4, 64, 4, SILU, 0.5], // pruned to half (the fast schedule's density)
  [10, 20, 56, 4, SILU, 0.5], // the paper-85KB shape, pruned
];
const NAMES = { [RELU]: 'relu', [SILU]: 'silu', [GELU]: 'gelu' };
const V = Number(process.argv[2] ?? 100000);

if (process.argv[3] === undefined) {
  for (let i = 0; i < CONFIGS.length; i++) {
    process.stdout.write(execFileSync(process.execPath, [fileURLToPath(import.meta.url), String(V), String(i)]));
  }
} else {
  const [Q, l, k, g, act, density] = CONFIGS[Number(process.argv[3])];
  const { p, faces } = wavySheet(Math.ceil(Math.sqrt(V)));
  const N = p.length / 3;
  const extra = { 'f.cx': 0, 'f.cy': 0, 'f.cz': 0, 'f.s': 1, 'f.e': 100, 'f.o': 0.01 };
  const T = randomNetwork(Q, l, k, g, 1 - density, 5);
  const header = { peFrequencies: Q, layers: l, width: k, ringLayers: g, activation: act, extra };
  const t0 = performance.now();
  const c0 = process.cpuUsage();
  neuralDisplacements(header, T, p, faces, N);
  const cpu = process.cpuUsage(c0);
  const wall = (performance.now() - t0) / 1000;
  const s = (cpu.user + cpu.system) / 1e6;
  const macs = 6 * Q * k * (1 + (g > 0)) + (l - 1) * k * k + (g > 1 ? (g - 1) * k * k : 0) + 3 * k;
  console.log(`${N} vertices, Q=${Q} l=${l} k=${k} g=${g} ${NAMES[act]} density ${density}: ` +
    `${s.toFixed(2)} s CPU (${wall.toFixed(2)} s wall), ${Math.round(N / s).toLocaleString('en')} ` +
    `vertices/s (${(N * macs * density / s / 1e9).toFixed(2)} G weight MAC/s)`);
}
