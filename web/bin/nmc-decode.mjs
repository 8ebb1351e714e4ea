#!/usr/bin/env node
// Decode an .nmc file to a binary little-endian PLY:
//   node web/bin/nmc-decode.mjs IN.nmc OUT.ply [--level L] [--partial] [--fill] [--max-faces N] [--float32]
// Vertices are written as `double x, y, z` (exact) or with --float32 as `float`; faces as
// `uchar` count + `uint` indices. Bad input: one line on stderr, exit code 2.

import { readFileSync, writeFileSync } from 'node:fs';
import { decode, NmcError } from '../src/index.js';

const USAGE = 'usage: nmc-decode IN.nmc OUT.ply [--level L] [--partial] [--fill] [--max-faces N] [--float32]';

function fail(msg, code = 2) {
  process.stderr.write(`nmc-decode: ${msg}\n`);
  process.exit(code);
}

function parseArgs(argv) {
  const opts = { files: [], float32: false, partial: false, fill: false };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    const intArg = (name) => {
      const v = argv[++i];
      if (v === undefined || !/^\d+$/.test(v)) fail(`${name} needs a non-negative integer; ${USAGE}`);
      return Number(v);
    };
    if (a === '--level') opts.level = intArg('--level');
    else if (a === '--max-faces') opts.maxFaces = intArg('--max-faces');
    else if (a === '--partial') opts.partial = true;
    else if (a === '--fill') opts.fill = true;
    else if (a === '--float32') opts.float32 = true;
    else if (a === '-h' || a === '--help') { process.stdout.write(USAGE + '\n'); process.exit(0); }
    else if (a.startsWith('--')) fail(`unknown option ${a}; ${USAGE}`);
    else opts.files.push(a);
  }
  if (opts.files.length !== 2) fail(USAGE);
  return opts;
}

/** Binary little-endian PLY of positions (3V) and faces (3F). */
export function plyBytes(positions, faces, float32 = false) {
  const nv = positions.length / 3, nf = faces.length / 3;
  const t = float32 ? 'float' : 'double';
  const head = new TextEncoder().encode('ply\nformat binary_little_endian 1.0\ncomment nmc-decode\n' +
    `element vertex ${nv}\nproperty ${t} x\nproperty ${t} y\nproperty ${t} z\n` +
    `element face ${nf}\nproperty list uchar uint vertex_indices\nend_header\n`);
  const vs = float32 ? 12 : 24;
  const out = new Uint8Array(head.length + nv * vs + nf * 13);
  out.set(head);
  const dv = new DataView(out.buffer);
  let o = head.length;
  if (float32) for (let i = 0; i < positions.length; i++, o += 4) dv.setFloat32(o, positions[i], true);
  else for (let i = 0; i < positions.length; i++, o += 8) dv.setFloat64(o, positions[i], true);
  for (let i = 0; i < faces.length; i += 3, o += 13) {
    out[o] = 3;
    dv.setUint32(o + 1, faces[i], true);
    dv.setUint32(o + 5, faces[i + 1], true);
    dv.setUint32(o + 9, faces[i + 2], true);
  }
  return out;
}

async function main() {
  const opts = parseArgs(process.argv.slice(2));
  const [src, dst] = opts.files;
  let data;
  try {
    data = readFileSync(src);
  } catch (e) {
    fail(`cannot read ${src}: ${e.code === 'ENOENT' ? 'no such file' : e.message}`);
  }
  let r;
  try {
    r = await decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength), {
      level: opts.level, maxFaces: opts.maxFaces, partial: opts.partial, fill: opts.fill,
    });
  } catch (e) {
    if (e instanceof NmcError) fail(`${src}: ${e.name}: ${e.message}`);
    fail(`${src}: internal error while decoding (${e && e.name}: ${e && e.message})`, 1);
  }
  try {
    writeFileSync(dst, plyBytes(r.positions, r.faces, opts.float32));
  } catch (e) {
    fail(`cannot write ${dst}: ${e.message}`);
  }
  process.stdout.write(`${src}: ${r.codec} ${r.version.join('.')}, level ${r.level} of ${r.levels}` +
    `${r.complete ? '' : ` (partial, coded to level ${r.codedLevel})`}: ${r.vertexCount} vertices, ${r.faceCount} faces -> ${dst}\n`);
}

main().catch((e) => fail(`internal error (${e && e.message})`, 1));
