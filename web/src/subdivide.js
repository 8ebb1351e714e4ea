// Subdivision and vertex numbering (docs/format.md §5): sorted-key edges, 1-to-4 face split,
// midpoint or Loop positions (binary64, the written order of additions). Typed arrays only:
// the base mesh's edges come from a counting sort on their lower end, each bucket sorted by the
// upper end; the edges of later levels from the structure of the split (edgesOfSplit).

/**
 * The sorted unique edges of `faces` and the edge opposite each corner.
 * @param {Uint32Array} f  faces (3F), indices < n
 * @param {number} n  vertex count
 * @returns {{ne: number, ea: Int32Array, eb: Int32Array, faceEdge: Int32Array}}
 *   edges e = (ea[e], eb[e]) with ea <= eb sorted by key; faceEdge[3i+k] the edge opposite
 *   corner k of face i
 */
export function edges(f, n) {
  const nc = f.length;
  const start = new Int32Array(n + 1);
  for (let i = 0; i < nc; i += 3) {
    const a = f[i], b = f[i + 1], c = f[i + 2];
    start[(b < c ? b : c) + 1]++;
    start[(c < a ? c : a) + 1]++;
    start[(a < b ? a : b) + 1]++;
  }
  for (let i = 0; i < n; i++) start[i + 1] += start[i];
  const fill = start.slice(0, n);
  const hi = new Int32Array(nc);
  const slot = new Int32Array(nc);
  for (let i = 0; i < nc; i += 3) {
    const a = f[i], b = f[i + 1], c = f[i + 2];
    let p = fill[b < c ? b : c]++;
    hi[p] = b < c ? c : b; slot[p] = i;
    p = fill[c < a ? c : a]++;
    hi[p] = c < a ? a : c; slot[p] = i + 1;
    p = fill[a < b ? a : b]++;
    hi[p] = a < b ? b : a; slot[p] = i + 2;
  }
  const faceEdge = new Int32Array(nc);
  const ea = new Int32Array(nc);
  const eb = new Int32Array(nc);
  const ne = numberBuckets(start, n, hi, slot, 0, ea, eb, 0, faceEdge);
  return { ne, ea: ea.subarray(0, ne), eb: eb.subarray(0, ne), faceEdge };
}

/**
 * edges() of the faces that split() made from `f` (level l - 1 with `n` vertices and edges
 * `ed`), from the structure of the split instead of a sort of all corners: the level-l edges
 * are (old vertex x, n + e) for every old edge e at x (keys with an old lower end, ascending by
 * x then e), then the edges between two new vertices inside each old face (sorted like edges()).
 * Same result as edges(split(f, n, ed.faceEdge), n + ed.ne).
 */
export function edgesOfSplit(f, n, ed) {
  const { ne: pe, ea: pa, eb: pb, faceEdge: fe } = ed;
  const nf = f.length / 3;
  // (A) per old vertex, its old edges ascending: new edge ids of (x, n + e)
  const start = new Int32Array(n + 1);
  for (let e = 0; e < pe; e++) {
    start[pa[e] + 1]++;
    if (pb[e] !== pa[e]) start[pb[e] + 1]++;
  }
  for (let i = 0; i < n; i++) start[i + 1] += start[i];
  const na = start[n];
  const idLo = new Int32Array(pe);
  const idHi = new Int32Array(pe);
  const nb3 = 3 * nf;
  const ea = new Int32Array(na + nb3);
  const eb = new Int32Array(na + nb3);
  const fill = start.slice(0, n);
  for (let e = 0; e < pe; e++) {
    const a = pa[e], b = pb[e];
    let id = fill[a]++;
    ea[id] = a; eb[id] = n + e; idLo[e] = id;
    if (b !== a) { id = fill[b]++; ea[id] = b; eb[id] = n + e; }
    idHi[e] = id;
  }
  // (B) three edges between new vertices per old face, bucketed by their lower end
  const bstart = new Int32Array(pe + 1);
  const key = (u, v) => (u < v ? u : v);
  for (let i = 0; i < nb3; i += 3) {
    const mbc = fe[i], mca = fe[i + 1], mab = fe[i + 2];
    bstart[key(mbc, mca) + 1]++;
    bstart[key(mca, mab) + 1]++;
    bstart[key(mab, mbc) + 1]++;
  }
  for (let i = 0; i < pe; i++) bstart[i + 1] += bstart[i];
  const bfill = bstart.slice(0, pe);
  const hi = new Int32Array(nb3);
  const slot = new Int32Array(nb3);
  for (let i = 0; i < nb3; i += 3) {
    const mbc = fe[i], mca = fe[i + 1], mab = fe[i + 2];
    let p = bfill[key(mbc, mca)]++; hi[p] = mbc < mca ? mca : mbc; slot[p] = i;
    p = bfill[key(mca, mab)]++; hi[p] = mca < mab ? mab : mca; slot[p] = i + 1;
    p = bfill[key(mab, mbc)]++; hi[p] = mab < mbc ? mbc : mab; slot[p] = i + 2;
  }
  const bid = new Int32Array(nb3);
  const ne = numberBuckets(bstart, pe, hi, slot, n, ea, eb, na, bid);
  // the edge opposite each corner of the child faces 4i .. 4i+3 (see split())
  const faceEdge = new Int32Array(12 * nf);
  for (let i = 0, t = 0, o = 0; i < nf; i++, t += 3, o += 12) {
    const a = f[t], b = f[t + 1], c = f[t + 2];
    const ebc = fe[t], eca = fe[t + 1], eab = fe[t + 2];
    const b0 = bid[t], b1 = bid[t + 1], b2 = bid[t + 2]; // (m_bc, m_ca), (m_ca, m_ab), (m_ab, m_bc)
    faceEdge[o] = b1;
    faceEdge[o + 1] = a === pa[eca] ? idLo[eca] : idHi[eca];
    faceEdge[o + 2] = a === pa[eab] ? idLo[eab] : idHi[eab];
    faceEdge[o + 3] = b === pa[ebc] ? idLo[ebc] : idHi[ebc];
    faceEdge[o + 4] = b2;
    faceEdge[o + 5] = b === pa[eab] ? idLo[eab] : idHi[eab];
    faceEdge[o + 6] = c === pa[ebc] ? idLo[ebc] : idHi[ebc];
    faceEdge[o + 7] = c === pa[eca] ? idLo[eca] : idHi[eca];
    faceEdge[o + 8] = b0;
    faceEdge[o + 9] = b0;
    faceEdge[o + 10] = b1;
    faceEdge[o + 11] = b2;
  }
  return { ne, ea: ea.subarray(0, ne), eb: eb.subarray(0, ne), faceEdge };
}

/**
 * Sort each bucket start[lo] .. start[lo + 1] - 1 of (hi, slot) pairs by hi, then slot, and
 * number its distinct upper ends: edge (off + lo, off + hi) gets the next id from `ne` on
 * (written to ea, eb), and edgeOf[slot] that id. Returns the edge count after the last bucket.
 */
function numberBuckets(start, nBuckets, hi, slot, off, ea, eb, ne, edgeOf) {
  const w = hi.length; // packed keys hi * w + slot stay below 2^53 by the decoder's limits
  let keys = null;
  for (let lo = 0; lo < nBuckets; lo++) {
    const s = start[lo], e = start[lo + 1];
    if (e - s > 24) {
      const m = e - s;
      if (keys === null || keys.length < m) keys = new Float64Array(Math.max(m, 64));
      const kk = keys.subarray(0, m);
      for (let p = 0; p < m; p++) kk[p] = hi[s + p] * w + slot[s + p];
      kk.sort();
      for (let p = 0; p < m; p++) {
        const h = Math.floor(kk[p] / w);
        hi[s + p] = h;
        slot[s + p] = kk[p] - h * w;
      }
    } else {
      for (let p = s + 1; p < e; p++) {
        const h = hi[p], sl = slot[p];
        let q = p - 1;
        while (q >= s && hi[q] > h) { hi[q + 1] = hi[q]; slot[q + 1] = slot[q]; q--; }
        hi[q + 1] = h;
        slot[q + 1] = sl;
      }
    }
    let prev = -1;
    for (let p = s; p < e; p++) {
      if (hi[p] !== prev) {
        prev = hi[p];
        ea[ne] = off + lo;
        eb[ne] = off + prev;
        ne++;
      }
      edgeOf[slot[p]] = ne - 1;
    }
  }
  return ne;
}

/** Faces after a 1-to-4 split (§5 step 3); new vertex of edge e is n + e. */
function split(f, n, faceEdge) {
  const nc = f.length;
  const out = new Uint32Array(4 * nc);
  for (let i = 0, o = 0; i < nc; i += 3, o += 12) {
    const a = f[i], b = f[i + 1], c = f[i + 2];
    const mbc = n + faceEdge[i], mca = n + faceEdge[i + 1], mab = n + faceEdge[i + 2];
    out[o] = a; out[o + 1] = mab; out[o + 2] = mca;
    out[o + 3] = mab; out[o + 4] = b; out[o + 5] = mbc;
    out[o + 6] = mca; out[o + 7] = mbc; out[o + 8] = c;
    out[o + 9] = mab; out[o + 10] = mbc; out[o + 11] = mca;
  }
  return out;
}

/** §5 step 4: v[n + e] = 0.5 * (v[a] + v[b]). */
function midpoint(v, n, ne, ea, eb) {
  const out = new Float64Array(3 * (n + ne));
  out.set(v.subarray(0, 3 * n));
  for (let e = 0; e < ne; e++) {
    const a = 3 * ea[e], b = 3 * eb[e], o = 3 * (n + e);
    out[o] = 0.5 * (v[a] + v[b]);
    out[o + 1] = 0.5 * (v[a + 1] + v[b + 1]);
    out[o + 2] = 0.5 * (v[a + 2] + v[b + 2]);
  }
  return out;
}

/**
 * §5 step 5, Loop: each row summed from 0.0 over its entries in ascending vertex order.
 * Valence counts edge ends (an edge (i, i) counts twice, and its two ends add beta to i's own
 * weight after 1 - k beta), as the reference.
 */
function loop(v, f, n, ne, ea, eb, faceEdge) {
  const nc = f.length;
  // first and second slot of every edge, interior = exactly two slots
  const first = new Int32Array(ne).fill(-1);
  const second = new Int32Array(ne).fill(-1);
  const count = new Int32Array(ne);
  for (let s = 0; s < nc; s++) {
    const e = faceEdge[s];
    const c = count[e];
    if (c === 0) first[e] = s; else if (c === 1) second[e] = s;
    count[e] = c + 1;
  }
  const valence = new Int32Array(n);
  const fixed = new Uint8Array(n);
  for (let e = 0; e < ne; e++) {
    const a = ea[e], b = eb[e];
    valence[a]++;
    valence[b]++;
    if (count[e] !== 2) { fixed[a] = 1; fixed[b] = 1; }
  }
  // neighbours of r ascending: the lower ends of the edges (a, r) (a scatter, a ascending),
  // then the upper ends of the edges (r, b), which are the run of r in the sorted edge list
  const lptr = new Int32Array(n + 1);
  const uptr = new Int32Array(n + 1);
  for (let e = 0; e < ne; e++) { lptr[eb[e] + 1]++; uptr[ea[e] + 1]++; }
  for (let i = 0; i < n; i++) { lptr[i + 1] += lptr[i]; uptr[i + 1] += uptr[i]; }
  const fill = lptr.slice(0, n);
  const lower = new Int32Array(ne);
  for (let e = 0; e < ne; e++) lower[fill[eb[e]]++] = ea[e];
  const out = new Float64Array(3 * (n + ne));
  for (let r = 0; r < n; r++) {
    const k = valence[r];
    let beta = k === 3 ? 3.0 / 16.0 : 3.0 / (8.0 * (k > 1 ? k : 1));
    if (fixed[r] || k === 0) beta = 0.0;
    let s0 = 0.0, s1 = 0.0, s2 = 0.0;
    let w = 1.0 - k * beta;
    const lend = lptr[r + 1];
    for (let j = lptr[r]; j < lend; j++) {
      const a = lower[j];
      if (a === r) { w += beta; continue; } // an edge (r, r): its lower end
      const c = 3 * a;
      s0 += beta * v[c]; s1 += beta * v[c + 1]; s2 += beta * v[c + 2];
    }
    let j = uptr[r];
    const uend = uptr[r + 1];
    if (j < uend && eb[j] === r) { w += beta; j++; } // ... and its upper end
    const c = 3 * r;
    s0 += w * v[c]; s1 += w * v[c + 1]; s2 += w * v[c + 2];
    for (; j < uend; j++) {
      const c2 = 3 * eb[j];
      s0 += beta * v[c2]; s1 += beta * v[c2 + 1]; s2 += beta * v[c2 + 2];
    }
    out[c] = s0; out[c + 1] = s1; out[c + 2] = s2;
  }
  const cols = new Int32Array(4);
  const ws = new Float64Array(4);
  for (let e = 0; e < ne; e++) {
    const o = 3 * (n + e);
    const a = ea[e], b = eb[e];
    if (count[e] !== 2) {
      if (a === b) {
        out[o] = 0.0 + 1.0 * v[3 * a]; out[o + 1] = 0.0 + 1.0 * v[3 * a + 1]; out[o + 2] = 0.0 + 1.0 * v[3 * a + 2];
      } else {
        const pa = 3 * a, pb = 3 * b;
        out[o] = 0.0 + 0.5 * v[pa] + 0.5 * v[pb];
        out[o + 1] = 0.0 + 0.5 * v[pa + 1] + 0.5 * v[pb + 1];
        out[o + 2] = 0.0 + 0.5 * v[pa + 2] + 0.5 * v[pb + 2];
      }
      continue;
    }
    let c = f[first[e]], d = f[second[e]];
    if (a !== b && c !== d && c !== a && c !== b && d !== a && d !== b) {
      // four distinct vertices: merge the ascending pairs (a, b) and (min, max of c, d)
      if (c > d) { const t = c; c = d; d = t; }
      let i = 0, j = 0, s0 = 0.0, s1 = 0.0, s2 = 0.0;
      for (let q = 0; q < 4; q++) {
        let col, w;
        if (j === 2 || (i < 2 && (i === 0 ? a : b) < (j === 0 ? c : d))) {
          col = i === 0 ? a : b; w = 0.375; i++;
        } else {
          col = j === 0 ? c : d; w = 0.125; j++;
        }
        const p = 3 * col;
        s0 += w * v[p]; s1 += w * v[p + 1]; s2 += w * v[p + 2];
      }
      out[o] = s0; out[o + 1] = s1; out[o + 2] = s2;
      continue;
    }
    cols[0] = a; cols[1] = b; cols[2] = c; cols[3] = d;
    ws[0] = 0.375; ws[1] = 0.375; ws[2] = 0.125; ws[3] = 0.125;
    for (let q = 1; q < 4; q++) { // stable insertion sort by column
      const cq = cols[q], wq = ws[q];
      let t = q - 1;
      while (t >= 0 && cols[t] > cq) { cols[t + 1] = cols[t]; ws[t + 1] = ws[t]; t--; }
      cols[t + 1] = cq; ws[t + 1] = wq;
    }
    let s0 = 0.0, s1 = 0.0, s2 = 0.0;
    let q = 0;
    while (q < 4) { // repeated columns merged (their weights summed first)
      const cq = cols[q];
      let wq = ws[q++];
      while (q < 4 && cols[q] === cq) wq += ws[q++];
      const p = 3 * cq;
      s0 += wq * v[p]; s1 += wq * v[p + 1]; s2 += wq * v[p + 2];
    }
    out[o] = s0; out[o + 1] = s1; out[o + 2] = s2;
  }
  return out;
}

/**
 * Subdivide `levels` times (§5).
 * @param {Float64Array} positions  3V
 * @param {Uint32Array} faces  3F, indices < V
 * @param {number} levels  s
 * @param {boolean} isLoop  Loop rule (else midpoint)
 * @param {object} [e0]  edges(faces, V), when already computed
 * @returns {{positions: Float64Array, faces: Uint32Array, levelFaces: Uint32Array[],
 *   levelSizes: number[], parents: Int32Array}} parents: 2 (N - V) interleaved (a, b)
 */
export function subdivide(positions, faces, levels, isLoop, e0 = null) {
  let v = positions;
  let f = faces;
  let n = positions.length / 3;
  const levelSizes = [n];
  const levelFaces = [faces];
  const parts = [];
  let ed = e0 ?? (levels > 0 ? edges(f, n) : null);
  for (let level = 0; level < levels; level++) {
    const { ne, ea, eb, faceEdge } = ed;
    const fNext = split(f, n, faceEdge);
    v = isLoop ? loop(v, f, n, ne, ea, eb, faceEdge) : midpoint(v, n, ne, ea, eb);
    parts.push(ea, eb);
    if (level + 1 < levels) ed = edgesOfSplit(f, n, ed);
    f = fNext;
    n += ne;
    levelSizes.push(n);
    levelFaces.push(f);
  }
  const parents = new Int32Array(2 * (n - levelSizes[0]));
  let o = 0;
  for (let i = 0; i < parts.length; i += 2) {
    const ea = parts[i], eb = parts[i + 1];
    for (let e = 0; e < ea.length; e++, o += 2) { parents[o] = ea[e]; parents[o + 1] = eb[e]; }
  }
  return { positions: v, faces: f, levelFaces, levelSizes, parents };
}

/** Vertices after `levels` steps from the base counts (§5, §8.3): V' = V + E, E' = 2E + 3F, F' = 4F. */
export function subdividedVertexCount(nv, ne, nf, levels) {
  let v = nv, e = ne, f = nf;
  for (let i = 0; i < levels; i++) { v += e; e = 2 * e + 3 * f; f *= 4; }
  return v;
}
