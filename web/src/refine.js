/**
 * Adaptive finest level of a WAVELET file with `w.rt` (docs/format.md §6.6, format 1.5).
 *
 * A vertex of the last subdivision step is kept when its squared distance from the midpoint of
 * its two parents, `(ex*ex + ey*ey) + ez*ez`, is above `w.rt`; each face of level s - 1 is split
 * by which of its three edge vertices are kept (table SPLITS), face by face.
 */

/** Triangles per mask (bit 0: m_ab kept, bit 1: m_bc, bit 2: m_ca); corners 0 a, 1 b, 2 c, 3 m_ab, 4 m_bc, 5 m_ca. */
const SPLITS = [
  [[0, 1, 2]],
  [[0, 3, 2], [3, 1, 2]],
  [[1, 4, 0], [4, 2, 0]],
  [[3, 1, 4], [2, 0, 3], [2, 3, 4]],
  [[2, 5, 1], [5, 0, 1]],
  [[5, 0, 3], [1, 2, 5], [1, 5, 3]],
  [[4, 2, 5], [0, 1, 4], [0, 4, 5]],
  [[0, 3, 5], [3, 1, 4], [5, 4, 2], [3, 4, 5]],
];

/**
 * @param {Float64Array} P  3N level-s positions, unit frame, displacements added
 * @param {Uint32Array} faces  level-s faces (children 4f .. 4f+3 of face f)
 * @param {number[]} levelSizes  vertices of levels 0..s (s >= 1)
 * @param {Int32Array} parents  2 (N - V0) interleaved
 * @param {number} threshold  w.rt
 * @returns {{positions: Float64Array, faces: Uint32Array}}
 */
export function refine(P, faces, levelSizes, parents, threshold) {
  const s = levelSizes.length - 1;
  const lo = levelSizes[s - 1], hi = levelSizes[s], v0 = levelSizes[0];
  const keep = new Uint8Array(hi);
  keep.fill(1, 0, lo);
  for (let i = lo; i < hi; i++) {
    const a = 3 * parents[2 * (i - v0)], b = 3 * parents[2 * (i - v0) + 1], k = 3 * i;
    const ex = P[k] - 0.5 * (P[a] + P[b]);
    const ey = P[k + 1] - 0.5 * (P[a + 1] + P[b + 1]);
    const ez = P[k + 2] - 0.5 * (P[a + 2] + P[b + 2]);
    keep[i] = ex * ex + ey * ey + ez * ez > threshold ? 1 : 0;
  }
  const index = new Int32Array(hi);
  let n = 0;
  for (let i = 0; i < hi; i++) index[i] = keep[i] ? n++ : -1;
  const out = new Float64Array(3 * n);
  for (let i = 0; i < hi; i++) {
    if (keep[i]) { const j = 3 * index[i]; out[j] = P[3 * i]; out[j + 1] = P[3 * i + 1]; out[j + 2] = P[3 * i + 2]; }
  }
  const nf = faces.length / 12;
  const masks = new Uint8Array(nf);
  let total = 0;
  for (let f = 0; f < nf; f++) {
    const o = 12 * f;
    const m = keep[faces[o + 1]] | (keep[faces[o + 5]] << 1) | (keep[faces[o + 2]] << 2);
    masks[f] = m;
    total += SPLITS[m].length;
  }
  const F = new Uint32Array(3 * total);
  const c = new Uint32Array(6);
  let w = 0;
  for (let f = 0; f < nf; f++) {
    const o = 12 * f; // (a, m_ab, m_ca), (m_ab, b, m_bc), (m_ca, m_bc, c), (m_ab, m_bc, m_ca)
    c[0] = faces[o]; c[1] = faces[o + 4]; c[2] = faces[o + 8];
    c[3] = faces[o + 1]; c[4] = faces[o + 5]; c[5] = faces[o + 2];
    for (const t of SPLITS[masks[f]]) {
      F[w++] = index[c[t[0]]]; F[w++] = index[c[t[1]]]; F[w++] = index[c[t[2]]];
    }
  }
  return { positions: out, faces: F };
}
