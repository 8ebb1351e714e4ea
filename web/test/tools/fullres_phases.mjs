// Time of each phase of a FULLRES decode (docs/format.md §12): node test/tools/fullres_phases.mjs FILE
import { readFileSync } from 'node:fs';
import { readContainer, SectionId, requireSection } from '../../src/container.js';
import { decodeDraco } from '../../src/draco.js';
import { fullresFields, traverse, unpackResiduals, positions } from '../../src/fullres.js';

const b = readFileSync(process.argv[2]);
const data = new Uint8Array(b.buffer, b.byteOffset, b.byteLength);
const runs = Number(process.argv[3] ?? 15);
const t = { container: [], draco: [], traverse: [], residuals: [], positions: [] };
for (let i = 0; i < runs + 3; i++) {
  let t0 = performance.now();
  const c = readContainer(data);
  const f = fullresFields(c.header.extra);
  let t1 = performance.now(); if (i >= 3) t.container.push(t1 - t0); t0 = t1;
  const m = await decodeDraco(requireSection(c, SectionId.BASE_MESH));
  t1 = performance.now(); if (i >= 3) t.draco.push(t1 - t0); t0 = t1;
  const tr = traverse(m.faces, m.vertexCount);
  t1 = performance.now(); if (i >= 3) t.traverse.push(t1 - t0); t0 = t1;
  const q = unpackResiduals(tr, requireSection(c, SectionId.GEOMETRY));
  t1 = performance.now(); if (i >= 3) t.residuals.push(t1 - t0); t0 = t1;
  positions(tr, q, m.faces, f);
  t1 = performance.now(); if (i >= 3) t.positions.push(t1 - t0);
}
const med = (a) => [...a].sort((x, y) => x - y)[a.length >> 1];
console.log(JSON.stringify(Object.fromEntries(Object.entries(t).map(([k, v]) => [k, +med(v).toFixed(2)]))));
