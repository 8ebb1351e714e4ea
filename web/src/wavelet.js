// Wavelet displacements (docs/format.md §3.5 coefficient segments of format 1.2, §6 normals,
// frames, steps, inverse lifting, displacement), binary64 in the written order.

import { crc32 } from './crc32.js';
import { ChecksumError, CorruptFileError } from './errors.js';
import { frequencyRule, cumulative, RansDecoder, slotTable } from './entropy.js';

const SIGN_FREQ = new Float64Array([32768, 32768]);
const SIGN_CUM = new Float64Array([0, 32768, 65536]);

/** §3.5 magnitude model: frequencies of 0 … M summing to 65536. */
export function magnitudeModel(p0, ratio, maxMag) {
  const k = maxMag + 1;
  const t = 65536;
  const f0 = 1 + Math.floor((p0 * (t - k)) / 65536);
  const g = new Float64Array(maxMag);
  let acc = 65536;
  for (let m = 0; m < maxMag; m++) {
    g[m] = acc;
    acc = Math.floor((acc * ratio) / 65536);
  }
  const tail = frequencyRule(g, t - f0);
  const f = new Float64Array(k);
  f[0] = f0;
  f.set(tail, 1);
  return f;
}

/** (offset, size, crc) of each level segment; CorruptFileError if the table is incomplete. */
export function levelTable(data, levels) {
  const head = 8 * levels;
  if (data.length < head) {
    throw new CorruptFileError(`the wavelet coefficient stream ends inside its level table (${data.length} of ${head} bytes)`);
  }
  const dv = new DataView(data.buffer, data.byteOffset, data.byteLength);
  const out = [];
  let pos = head;
  for (let l = 0; l < levels; l++) {
    const size = dv.getUint32(8 * l, true);
    out.push({ offset: pos, size, crc: dv.getUint32(8 * l + 4, true) });
    pos += size;
  }
  return out;
}

/** One verified segment: coefficients of level `lev` into q (row-major N x C) rows [lo, lo+n). */
function decodeLevel(seg, q, lo, n, comps, lev) {
  const what = `the wavelet coefficients of level ${lev}`;
  const head = 7 * comps;
  if (seg.length < head) throw new CorruptFileError(`${what}: the segment is shorter than its context headers`);
  const dv = new DataView(seg.buffer, seg.byteOffset, seg.byteLength);
  const dec = new RansDecoder(seg, what, head, seg.length);
  const mag = new Int32Array(n);
  const sign = new Int32Array(n);
  for (let c = 0; c < comps; c++) {
    const flags = dv.getUint8(7 * c);
    const p0 = dv.getUint16(7 * c + 1, true);
    const ratio = dv.getUint16(7 * c + 3, true);
    const maxMag = dv.getUint16(7 * c + 5, true);
    if (flags & 1) continue;
    if (maxMag === 0) throw new CorruptFileError('a wavelet context claims data but has magnitude 0');
    const freq = magnitudeModel(p0, ratio, maxMag);
    const lut = n >= 1024 && maxMag > 3 ? slotTable(freq, 16) : null;
    dec.decode(n, freq, cumulative(freq), 16, mag, 0, lut);
    let nz = 0;
    for (let i = 0; i < n; i++) nz += (-mag[i]) >>> 31; // magnitudes are >= 0
    dec.decode(nz, SIGN_FREQ, SIGN_CUM, 16, sign, 0, null);
    let j = 0;
    if (nz < n) sign[nz] = 0; // read (and not used) after the last non-zero magnitude
    for (let i = 0; i < n; i++) { // branch-free: q = m (1 - 2 sign) for m != 0
      const m = mag[i];
      const nonzero = (-m) >>> 31;
      q[(lo + i) * comps + c] = m * (1 - 2 * (sign[j] & nonzero));
      j += nonzero;
    }
  }
  dec.finish();
}

/**
 * §3.5 format 1.2: the coefficients of every complete level segment of `data` (the whole
 * DISPLACEMENTS payload, or a prefix of it).
 * @returns {{q: Int32Array (N x C), top: number}} top: last complete level (-1: none)
 */
export function decodeCoefficients(data, levelSizes, comps) {
  const table = levelTable(data, levelSizes.length);
  const q = new Int32Array(levelSizes[levelSizes.length - 1] * comps);
  let top = -1;
  for (let lev = 0; lev < table.length; lev++) {
    const { offset, size, crc } = table[lev];
    if (offset + size > data.length) return { q, top };
    const got = crc32(data, 0, offset, offset + size);
    if (got !== crc) {
      throw new ChecksumError(`the wavelet coefficients of level ${lev} fail their CRC32 ` +
        `(stored 0x${crc.toString(16).padStart(8, '0')}, computed 0x${got.toString(16).padStart(8, '0')}): the file is corrupt`);
    }
    const lo = lev === 0 ? 0 : levelSizes[lev - 1];
    decodeLevel(data.subarray(offset, offset + size), q, lo, levelSizes[lev] - lo, comps, lev);
    top = lev;
  }
  const last = table[table.length - 1];
  if (data.length !== last.offset + last.size) {
    throw new CorruptFileError(`the wavelet coefficient stream has ${data.length - last.offset - last.size} bytes after its last level`);
  }
  return { q, top };
}

/** §6.1 unit vertex normals (3N) of positions p (3N) and faces (3F). */
export function vertexNormals(p, faces, nv) {
  const nc = faces.length;
  const fn = new Float64Array(nc);
  const n = new Float64Array(3 * nv);
  // corner 0 of every face (computing the face's cross product once), then corners 1 and 2
  for (let i = 0; i < nc; i += 3) {
    const a = 3 * faces[i], b = 3 * faces[i + 1], c = 3 * faces[i + 2];
    const pa0 = p[a], pa1 = p[a + 1], pa2 = p[a + 2];
    const x0 = p[b] - pa0, x1 = p[b + 1] - pa1, x2 = p[b + 2] - pa2;
    const y0 = p[c] - pa0, y1 = p[c + 1] - pa1, y2 = p[c + 2] - pa2;
    const f0 = x1 * y2 - x2 * y1, f1 = x2 * y0 - x0 * y2, f2 = x0 * y1 - x1 * y0;
    fn[i] = f0; fn[i + 1] = f1; fn[i + 2] = f2;
    n[a] += f0; n[a + 1] += f1; n[a + 2] += f2;
  }
  for (let k = 1; k < 3; k++) {
    for (let i = 0; i < nc; i += 3) {
      const j = 3 * faces[i + k];
      n[j] += fn[i];
      n[j + 1] += fn[i + 1];
      n[j + 2] += fn[i + 2];
    }
  }
  for (let j = 0; j < 3 * nv; j += 3) {
    const x = n[j], y = n[j + 1], z = n[j + 2];
    const len = Math.sqrt((x * x + y * y) + z * z);
    if (len > 0) {
      n[j] = x / len; n[j + 1] = y / len; n[j + 2] = z / len;
    } else {
      n[j] = 0.0; n[j + 1] = 0.0; n[j + 2] = len === 0 ? 1.0 : 0.0; // NaN length: 0
    }
  }
  return n;
}

/** §6.1 frame `local`: tangents t (3N) and bitangents b (3N) of unit normals. */
export function localFrames(n, nv) {
  const t = new Float64Array(3 * nv);
  const b = new Float64Array(3 * nv);
  for (let i = 0; i < 3 * nv; i += 3) {
    const a0 = n[i], a1 = n[i + 1], a2 = n[i + 2];
    let axis = 0;
    let best = Math.abs(a0);
    if (!Number.isNaN(best)) {
      for (let k = 1; k < 3; k++) {
        const x = Math.abs(n[i + k]);
        if (Number.isNaN(x) || x < best) {
          axis = k;
          best = x;
          if (Number.isNaN(x)) break;
        }
      }
    }
    const dot = n[i + axis];
    let t0 = (axis === 0 ? 1.0 : 0.0) - dot * a0;
    let t1 = (axis === 1 ? 1.0 : 0.0) - dot * a1;
    let t2 = (axis === 2 ? 1.0 : 0.0) - dot * a2;
    const len = Math.sqrt((t0 * t0 + t1 * t1) + t2 * t2);
    t0 /= len; t1 /= len; t2 /= len;
    t[i] = t0; t[i + 1] = t1; t[i + 2] = t2;
    b[i] = a1 * t2 - a2 * t1;
    b[i + 1] = a2 * t0 - a0 * t2;
    b[i + 2] = a0 * t1 - a1 * t0;
  }
  return { t, b };
}

/** Correctly rounded x^k of a double x and an integer 0 <= k <= 64 (exact rational, then rounded once). */
export function powInt(x, k) {
  if (k === 0) return 1.0;
  if (k === 1 || x === 0 || !Number.isFinite(x)) return Math.pow(x, k);
  const neg = x < 0 && k % 2 === 1;
  // x = m * 2^e exactly
  const dv = new DataView(new ArrayBuffer(8));
  dv.setFloat64(0, Math.abs(x));
  const hiw = dv.getUint32(0), low = dv.getUint32(4);
  const bexp = (hiw >>> 20) & 0x7ff;
  let m = (BigInt(hiw & 0xfffff) << 32n) | BigInt(low);
  let e;
  if (bexp === 0) e = -1074; else { m |= 1n << 52n; e = bexp - 1075; }
  let mk = m ** BigInt(k);
  let ek = e * k; // value = mk * 2^ek
  // round mk * 2^ek to 53 significant bits (ties to even), then scale
  const bits = mk.toString(2).length;
  if (bits > 53) {
    const sh = BigInt(bits - 53);
    const q = mk >> sh;
    const r = mk - (q << sh);
    const half = 1n << (sh - 1n);
    let qq = q;
    if (r > half || (r === half && (q & 1n))) qq = q + 1n;
    mk = qq;
    ek += bits - 53;
  }
  // Number(mk) exact (<= 2^53); scale by 2^ek in steps that stay exact (normal range)
  let v = Number(mk);
  while (ek > 0) { const s = Math.min(ek, 1000); v *= 2 ** s; ek -= s; }
  while (ek < 0) { const s = Math.min(-ek, 1000); v *= 2 ** -s; ek += s; }
  return neg ? -v : v;
}

/**
 * §6.2–§6.4: displacements (3N) from coefficients q (N x C) on positions p (3N) and
 * level-s faces.
 * @param {{step, lf, tf, frame, predict, update}} w
 */
export function displacements(q, comps, p, faces, levelSizes, parents, w) {
  const nv = levelSizes[levelSizes.length - 1];
  const n0 = levelSizes[0];
  const D = new Float64Array(nv * comps);
  for (let lev = 0; lev < levelSizes.length; lev++) {
    const lo = lev === 0 ? 0 : levelSizes[lev - 1];
    const hi = levelSizes[lev];
    const base = w.step * powInt(w.lf, lev);
    for (let c = 0; c < comps; c++) {
      const st = base * (w.frame === 1 && c >= 1 ? w.tf : 1.0);
      for (let v = lo; v < hi; v++) D[v * comps + c] = q[v * comps + c] * st;
    }
  }
  // §6.3 inverse lifting, coarse to fine
  const mu = -w.update;
  const pw = w.predict;
  for (let lev = 0; lev + 1 < levelSizes.length; lev++) {
    const lo = levelSizes[lev], hi = levelSizes[lev + 1];
    if (w.update !== 0) {
      for (let side = 0; side < 2; side++) {
        for (let v = lo; v < hi; v++) {
          const a = parents[2 * (v - n0) + side] * comps;
          for (let c = 0; c < comps; c++) D[a + c] += mu * D[v * comps + c];
        }
      }
    }
    for (let v = lo; v < hi; v++) {
      const a = parents[2 * (v - n0)] * comps, b = parents[2 * (v - n0) + 1] * comps;
      for (let c = 0; c < comps; c++) D[v * comps + c] += pw * (D[a + c] + D[b + c]);
    }
  }
  // §6.4 d = sum_c D[c] basis_c, from 0.0
  const d = new Float64Array(3 * nv);
  if (w.frame === 2) {
    for (let v = 0; v < nv; v++) {
      const x = D[3 * v], y = D[3 * v + 1], z = D[3 * v + 2];
      d[3 * v] = ((0.0 + x * 1.0) + y * 0.0) + z * 0.0;
      d[3 * v + 1] = ((0.0 + x * 0.0) + y * 1.0) + z * 0.0;
      d[3 * v + 2] = ((0.0 + x * 0.0) + y * 0.0) + z * 1.0;
    }
    return d;
  }
  const nrm = vertexNormals(p, faces, nv);
  if (w.frame === 0) {
    for (let v = 0; v < nv; v++) {
      const s = D[v];
      d[3 * v] = 0.0 + nrm[3 * v] * s;
      d[3 * v + 1] = 0.0 + nrm[3 * v + 1] * s;
      d[3 * v + 2] = 0.0 + nrm[3 * v + 2] * s;
    }
    return d;
  }
  const { t, b } = localFrames(nrm, nv);
  for (let v = 0; v < nv; v++) {
    const s0 = D[3 * v], s1 = D[3 * v + 1], s2 = D[3 * v + 2];
    for (let j = 0; j < 3; j++) {
      const i = 3 * v + j;
      d[i] = ((0.0 + nrm[i] * s0) + t[i] * s1) + b[i] * s2;
    }
  }
  return d;
}
