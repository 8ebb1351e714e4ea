// Full-resolution decoding (CodecKind FULLRES, docs/format.md §12): the connectivity from the
// Draco or valence BASE_MESH (§12.1, §12.5), the face traversal (§12.2), the residual classes of GEOMETRY (§12.4)
// and the positions by closed-loop prediction in binary64, in the order written (§12.3); the
// high-rate regime of paper §4, decoded bit-identically to nmc.codecs.fullres / nmc.meshcoder;
// and the PREDICTIVE base mesh (§3.7), the same coder over a coarse mesh (nmc.basemesh).
// decode.js loads this module with import() only for the files that need it.

import { Reader } from './bytes.js';
import { BaseMeshCoding, SectionId, extraValue, requireSection } from './container.js';
import { decodeDraco } from './draco.js';
import { RANS_L, RansDecoder, slotTable } from './entropy.js';
import { CorruptFileError } from './errors.js';
import { edges } from './subdivide.js';
import { decodeValence } from './valence.js';

const MAX_VERTICES = 2 ** 26;
const SMALL = 16; // magnitudes below are their own class
const MAX_CLASSES = SMALL + 2 * (30 - 5) + 2; // 68: classes 0 … 67
const MODEL_PRECISION = 15;
const MAX_FREQUENCY = (1 << MODEL_PRECISION) - 1;

/** §3.6 FULLRES entries, checked. */
export function fullresFields(extra) {
  const f = {
    step: extraValue(extra, 'r.h', 'float'),
    tangent: extraValue(extra, 'r.t', 'float'),
    predictor: extraValue(extra, 'r.pred', 'int'),
    frame: extraValue(extra, 'r.frame', 'int'),
  };
  if (!(f.predictor === 0 || f.predictor === 1 || f.predictor === 2)) throw new CorruptFileError(`unknown FULLRES predictor id ${f.predictor}`);
  if (!(f.frame === 0 || f.frame === 1 || f.frame === 2)) throw new CorruptFileError(`unknown FULLRES frame id ${f.frame}`);
  if (!(f.step >= 2 ** -40 && f.step <= 1)) throw new CorruptFileError(`FULLRES step r.h = ${f.step} is outside [2^-40, 1]`);
  if (!(f.tangent >= 1 && f.tangent <= 1024)) throw new CorruptFileError(`FULLRES tangent factor r.t = ${f.tangent} is outside [1, 1024]`);
  if (f.frame === 1 && f.tangent !== 1) throw new CorruptFileError('FULLRES xyz frame with a tangent factor other than 1');
  return f;
}

/**
 * §12.2 traversal of `nv` vertices over `faces` (Uint32Array(3F), indices < nv).
 * @returns {{order: Int32Array, kind: Uint8Array, ra: Int32Array, rb: Int32Array,
 *   ro: Int32Array, nGate: number}}  per step: vertex, 1 gate / 0 free, gate (a, b) and
 *   opposite o, or the free step's reference in `ra` (-1: the origin)
 */
export function traverse(faces, nv) {
  // the faces of each edge, increasing: §5's sorted edges, then a counting sort by edge
  const { ne, faceEdge } = edges(faces, nv);
  const ptr = new Int32Array(ne + 1);
  for (let i = 0; i < faceEdge.length; i++) ptr[faceEdge[i] + 1]++;
  for (let e = 0; e < ne; e++) ptr[e + 1] += ptr[e];
  const fill = ptr.slice(0, ne);
  const nbr = new Int32Array(faceEdge.length);
  for (let i = 0; i < faceEdge.length; i++) nbr[fill[faceEdge[i]]++] = (i / 3) | 0;
  // the same indices as Int32Array (each below 2^26): faster element reads in the search
  const fi = faces instanceof Int32Array ? faces : new Int32Array(faces.buffer, faces.byteOffset, faces.length);
  return bfs(fi, nv, faceEdge, ptr, nbr);
}

/**
 * §12.2 steps 2 and 3. The faces across edge k of face f (corners k, k + 1: the edge opposite
 * corner k + 2) are nbr[ptr[e] … ptr[e + 1]), e = faceEdge[3f + (k + 2) mod 3].
 */
function bfs(faces, nv, faceEdge, ptr, nbr) {
  const nf = faces.length / 3;
  const seen = new Uint8Array(nf), done = new Uint8Array(nv);
  const parent = new Int32Array(nf).fill(-1);
  const queue = new Int32Array(nf);
  const order = new Int32Array(nv), kind = new Uint8Array(nv);
  const ra = new Int32Array(nv).fill(-1), rb = new Int32Array(nv).fill(-1), ro = new Int32Array(nv).fill(-1);
  let n = 0, last = -1, nGate = 0;
  for (let seed = 0; seed < nf; seed++) {
    if (seen[seed]) continue;
    seen[seed] = 1;
    let head = 0, tail = 1;
    queue[0] = seed;
    while (head < tail) {
      const f = queue[head++];
      for (let k = 0; k < 3; k++) {
        const v = faces[3 * f + k];
        if (done[v]) continue;
        const a = faces[3 * f + (k + 1) % 3], b = faces[3 * f + (k + 2) % 3];
        const g = parent[f];
        let o = -1;
        if (done[a] && done[b] && a !== b && g >= 0) {
          let hasA = false, hasB = false;
          for (let j = 0; j < 3; j++) {
            const w = faces[3 * g + j];
            if (w === a) hasA = true;
            else if (w === b) hasB = true;
            else if (o < 0) o = w;
          }
          if (!(hasA && hasB)) o = -1;
        }
        order[n] = v;
        if (o >= 0) {
          kind[n] = 1;
          ra[n] = a; rb[n] = b; ro[n] = o;
          nGate++;
        } else {
          ra[n] = done[a] ? a : done[b] ? b : last;
        }
        n++;
        done[v] = 1;
        last = v;
      }
      for (let k = 0; k < 3; k++) {
        const e = faceEdge[3 * f + (k === 0 ? 2 : k - 1)];
        for (let i = ptr[e], end = ptr[e + 1]; i < end; i++) {
          const g2 = nbr[i];
          if (!seen[g2]) {
            seen[g2] = 1;
            parent[g2] = f;
            queue[tail++] = g2;
          }
        }
      }
    }
  }
  for (let v = 0; v < nv; v++) {
    if (!done[v]) {
      order[n] = v;
      ra[n] = last;
      n++;
      done[v] = 1;
      last = v;
    }
  }
  return { order, kind, ra, rb, ro, nGate };
}

/**
 * `count` (<= 28) equiprobable symbols of `dec` (frequencies (32768, 32768), P = 16, §12.4) as
 * the bits of an integer, the first most significant. Each takes exactly one bit of the data.
 */
function readBits(dec, count) {
  let x = dec.x, pos = dec.pos, v = 0;
  const d = dec.d, end = dec.end;
  for (let j = 0; j < count; j++) {
    const slot = x & 0xffff; // symbol slot >>> 15; x = 32768 (x >>> 16) + slot - 32768 symbol
    v = v * 2 + (slot >>> 15);
    x = (x >>> 16) * 32768 + (slot & 0x7fff);
    while (x < RANS_L) {
      if (pos >= end) throw new CorruptFileError(`${dec.what}: the data ends before its last symbol`);
      x = (x << 8) | d[pos++];
    }
  }
  dec.x = x;
  dec.pos = pos;
  return v;
}

/**
 * §12.4 GEOMETRY: the residuals per step.
 * @returns {Int32Array} (3V) q_0, q_1, q_2 of each step
 */
export function unpackResiduals(trav, payload) {
  const nv = trav.order.length;
  const nGate = trav.nGate, nFree = nv - nGate;
  const r = new Reader(payload, 'GEOMETRY', CorruptFileError);
  const stored = r.varint(2 ** 40, 'vertex count');
  if (stored !== nv) {
    throw new CorruptFileError(`GEOMETRY codes ${stored} vertices, the connectivity has ${nv}`);
  }
  const sizes = [nGate, nGate, nGate, 3 * nFree];
  const models = sizes.map((n) => {
    if (n === 0) return null;
    const k = r.u8();
    if (!(k >= 1 && k <= MAX_CLASSES)) throw new CorruptFileError(`GEOMETRY: ${k} classes in a model (1..${MAX_CLASSES})`);
    if (k - 1 > r.remaining) throw new CorruptFileError(`GEOMETRY: ${k - 1} class frequencies cannot fit in ${r.remaining} bytes`);
    const freq = new Int32Array(k);
    let sum = 0;
    for (let j = 0; j + 1 < k; j++) {
      freq[j] = r.varint(MAX_FREQUENCY, 'class frequency', 9);
      sum += freq[j];
    }
    freq[k - 1] = (1 << MODEL_PRECISION) - sum;
    if (freq.some((x) => x < 1)) throw new CorruptFileError('GEOMETRY: class frequencies must be >= 1 and sum to 2^15');
    const cum = new Int32Array(k + 1);
    for (let j = 0; j < k; j++) cum[j + 1] = cum[j] + freq[j];
    return { freq, cum, lut: slotTable(freq, MODEL_PRECISION) };
  });
  const dec = new RansDecoder(payload, 'GEOMETRY residuals', r.pos, payload.length);
  const classes = sizes.map((n, g) => {
    const out = new Uint8Array(n);
    const m = models[g];
    if (m) dec.decode(n, m.freq, m.cum, MODEL_PRECISION, out, 0, m.lut);
    return out;
  });
  // extra bits, then signs (§12.4 items 2 and 3), straight into the values
  const values = classes.map((cl) => new Int32Array(cl.length));
  classes.forEach((cl, g) => {
    const val = values[g];
    for (let i = 0; i < cl.length; i++) {
      const s = cl[i];
      if (s < SMALL) val[i] = s;
      else {
        const nb = ((s - SMALL) >> 1) + 3;
        val[i] = ((2 + ((s - SMALL) & 1)) << nb) + readBits(dec, nb); // < 2^30
      }
    }
  });
  for (const val of values) {
    for (let i = 0; i < val.length; i++) if (val[i] !== 0 && readBits(dec, 1)) val[i] = -val[i];
  }
  dec.finish();
  const q = new Int32Array(3 * nv);
  let gi = 0, fi = 0;
  const [q0, q1, q2, qf] = values;
  for (let i = 0; i < nv; i++) {
    if (trav.kind[i]) {
      q[3 * i] = q0[gi]; q[3 * i + 1] = q1[gi]; q[3 * i + 2] = q2[gi];
      gi++;
    } else {
      q[3 * i] = qf[fi]; q[3 * i + 1] = qf[fi + 1]; q[3 * i + 2] = qf[fi + 2];
      fi += 3;
    }
  }
  return q;
}

/**
 * §12.3 positions (unit frame) of the steps' residuals `q`.
 * @returns {Float64Array} (3V) indexed by vertex
 */
export function positions(trav, q, faces, fields) {
  const { order, kind, ra, rb, ro } = trav;
  const nv = order.length;
  const h = fields.step;
  const ht = fields.frame === 1 ? h : h * fields.tangent;
  const midpoint = fields.predictor === 1;
  const multi = fields.predictor === 2;
  const frame = fields.frame;
  let stepOf = null, vfPtr = null, vfIdx = null;
  if (frame === 2 || multi) { // faces of each vertex, increasing (once per corner), and each vertex's step
    stepOf = new Int32Array(nv);
    for (let i = 0; i < nv; i++) stepOf[order[i]] = i;
    vfPtr = new Int32Array(nv + 1);
    for (let i = 0; i < faces.length; i++) vfPtr[faces[i] + 1]++;
    for (let v = 0; v < nv; v++) vfPtr[v + 1] += vfPtr[v];
    const fill = vfPtr.slice(0, nv);
    vfIdx = new Int32Array(faces.length);
    for (let i = 0; i < faces.length; i++) vfIdx[fill[faces[i]]++] = (i / 3) | 0;
  }
  const P = new Float64Array(3 * nv);
  for (let i = 0; i < nv; i++) {
    const v = order[i];
    let a00 = 1, a01 = 0, a02 = 0, a10 = 0, a11 = 1, a12 = 0, a20 = 0, a21 = 0, a22 = 1;
    let s0 = h, s1 = h, s2 = h;
    let p0, p1, p2;
    if (kind[i]) {
      const a = 3 * ra[i], b = 3 * rb[i], o = 3 * ro[i];
      if (midpoint) {
        p0 = (P[a] + P[b]) * 0.5; p1 = (P[a + 1] + P[b + 1]) * 0.5; p2 = (P[a + 2] + P[b + 2]) * 0.5;
      } else {
        p0 = (P[a] + P[b]) - P[o]; p1 = (P[a + 1] + P[b + 1]) - P[o + 1]; p2 = (P[a + 2] + P[b + 2]) - P[o + 2];
      }
      if (multi) { // §12.3 MULTI: the mean of the parallelograms of v's decoded faces
        let S0 = 0, S1 = 0, S2 = 0, k = 0;
        for (let j = vfPtr[v]; j < vfPtr[v + 1]; j++) {
          const f = 3 * vfIdx[j];
          let x, y;
          if (faces[f] === v) { x = faces[f + 1]; y = faces[f + 2]; }
          else if (faces[f + 1] === v) { x = faces[f + 2]; y = faces[f]; }
          else { x = faces[f]; y = faces[f + 1]; }
          if (x === v || y === v || x === y || stepOf[x] >= i || stepOf[y] >= i) continue;
          let w = -1;
          for (let jj = vfPtr[x]; jj < vfPtr[x + 1] && w < 0; jj++) {
            const g = 3 * vfIdx[jj];
            if (g === f || (faces[g] !== y && faces[g + 1] !== y && faces[g + 2] !== y)) continue;
            for (let c = 0; c < 3; c++) {
              const z = faces[g + c];
              if (z !== x && z !== y && z !== v && stepOf[z] < i) { w = z; break; }
            }
          }
          if (w < 0) continue;
          const X = 3 * x, Y = 3 * y, W = 3 * w;
          S0 += (P[X] + P[Y]) - P[W];
          S1 += (P[X + 1] + P[Y + 1]) - P[W + 1];
          S2 += (P[X + 2] + P[Y + 2]) - P[W + 2];
          k++;
        }
        if (k > 0) { p0 = S0 / k; p1 = S1 / k; p2 = S2 / k; }
      }
      if (frame !== 1) {
        s1 = ht; s2 = ht;
        const e0 = P[b] - P[a], e1 = P[b + 1] - P[a + 1], e2 = P[b + 2] - P[a + 2];
        const d0 = P[o] - P[a], d1 = P[o + 1] - P[a + 1], d2 = P[o + 2] - P[a + 2];
        let m0 = e1 * d2 - e2 * d1, m1 = e2 * d0 - e0 * d2, m2 = e0 * d1 - e1 * d0;
        if (frame === 2) {
          const va = ra[i], vb = rb[i];
          let f0 = 0, f1 = 0, f2 = 0;
          for (let side = 0; side < 2; side++) {
            const w = side === 0 ? va : vb;
            for (let j = vfPtr[w]; j < vfPtr[w + 1]; j++) {
              const f = 3 * vfIdx[j];
              const x = faces[f], y = faces[f + 1], z = faces[f + 2];
              if (side === 1 && (x === va || y === va || z === va)) continue;
              if (stepOf[x] >= i || stepOf[y] >= i || stepOf[z] >= i) continue;
              const X = 3 * x, Y = 3 * y, Z = 3 * z;
              const u0 = P[Y] - P[X], u1 = P[Y + 1] - P[X + 1], u2 = P[Y + 2] - P[X + 2];
              const w0 = P[Z] - P[X], w1 = P[Z + 1] - P[X + 1], w2 = P[Z + 2] - P[X + 2];
              f0 += u1 * w2 - u2 * w1;
              f1 += u2 * w0 - u0 * w2;
              f2 += u0 * w1 - u1 * w0;
            }
          }
          if ((f0 * f0 + f1 * f1) + f2 * f2 > 0) { m0 = f0; m1 = f1; m2 = f2; }
        }
        const nn = (m0 * m0 + m1 * m1) + m2 * m2;
        if (nn > 0) {
          const ln = Math.sqrt(nn);
          const n0 = m0 / ln, n1 = m1 / ln, n2 = m2 / ln;
          const ed = (e0 * n0 + e1 * n1) + e2 * n2;
          const g0 = e0 - ed * n0, g1 = e1 - ed * n1, g2 = e2 - ed * n2;
          const gg = (g0 * g0 + g1 * g1) + g2 * g2;
          if (gg > 0) {
            const lg = Math.sqrt(gg);
            const t0 = g0 / lg, t1 = g1 / lg, t2 = g2 / lg;
            a00 = n0; a01 = n1; a02 = n2;
            a10 = t0; a11 = t1; a12 = t2;
            a20 = n1 * t2 - n2 * t1; a21 = n2 * t0 - n0 * t2; a22 = n0 * t1 - n1 * t0;
          }
        }
      }
    } else if (ra[i] >= 0) {
      const a = 3 * ra[i];
      p0 = P[a]; p1 = P[a + 1]; p2 = P[a + 2];
    } else {
      p0 = 0; p1 = 0; p2 = 0;
    }
    const z0 = q[3 * i] * s0, z1 = q[3 * i + 1] * s1, z2 = q[3 * i + 2] * s2;
    const V = 3 * v;
    P[V] = ((p0 + z0 * a00) + z1 * a10) + z2 * a20;
    P[V + 1] = ((p1 + z0 * a01) + z1 * a11) + z2 * a21;
    P[V + 2] = ((p2 + z0 * a02) + z1 * a12) + z2 * a22;
  }
  return P;
}

/**
 * Decode a FULLRES file (§12) from its read container.
 * @returns {Promise<{positions: Float64Array, faces: Uint32Array}>} positions in the input frame
 */
export async function decodeFullres(c) {
  if (c.version[1] < 3) {
    throw new CorruptFileError(`codec FULLRES in a format ${c.version.join('.')} file (it needs 1.3)`);
  }
  const h = c.header;
  const fields = fullresFields(h.extra);
  if (fields.predictor === 2 && c.version[1] < 4) {
    throw new CorruptFileError(`FULLRES predictor MULTI in a format ${c.version.join('.')} file (it needs 1.4)`);
  }
  if (h.baseMeshCoding !== BaseMeshCoding.DRACO && h.baseMeshCoding !== BaseMeshCoding.VALENCE) {
    throw new CorruptFileError("a FULLRES file's BASE_MESH must be a Draco or valence stream");
  }
  const geometry = requireSection(c, SectionId.GEOMETRY);
  const { positions: P, faces } = await decodeMesh(requireSection(c, SectionId.BASE_MESH), geometry, fields,
    h.baseMeshCoding);
  for (let i = 0; i < P.length; i++) {
    if (!Number.isFinite(P[i])) throw new CorruptFileError('GEOMETRY decodes to non-finite positions');
  }
  const { center, scale } = h;
  for (let i = 0; i < P.length; i += 3) { // unit frame -> input frame (binary64: divide, then add)
    P[i] = P[i] / scale + center[0];
    P[i + 1] = P[i + 1] / scale + center[1];
    P[i + 2] = P[i + 2] / scale + center[2];
  }
  return { positions: P, faces };
}

/**
 * Decode a PREDICTIVE or VALENCE BASE_MESH payload (§3.7): u8 tangent factor, u32 connectivity
 * length, the connectivity (Draco, or a valence stream for VALENCE), then the positions (§12.4
 * residuals, §12.3 MULTI prediction in the gate frame, step 2^-bits along the normal and
 * tangent * 2^-bits along the surface).
 * @returns {Promise<{positions: Float64Array, faces: Uint32Array}>} positions in the unit frame
 */
export async function decodePredictiveBase(payload, bits, coding = BaseMeshCoding.PREDICTIVE) {
  if (!(bits >= 1 && bits <= 30)) throw new CorruptFileError(`predictive base mesh with ${bits} bits (1..30)`);
  const r = new Reader(payload, 'BASE_MESH', CorruptFileError);
  const tangent = r.u8();
  if (tangent < 1) throw new CorruptFileError('BASE_MESH: tangent factor 0');
  const conn = r.bytes(r.u32());
  return decodeMesh(conn, payload.subarray(r.pos), { step: 2 ** -bits, tangent, predictor: 2, frame: 0 },
    coding === BaseMeshCoding.VALENCE ? BaseMeshCoding.VALENCE : BaseMeshCoding.DRACO);
}

/**
 * The faces of a connectivity stream (§12.1: Draco, or a valence stream for `coding` VALENCE,
 * checked) and the positions (unit frame) of a GEOMETRY payload over them (§12.2–§12.4) under
 * `fields`.
 * @returns {Promise<{positions: Float64Array, faces: Uint32Array}>}
 */
async function decodeMesh(connectivity, geometry, fields, coding) {
  const m = coding === BaseMeshCoding.VALENCE ? decodeValence(connectivity) : await decodeDraco(connectivity);
  const nv = m.vertexCount;
  const faces = m.faces;
  if (nv > MAX_VERTICES) throw new CorruptFileError(`BASE_MESH has ${nv} vertices, more than the ${MAX_VERTICES} allowed`);
  for (let i = 0; i < faces.length; i++) {
    if (faces[i] >= nv) throw new CorruptFileError('BASE_MESH face indices out of range');
  }
  const trav = traverse(faces, nv);
  const q = unpackResiduals(trav, geometry);
  return { positions: positions(trav, q, faces, fields), faces };
}
