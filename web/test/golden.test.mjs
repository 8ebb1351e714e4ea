// The golden files of docs/format.md §9: every 1.2 WAVELET/DRACO file decodes bit-identically to
// the reference decoder's frozen output (tests/golden/expected.json); 1.0/1.1 files decode the
// same or are refused with UnsupportedError; every level prefix B_L of the 1.2 wavelet files
// decodes with partial: true.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, existsSync } from 'node:fs';
import { createHash } from 'node:crypto';
import { decode, levelPrefixes, info, UnsupportedError, TruncatedFileError } from '../src/index.js';

const DIR = new URL('../../tests/golden/', import.meta.url);
const EXPECTED = JSON.parse(readFileSync(new URL('expected.json', DIR)));
const HAVE_NEURAL = existsSync(new URL('../src/neural.js', import.meta.url));

function sha(bytes) {
  return createHash('sha256').update(bytes).digest('hex');
}
function vertexHash(pos) {
  return sha(new Uint8Array(pos.buffer, pos.byteOffset, pos.byteLength));
}
function faceHash(faces) {
  const f = new BigInt64Array(faces.length);
  for (let i = 0; i < faces.length; i++) f[i] = BigInt(faces[i]);
  return sha(new Uint8Array(f.buffer));
}
function load(name) {
  const b = readFileSync(new URL(name, DIR));
  return new Uint8Array(b.buffer, b.byteOffset, b.byteLength);
}

for (const [name, e] of Object.entries(EXPECTED)) {
  const neural = name.startsWith('neural');
  const v12 = e.format_version[1] === 2;
  test(`golden ${name}`, { skip: neural && !HAVE_NEURAL ? 'neural.js is not in this tree' : false }, async () => {
    const data = load(name);
    assert.equal(sha(data), e.file_sha256);
    let r;
    try {
      r = await decode(data);
    } catch (err) {
      if (!v12 && err instanceof UnsupportedError) {
        assert.match(err.message, /format 1\.2|1\.0\/1\.1/);
        return;
      }
      throw err;
    }
    assert.equal(r.vertexCount, e.n_vertices);
    assert.equal(r.faceCount, e.n_faces);
    assert.deepEqual(r.version, e.format_version);
    assert.equal(faceHash(r.faces), e.faces_sha256);
    if (neural) {
      let worst = 0;
      e.probe_index.forEach((vi, j) => {
        for (let k = 0; k < 3; k++) worst = Math.max(worst, Math.abs(r.positions[3 * vi + k] - e.probe_vertices[j][k]));
      });
      assert.ok(worst <= 1e-6 * e.bbox_diagonal, `probe error ${worst}`);
    } else {
      assert.equal(vertexHash(r.positions), e.vertices_sha256);
      e.probe_index.forEach((vi, j) => {
        for (let k = 0; k < 3; k++) assert.equal(r.positions[3 * vi + k], e.probe_vertices[j][k]);
      });
    }
  });
}

for (const name of Object.keys(EXPECTED).filter((n) => n.startsWith('wavelet') && n.endsWith('_1_2.nmc'))) {
  test(`level prefixes of ${name} decode with partial`, async () => {
    const data = load(name);
    const full = await decode(data);
    const s = full.levels;
    const table = levelPrefixes(data);
    assert.equal(table.length, s + 1);
    assert.equal(table[s], data.length);
    // B_L is §3.5's formula from the header and section sizes
    const inf = info(data);
    const base = inf.sections.find((x) => x.name === 'BASE_MESH').size;
    const dv = new DataView(data.buffer, data.byteOffset);
    const hsize = dv.getUint32(8, true);
    const dispOffset = 18 + hsize + 10 + base + 10;
    let acc = 18 + hsize + 10 + base + 10 + 8 * (s + 1);
    for (let L = 0; L <= s; L++) {
      acc += dv.getUint32(dispOffset + 8 * L, true);
      assert.equal(table[L], acc);
    }
    // the level table alone suffices for levelPrefixes; less is truncated
    assert.deepEqual(levelPrefixes(data.subarray(0, dispOffset + 8 * (s + 1))), table);
    assert.throws(() => levelPrefixes(data.subarray(0, dispOffset + 8 * (s + 1) - 1)), TruncatedFileError);
    let prev = null;
    for (let L = 0; L <= s; L++) {
      const r = await decode(data.subarray(0, table[L]), { partial: true });
      assert.equal(r.level, L);
      assert.equal(r.codedLevel, L);
      assert.equal(r.complete, L === s);
      assert.equal(r.vertexCount, full.levelSizes[L]);
      const lev = await decode(data, { level: L });
      assert.deepEqual(r.faces, lev.faces);
      if (L === s) assert.deepEqual(r.positions, full.positions);
      // one byte short: the previous level; any longer prefix before B_{L+1}: the same mesh
      if (L > 0) {
        const short = await decode(data.subarray(0, table[L] - 1), { partial: true });
        assert.equal(short.level, L - 1);
        assert.deepEqual(short.positions, prev.positions);
      } else {
        await assert.rejects(decode(data.subarray(0, table[0] - 1), { partial: true }), TruncatedFileError);
      }
      if (L < s) {
        const longer = await decode(data.subarray(0, table[L + 1] - 1), { partial: true });
        assert.deepEqual(longer.positions, r.positions);
        const filled = await decode(data.subarray(0, table[L]), { partial: true, fill: true });
        assert.equal(filled.level, s);
        assert.equal(filled.codedLevel, L);
        assert.deepEqual(filled.positions.subarray(0, 3 * r.vertexCount), r.positions);
      }
      prev = r;
    }
  });
}

test('levels and maxFaces of a golden wavelet file', async () => {
  const data = load('wavelet_loop_1_2.nmc');
  const full = await decode(data);
  const f0 = full.faceCount / 16;
  for (let L = 0; L <= 2; L++) {
    const r = await decode(data, { level: L });
    assert.equal(r.faceCount, f0 * 4 ** L);
    assert.equal(r.vertexCount, full.levelSizes[L]);
    assert.deepEqual(r.positions, full.positions.subarray(0, 3 * r.vertexCount));
  }
  assert.equal((await decode(data, { maxFaces: f0 * 4 })).level, 1);
  assert.equal((await decode(data, { maxFaces: f0 * 16 - 1 })).level, 1);
  assert.equal((await decode(data, { maxFaces: 10 ** 9 })).level, 2);
  await assert.rejects(decode(data, { maxFaces: f0 - 1 }), { name: 'ConfigError' });
  await assert.rejects(decode(data, { level: 3 }), { name: 'ConfigError' });
});
