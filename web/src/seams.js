/**
 * Seam closing of files with `seams = 1`: docs/format.md §8.2 (paper §5, limitation 3).
 *
 * The encoder split non-manifold edges and vertices into manifold pieces; after decoding, this
 * snaps the pieces' border vertices onto the neighbouring surface and stitches the border edges
 * that lie on a sheet, exactly as the reference `nmc.mesh.manifold.close_cracks` with its default
 * CrackConfig (4 rounds, one-ring exclusion, stitching), `tol = 0.25 ·` mean first-edge length:
 *
 *   border edges (held by one half-edge, ascending (min, max) vertex pair) and vertices
 *   -> snap: rounds of nearest foreign face per border vertex, full or halfway moves
 *   -> final pass: border vertices on a sheet
 *   -> stitch: edges with both ends on a sheet, sampled and bisected on the nearest face; fans
 *
 * Faces near a point come from a hashed uniform grid over the face centroids; a face is a
 * candidate when its centroid lies within `radius + max face radius` of the point (the
 * reference's criterion), and candidates are visited in ascending face index, so the first
 * (lowest) face wins an exact tie. All arithmetic is binary64 in the reference's written order.
 */

import { oneRing } from './neural.js';

/** CrackConfig defaults of the reference. */
const ITERATIONS = 4;
const SEAM_TOLERANCE = 0.25;
const BISECTIONS = 30;
const MAX_CHANGES = 16;

/** numpy's pairwise summation (np.add.reduce of a contiguous binary64 array). */
function pairwiseSum(a, lo, n) {
  if (n < 8) {
    let r = 0;
    for (let i = 0; i < n; i++) r += a[lo + i];
    return r;
  }
  if (n <= 128) {
    let r0 = a[lo], r1 = a[lo + 1], r2 = a[lo + 2], r3 = a[lo + 3];
    let r4 = a[lo + 4], r5 = a[lo + 5], r6 = a[lo + 6], r7 = a[lo + 7];
    let i = 8;
    for (; i < n - (n % 8); i += 8) {
      const j = lo + i;
      r0 += a[j]; r1 += a[j + 1]; r2 += a[j + 2]; r3 += a[j + 3];
      r4 += a[j + 4]; r5 += a[j + 5]; r6 += a[j + 6]; r7 += a[j + 7];
    }
    let res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7));
    for (; i < n; i++) res += a[lo + i];
    return res;
  }
  let n2 = Math.floor(n / 2);
  n2 -= n2 % 8;
  return pairwiseSum(a, lo, n2) + pairwiseSum(a, lo + n2, n - n2);
}

/**
 * Closest point to p on triangle (a, b, c), written into out[0..2] (Voronoi-region case
 * analysis; a degenerate triangle falls back to a).
 */
export function closestOnTriangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz, out) {
  const abx = bx - ax, aby = by - ay, abz = bz - az;
  const acx = cx - ax, acy = cy - ay, acz = cz - az;
  const apx = px - ax, apy = py - ay, apz = pz - az;
  const d1 = abx * apx + aby * apy + abz * apz;
  const d2 = acx * apx + acy * apy + acz * apz;
  if (d1 <= 0 && d2 <= 0) { out[0] = ax; out[1] = ay; out[2] = az; return; }
  const bpx = px - bx, bpy = py - by, bpz = pz - bz;
  const d3 = abx * bpx + aby * bpy + abz * bpz;
  const d4 = acx * bpx + acy * bpy + acz * bpz;
  if (d3 >= 0 && d4 <= d3) { out[0] = bx; out[1] = by; out[2] = bz; return; }
  const vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0 && d1 - d3 > 0) {
    const t = d1 / (d1 - d3);
    out[0] = ax + t * abx; out[1] = ay + t * aby; out[2] = az + t * abz;
    return;
  }
  const cpx = px - cx, cpy = py - cy, cpz = pz - cz;
  const d5 = abx * cpx + aby * cpy + abz * cpz;
  const d6 = acx * cpx + acy * cpy + acz * cpz;
  if (d6 >= 0 && d5 <= d6) { out[0] = cx; out[1] = cy; out[2] = cz; return; }
  const vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0 && d2 - d6 > 0) {
    const t = d2 / (d2 - d6);
    out[0] = ax + t * acx; out[1] = ay + t * acy; out[2] = az + t * acz;
    return;
  }
  const va = d3 * d6 - d5 * d4;
  if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0 && (d4 - d3) + (d5 - d6) > 0) {
    const w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    out[0] = bx + w * (cx - bx); out[1] = by + w * (cy - by); out[2] = bz + w * (cz - bz);
    return;
  }
  const den = va + vb + vc;
  if (den === 0) { out[0] = ax; out[1] = ay; out[2] = az; return; }
  const v = vb / den, w = vc / den;
  out[0] = ax + abx * v + acx * w; out[1] = ay + aby * v + acy * w; out[2] = az + abz * v + acz * w;
}

/**
 * Border edges: undirected edges held by exactly one half-edge (half-edge 3f + k runs from
 * corner k to corner k+1), in ascending (min, max) vertex order, oriented as their half-edge.
 * @returns {{a: Int32Array, b: Int32Array, face: Int32Array}}
 */
function borderEdges(faces, nv) {
  const nh = faces.length;
  const cnt = new Int32Array(nv + 1);
  for (let h = 0; h < nh; h++) {
    const u = faces[h], w = faces[h - (h % 3) + ((h % 3) + 1) % 3];
    cnt[Math.min(u, w) + 1]++;
  }
  for (let i = 0; i < nv; i++) cnt[i + 1] += cnt[i];
  const fill = cnt.slice(0, nv);
  const hi = new Int32Array(nh);
  const he = new Int32Array(nh);
  for (let h = 0; h < nh; h++) {
    const u = faces[h], w = faces[h - (h % 3) + ((h % 3) + 1) % 3];
    const q = fill[Math.min(u, w)]++;
    hi[q] = Math.max(u, w); he[q] = h;
  }
  const a = [], b = [], face = [];
  for (let v = 0; v < nv; v++) {
    const lo = cnt[v], end = cnt[v + 1];
    for (let x = lo + 1; x < end; x++) { // by upper end, then half-edge (a stable sort)
      const kh = hi[x], kh2 = he[x];
      let y = x - 1;
      while (y >= lo && (hi[y] > kh || (hi[y] === kh && he[y] > kh2))) {
        hi[y + 1] = hi[y]; he[y + 1] = he[y]; y--;
      }
      hi[y + 1] = kh; he[y + 1] = kh2;
    }
    for (let x = lo; x < end;) {
      let y = x + 1;
      while (y < end && hi[y] === hi[x]) y++;
      if (y - x === 1) {
        const h = he[x];
        a.push(faces[h]); b.push(faces[h - (h % 3) + ((h % 3) + 1) % 3]); face.push((h / 3) | 0);
      }
      x = y;
    }
  }
  return { a: Int32Array.from(a), b: Int32Array.from(b), face: Int32Array.from(face) };
}

/**
 * Faces by centroid in a hashed uniform grid with cells of the query radius r = radius + the
 * largest distance from a face's centroid to its corners.
 */
class FaceGrid {
  constructor(x, faces, radius) {
    const nf = faces.length / 3;
    const cen = new Float64Array(3 * nf);
    let rmax = 0;
    for (let f = 0; f < nf; f++) {
      const i = 3 * faces[3 * f], j = 3 * faces[3 * f + 1], k = 3 * faces[3 * f + 2];
      for (let c = 0; c < 3; c++) cen[3 * f + c] = ((x[i + c] + x[j + c]) + x[k + c]) / 3;
      for (let t = 0; t < 3; t++) {
        const v = 3 * faces[3 * f + t];
        const dx = x[v] - cen[3 * f], dy = x[v + 1] - cen[3 * f + 1], dz = x[v + 2] - cen[3 * f + 2];
        const r = Math.sqrt((dx * dx + dy * dy) + dz * dz);
        if (r > rmax) rmax = r;
      }
    }
    let extent = 0;
    for (let i = 0; i < x.length; i++) extent = Math.max(extent, Math.abs(x[i]));
    this.r = radius + rmax;
    // Cells of the query radius, but at most 2^40 per coordinate unit of the extent, so that
    // cell coordinates stay exact integers however small the faces are.
    this.cell = Math.max(this.r, extent * 2 ** -40) || 1;
    let size = 1;
    while (size < 2 * nf) size *= 2;
    this.mask = size - 1;
    const key = new Int32Array(nf);
    const start = new Int32Array(size + 1);
    for (let f = 0; f < nf; f++) {
      key[f] = this.hash(this.coord(cen[3 * f]), this.coord(cen[3 * f + 1]), this.coord(cen[3 * f + 2]));
      start[key[f] + 1]++;
    }
    for (let s = 0; s < size; s++) start[s + 1] += start[s];
    const fill = start.slice(0, size);
    const items = new Int32Array(nf);
    for (let f = 0; f < nf; f++) items[fill[key[f]]++] = f;
    this.cen = cen;
    this.start = start;
    this.items = items;
    this.stamp = new Int32Array(nf).fill(-1);
    this.query_id = 0;
    this.out = new Int32Array(64);
  }

  coord(v) { return Math.floor(v / this.cell); }

  hash(ix, iy, iz) {
    return (Math.imul(ix, 73856093) ^ Math.imul(iy, 19349663) ^ Math.imul(iz, 83492791)) & this.mask;
  }

  /** Faces whose centroid is within r of (px, py, pz), ascending; returns their count (in out). */
  near(px, py, pz) {
    const r = this.r, r2 = r * r, cen = this.cen, stamp = this.stamp, items = this.items;
    const id = this.query_id++;
    const x0 = this.coord(px - r), x1 = this.coord(px + r);
    const y0 = this.coord(py - r), y1 = this.coord(py + r);
    const z0 = this.coord(pz - r), z1 = this.coord(pz + r);
    let m = 0;
    for (let ix = x0; ix <= x1; ix++) {
      for (let iy = y0; iy <= y1; iy++) {
        for (let iz = z0; iz <= z1; iz++) {
          const s = this.hash(ix, iy, iz);
          for (let q = this.start[s], e = this.start[s + 1]; q < e; q++) {
            const f = items[q];
            if (stamp[f] === id) continue;
            stamp[f] = id;
            const dx = px - cen[3 * f], dy = py - cen[3 * f + 1], dz = pz - cen[3 * f + 2];
            if ((dx * dx + dy * dy) + dz * dz <= r2) {
              if (m === this.out.length) {
                const bigger = new Int32Array(2 * m);
                bigger.set(this.out);
                this.out = bigger;
              }
              this.out[m++] = f;
            }
          }
        }
      }
    }
    this.out.subarray(0, m).sort();
    return m;
  }
}

/**
 * Nearest face among cand[0 … m-1] with no marked vertex: sets best = [face or -1, distance
 * (Infinity if none)] and the closest point in pt (p itself if none); the first face wins a tie.
 */
function nearestFace(px, py, pz, cand, m, faces, x, mark, pt, best) {
  let bf = -1, bd = Infinity;
  pt[0] = px; pt[1] = py; pt[2] = pz;
  for (let q = 0; q < m; q++) {
    const f = cand[q];
    const a = faces[3 * f], b = faces[3 * f + 1], c = faces[3 * f + 2];
    if (mark[a] || mark[b] || mark[c]) continue;
    closestOnTriangle(px, py, pz, x[3 * a], x[3 * a + 1], x[3 * a + 2], x[3 * b], x[3 * b + 1],
      x[3 * b + 2], x[3 * c], x[3 * c + 1], x[3 * c + 2], TMP);
    const dx = TMP[0] - px, dy = TMP[1] - py, dz = TMP[2] - pz;
    const d = Math.sqrt((dx * dx + dy * dy) + dz * dz);
    if (d < bd) { bd = d; bf = f; pt[0] = TMP[0]; pt[1] = TMP[1]; pt[2] = TMP[2]; }
  }
  best[0] = bf; best[1] = bd;
}
const TMP = new Float64Array(3);

/** Set mark on v and its one-ring (the local set of §8.2). */
function markLocal(ring, v, mark, value) {
  mark[v] = value;
  for (let q = ring.ptr[v]; q < ring.ptr[v + 1]; q++) mark[ring.idx[q]] = value;
}

/**
 * docs/format.md §8.2: close the seams of a decoded `seams = 1` mesh.
 *
 * @param {Float64Array} positions  3·n unit-frame positions (not modified)
 * @param {Uint32Array} faces  3·F vertex indices (not modified)
 * @returns {{positions: Float64Array, faces: Uint32Array}} the input vertices (seam vertices
 *   moved) then the stitching's new vertices; the kept faces in order, then the fans
 */
export function closeSeams(positions, faces) {
  const nv = positions.length / 3, nf = faces.length / 3;
  if (!Number.isInteger(nv) || !Number.isInteger(nf)) {
    throw new TypeError('closeSeams needs 3 coordinates per vertex and 3 indices per face');
  }
  for (let t = 0; t < faces.length; t++) {
    if (!(faces[t] < nv)) throw new RangeError(`face index ${faces[t]} is not below the ${nv} vertices`);
  }
  const x = Float64Array.from(positions);
  const f = Uint32Array.from(faces);
  if (nf === 0) return { positions: x, faces: f };
  const first = new Float64Array(nf);
  for (let t = 0; t < nf; t++) {
    const i = 3 * f[3 * t], j = 3 * f[3 * t + 1];
    const dx = x[i] - x[j], dy = x[i + 1] - x[j + 1], dz = x[i + 2] - x[j + 2];
    first[t] = Math.sqrt((dx * dx + dy * dy) + dz * dz);
  }
  const h = pairwiseSum(first, 0, nf) / nf;
  if (!(h > 0)) return { positions: x, faces: f };
  return closeCracks(x, f, SEAM_TOLERANCE * h);
}

/** close_cracks(x, f, tol) with the default CrackConfig; x is modified in place. */
function closeCracks(x, f, tol) {
  const nv = x.length / 3;
  const border = borderEdges(f, nv);
  const isBorder = new Uint8Array(nv);
  for (let e = 0; e < border.a.length; e++) { isBorder[border.a[e]] = 1; isBorder[border.b[e]] = 1; }
  const bverts = [];
  for (let v = 0; v < nv; v++) if (isBorder[v]) bverts.push(v);
  if (bverts.length === 0) return { positions: x, faces: f };
  const ring = oneRing(f, nv);
  const mark = new Uint8Array(nv);
  const nb = bverts.length;
  const bx = new Float64Array(3 * nb);
  const dist = new Float64Array(nb);
  const tmov = new Uint8Array(nb);
  const onSheet = new Uint8Array(nv);
  const pt = new Float64Array(3);
  const best = [0, 0];

  for (let it = 0; it <= ITERATIONS; it++) {
    const grid = new FaceGrid(x, f, tol);
    let anyHit = false;
    for (let i = 0; i < nb; i++) {
      const v = bverts[i];
      const px = x[3 * v], py = x[3 * v + 1], pz = x[3 * v + 2];
      const m = grid.near(px, py, pz);
      markLocal(ring, v, mark, 1);
      nearestFace(px, py, pz, grid.out, m, f, x, mark, pt, best);
      markLocal(ring, v, mark, 0);
      bx[3 * i] = pt[0]; bx[3 * i + 1] = pt[1]; bx[3 * i + 2] = pt[2];
      dist[i] = best[1];
      const bf = best[0];
      tmov[i] = bf >= 0 && (isBorder[f[3 * bf]] || isBorder[f[3 * bf + 1]] || isBorder[f[3 * bf + 2]]) ? 1 : 0;
      if (best[1] <= tol) anyHit = true;
    }
    if (it === ITERATIONS || !anyHit) {
      for (let i = 0; i < nb; i++) {
        onSheet[bverts[i]] = dist[i] <= tol && !tmov[i] && dist[i] <= 1e-9 * tol ? 1 : 0;
      }
      break;
    }
    for (let i = 0; i < nb; i++) {
      if (!(dist[i] <= tol)) continue;
      const s = tmov[i] ? 0.5 : 1.0;
      const v = bverts[i];
      for (let c = 0; c < 3; c++) x[3 * v + c] = x[3 * v + c] + s * (bx[3 * i + c] - x[3 * v + c]);
    }
  }
  return stitch(x, f, border, onSheet, ring, tol);
}

/** Fan border faces whose edge lies on a foreign sheet, with a vertex at each face change. */
function stitch(x, f, border, onSheet, ring, tol) {
  const nv = x.length / 3, nf = f.length / 3;
  let sel = [];
  for (let e = 0; e < border.a.length; e++) if (onSheet[border.a[e]] && onSheet[border.b[e]]) sel.push(e);
  const perFace = new Int32Array(nf);
  for (const e of sel) perFace[border.face[e]]++;
  sel = sel.filter((e) => perFace[border.face[e]] === 1);
  if (sel.length === 0) return { positions: x, faces: f };
  const ne = sel.length;
  const length = new Float64Array(ne);
  let lmax = -Infinity;
  for (let s = 0; s < ne; s++) {
    const a = 3 * border.a[sel[s]], b = 3 * border.b[sel[s]];
    const dx = x[b] - x[a], dy = x[b + 1] - x[a + 1], dz = x[b + 2] - x[a + 2];
    length[s] = Math.sqrt((dx * dx + dy * dy) + dz * dz);
    if (length[s] > lmax) lmax = length[s];
  }
  const grid = new FaceGrid(x, f, tol + 0.5 * lmax);
  // h_med: the median of the 3F edge lengths |x[f_k] - x[f_(k-1)]|.
  const el = new Float64Array(3 * nf);
  for (let t = 0; t < nf; t++) {
    for (let k = 0; k < 3; k++) {
      const i = 3 * f[3 * t + k], j = 3 * f[3 * t + (k + 2) % 3];
      const dx = x[i] - x[j], dy = x[i + 1] - x[j + 1], dz = x[i + 2] - x[j + 2];
      el[3 * t + k] = Math.sqrt((dx * dx + dy * dy) + dz * dz);
    }
  }
  el.sort();
  const mid3 = el.length >> 1;
  const hMed = el.length % 2 ? el[mid3] : (el[mid3 - 1] + el[mid3]) / 2;
  const samples = new Int32Array(ne);
  let cap = 0;
  for (let s = 0; s < ne; s++) {
    samples[s] = Math.min(256, Math.max(4, Math.ceil(4 * length[s] / Math.max(hMed, 1e-300))));
    cap += 4 * samples[s];
  }
  const mark = new Uint8Array(nv);
  const pt = new Float64Array(3);
  const best = [0, 0];
  const pts = [];
  const count = new Int32Array(ne);
  for (let s = 0; s < ne; s++) {
    const va = border.a[sel[s]], vb = border.b[sel[s]];
    markLocal(ring, va, mark, 1);
    markLocal(ring, vb, mark, 1);
    const p0x = x[3 * va], p0y = x[3 * va + 1], p0z = x[3 * va + 2];
    const dx = x[3 * vb] - p0x, dy = x[3 * vb + 1] - p0y, dz = x[3 * vb + 2] - p0z;
    const m = grid.near((p0x + x[3 * vb]) / 2, (p0y + x[3 * vb + 1]) / 2, (p0z + x[3 * vb + 2]) / 2);
    const cand = grid.out;
    const faceAt = (t) => {
      nearestFace(p0x + t * dx, p0y + t * dy, p0z + t * dz, cand, m, f, x, mark, pt, best);
      return best[0];
    };
    const n = samples[s];
    let fprev = faceAt(0);
    let dprev = best[1];
    let tprev = 0;
    for (let i = 1; i <= n; i++) {
      const tc = i / n;
      const fc = faceAt(tc);
      const dc = best[1];
      if (fc >= 0 && fprev >= 0 && dc <= tol && dprev <= tol) {
        let a0 = tprev, fa = fprev;
        for (let rep = 0; rep < MAX_CHANGES; rep++) {
          if (fa === fc || pts.length / 3 >= cap) break;
          let lo = a0, hi = tc;
          for (let b = 0; b < BISECTIONS; b++) {
            const mid = 0.5 * (lo + hi);
            if (faceAt(mid) === fa) lo = mid; else hi = mid;
          }
          const fb = faceAt(hi);
          pts.push(pt[0], pt[1], pt[2]);
          count[s]++;
          fa = fb;
          a0 = hi;
        }
      }
      fprev = fc;
      dprev = dc;
      tprev = tc;
    }
    markLocal(ring, va, mark, 0);
    markLocal(ring, vb, mark, 0);
  }
  let added = 0, fans = 0, fanned = 0;
  const drop = new Uint8Array(nf);
  for (let s = 0; s < ne; s++) {
    if (count[s] > 0) { added += count[s]; fans += count[s] + 1; fanned++; drop[border.face[sel[s]]] = 1; }
  }
  if (added === 0) return { positions: x, faces: f };
  const outX = new Float64Array(x.length + pts.length);
  outX.set(x);
  outX.set(pts, x.length);
  const outF = new Uint32Array(3 * (nf - fanned + fans));
  let q = 0;
  for (let t = 0; t < nf; t++) {
    if (drop[t]) continue;
    outF[q++] = f[3 * t]; outF[q++] = f[3 * t + 1]; outF[q++] = f[3 * t + 2];
  }
  let next = nv;
  for (let s = 0; s < ne; s++) {
    if (count[s] === 0) continue;
    const e = sel[s], t = border.face[e];
    const a = border.a[e], b = border.b[e];
    const c = f[3 * t] + f[3 * t + 1] + f[3 * t + 2] - a - b;
    let prev = a;
    for (let i = 0; i <= count[s]; i++) {
      const cur = i < count[s] ? next++ : b;
      outF[q++] = prev; outF[q++] = cur; outF[q++] = c;
      prev = cur;
    }
  }
  return { positions: outX, faces: outF };
}
