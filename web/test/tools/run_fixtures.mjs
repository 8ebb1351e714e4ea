#!/usr/bin/env node
// Runs web/src/neural.js and web/src/seams.js on fixtures written by
// tests/test_web_neural_seams.py and writes the results next to them.
//
//   node web/test/tools/run_fixtures.mjs DIR
//
// DIR/cases.json: {"neural": [{name, header, tensors: [file…], p, faces, N}],
//                  "seams": [{name, positions, faces}], "erf": file | null}
// Binary files are raw little-endian arrays (.f32, .f64, .u32). Writes DIR/<name>.d.f64 (neural
// displacements), DIR/<name>.v.f64 and DIR/<name>.f.u32 (closed seams), DIR/erf.y.f64, and
// DIR/timings.json (seconds per case).
import { readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { neuralDisplacements, erf } from '../../src/neural.js';

// `node --test test/` loads every file under test/: this tool is not a test.
if (process.env.NODE_TEST_CONTEXT) process.exit(0);

const dir = process.argv[2];
if (!dir) {
  console.error('usage: node run_fixtures.mjs DIR (a folder with cases.json)');
  process.exit(2);
}
const cases = JSON.parse(readFileSync(join(dir, 'cases.json'), 'utf8'));

function load(name, Type) {
  const b = readFileSync(join(dir, name));
  const copy = new Uint8Array(b.byteLength);
  copy.set(b);
  return new Type(copy.buffer, 0, b.byteLength / Type.BYTES_PER_ELEMENT);
}

function save(name, arr) {
  writeFileSync(join(dir, name), new Uint8Array(arr.buffer, arr.byteOffset, arr.byteLength));
}

const timings = {};
for (const c of cases.neural ?? []) {
  const tensors = c.tensors.map((f) => load(f, Float32Array));
  const p = load(c.p, Float64Array);
  const faces = load(c.faces, Uint32Array);
  const t0 = performance.now();
  const d = neuralDisplacements(c.header, tensors, p, faces, c.N);
  timings[c.name] = (performance.now() - t0) / 1000;
  save(`${c.name}.d.f64`, d);
}
const { closeSeams } = cases.seams?.length ? await import('../../src/seams.js') : {};
for (const c of cases.seams ?? []) {
  const v = load(c.positions, Float64Array);
  const f = load(c.faces, Uint32Array);
  const t0 = performance.now();
  const r = closeSeams(v, f);
  timings[c.name] = (performance.now() - t0) / 1000;
  save(`${c.name}.v.f64`, r.positions);
  save(`${c.name}.f.u32`, r.faces);
}
if (cases.erf) {
  const x = load(cases.erf, Float64Array);
  const y = new Float64Array(x.length);
  for (let i = 0; i < x.length; i++) y[i] = erf(x[i]);
  save('erf.y.f64', y);
}
writeFileSync(join(dir, 'timings.json'), JSON.stringify(timings, null, 1));
