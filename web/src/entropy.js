// Entropy streams (docs/format.md §4): alphabet (§4.1), canonical Huffman (§4.2), RANGE32 with
// Exp-Golomb count tables (§4.3), the frequency rule (§4.4) and the rANS decoder (§4.5).
// RANGE (constriction 0.5, formats 1.0/1.1) is refused with UnsupportedError.

import { Reader } from './bytes.js';
import { CorruptFileError, UnsupportedError } from './errors.js';

export const MAX_SYMBOLS = 1 << 24;
const MAX_ALPHABET = 1 << 17;
const MAX_HUFFMAN_LENGTH = 15;
const MAX_RANGE_COUNT = 1 << 24;
const SYMBOL_LIMIT = 2 ** 31 - 1;
export const RANS_L = 1 << 23;
const TWO31 = 2 ** 31;

/**
 * §4.4: frequencies f_i >= 1 summing to `total` from non-negative integer weights.
 * @param {ArrayLike<number>} counts  K weights
 * @returns {Float64Array} K frequencies (integers)
 */
export function frequencyRule(counts, total) {
  const k = counts.length;
  let s = 0;
  for (let i = 0; i < k; i++) s += counts[i];
  let c = counts;
  if (s === 0) {
    c = new Float64Array(k).fill(1);
    s = k;
  }
  const spare = total - k;
  const f = new Float64Array(k);
  const rem = new Float64Array(k);
  let used = 0;
  for (let i = 0; i < k; i++) {
    const prod = c[i] * spare; // < 2^53
    const q = Math.floor(prod / s);
    // exact floor division: the double quotient may be off by one near integers
    let fl = q;
    let r = prod - fl * s;
    if (r < 0) { fl -= 1; r += s; } else if (r >= s) { fl += 1; r -= s; }
    f[i] = 1 + fl;
    rem[i] = r;
    used += f[i];
  }
  const d = total - used;
  if (d > 0) {
    const order = new Int32Array(k);
    for (let i = 0; i < k; i++) order[i] = i;
    if (s * k < 2 ** 53) {
      // packed keys: remainder descending, index ascending
      const key = new Float64Array(k);
      for (let i = 0; i < k; i++) key[i] = (s - 1 - rem[i]) * k + i;
      key.sort();
      for (let j = 0; j < d; j++) f[key[j] % k] += 1;
    } else {
      order.sort((a, b) => (rem[b] - rem[a]) || (a - b));
      for (let j = 0; j < d; j++) f[order[j]] += 1;
    }
  }
  return f;
}

/** Cumulative frequencies C_0 = 0 ... C_K (Float64Array of K + 1). */
export function cumulative(freq) {
  const c = new Float64Array(freq.length + 1);
  for (let i = 0; i < freq.length; i++) c[i + 1] = c[i] + freq[i];
  return c;
}

/** §4.5 rANS decoder over `data[start, end)`. */
export class RansDecoder {
  constructor(data, what = 'range-coded data', start = 0, end = data.length) {
    this.what = what;
    this.d = data;
    this.end = end;
    if (end - start < 4) throw new CorruptFileError(`${what}: shorter than the coder's 4-byte state`);
    const x = (data[start] | (data[start + 1] << 8) | (data[start + 2] << 16)) + data[start + 3] * 16777216;
    if (!(x >= RANS_L && x < TWO31)) throw new CorruptFileError(`${what}: initial coder state out of range`);
    this.x = x;
    this.pos = start + 4;
  }

  /**
   * Decode `n` symbols under (freq, cum, P) into `out` (from `at`); `lut` optional slot->symbol
   * table (Uint16Array/Int32Array of 2^P entries).
   */
  decode(n, freq, cum, prec, out, at = 0, lut = null) {
    // integer tables: every value of §4.5 is below 2^31
    if (!(freq instanceof Int32Array)) freq = Int32Array.from(freq);
    if (!(cum instanceof Int32Array)) cum = Int32Array.from(cum);
    const d = this.d;
    const end = this.end;
    const mask = (1 << prec) - 1;
    const k = freq.length;
    let x = this.x;
    let pos = this.pos;
    for (let i = 0; i < n; i++) {
      const slot = x & mask;
      let s;
      if (lut !== null) s = lut[slot];
      else {
        let lo = 0;
        let hi = k;
        while (hi - lo > 1) {
          const mid = (lo + hi) >>> 1;
          if (cum[mid] <= slot) lo = mid; else hi = mid;
        }
        s = lo;
      }
      out[at + i] = s;
      x = (freq[s] * (x >>> prec) + slot - cum[s]) | 0;
      while (x < RANS_L) {
        if (pos >= end) throw new CorruptFileError(`${this.what}: the data ends before its last symbol`);
        x = (x << 8) | d[pos++];
      }
    }
    this.x = x;
    this.pos = pos;
  }

  finish() {
    if (this.x !== RANS_L || this.pos !== this.end) {
      throw new CorruptFileError(`${this.what}: the coded data is truncated, altered or has trailing bytes ` +
        `(final state ${this.x}, ${this.end - this.pos} bytes unread)`);
    }
  }
}

/** slot -> symbol table of a model of precision P. */
export function slotTable(freq, prec) {
  const t = freq.length <= 65536 ? new Uint16Array(1 << prec) : new Int32Array(1 << prec);
  let p = 0;
  for (let s = 0; s < freq.length; s++) {
    t.fill(s, p, p + freq[s]);
    p += freq[s];
  }
  return t;
}

// --- alphabet and tables ----------------------------------------------------------------------

function readNibbles(r, n) {
  const nb = (n + 1) >> 1;
  if (nb > r.remaining) throw new CorruptFileError(`entropy stream: code-length table needs ${nb} bytes`);
  const b = r.bytes(nb);
  const e = new Float64Array(n);
  for (let i = 0; i < n; i++) e[i] = (b[i >> 1] >> (4 * (i & 1))) & 15;
  if (n % 2 && b[nb - 1] >> 4) throw new CorruptFileError('entropy stream: padding nibble of the code-length table set');
  return e;
}

function readExpGolomb(r, n, maxValue) {
  const k = r.u8();
  if (k > 24) throw new CorruptFileError(`entropy stream: Exp-Golomb order ${k} is impossible`);
  const nbytes = r.varint(r.remaining, 'count table length');
  if (n > 8 * nbytes) throw new CorruptFileError(`entropy stream: ${n} counts cannot fit in ${nbytes} bytes`);
  const data = r.bytes(nbytes);
  const total = 8 * nbytes;
  const out = new Float64Array(n);
  let bit = 0;
  const bad = () => new CorruptFileError('entropy stream: malformed count table');
  for (let i = 0; i < n; i++) {
    let zeros = 0;
    for (;;) {
      if (bit >= total) throw bad();
      const b = (data[bit >> 3] >> (7 - (bit & 7))) & 1;
      bit++;
      if (b) break;
      zeros++;
      if (zeros + k > 40) throw bad();
    }
    const nrest = zeros + k;
    if (bit + nrest > total) throw bad();
    let u = 1;
    for (let j = 0; j < nrest; j++) {
      u = u * 2 + ((data[bit >> 3] >> (7 - (bit & 7))) & 1);
      bit++;
    }
    const v = u - 2 ** k;
    if (v > maxValue) throw bad();
    out[i] = v;
  }
  if (((bit + 7) >> 3) !== nbytes) throw new CorruptFileError('entropy stream: count table has trailing bytes');
  return out;
}

/** §4.1: {values: Float64Array (sorted), entries: Float64Array (all > 0)}. */
function readAlphabet(r, huffman) {
  const table = (n) => (huffman ? readNibbles(r, n) : readExpGolomb(r, n, MAX_RANGE_COUNT));
  const mode = r.u8();
  if (mode === 0) {
    const lo = r.svarint(SYMBOL_LIMIT, 'alphabet start');
    const span = r.varint(MAX_ALPHABET, 'alphabet span');
    if (span < 1 || lo + span - 1 > SYMBOL_LIMIT) throw new CorruptFileError(`entropy stream: alphabet span ${span} from ${lo} is impossible`);
    const ent = table(span);
    let k = 0;
    for (let i = 0; i < span; i++) if (ent[i]) k++;
    if (k === 0) throw new CorruptFileError('entropy stream: the alphabet is empty');
    const values = new Float64Array(k);
    const entries = new Float64Array(k);
    k = 0;
    for (let i = 0; i < span; i++) if (ent[i]) { values[k] = lo + i; entries[k++] = ent[i]; }
    return { values, entries };
  }
  if (mode === 1) {
    const k = r.varint(Math.min(MAX_ALPHABET, r.remaining), 'alphabet size');
    if (k < 1) throw new CorruptFileError('entropy stream: the alphabet is empty');
    const lo = r.svarint(SYMBOL_LIMIT, 'alphabet start');
    if (k - 1 > r.remaining) throw new CorruptFileError(`entropy stream: ${k - 1} alphabet gaps cannot fit in ${r.remaining} bytes`);
    const values = new Float64Array(k);
    values[0] = lo;
    for (let i = 1; i < k; i++) {
      values[i] = values[i - 1] + r.varint(2 * SYMBOL_LIMIT, 'alphabet gaps', 9) + 1;
    }
    if (values[k - 1] > SYMBOL_LIMIT) throw new CorruptFileError('entropy stream: alphabet value out of range');
    const entries = table(k);
    for (let i = 0; i < k; i++) if (entries[i] === 0) throw new CorruptFileError('entropy stream: a listed alphabet value has no code');
    return { values, entries };
  }
  throw new CorruptFileError(`entropy stream: unknown alphabet mode ${mode}`);
}

// --- coders -----------------------------------------------------------------------------------

function decodeHuffman(r, n) {
  const { values, entries: lengths } = readAlphabet(r, true);
  const k = values.length;
  if (k > 1 << MAX_HUFFMAN_LENGTH) throw new CorruptFileError(`entropy stream: Huffman alphabet of ${k} values`);
  if (k === 1) {
    if (lengths[0] !== 1 || r.remaining) throw new CorruptFileError('entropy stream: single-symbol Huffman stream has a payload');
    return new Float64Array(n).fill(values[0]);
  }
  let kraft = 0;
  for (let i = 0; i < k; i++) kraft += 2 ** -lengths[i];
  if (kraft > 1) throw new CorruptFileError('entropy stream: Huffman code lengths are over-subscribed');
  const data = r.bytes(r.remaining);
  if (n > 8 * data.length) throw new CorruptFileError(`entropy stream: ${n} symbols cannot fit in ${data.length} payload bytes`);
  // canonical codes: order by (length, value); 15-bit lookup table
  const order = new Int32Array(k);
  for (let i = 0; i < k; i++) order[i] = i;
  order.sort((a, b) => lengths[a] - lengths[b] || a - b);
  const W = MAX_HUFFMAN_LENGTH;
  const tSym = new Int32Array(1 << W);
  const tLen = new Uint8Array(1 << W);
  let code = 0;
  let prev = lengths[order[0]];
  for (let j = 0; j < k; j++) {
    const i = order[j];
    const ln = lengths[i];
    if (j) code = (code + 1) * 2 ** (ln - prev);
    prev = ln;
    const start = code * 2 ** (W - ln);
    const span = 2 ** (W - ln);
    tSym.fill(i, start, start + span);
    tLen.fill(ln, start, start + span);
  }
  const out = new Float64Array(n);
  const limit = 8 * data.length;
  let acc = 0;
  let nacc = 0;
  let pos = 0;
  let used = 0;
  const mask = (1 << W) - 1;
  for (let i = 0; i < n; i++) {
    while (nacc < W) {
      acc = ((acc << 8) | (pos < data.length ? data[pos] : 0)) & 0x7fffff;
      pos++;
      nacc += 8;
    }
    const peek = (acc >>> (nacc - W)) & mask;
    const ln = tLen[peek];
    if (ln === 0) throw new CorruptFileError('entropy stream: invalid Huffman code or data ends early');
    out[i] = values[tSym[peek]];
    nacc -= ln;
    used += ln;
    if (used > limit) throw new CorruptFileError('entropy stream: invalid Huffman code or data ends early');
  }
  if (((used + 7) >> 3) !== data.length) {
    throw new CorruptFileError(`entropy stream: Huffman data has ${data.length - ((used + 7) >> 3)} trailing bytes`);
  }
  return out;
}

function decodeRange32(r, n) {
  const { values, entries: counts } = readAlphabet(r, false);
  const k = values.length;
  if (k === 1) {
    if (counts[0] !== 1 || r.remaining) throw new CorruptFileError('entropy stream: single-symbol range stream has a payload');
    return new Float64Array(n).fill(values[0]);
  }
  const prec = k <= 1 << 15 ? 16 : 18;
  const freq = frequencyRule(counts, 2 ** prec);
  let fmax = 0;
  for (let i = 0; i < k; i++) if (freq[i] > fmax) fmax = freq[i];
  const len = r.remaining;
  if (n * (prec - Math.log2(fmax)) * 0.99 > 8 * len + 64) {
    throw new CorruptFileError(`entropy stream: ${n} symbols cannot be coded in ${len} bytes under its model`);
  }
  const dec = new RansDecoder(r.b, 'entropy stream', r.pos, r.end);
  const idx = new Int32Array(n);
  dec.decode(n, freq, cumulative(freq), prec, idx, 0, n > 4096 ? slotTable(freq, prec) : null);
  dec.finish();
  const out = new Float64Array(n);
  for (let i = 0; i < n; i++) out[i] = values[idx[i]];
  return out;
}

/**
 * Decode one entropy stream (§4).
 * @param {Uint8Array} data
 * @returns {Float64Array} the n symbol values
 */
export function decodeSymbols(data) {
  const r = new Reader(data, 'entropy stream', CorruptFileError);
  const coder = r.u8();
  if (coder < 1 || coder > 3) throw new CorruptFileError(`entropy stream: unknown coder id ${coder}`);
  const n = r.varint(MAX_SYMBOLS, 'symbol count');
  if (n === 0) {
    if (r.remaining) throw new CorruptFileError('entropy stream: empty stream has trailing bytes');
    return new Float64Array(0);
  }
  if (coder === 1) return decodeHuffman(r, n);
  if (coder === 3) return decodeRange32(r, n);
  throw new UnsupportedError('the weights are coded with the RANGE coder of formats 1.0/1.1 ' +
    '(constriction 0.5), which this decoder does not implement; decode with the Python nmc ' +
    'package, or re-encode the mesh with nmc >= format 1.2 (RANGE32/Huffman)');
}
