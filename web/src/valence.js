// The valence connectivity stream (BaseMeshCoding VALENCE, docs/format.md §12.5), decoded as
// that section says: valences of the vertices as they appear, border loops conquered with
// implied fan closings, splits and merges, holes closed by hole vertices; binary decisions under
// adaptive count contexts on the rANS coder of §4.5 at precision 16. Bit-identical to
// nmc.coding.valence.

import { CorruptFileError } from './errors.js';

const MAGIC = [0x4e, 0x4d, 0x43, 0x56]; // "NMCV"
const MAX_VERTICES = 2 ** 26;
const MAX_FACES = 2 ** 27;
const FACES_FREE = 2 ** 16;
const FACES_PER_BYTE = 2 ** 8;
const WALK_FREE = 2 ** 16;
const WALK_PER_FACE = 64;
const L = 2 ** 23;
const M = 65536;
const LIMIT = 1024;
const WINDOW = 64;
const UNARY = 12;
const [COMP, HOLE, NEW, ISF, ISB, ISS, SDIR] = [0, 1, 2, 3, 4, 5, 6];
const VAL = 7;
const VESC = 19;
const HVAL = 51;
const SOFF = 83;
const ULOOP = 115;
const UOFF = 147;
const N_CONTEXTS = 179;

function corrupt(what) {
  return new CorruptFileError(`connectivity: the valence stream ${what}`);
}

/** Binary decisions of §12.5 over one rANS stream. */
class Bits {
  constructor(data) {
    if (data.length < 4) throw corrupt('ends early');
    this.data = data;
    this.pos = 4;
    this.x = data[0] + data[1] * 2 ** 8 + data[2] * 2 ** 16 + data[3] * 2 ** 24;
    if (this.x < L || this.x >= 2 ** 31) throw corrupt('is inconsistent');
    this.n0 = new Int32Array(N_CONTEXTS).fill(1);
    this.n1 = new Int32Array(N_CONTEXTS).fill(1);
  }

  symbol(f0) {
    const slot = this.x % M;
    const hi = Math.floor(this.x / M);
    let b;
    if (slot < f0) {
      b = 0;
      this.x = f0 * hi + slot;
    } else {
      b = 1;
      this.x = (M - f0) * hi + slot - f0;
    }
    while (this.x < L) {
      if (this.pos >= this.data.length) throw corrupt('ends early');
      this.x = this.x * 256 + this.data[this.pos++];
    }
    return b;
  }

  bit(c) {
    const n0 = this.n0[c];
    const n1 = this.n1[c];
    const p = Math.min(Math.max(Math.floor((n1 * M) / (n0 + n1)), 1), M - 1);
    const b = this.symbol(M - p);
    if (b) this.n1[c] += 2;
    else this.n0[c] += 2;
    if (this.n0[c] + this.n1[c] > LIMIT) {
      this.n0[c] = (this.n0[c] + 1) >> 1;
      this.n1[c] = (this.n1[c] + 1) >> 1;
    }
    return b;
  }

  golomb(family) {
    let n = 0;
    while (this.bit(family + Math.min(n, 31))) {
      n += 1;
      if (n > 40) throw corrupt('is inconsistent');
    }
    let w = 1;
    for (let i = 0; i < n; i++) w = 2 * w + this.symbol(32768);
    return w - 1;
  }

  finish() {
    if (this.x !== L || this.pos !== this.data.length) {
      throw corrupt('is truncated, altered or has trailing bytes');
    }
  }
}

/**
 * Decode a valence stream (§12.5).
 * @param {Uint8Array} bytes
 * @returns {{faces: Uint32Array, vertexCount: number}} faces in emission order, hole vertices
 *   and their faces removed
 */
export function decodeValence(bytes) {
  if (bytes.length < 12 || MAGIC.some((m, i) => bytes[i] !== m)) {
    throw new CorruptFileError('connectivity: not a valence stream');
  }
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const V = dv.getUint32(4, true);
  const F = dv.getUint32(8, true);
  if (!(V >= 3 && V <= MAX_VERTICES && F >= 1 && F <= MAX_FACES && V <= 3 * F)) {
    throw new CorruptFileError(`connectivity: ${V} vertices and ${F} faces are impossible`);
  }
  if (F > FACES_FREE + FACES_PER_BYTE * (bytes.length - 12)) {
    throw new CorruptFileError(`connectivity: ${F} faces in a valence stream of ${bytes.length - 12} bytes`);
  }
  const r = new Bits(bytes.subarray(12));
  const hole = new Uint8Array(V);
  const val = new Int32Array(V);
  const deg = new Int32Array(V);
  const occ = new Int32Array(V);
  const out = new Uint32Array(3 * F);
  const cap = 4 * F + 8;
  const vert = new Int32Array(cap);
  const next = new Int32Array(cap);
  const prev = new Int32Array(cap);
  const stack = [];
  let nVertices = 0;
  let nFaces = 0;
  let nNodes = 0;
  let walked = 0; // steps of the splits' and merges' walks

  const newVertex = () => {
    if (nVertices >= V) throw corrupt('is inconsistent');
    const k = nVertices++;
    const hv = r.bit(HOLE);
    hole[k] = hv;
    let u = 0;
    if (hv) u = r.golomb(HVAL);
    else {
      while (u < UNARY && r.bit(VAL + u)) u += 1;
      if (u === UNARY) u += r.golomb(VESC);
    }
    if (u + 3 > 3 * F) throw corrupt('is inconsistent'); // before the Int32Array could wrap it
    val[k] = u + 3;
    return k;
  };
  const newNode = (v) => {
    vert[nNodes] = v;
    occ[v] += 1;
    return nNodes++;
  };
  const link = (x, y) => {
    next[x] = y;
    prev[y] = x;
  };
  const emit = (x, y, z) => {
    if (nFaces >= F) throw corrupt('is inconsistent');
    out[3 * nFaces] = x;
    out[3 * nFaces + 1] = y;
    out[3 * nFaces + 2] = z;
    nFaces += 1;
    deg[x] += 1;
    deg[y] += 1;
    deg[z] += 1;
    if (deg[x] > val[x] || deg[y] > val[y] || deg[z] > val[z]) throw corrupt('is inconsistent');
  };
  const rem = (v) => val[v] - deg[v];

  while (r.bit(COMP)) {
    const a0 = newVertex();
    const a1 = newVertex();
    const a2 = newVertex();
    emit(a0, a1, a2);
    const n0 = newNode(a0);
    const n1 = newNode(a1);
    const n2 = newNode(a2);
    link(n0, n1);
    link(n1, n2);
    link(n2, n0);
    let g = n0;
    for (;;) {
      if (g < 0) {
        if (stack.length === 0) break;
        g = stack.pop();
      }
      const h = next[g];
      const p = prev[g];
      const a = vert[g];
      const b = vert[h];
      let op;
      let t = -1;
      let c;
      if (occ[b] === 1 && rem(b) === 1) op = 'F';
      else if (occ[a] === 1 && rem(a) === 1) op = 'B';
      else if (r.bit(NEW)) op = 'N';
      else if (occ[b] > 1 && r.bit(ISF)) op = 'F';
      else if (occ[a] > 1 && r.bit(ISB)) op = 'B';
      else if (stack.length === 0 || r.bit(ISS)) op = 'S';
      else op = 'U';
      if (op === 'F') c = vert[next[h]];
      else if (op === 'B') c = vert[p];
      else if (op === 'N') c = newVertex();
      else if (op === 'S') {
        const forward = r.bit(SDIR);
        const d = r.golomb(SOFF) + 2;
        walked += d;
        if (walked > WALK_PER_FACE * nFaces + WALK_FREE) throw corrupt('is inconsistent');
        t = forward ? h : g;
        for (let i = 0; i < d; i++) {
          t = forward ? next[t] : prev[t];
          if (t === (forward ? g : h)) throw corrupt('is inconsistent');
        }
        c = vert[t];
      } else {
        const j = r.golomb(ULOOP);
        const o = r.golomb(UOFF);
        walked += o;
        if (walked > WALK_PER_FACE * nFaces + WALK_FREE) throw corrupt('is inconsistent');
        if (j >= stack.length) throw corrupt('is inconsistent');
        const [e] = stack.splice(stack.length - 1 - j, 1);
        t = e;
        for (let i = 0; i < o; i++) {
          t = next[t];
          if (t === e) throw corrupt('is inconsistent');
        }
        c = vert[t];
      }
      if (c === a || c === b) throw corrupt('is inconsistent');
      emit(b, a, c);
      if (op === 'N') {
        const m = newNode(c);
        link(g, m);
        link(m, h);
      } else if (op === 'F') {
        occ[b] -= 1;
        link(g, next[h]);
        if (next[next[g]] === g) {
          occ[a] -= 1;
          occ[vert[next[g]]] -= 1;
          g = -1;
        }
      } else if (op === 'B') {
        occ[a] -= 1;
        link(p, h);
        if (next[h] === p) {
          occ[vert[p]] -= 1;
          occ[b] -= 1;
          g = -1;
        } else {
          let best = p;
          let bestRem = rem(vert[p]);
          let y = prev[p];
          for (let i = 1; i < WINDOW && y !== p && bestRem > 1; i++) {
            const ry = val[vert[y]] - deg[vert[y]];
            if (ry < bestRem) {
              best = y;
              bestRem = ry;
            }
            y = prev[y];
          }
          g = best;
        }
      } else {
        const t2 = newNode(c);
        link(t2, next[t]);
        link(g, t2);
        link(t, h);
        if (op === 'S') stack.push(t);
      }
    }
  }
  r.finish();
  if (nVertices !== V || nFaces !== F) throw corrupt('is inconsistent');
  for (let v = 0; v < V; v++) if (deg[v] !== val[v]) throw corrupt('is inconsistent');
  const newId = new Int32Array(V);
  let n = 0;
  for (let v = 0; v < V; v++) {
    newId[v] = n;
    if (!hole[v]) n += 1;
  }
  const kept = new Uint32Array(3 * F);
  let k = 0;
  for (let f = 0; f < F; f++) {
    const x = out[3 * f];
    const y = out[3 * f + 1];
    const z = out[3 * f + 2];
    if (!hole[x] && !hole[y] && !hole[z]) {
      kept[k++] = newId[x];
      kept[k++] = newId[y];
      kept[k++] = newId[z];
    }
  }
  if (k === 0) throw new CorruptFileError('connectivity: no faces once the holes are removed');
  return { faces: k === kept.length ? kept : kept.slice(0, k), vertexCount: n };
}
