// Decoding a .nmc file (docs/format.md §8.1): the container, the base mesh (§3.1, §3.2), the
// subdivision (§5) and the codec's displacements (§6 wavelet, §7 neural), partial decoding of a
// prefix (§8.1 DecodePartial, §6.5) and the level of detail. Neural fields, seam closing, the
// full-resolution codec (§12) and the predictive base mesh (§3.7) are loaded with import() only
// when a file needs them.

import { Reader } from './bytes.js';
import {
  BaseMeshCoding, CODEC_NAMES, CodecKind, SectionId, extraValue, getSection, plainExtra,
  readContainer, requireSection,
} from './container.js';
import { decodeDraco } from './draco.js';
import { MAX_SYMBOLS, decodeSymbols } from './entropy.js';
import {
  ConfigError, CorruptFileError, TruncatedFileError, UnsupportedError,
} from './errors.js';
import { edges, subdivide, subdividedVertexCount } from './subdivide.js';
import { decodeCoefficients, displacements, levelTable } from './wavelet.js';

const MAX_DECODED_VERTICES = 1 << 23;
const MAX_VERTICES_PER_BYTE = 256;
const MAX_RAW_VERTICES = 2 ** 26;
const MAX_RAW_FACES = 2 ** 27;

export function toBytes(bytes) {
  if (bytes instanceof Uint8Array) return bytes;
  if (bytes instanceof ArrayBuffer) return new Uint8Array(bytes);
  if (ArrayBuffer.isView(bytes)) return new Uint8Array(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  throw new TypeError('decode() needs the file as a Uint8Array or ArrayBuffer');
}

// --- base mesh ----------------------------------------------------------------------------------

/** §3.1 raw layout. */
function decodeRaw(payload, coding) {
  const r = new Reader(payload, 'raw base mesh', CorruptFileError);
  const nv = r.u32(), nf = r.u32();
  if (nv > MAX_RAW_VERTICES || nf > MAX_RAW_FACES) {
    throw new CorruptFileError(`raw base mesh: ${nv} vertices / ${nf} faces exceed the limits`);
  }
  const vsz = coding === BaseMeshCoding.RAW_F32 ? 4 : 8;
  if (r.remaining !== nv * 3 * vsz + nf * 12) {
    throw new CorruptFileError(`raw base mesh: ${nv} vertices and ${nf} faces need ` +
      `${8 + nv * 3 * vsz + nf * 12} bytes, the section has ${payload.length}`);
  }
  const dv = r.dv;
  const positions = new Float64Array(3 * nv);
  let o = 8;
  for (let i = 0; i < 3 * nv; i++, o += vsz) {
    positions[i] = vsz === 4 ? dv.getFloat32(o, true) : dv.getFloat64(o, true);
  }
  const faces = new Uint32Array(3 * nf);
  for (let i = 0; i < 3 * nf; i++, o += 4) faces[i] = dv.getUint32(o, true);
  for (let i = 0; i < positions.length; i++) {
    if (!Number.isFinite(positions[i])) throw new CorruptFileError('raw base mesh: vertex coordinates are not finite');
  }
  for (let i = 0; i < faces.length; i++) {
    if (faces[i] >= nv) throw new CorruptFileError('raw base mesh: a face refers to a vertex that does not exist');
  }
  return { positions, faces };
}

/** The checked base mesh of a NEURAL_FIELD or WAVELET file. */
async function decodeBase(c) {
  const coding = c.header.baseMeshCoding;
  let m;
  if (coding === BaseMeshCoding.DRACO) m = await decodeDraco(requireSection(c, SectionId.BASE_MESH));
  else if (coding === BaseMeshCoding.RAW_F32) m = decodeRaw(requireSection(c, SectionId.BASE_MESH), coding);
  else if (coding === BaseMeshCoding.PREDICTIVE || coding === BaseMeshCoding.VALENCE) {
    const { decodePredictiveBase } = await import('./fullres.js');
    m = await decodePredictiveBase(requireSection(c, SectionId.BASE_MESH), c.header.baseMeshBits, coding);
  }
  else if (coding === BaseMeshCoding.RAW_F64) {
    throw new UnsupportedError('the base mesh is coded RAW_F64, which no nmc encoder writes and ' +
      'the reference decoder refuses (docs/format.md §3.1)');
  } else throw new CorruptFileError('unsupported base-mesh coding NONE');
  const nv = m.positions.length / 3;
  if (m.faces.length === 0) throw new CorruptFileError('BASE_MESH holds no faces');
  for (let i = 0; i < m.positions.length; i++) {
    if (!Number.isFinite(m.positions[i])) throw new CorruptFileError('BASE_MESH holds non-finite coordinates');
  }
  for (let i = 0; i < m.faces.length; i++) {
    if (m.faces[i] >= nv) throw new CorruptFileError('BASE_MESH face indices out of range');
  }
  return m;
}

// --- header fields ------------------------------------------------------------------------------

function seamsOf(extra) {
  return extraValue(extra, 'seams', 'int', 0);
}

/** §3.6 WAVELET entries, checked. */
function waveletFields(extra) {
  const w = {
    seams: seamsOf(extra),
    step: extraValue(extra, 'w.step', 'float'),
    lf: extraValue(extra, 'w.lf', 'float'),
    tf: extraValue(extra, 'w.tf', 'float'),
    frame: extraValue(extra, 'w.frame', 'int'),
    predict: extraValue(extra, 'w.p', 'float'),
    update: extraValue(extra, 'w.u', 'float'),
    deadzone: extraValue(extra, 'w.dz', 'float'),
    sub: extraValue(extra, 'w.sub', 'int', 0),
    rt: extraValue(extra, 'w.rt', 'float', null),
  };
  if (!(w.frame === 0 || w.frame === 1 || w.frame === 2)) throw new CorruptFileError(`unknown wavelet frame id ${w.frame}`);
  if (!(w.sub === 0 || w.sub === 1)) throw new CorruptFileError(`unknown wavelet subdivision scheme id ${w.sub}`);
  if (!(w.step > 0 && w.lf > 0 && w.tf > 0)) {
    throw new CorruptFileError('header holds an impossible wavelet configuration: step, level_factor and tangent_factor must be > 0');
  }
  if (!(w.deadzone >= 0 && w.deadzone <= 0.5)) {
    throw new CorruptFileError(`header holds an impossible wavelet configuration: deadzone must be in [0, 0.5], got ${w.deadzone}`);
  }
  return w;
}

/** §3.6 NEURAL_FIELD entries, checked. */
function neuralFields(extra) {
  const out = { seams: seamsOf(extra) };
  for (const k of ['f.cx', 'f.cy', 'f.cz', 'f.s', 'f.e', 'f.o']) out[k] = extraValue(extra, k, 'float');
  return out;
}

// --- neural field -------------------------------------------------------------------------------

/** §3.3 QUANT_PARAMS. */
function tensorParams(payload) {
  const r = new Reader(payload, 'QUANT_PARAMS section', CorruptFileError);
  const n = r.varint(Math.min(4096, r.remaining), 'tensor count');
  const out = [];
  let total = 0;
  for (let i = 0; i < n; i++) {
    const bits = r.u8();
    if (!(bits >= 2 && bits <= 16)) throw new CorruptFileError(`QUANT_PARAMS: tensor ${i} has bits=${bits}`);
    const ndim = r.u8();
    if (ndim > 8) throw new CorruptFileError(`QUANT_PARAMS: tensor ${i} has ${ndim} dimensions`);
    const shape = [];
    for (let d = 0; d < ndim; d++) shape.push(r.varint(MAX_SYMBOLS, 'dimension'));
    const zp = r.varint(2 ** bits - 1, 'zero point');
    const scale = r.f32();
    if (!(Number.isFinite(scale) && scale > 0)) throw new CorruptFileError(`QUANT_PARAMS: tensor ${i} has scale ${scale}`);
    let size = 1;
    for (const d of shape) size *= d;
    total += size;
    if (total > MAX_SYMBOLS) throw new CorruptFileError(`QUANT_PARAMS: tensors hold more than ${MAX_SYMBOLS} values`);
    out.push({ bits, shape, zp, scale, size });
  }
  if (r.remaining) throw new CorruptFileError(`QUANT_PARAMS: ${r.remaining} trailing bytes`);
  return out;
}

/** §7.1 the shapes of the network's tensors, in file order. */
function networkShapes(h) {
  const { peFrequencies: Q, layers: l, width: k, ringLayers: g } = h;
  const s = [];
  for (let i = 0; i < l; i++) s.push([k, i === 0 ? 6 * Q : k], [k]);
  for (let i = 0; i < l; i++) s.push([k], [k]);
  for (let j = 0; j < g; j++) s.push([k, j === 0 ? 6 * Q : k], [k]);
  for (let j = 0; j + 1 < g; j++) s.push([k], [k]);
  s.push([3, k], [3]);
  return s;
}

/** The dequantized tensors (§3.3, §7.1) of a NEURAL_FIELD file, checked against its header. */
function neuralTensors(c) {
  const h = c.header;
  if (!(h.activation >= 1 && h.activation <= 3)) {
    throw new CorruptFileError(`unsupported activation ${['NONE', 'RELU', 'SILU', 'GELU', 'SINE', 'TANH', 'LEAKY_RELU'][h.activation]}`);
  }
  if (h.layers < 1 || h.width < 1 || !(h.ringLayers <= h.layers) || !(h.peFrequencies >= 1 && h.peFrequencies <= 24)) {
    throw new CorruptFileError(`header describes an impossible network (${h.layers} layers of width ${h.width}, ` +
      `${h.ringLayers} ring layers, ${h.peFrequencies} frequencies)`);
  }
  if (h.width > 4096 || h.layers > 256) throw new CorruptFileError(`network ${h.layers}x${h.width} exceeds decoder limits`);
  const params = tensorParams(requireSection(c, SectionId.QUANT_PARAMS));
  let total = 0;
  for (const p of params) total += p.size;
  const weights = requireSection(c, SectionId.WEIGHTS);
  // the stream's symbol count (coder u8, n varint) must match before anything is allocated
  const head = new Reader(weights, 'entropy stream', CorruptFileError);
  head.u8();
  const count = head.varint(MAX_SYMBOLS, 'symbol count');
  if (count !== total) throw new CorruptFileError(`WEIGHTS holds ${count} values but QUANT_PARAMS describes ${total}`);
  const sym = decodeSymbols(weights);
  if (sym.length !== total) throw new CorruptFileError(`WEIGHTS holds ${sym.length} values but QUANT_PARAMS describes ${total}`);
  const tensors = [];
  let off = 0;
  params.forEach((p, i) => {
    const t = new Float32Array(p.size);
    const top = 2 ** p.bits - 1;
    for (let j = 0; j < p.size; j++) {
      const d = sym[off + j];
      const q = d + p.zp;
      if (q < 0 || q > top) throw new CorruptFileError(`WEIGHTS: tensor ${i} has values outside its ${p.bits}-bit range`);
      t[j] = d * p.scale; // f32(f64(q - zp) * f64(scale))
      if (!(Math.abs(t[j]) <= 2 ** 32)) throw new CorruptFileError(`QUANT_PARAMS: tensor ${i} dequantizes to a weight of magnitude ${Math.abs(t[j])} > 2^32 (scale ${p.scale}): corrupt`);
    }
    off += p.size;
    tensors.push(t);
  });
  const shapes = networkShapes(h);
  if (tensors.length !== shapes.length) throw new CorruptFileError(`WEIGHTS holds ${tensors.length} tensors, the network has ${shapes.length}`);
  for (let i = 0; i < shapes.length; i++) {
    const want = shapes[i], got = params[i].shape;
    if (want.length !== got.length || want.some((d, j) => d !== got[j])) {
      throw new CorruptFileError(`tensor ${i} has shape (${got.join(', ')}), expected (${want.join(', ')})`);
    }
  }
  return tensors;
}

/** import() of a module that decodes `what`; UnsupportedError when it cannot be loaded. */
async function optional(path, what) {
  let mod;
  try {
    mod = await import(path);
  } catch (e) {
    throw new UnsupportedError(`this decoder cannot decode ${what}: ${path.slice(2)} does not load (${e.message})`);
  }
  return mod;
}

// --- the decoder --------------------------------------------------------------------------------

function levelCheck(level, s) {
  if (level === undefined || level === null) return s;
  if (!Number.isInteger(level) || level < 0 || level > s) {
    throw new ConfigError(`level must be in 0..${s} for this file, got ${level}`);
  }
  return level;
}

/** DISPLACEMENTS bytes present in a truncated container (§8.1 DecodePartial). */
function prefixPayload(c) {
  const n = c.fileSize;
  if (c.version[0] === 1 && c.version[1] <= 1) {
    throw new TruncatedFileError(`the file is truncated (${n} bytes) and is of format ${c.version.join('.')}, ` +
      'whose wavelet coefficients have no partial levels (format 1.2 files have); get the whole file');
  }
  if (getSection(c, SectionId.BASE_MESH) === null) {
    throw new TruncatedFileError(`the file is truncated (${n} bytes) before its base mesh ends: no level can be decoded; get more of the file`);
  }
  const d = getSection(c, SectionId.DISPLACEMENTS);
  if (d !== null) return d;
  if (c.truncated === null || c.truncated.id !== SectionId.DISPLACEMENTS) {
    throw new TruncatedFileError(`the file is truncated (${n} bytes) before its wavelet coefficients begin: no level can be decoded; get more of the file`);
  }
  return c.truncated.payload;
}

/** The finest level whose coefficients a truncated container holds completely. */
function prefixLevel(c) {
  const data = prefixPayload(c);
  let table = [];
  try {
    table = levelTable(data, c.header.subdivisions + 1);
  } catch (e) {
    if (!(e instanceof CorruptFileError)) throw e;
  }
  const top = table.filter((t) => t.offset + t.size <= data.length).length - 1;
  if (top < 0) {
    throw new TruncatedFileError(`the file is truncated (${c.fileSize} bytes) before the coefficients of level 0 end: no level can be decoded; get more of the file`);
  }
  return top;
}

/**
 * Decode the surface codecs (NEURAL_FIELD, WAVELET) at `level`.
 * @returns {Promise<{positions, faces, level, codedLevel, levelSizes}>}
 */
async function decodeSurface(c, level, state) {
  const h = c.header;
  const s = h.subdivisions;
  level = levelCheck(level, s);
  const base = state.base ?? await decodeBase(c);
  state.base = base;
  const wavelet = h.codec === CodecKind.WAVELET;
  const fields = wavelet ? waveletFields(h.extra) : neuralFields(h.extra);
  if (s > 8) throw new CorruptFileError(`header asks for ${s} subdivisions; at most 8 are supported`);
  if (wavelet && fields.rt !== null) {
    if (c.version[1] < 5) {
      throw new CorruptFileError(`header entry 'w.rt' (adaptive finest level) in a format ${c.version.join('.')} file (it needs 1.5)`);
    }
    if (s < 1 || !(fields.rt >= 0)) {
      throw new CorruptFileError(`header entry 'w.rt' = ${fields.rt} needs at least one subdivision and a value >= 0`);
    }
  }
  let sub = state.sub;
  if (!sub) {
    const nv0 = base.positions.length / 3;
    const e0 = edges(base.faces, nv0);
    const nv = subdividedVertexCount(nv0, e0.ne, base.faces.length / 3, s);
    const limit = Math.min(MAX_DECODED_VERTICES, MAX_VERTICES_PER_BYTE * c.fileSize);
    if (nv > limit) {
      throw new CorruptFileError(`${base.faces.length / 3} base faces subdivided ${s} times give ${nv} vertices, ` +
        `more than this ${c.fileSize}-byte file can describe (limit ${limit}); the header is corrupt`);
    }
    sub = subdivide(base.positions, base.faces, s, wavelet && fields.sub === 1, e0);
    state.sub = sub;
  }
  const sizes = sub.levelSizes;
  const n = sizes[level];
  let d = state.d;
  let codedLevel = s;
  if (!d) {
    if (wavelet) {
      if (c.version[1] <= 1) {
        throw new UnsupportedError(`this wavelet file is of format ${c.version.join('.')}, whose coefficients are coded with ` +
          'constriction 0.5 (docs/format.md §3.5); this decoder reads the coefficients of format 1.2: decode it with the ' +
          'Python nmc package, or re-encode the mesh with nmc (format 1.2)');
      }
      const comps = fields.frame === 0 ? 1 : 3;
      let q;
      if (c.complete) {
        const r = decodeCoefficients(requireSection(c, SectionId.DISPLACEMENTS), sizes, comps);
        if (r.top !== sizes.length - 1) {
          throw new CorruptFileError(`the wavelet coefficient stream is truncated: level ${r.top + 1} of 0..${sizes.length - 1} is incomplete`);
        }
        q = r.q;
      } else {
        const r = decodeCoefficients(prefixPayload(c), sizes, comps);
        if (r.top < 0) {
          throw new TruncatedFileError('the truncated file does not hold the coefficients of level 0: no level can be decoded; get more of the file');
        }
        q = r.q;
        codedLevel = r.top;
      }
      d = displacements(q, comps, sub.positions, sub.faces, sizes, sub.parents, fields);
    } else {
      const tensors = neuralTensors(c);
      const { neuralDisplacements } = await optional('./neural.js', 'neural-field files');
      const extra = {};
      for (const k of ['f.cx', 'f.cy', 'f.cz', 'f.s', 'f.e', 'f.o']) extra[k] = fields[k];
      const nh = {
        peFrequencies: h.peFrequencies, layers: h.layers, width: h.width,
        ringLayers: h.ringLayers, activation: h.activation, extra,
      };
      d = neuralDisplacements(nh, tensors, sub.positions, sub.faces, sizes[s]);
    }
    state.d = d;
    state.codedLevel = codedLevel;
  }
  const p = sub.positions;
  const { center, scale } = h;
  const [c0, c1, c2] = center;
  const seams = fields.seams === 1;
  const refining = wavelet && fields.rt !== null && level === s;
  const unit = seams || refining; // the frame is applied after refining and closing seams
  let P = new Float64Array(3 * n);
  for (let i = 0; i < 3 * n; i += 3) {
    const x = p[i] + d[i], y = p[i + 1] + d[i + 1], z = p[i + 2] + d[i + 2];
    if (!(Number.isFinite(x) && Number.isFinite(y) && Number.isFinite(z))) {
      throw new CorruptFileError('the decoded vertices are not finite');
    }
    if (unit) {
      P[i] = x; P[i + 1] = y; P[i + 2] = z;
    } else { // unit frame -> input frame (binary64: divide, then add)
      P[i] = x / scale + c0; P[i + 1] = y / scale + c1; P[i + 2] = z / scale + c2;
    }
  }
  let faces = sub.levelFaces[level];
  if (refining) {
    const { refine } = await optional('./refine.js', 'files with an adaptive finest level (w.rt)');
    const r = refine(P, faces, sizes, sub.parents, fields.rt);
    P = r.positions;
    faces = r.faces;
  }
  if (seams) {
    const { closeSeams } = await optional('./seams.js', 'files with seams (seams = 1)');
    const r = closeSeams(P, faces);
    P = r.positions;
    faces = r.faces;
  }
  if (unit) {
    for (let i = 0; i < P.length; i += 3) {
      P[i] = P[i] / scale + c0;
      P[i + 1] = P[i + 1] / scale + c1;
      P[i + 2] = P[i + 2] / scale + c2;
    }
  }
  return { positions: P, faces, level, codedLevel: state.codedLevel, levelSizes: sizes.slice() };
}

/** DRACO and FULLRES files have a single level (0). */
function singleLevel(codec) {
  return codec === CodecKind.DRACO || codec === CodecKind.FULLRES;
}

async function decodeLevel(c, level, state) {
  if (singleLevel(c.header.codec)) {
    if (!(level === undefined || level === null || level === 0)) {
      throw new ConfigError(`a ${c.header.codec === CodecKind.DRACO ? 'DRACO' : 'FULLRES'}-coded file has a single level (0)`);
    }
    let m;
    if (c.header.codec === CodecKind.DRACO) m = await decodeDraco(requireSection(c, SectionId.BASE_MESH));
    else m = await (await optional('./fullres.js', 'full-resolution (FULLRES) files')).decodeFullres(c);
    return { positions: m.positions, faces: m.faces, level: 0, codedLevel: 0, levelSizes: [m.positions.length / 3] };
  }
  return decodeSurface(c, level, state);
}

function result(c, r, complete) {
  const h = c.header;
  return {
    positions: r.positions,
    faces: r.faces,
    vertexCount: r.positions.length / 3,
    faceCount: r.faces.length / 3,
    level: r.level,
    levels: singleLevel(h.codec) ? 0 : h.subdivisions,
    codedLevel: r.codedLevel,
    complete,
    codec: CODEC_NAMES[h.codec],
    version: c.version.slice(),
    levelSizes: r.levelSizes, // uniform levels; an adaptive finest level (w.rt) keeps fewer than levelSizes[s]
  };
}

/**
 * Decode an .nmc file (docs/format.md §8.1).
 * @param {Uint8Array|ArrayBuffer} bytes
 * @param {{level?: number, maxFaces?: number, partial?: boolean, fill?: boolean}} [opts]
 */
export async function decode(bytes, { level, maxFaces, partial = false, fill = false } = {}) {
  const data = toBytes(bytes);
  if (partial && maxFaces !== undefined && maxFaces !== null) throw new ConfigError('give partial or maxFaces, not both');
  if (maxFaces !== undefined && maxFaces !== null && level !== undefined && level !== null) {
    throw new ConfigError('give level or maxFaces, not both');
  }
  let c;
  try {
    c = readContainer(data, { verify: true, partial });
  } catch (e) {
    if (e instanceof TruncatedFileError && !partial) {
      throw new TruncatedFileError(`${e.message} (a truncated wavelet file of format 1.2 decodes to its complete levels with partial: true)`);
    }
    throw e;
  }
  const state = {};
  const h = c.header;
  const s = singleLevel(h.codec) ? 0 : h.subdivisions;
  if (partial) {
    if (level !== undefined && level !== null && !(Number.isInteger(level) && level >= 0 && level <= s)) {
      throw new ConfigError(`level must be in 0..${s} for this file, got ${level}`);
    }
    const want = level ?? s;
    if (c.complete) return result(c, await decodeLevel(c, want, state), true);
    if (h.codec !== CodecKind.WAVELET) {
      throw new TruncatedFileError(`the file is truncated (${data.length} bytes) and ${CODEC_NAMES[h.codec]} files have no ` +
        'partial levels (only wavelet files decode from a prefix); get the whole file');
    }
    const top = prefixLevel(c);
    const got = fill ? want : Math.min(want, top);
    return result(c, await decodeLevel(c, got, state), false);
  }
  if (maxFaces === undefined || maxFaces === null) return result(c, await decodeLevel(c, level, state), true);
  if (!(Number.isInteger(maxFaces) && maxFaces >= 1)) throw new ConfigError(`maxFaces must be an integer >= 1, got ${maxFaces}`);
  let lev = 0;
  if (!singleLevel(h.codec)) {
    state.base = await decodeBase(c);
    const f0 = state.base.faces.length / 3;
    while (lev < h.subdivisions && f0 * 4 ** (lev + 1) <= maxFaces) lev++;
    // an adaptive finest level may fit where the uniform one does not (it falls back below)
    if (lev === h.subdivisions - 1 && h.codec === CodecKind.WAVELET && h.extra['w.rt'] !== undefined) lev++;
    if (f0 > maxFaces) {
      throw new ConfigError(`level 0 of this file has ${f0} faces, more than maxFaces ${maxFaces}; give a larger maxFaces`);
    }
  }
  let r = await decodeLevel(c, lev, state);
  while (r.faces.length / 3 > maxFaces && lev > 0) { // closed seams may add a few faces
    lev--;
    r = await decodeLevel(c, lev, state);
  }
  if (r.faces.length / 3 > maxFaces) {
    throw new ConfigError(`the coarsest level of this file has ${r.faces.length / 3} faces, more than maxFaces ${maxFaces}`);
  }
  return result(c, r, true);
}

/** Header fields and section sizes, read without decoding any payload (§8.1 `nmc info`). */
export function info(bytes) {
  const data = toBytes(bytes);
  const c = readContainer(data, { verify: false });
  const h = c.header;
  return {
    version: c.version.slice(),
    codec: CODEC_NAMES[h.codec],
    subdivisions: h.subdivisions,
    header: { ...h, center: h.center.slice(), extra: plainExtra(h.extra) },
    sections: c.sections.map((s) => ({ id: s.id, name: s.name, size: s.size })),
    fileSize: data.length,
  };
}

/**
 * B_L of §3.5 for L = 0..s: bytes of the shortest prefix that decodes each level. Needs the
 * data up to the end of the DISPLACEMENTS level table; for files that are not progressive
 * (other codecs, formats 1.0/1.1, DISPLACEMENTS before BASE_MESH): [fileSize].
 */
export function levelPrefixes(bytes) {
  const data = toBytes(bytes);
  const c = readContainer(data, { verify: true, partial: true });
  const h = c.header;
  const ids = c.sections.map((s) => s.id);
  let offset;
  let payload;
  let ok;
  if (ids.includes(SectionId.DISPLACEMENTS)) {
    const sec = c.sections[ids.indexOf(SectionId.DISPLACEMENTS)];
    offset = sec.offset;
    payload = sec.payload;
    ok = ids.slice(0, ids.indexOf(SectionId.DISPLACEMENTS)).includes(SectionId.BASE_MESH);
  } else if (c.truncated && c.truncated.id === SectionId.DISPLACEMENTS) {
    offset = c.truncated.offset;
    payload = c.truncated.payload;
    ok = ids.includes(SectionId.BASE_MESH);
  } else if (c.complete) {
    return [data.length];
  } else {
    throw new TruncatedFileError('the data ends before the wavelet coefficients begin; give more of the file');
  }
  if (h.codec !== CodecKind.WAVELET || c.version[1] <= 1 || !ok) {
    if (!c.complete) throw new TruncatedFileError(`this file is not progressive; all ${data.length} bytes given are not the whole file`);
    return [data.length];
  }
  let table;
  try {
    table = levelTable(payload, h.subdivisions + 1);
  } catch (e) {
    if (e instanceof CorruptFileError && !c.complete) {
      throw new TruncatedFileError(`the data ends inside the level table of the wavelet coefficients; give at least ${offset + 8 * (h.subdivisions + 1)} bytes`);
    }
    throw e;
  }
  return table.map((t) => offset + t.offset + t.size);
}

