// Unit tests of the primitives against values fixed by docs/format.md and brute-force references.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { crc32 } from '../src/crc32.js';
import { Reader } from '../src/bytes.js';
import { frequencyRule, RansDecoder, cumulative, decodeSymbols } from '../src/entropy.js';
import { magnitudeModel, powInt } from '../src/wavelet.js';
import { edges, edgesOfSplit, subdivide } from '../src/subdivide.js';
import { CorruptFileError, NmcError } from '../src/errors.js';

test('CRC-32 of "123456789" is 0xCBF43926 (§1), also continued and unaligned', () => {
  const b = new TextEncoder().encode('123456789');
  assert.equal(crc32(b), 0xcbf43926);
  assert.equal(crc32(b, crc32(b, 0, 0, 3), 3), 0xcbf43926);
  const big = new Uint8Array(1003).map((_, i) => (i * 31 + 7) & 255);
  // bitwise reference
  let c = 0xffffffff;
  for (const x of big.subarray(1)) {
    c ^= x;
    for (let k = 0; k < 8; k++) c = c & 1 ? (c >>> 1) ^ 0xedb88320 : c >>> 1;
  }
  assert.equal(crc32(big, 0, 1), (c ^ 0xffffffff) >>> 0);
});

test('varint: LEB128 values, 10-byte limit, u64 limit, field limits, zigzag', () => {
  const r = (bytes) => new Reader(Uint8Array.from(bytes));
  assert.equal(r([0x00]).varint(), 0);
  assert.equal(r([0xac, 0x02]).varint(), 300);
  assert.equal(r([0xff, 0xff, 0xff, 0xff, 0x0f]).varint(), 2 ** 32 - 1);
  assert.equal(r([0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x01]).varint(), 2 ** 63);
  // 2^64 - 1 is the largest value; 2^64 exceeds it; 11 bytes are too many
  assert.equal(r([0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01]).varint(), 2 ** 64);
  assert.throws(() => r([0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x02]).varint(), CorruptFileError);
  assert.throws(() => r([0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x00]).varint(), CorruptFileError);
  assert.throws(() => r([0x81, 0x02]).varint(256), CorruptFileError);
  assert.equal(r([0x80, 0x02]).varint(256), 256);
  assert.throws(() => r([0x80]).varint(), NmcError); // ends inside
  assert.deepEqual([0, 1, 2, 3, 4].map((z) => r([z]).svarint()), [0, -1, 1, -2, 2]);
  assert.equal(r([0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x01]).svarint(), -(2 ** 63));
  assert.throws(() => r([0x05]).svarint(2), CorruptFileError);
});

// exact §4.4 with BigInt, sorting with the comparator written in the spec
function frequencyRuleRef(counts, total) {
  const k = counts.length;
  let c = counts.map(BigInt);
  let s = c.reduce((a, b) => a + b, 0n);
  if (s === 0n) { c = c.map(() => 1n); s = BigInt(k); }
  const sp = BigInt(total - k);
  const f = c.map((x) => 1n + (x * sp) / s);
  const r = c.map((x) => (x * sp) % s);
  const d = Number(BigInt(total) - f.reduce((a, b) => a + b, 0n));
  const idx = [...Array(k).keys()].sort((i, j) => (r[j] > r[i] ? 1 : r[j] < r[i] ? -1 : i - j));
  for (const i of idx.slice(0, d)) f[i] += 1n;
  return f.map(Number);
}

test('frequency rule: the §4.4 example and random tables against an exact reference', () => {
  assert.deepEqual(Array.from(frequencyRule([3, 1, 0], 8)), [5, 2, 1]);
  let seed = 12345;
  const rnd = () => ((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648);
  for (let t = 0; t < 300; t++) {
    const k = 1 + Math.floor(rnd() * 40);
    const total = 2 ** (6 + Math.floor(rnd() * 13));
    if (total < k) continue;
    const big = rnd() < 0.3;
    const counts = Array.from({ length: k }, () => (rnd() < 0.2 ? 0 : Math.floor(rnd() * (big ? 2 ** 24 : 50))));
    const f = Array.from(frequencyRule(counts, total));
    assert.deepEqual(f, frequencyRuleRef(counts, total));
    assert.equal(f.reduce((a, b) => a + b, 0), total);
  }
});

// the informative encoder of §4.5, written here from the text
function ransEncode(chunks) {
  let x = 2 ** 23;
  const out = [];
  for (const { syms, freq, prec } of [...chunks].reverse()) {
    const cum = cumulative(freq);
    for (const s of [...syms].reverse()) {
      const f = freq[s];
      while (x >= 2 ** (31 - prec) * f) { out.push(x % 256); x = Math.floor(x / 256); }
      x = Math.floor(x / f) * 2 ** prec + (x % f) + cum[s];
    }
  }
  out.push(Math.floor(x / 2 ** 24) % 256, Math.floor(x / 2 ** 16) % 256, Math.floor(x / 256) % 256, x % 256);
  return Uint8Array.from(out.reverse());
}

test('rANS: the fixed bytes example of §4.5 (5b 55 55 05)', () => {
  const data = Uint8Array.from([0x5b, 0x55, 0x55, 0x05]);
  assert.deepEqual(Array.from(ransEncode([{ syms: [1, 0], freq: [1, 3], prec: 2 }, { syms: [1], freq: [1, 1], prec: 1 }])), Array.from(data));
  const dec = new RansDecoder(data);
  const a = new Int32Array(2);
  const b = new Int32Array(1);
  dec.decode(2, new Float64Array([1, 3]), new Float64Array([0, 1, 4]), 2, a);
  dec.decode(1, new Float64Array([1, 1]), new Float64Array([0, 1, 2]), 1, b);
  dec.finish();
  assert.deepEqual([...a, ...b], [1, 0, 1]);
});

test('rANS: random streams round-trip; truncated or extended streams fail', () => {
  let seed = 7;
  const rnd = () => ((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648);
  for (let t = 0; t < 40; t++) {
    const chunks = [];
    for (let c = 0; c < 3; c++) {
      const prec = 1 + Math.floor(rnd() * 18);
      const k = Math.min(2 ** prec, 1 + Math.floor(rnd() * 30));
      const freq = frequencyRule(Array.from({ length: k }, () => Math.floor(rnd() * 100)), 2 ** prec);
      const syms = Array.from({ length: Math.floor(rnd() * 300) }, () => Math.floor(rnd() * k));
      chunks.push({ syms, freq, prec });
    }
    const data = ransEncode(chunks);
    const dec = new RansDecoder(data);
    for (const { syms, freq, prec } of chunks) {
      const out = new Int32Array(syms.length);
      dec.decode(syms.length, freq, cumulative(freq), prec, out);
      assert.deepEqual(Array.from(out), syms);
    }
    dec.finish();
    const longer = new Uint8Array(data.length + 1);
    longer.set(data);
    assert.throws(() => {
      const d2 = new RansDecoder(longer);
      for (const { syms, freq, prec } of chunks) d2.decode(syms.length, freq, cumulative(freq), prec, new Int32Array(syms.length));
      d2.finish();
    }, CorruptFileError);
  }
});

test('magnitude model of §3.5 sums to 65536 with every frequency >= 1', () => {
  for (const [p0, ratio, m] of [[30000, 20000, 1], [1, 65534, 200], [65535, 0, 7], [40000, 65535, 65535]]) {
    const f = magnitudeModel(p0, ratio, m);
    assert.equal(f.length, m + 1);
    assert.equal(f.reduce((a, b) => a + b, 0), 65536);
    assert.ok(f.every((x) => x >= 1));
    assert.equal(f[0], 1 + Math.floor(p0 * (65536 - m - 1) / 65536));
  }
});

test('entropy streams: Huffman and RANGE32 streams made by hand decode', () => {
  // Huffman, dense alphabet lo = -1, span 3, lengths (1, 2, 2) -> codes -1:0, 0:10, 1:11
  // symbols -1, 1, 0, -1 -> bits 0 11 10 0 -> 0111 0000 = 0x70
  const h = Uint8Array.from([1, 4, 0, 1, 3, 0x21, 0x02, 0x70]);
  assert.deepEqual(Array.from(decodeSymbols(h)), [-1, 1, 0, -1]);
  assert.throws(() => decodeSymbols(Uint8Array.from([1, 4, 0, 1, 3, 0x21, 0x02, 0x70, 0x00])), CorruptFileError);
  // RANGE32, list alphabet {5, 9}, counts (3, 1) with Exp-Golomb k=0: 3 -> 00100, 1 -> 010
  // -> 0010 0010 = 0x22; model P = 16: frequencies rule (3, 1) -> (49151, 16385)? computed:
  const freq = frequencyRule([3, 1], 65536);
  const data = ransEncode([{ syms: [0, 1, 0, 0], freq, prec: 16 }]);
  const head = [3, 4, 1, 2, 10, 3, 0, 1, 0x22];
  const s = decodeSymbols(Uint8Array.from([...head, ...data]));
  assert.deepEqual(Array.from(s), [5, 9, 5, 5]);
  assert.throws(() => decodeSymbols(Uint8Array.from([...head, ...data.subarray(0, data.length - 1)])), CorruptFileError);
});

test('powInt is the correctly rounded power (exact rational reference)', () => {
  for (const x of [1.7, 2.0, 0.3, 1.0000001, 3.14159, 1e-3, 7.5]) {
    for (let k = 0; k <= 8; k++) {
      const got = powInt(x, k);
      // reference: |got - x^k| <= half an ulp, checked with BigInt rationals
      const dv = new DataView(new ArrayBuffer(8));
      const toFrac = (v) => { // v = m * 2^e
        dv.setFloat64(0, v);
        const hi = dv.getUint32(0), lo = dv.getUint32(4);
        const be = (hi >>> 20) & 0x7ff;
        const m = (BigInt(hi & 0xfffff) << 32n) | BigInt(lo) | (be ? 1n << 52n : 0n);
        return [m, (be || 1) - 1075];
      };
      const [mx, ex] = toFrac(x);
      const [mg, eg] = toFrac(got);
      const num = mx ** BigInt(k); const en = ex * k; // exact = num * 2^en
      const e0 = Math.min(en, eg - 1);
      const exact = num << BigInt(en - e0);
      const g = mg << BigInt(eg - e0);
      const halfUlp = 1n << BigInt(eg - 1 - e0);
      const diff = exact > g ? exact - g : g - exact;
      assert.ok(diff <= halfUlp, `${x}^${k}`);
    }
  }
});

test('edges: sorted unique keys and the edge opposite each corner (brute force)', () => {
  let seed = 3;
  const rnd = () => ((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648);
  for (let t = 0; t < 20; t++) {
    const n = 3 + Math.floor(rnd() * 40);
    const nf = 1 + Math.floor(rnd() * 60);
    const f = Uint32Array.from({ length: 3 * nf }, () => Math.floor(rnd() * n));
    // one vertex with a large bucket
    for (let i = 0; i < 3 * nf; i += 3) if (rnd() < 0.5) f[i] = 0;
    const { ne, ea, eb, faceEdge } = edges(f, n);
    const keys = new Set();
    const key = (a, b) => Math.min(a, b) * 1000 + Math.max(a, b);
    for (let i = 0; i < 3 * nf; i += 3) {
      keys.add(key(f[i + 1], f[i + 2])); keys.add(key(f[i + 2], f[i])); keys.add(key(f[i], f[i + 1]));
    }
    const sorted = [...keys].sort((a, b) => a - b);
    assert.equal(ne, sorted.length);
    assert.deepEqual(Array.from(ea, (a, e) => a * 1000 + eb[e]), sorted);
    for (let i = 0; i < 3 * nf; i += 3) {
      assert.equal(sorted[faceEdge[i]], key(f[i + 1], f[i + 2]));
      assert.equal(sorted[faceEdge[i + 1]], key(f[i + 2], f[i]));
      assert.equal(sorted[faceEdge[i + 2]], key(f[i], f[i + 1]));
    }
  }
});

test('subdivision of one triangle: counts, numbering, midpoint and Loop positions', () => {
  const p = Float64Array.from([0, 0, 0, 1, 0, 0, 0, 1, 0]);
  const f = Uint32Array.from([0, 1, 2]);
  const m = subdivide(p, f, 2, false);
  assert.deepEqual(m.levelSizes, [3, 6, 15]);
  assert.equal(m.faces.length, 3 * 16);
  // edges (0,1), (0,2), (1,2) -> vertices 3, 4, 5
  assert.deepEqual(Array.from(m.positions.subarray(9, 18)), [0.5, 0, 0, 0, 0.5, 0, 0.5, 0.5, 0]);
  assert.deepEqual(Array.from(m.levelFaces[1].subarray(0, 12)), [0, 3, 4, 3, 1, 5, 4, 5, 2, 3, 5, 4]);
  assert.deepEqual(Array.from(m.parents.subarray(0, 6)), [0, 1, 0, 2, 1, 2]);
  // Loop on a boundary-only triangle: corners fixed, edge vertices at midpoints
  const l = subdivide(p, f, 1, true);
  assert.deepEqual(Array.from(l.positions), Array.from(subdivide(p, f, 1, false).positions));
});

test('Loop subdivision of a closed tetrahedron follows the weights of §5', () => {
  const p = Float64Array.from([1, 1, 1, 1, -1, -1, -1, 1, -1, -1, -1, 1]);
  const f = Uint32Array.from([0, 1, 2, 0, 3, 1, 0, 2, 3, 1, 3, 2]);
  const l = subdivide(p, f, 1, true);
  // old vertex 0: valence 3, beta 3/16: (1 - 9/16) v0 + 3/16 (v1 + v2 + v3) in ascending order
  const b = 3 / 16, w = 1 - 3 * b;
  for (let j = 0; j < 3; j++) {
    assert.equal(l.positions[j], ((w * p[j] + b * p[3 + j]) + b * p[6 + j]) + b * p[9 + j]);
  }
  // edge (0, 1) -> vertex 4; opposite corners 2 (face 0) and 3 (face 1)
  for (let j = 0; j < 3; j++) {
    const want = ((0.375 * p[j] + 0.375 * p[3 + j]) + 0.125 * p[6 + j]) + 0.125 * p[9 + j];
    assert.equal(l.positions[12 + j], want);
  }
});

test('edgesOfSplit equals edges() of the split faces, also with repeated corners and faces', () => {
  let seed = 5;
  const rnd = (k) => Math.floor(((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648) * k);
  const split = (f, n, fe) => { // §5 step 3
    const out = new Uint32Array(4 * f.length);
    for (let i = 0, o = 0; i < f.length; i += 3, o += 12) {
      const a = f[i], b = f[i + 1], c = f[i + 2];
      const mbc = n + fe[i], mca = n + fe[i + 1], mab = n + fe[i + 2];
      out.set([a, mab, mca, mab, b, mbc, mca, mbc, c, mab, mbc, mca], o);
    }
    return out;
  };
  for (let t = 0; t < 150; t++) {
    const n = 3 + rnd(30), nf = 1 + rnd(40);
    let f = Uint32Array.from({ length: 3 * nf }, () => rnd(n));
    if (t % 3 === 0) for (let i = 0; i < f.length; i += 3) if (rnd(3) === 0) f[i + 1] = f[i];
    if (t % 5 === 0) f = Uint32Array.from([...f, ...f.subarray(0, 6)]);
    let nv = n;
    let ed = edges(f, nv);
    for (let l = 0; l < 3; l++) {
      const g = split(f, nv, ed.faceEdge);
      const ref = edges(g, nv + ed.ne);
      const got = edgesOfSplit(f, nv, ed);
      assert.equal(got.ne, ref.ne);
      assert.deepEqual(Array.from(got.ea), Array.from(ref.ea));
      assert.deepEqual(Array.from(got.eb), Array.from(ref.eb));
      assert.deepEqual(Array.from(got.faceEdge), Array.from(ref.faceEdge));
      nv += ed.ne;
      f = g;
      ed = ref;
    }
  }
});
