#!/usr/bin/env node
// Decode speed in node: .nmc files with decode() and .drc files with draco3d alone.
//   node web/bin/nmc-bench.mjs FILE... [--runs N]
// Per file: median and minimum wall time and median CPU time of N decodes (after 3 warm-up
// decodes; the files take turns, so all see the same machine load), output triangles and
// triangles per second. For .drc: DecodeArrayToMesh + GetTrianglesUInt32Array +
// GetAttributeDataArrayForAllPoints (float32), no conversion.

import { readFileSync } from 'node:fs';
import { decode } from '../src/index.js';
import { dracoModule } from '../src/draco.js';

function dracoOnly(draco, bytes) {
  const decoder = new draco.Decoder();
  const mesh = new draco.Mesh();
  const status = decoder.DecodeArrayToMesh(bytes, bytes.length, mesh);
  if (!status.ok()) throw new Error(status.error_msg());
  const nf = mesh.num_faces(), nv = mesh.num_points();
  let ptr = draco._malloc(nf * 12);
  decoder.GetTrianglesUInt32Array(mesh, nf * 12, ptr);
  const faces = new Uint32Array(draco.HEAPF32.buffer, ptr, nf * 3).slice();
  draco._free(ptr);
  const att = decoder.GetAttribute(mesh, decoder.GetAttributeId(mesh, draco.POSITION));
  ptr = draco._malloc(nv * 12);
  decoder.GetAttributeDataArrayForAllPoints(mesh, att, draco.DT_FLOAT32, nv * 12, ptr);
  const pos = new Float32Array(draco.HEAPF32.buffer, ptr, nv * 3).slice();
  draco._free(ptr);
  draco.destroy(mesh);
  draco.destroy(decoder);
  return { faceCount: nf, vertexCount: nv, faces, pos };
}

const args = process.argv.slice(2);
let runs = 15;
const ri = args.indexOf('--runs');
if (ri >= 0) { runs = Number(args[ri + 1]); args.splice(ri, 2); }
const draco = await dracoModule();
const items = args.map((f) => {
  const b = readFileSync(f);
  const bytes = new Uint8Array(b.buffer, b.byteOffset, b.byteLength);
  const isDrc = f.endsWith('.drc');
  return { f, bytes, isDrc, once: async () => (isDrc ? dracoOnly(draco, bytes) : decode(bytes)), wall: [], cpu: [] };
});
// warm up, then interleave the files round by round (the same machine load for all)
for (const it of items) for (let k = 0; k < 3; k++) it.r = await it.once();
for (let i = 0; i < runs; i++) {
  for (const it of items) {
    const c0 = process.cpuUsage();
    const t0 = performance.now();
    it.r = await it.once();
    it.wall.push(performance.now() - t0);
    const c = process.cpuUsage(c0);
    it.cpu.push((c.user + c.system) / 1000);
  }
}
const med = (a) => { const s = [...a].sort((x, y) => x - y); return s[s.length >> 1]; };
for (const it of items) {
  const ms = med(it.wall), cpu = med(it.cpu);
  console.log(JSON.stringify({ file: it.f, bytes: it.bytes.length, decoder: it.isDrc ? 'draco3d' : 'nmc-js',
    faces: it.r.faceCount, vertices: it.r.vertexCount, wall_ms_median: +ms.toFixed(2),
    wall_ms_min: +Math.min(...it.wall).toFixed(2), cpu_ms_median: +cpu.toFixed(2),
    mtri_per_s_wall: +(it.r.faceCount / ms / 1000).toFixed(3), mtri_per_s_min: +(it.r.faceCount / Math.min(...it.wall) / 1000).toFixed(3) }));
}
