// Bad input gives an NmcError with a message (docs/format.md §8.1), never another exception;
// the command line tool prints one line and exits with code 2.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, writeFileSync, mkdtempSync } from 'node:fs';
import { spawnSync } from 'node:child_process';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { decode, info, NmcError } from '../src/index.js';
import { crc32 } from '../src/crc32.js';

const DIR = new URL('../../tests/golden/', import.meta.url);
const CLI = fileURLToPath(new URL('../bin/nmc-decode.mjs', import.meta.url));
const load = (name) => new Uint8Array(readFileSync(new URL(name, DIR)));

async function outcome(data, opts) {
  try {
    await decode(data, opts);
    return 'decoded';
  } catch (e) {
    if (e instanceof NmcError) {
      assert.equal(e.name, e.constructor.name);
      assert.ok(e.message.length > 10);
      return e.name;
    }
    throw e;
  }
}

test('preamble and container errors have their classes', async () => {
  const good = load('wavelet_loop_1_2.nmc');
  assert.equal(await outcome(new Uint8Array(0)), 'TruncatedFileError');
  assert.equal(await outcome(Uint8Array.from([0x4e, 0x4d])), 'TruncatedFileError');
  assert.equal(await outcome(new TextEncoder().encode('PLY file')), 'NotAnNMCFileError');
  assert.equal(await outcome(good.subarray(0, 17)), 'TruncatedFileError');
  const v2 = good.slice(); v2[4] = 2;
  assert.equal(await outcome(v2), 'UnsupportedVersionError');
  const flip = good.slice(); flip[30] ^= 1;
  assert.equal(await outcome(flip), 'ChecksumError');
  const sec = good.slice(); sec[good.length - 5] ^= 4;
  assert.equal(await outcome(sec), 'ChecksumError');
  const tail = new Uint8Array(good.length + 1); tail.set(good);
  assert.equal(await outcome(tail), 'CorruptFileError');
  for (const n of [20, 100, 500, good.length - 1]) {
    assert.equal(await outcome(good.subarray(0, n)), 'TruncatedFileError');
  }
  // flags with a valid header CRC
  const fl = good.slice(); fl[6] = 1;
  new DataView(fl.buffer).setUint32(14, crc32(fl, crc32(fl, 0, 0, 14), 18, 18 + new DataView(fl.buffer).getUint32(8, true)), true);
  assert.equal(await outcome(fl), 'CorruptFileError');
  assert.throws(() => info(good.subarray(0, 10)), { name: 'TruncatedFileError' });
});

test('random corruptions of every golden file raise only NmcError', async () => {
  let seed = 99;
  const rnd = (n) => Math.floor(((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648) * n);
  const names = ['wavelet_loop_1_2.nmc', 'wavelet_midpoint_1_2.nmc', 'wavelet_raw_1_2.nmc', 'draco_1_2.nmc', 'neural_huffman_1_2.nmc', 'wavelet_raw_1_0.nmc'];
  const seen = {};
  for (let i = 0; i < 300; i++) {
    const base = load(names[i % names.length]);
    let d = base.slice();
    const kind = rnd(3);
    if (kind === 0) for (let k = 0; k <= rnd(4); k++) d[rnd(d.length)] ^= 1 << rnd(8);
    else if (kind === 1) d = d.subarray(0, rnd(d.length));
    else d = Uint8Array.from({ length: rnd(300) }, () => rnd(256));
    const o = await outcome(d, { partial: rnd(2) === 1 });
    seen[o] = (seen[o] ?? 0) + 1;
  }
  assert.ok(seen.ChecksumError > 0 && seen.TruncatedFileError > 0, JSON.stringify(seen));
});

test('the command line tool writes a PLY and fails with one line and code 2', () => {
  const dir = mkdtempSync(join(tmpdir(), 'nmc-cli-'));
  const ok = spawnSync(process.execPath, [CLI, fileURLToPath(new URL('wavelet_loop_1_2.nmc', DIR)), join(dir, 'a.ply'), '--level', '1'], { encoding: 'utf8' });
  assert.equal(ok.status, 0, ok.stderr);
  const ply = readFileSync(join(dir, 'a.ply'));
  const head = ply.subarray(0, ply.indexOf('end_header\n') + 11).toString();
  assert.match(head, /format binary_little_endian 1\.0/);
  assert.match(head, /property double x/);
  const nv = Number(head.match(/element vertex (\d+)/)[1]);
  const nf = Number(head.match(/element face (\d+)/)[1]);
  assert.equal(ply.length, head.length + 24 * nv + 13 * nf);
  const f32 = spawnSync(process.execPath, [CLI, fileURLToPath(new URL('wavelet_loop_1_2.nmc', DIR)), join(dir, 'b.ply'), '--float32'], { encoding: 'utf8' });
  assert.equal(f32.status, 0);
  assert.match(readFileSync(join(dir, 'b.ply')).subarray(0, 300).toString(), /property float x/);
  const bad = join(dir, 'bad.nmc');
  writeFileSync(bad, load('wavelet_loop_1_2.nmc').subarray(0, 700));
  for (const args of [[bad, join(dir, 'c.ply')], [join(dir, 'missing.nmc'), join(dir, 'c.ply')], [bad, join(dir, 'c.ply'), '--partial'], [bad], [bad, 'x', '--level', 'x']]) {
    const r = spawnSync(process.execPath, [CLI, ...args], { encoding: 'utf8' });
    assert.equal(r.status, 2, r.stderr);
    assert.equal(r.stderr.trim().split('\n').length, 1, r.stderr);
    assert.doesNotMatch(r.stderr, /\n\s+at /);
  }
});
