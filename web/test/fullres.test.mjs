// FULLRES pieces of docs/format.md §12 against implementations written here from the text: the
// traversal (§12.2) against a plain one on maps and lists, and the GEOMETRY decoder (§12.4)
// against an encoder of the residual classes and the rANS encoder of §4.5.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { traverse, unpackResiduals } from '../src/fullres.js';
import { CorruptFileError } from '../src/errors.js';

function rng(seed) {
  let s = seed >>> 0;
  return () => {
    s = (s * 1664525 + 1013904223) >>> 0;
    return s / 2 ** 32;
  };
}

/** A closed nu x nv grid (torus connectivity), with some faces changed as `edit` says. */
function torusFaces(nu, nv) {
  const f = [];
  for (let i = 0; i < nu; i++) {
    for (let j = 0; j < nv; j++) {
      const a = i * nv + j, b = ((i + 1) % nu) * nv + j;
      const c = ((i + 1) % nu) * nv + (j + 1) % nv, d = i * nv + (j + 1) % nv;
      f.push([a, b, c], [a, c, d]);
    }
  }
  return f;
}

/** §12.2 read literally: neighbour lists in a Map keyed by the vertex pair. */
function plainTraverse(F, V) {
  const nb = new Map();
  const key = (x, y) => (x < y ? `${x},${y}` : `${y},${x}`);
  F.forEach((face, f) => {
    for (let k = 0; k < 3; k++) {
      const kk = key(face[k], face[(k + 1) % 3]);
      if (!nb.has(kk)) nb.set(kk, []);
      nb.get(kk).push(f);
    }
  });
  const seen = new Array(F.length).fill(false), done = new Array(V).fill(false);
  const parent = new Array(F.length).fill(null);
  const steps = [];
  for (let seed = 0; seed < F.length; seed++) {
    if (seen[seed]) continue;
    seen[seed] = true;
    const queue = [seed];
    while (queue.length) {
      const f = queue.shift();
      for (let k = 0; k < 3; k++) {
        const v = F[f][k];
        if (done[v]) continue;
        const a = F[f][(k + 1) % 3], b = F[f][(k + 2) % 3], g = parent[f];
        let o = null;
        if (done[a] && done[b] && a !== b && g !== null && F[g].includes(a) && F[g].includes(b)) {
          o = F[g].find((x) => x !== a && x !== b) ?? null;
        }
        if (o !== null) steps.push([v, 1, a, b, o]);
        else steps.push([v, 0, done[a] ? a : done[b] ? b : (steps.length ? steps[steps.length - 1][0] : -1), -1, -1]);
        done[v] = true;
      }
      for (let k = 0; k < 3; k++) {
        for (const g2 of nb.get(key(F[f][k], F[f][(k + 1) % 3])).slice().sort((x, y) => x - y)) {
          if (g2 !== f && !seen[g2]) {
            seen[g2] = true;
            parent[g2] = f;
            queue.push(g2);
          }
        }
      }
    }
  }
  for (let v = 0; v < V; v++) if (!done[v]) steps.push([v, 0, steps.length ? steps[steps.length - 1][0] : -1, -1, -1]);
  return steps;
}

test('traversal equals §12.2 read literally, also with repeated corners, faces and fins', () => {
  const r = rng(3);
  for (const [nu, nv] of [[6, 4], [9, 5]]) {
    let F = torusFaces(nu, nv);
    const V0 = nu * nv;
    // shuffle, repeated corners, repeated and reversed faces, a fin of three faces, unused vertices
    for (let i = F.length - 1; i > 0; i--) {
      const j = Math.floor(r() * (i + 1));
      [F[i], F[j]] = [F[j], F[i]];
    }
    F = F.map((f, i) => (i % 7 === 3 ? [f[0], f[0], f[2]] : f));
    F.push(F[2], F[5].slice().reverse(), [1, 1, 1], [3, 4, V0], [4, 3, V0 + 1], [3, 4, V0 + 2]);
    const V = V0 + 5;
    const want = plainTraverse(F, V);
    const got = traverse(Uint32Array.from(F.flat()), V);
    assert.equal(got.order.length, V);
    want.forEach(([v, kind, a, b, o], i) => {
      assert.deepEqual([got.order[i], got.kind[i], got.ra[i], got.rb[i], got.ro[i]], [v, kind, a, b, o], `step ${i}`);
    });
    assert.equal(got.nGate, want.filter((s) => s[1] === 1).length);
    assert.ok(got.nGate > V / 2 && got.nGate < V - 3);
  }
});

// --- an encoder of §12.4 written from the text --------------------------------------------------

function classOf(m) {
  if (m < 16) return { cls: m, nb: 0 };
  const e = Math.floor(Math.log2(m)) + 1;
  const u = Math.floor(m / 2 ** (e - 2)) & 1;
  return { cls: 16 + 2 * (e - 5) + u, nb: e - 2 };
}

function varint(v, out) {
  for (;;) {
    const b = v % 128;
    v = Math.floor(v / 128);
    if (v) out.push(b | 128);
    else { out.push(b); return; }
  }
}

/** §4.5 encoder: symbols [s, f, C, P] in stream order -> bytes. */
function ransEncode(symbols) {
  const front = []; // bytes in reverse order
  let x = 2 ** 23;
  for (let i = symbols.length - 1; i >= 0; i--) {
    const [s, f, C, P] = symbols[i];
    const xMax = 2 ** (31 - P) * f[s];
    while (x >= xMax) {
      front.push(x % 256);
      x = Math.floor(x / 256);
    }
    x = Math.floor(x / f[s]) * 2 ** P + (x % f[s]) + C[s];
  }
  for (let k = 3; k >= 0; k--) front.push(Math.floor(x / 2 ** (8 * k)) % 256);
  return front.reverse();
}

function geometry(trav, q) {
  const nv = trav.order.length;
  const groups = [[], [], [], []];
  for (let i = 0; i < nv; i++) {
    if (trav.kind[i]) for (let c = 0; c < 3; c++) groups[c].push(q[3 * i + c]);
    else for (let c = 0; c < 3; c++) groups[3].push(q[3 * i + c]);
  }
  const out = [];
  varint(nv, out);
  const syms = [], extra = [], signs = [];
  const bit = [32768, 32768], bitC = [0, 32768];
  for (const g of groups) {
    if (!g.length) continue;
    const cl = g.map((v) => classOf(Math.abs(v)));
    const K = Math.max(...cl.map((c) => c.cls)) + 1;
    const counts = new Array(K).fill(0);
    cl.forEach((c) => counts[c.cls]++);
    const f = counts.map((c) => 1 + Math.floor((c * (32768 - K)) / g.length));
    f[K - 1] += 32768 - f.reduce((a, b) => a + b, 0);
    out.push(K);
    for (let j = 0; j + 1 < K; j++) varint(f[j], out);
    const C = [0];
    for (let j = 0; j < K; j++) C.push(C[j] + f[j]);
    cl.forEach((c) => syms.push([c.cls, f, C, 15]));
    g.forEach((v, i) => {
      const m = Math.abs(v);
      for (let b = cl[i].nb - 1; b >= 0; b--) extra.push([Math.floor(m / 2 ** b) & 1, bit, bitC, 16]);
      if (v !== 0) signs.push([v < 0 ? 1 : 0, bit, bitC, 16]);
    });
  }
  return Uint8Array.from([...out, ...ransEncode([...syms, ...extra, ...signs])]);
}

test('GEOMETRY of every magnitude class decodes to its residuals; cut or extended streams are corrupt', () => {
  const r = rng(5);
  const F = torusFaces(8, 6);
  const trav = traverse(Uint32Array.from(F.flat()), 48 + 3); // 3 unused vertices: free steps
  const mags = [];
  for (let m = 0; m < 40; m++) mags.push(m);
  for (let e = 5; e <= 30; e++) mags.push(2 ** e - 1, 2 ** (e - 1), 3 * 2 ** (e - 2));
  const q = new Int32Array(3 * trav.order.length);
  for (let i = 0; i < q.length; i++) {
    const m = r() < 0.3 ? 0 : mags[Math.floor(r() * mags.length)];
    q[i] = r() < 0.5 ? -m : m;
  }
  const payload = geometry(trav, q);
  assert.deepEqual(Array.from(unpackResiduals(trav, payload)), Array.from(q));
  assert.throws(() => unpackResiduals(trav, payload.subarray(0, payload.length - 1)), CorruptFileError);
  assert.throws(() => unpackResiduals(trav, Uint8Array.from([...payload, 0])), CorruptFileError);
  const wrongCount = payload.slice();
  wrongCount[0] ^= 1; // V is one varint byte here
  assert.throws(() => unpackResiduals(trav, wrongCount), /vertex|connectivity/);
  // all-zero residuals: one class (K = 1, no frequency) per group, no bits at all
  const zero = geometry(trav, new Int32Array(q.length));
  assert.deepEqual(Array.from(unpackResiduals(trav, zero)), new Array(q.length).fill(0));
});

test('decode(), info() and levelPrefixes() of the golden FULLRES file', async () => {
  const { readFileSync } = await import('node:fs');
  const { decode, info, levelPrefixes, ConfigError, TruncatedFileError } = await import('../src/index.js');
  const b = readFileSync(new URL('../../tests/golden/fullres_1_3.nmc', import.meta.url));
  const data = new Uint8Array(b.buffer, b.byteOffset, b.byteLength);
  const r = await decode(data);
  assert.deepEqual([r.codec, r.version, r.level, r.levels, r.codedLevel, r.complete, r.levelSizes],
    ['fullres', [1, 3], 0, 0, 0, true, [r.vertexCount]]);
  const inf = info(data);
  assert.deepEqual([inf.codec, inf.sections.map((s) => s.name).sort()], ['fullres', ['BASE_MESH', 'GEOMETRY']]);
  assert.equal(inf.header.extra['r.frame'] !== undefined, true);
  assert.deepEqual(levelPrefixes(data), [data.length]);
  await assert.rejects(decode(data, { level: 1 }), ConfigError);
  await assert.rejects(decode(data.subarray(0, data.length - 7), { partial: true }), TruncatedFileError);
  assert.equal((await decode(data, { maxFaces: r.faceCount })).faceCount, r.faceCount);
});
