// The .nmc container (docs/format.md §2, §8.1): preamble, header block with its key/value area,
// CRC-checked sections; also the prefix reading of a partial decode (§8.1 DecodePartial).

import { Reader, decodeUtf8 } from './bytes.js';
import { crc32 } from './crc32.js';
import {
  ChecksumError, CorruptFileError, NotAnNMCFileError, TruncatedFileError,
  UnsupportedVersionError,
} from './errors.js';

export const FORMAT_VERSION = [1, 6];
export const PREAMBLE_SIZE = 18;
export const FRAMING_SIZE = 10;
const MAX_HEADER_SIZE = 1 << 20;
const MAX_SECTIONS = 256;
const MAX_KV_ENTRIES = 1024;
const MAX_KEY_LENGTH = 255;

export const CodecKind = { NEURAL_FIELD: 1, WAVELET: 2, DRACO: 3, FULLRES: 4 };
export const CODEC_NAMES = { 1: 'neural', 2: 'wavelet', 3: 'draco', 4: 'fullres' };
export const SectionId = { BASE_MESH: 1, WEIGHTS: 2, QUANT_PARAMS: 3, METADATA: 4, DISPLACEMENTS: 5, GEOMETRY: 6 };
export const SECTION_NAMES = { 1: 'BASE_MESH', 2: 'WEIGHTS', 3: 'QUANT_PARAMS', 4: 'METADATA', 5: 'DISPLACEMENTS', 6: 'GEOMETRY' };
export const BaseMeshCoding = { NONE: 0, DRACO: 1, RAW_F32: 2, RAW_F64: 3, PREDICTIVE: 4, VALENCE: 5 };
export const ValueType = { INT: 0, FLOAT: 1, STR: 2, BYTES: 3 };

export function sectionName(id) {
  return SECTION_NAMES[id] ?? `SECTION_${id}`;
}

function hex32(v) {
  return '0x' + (v >>> 0).toString(16).padStart(8, '0');
}

/** Byte-wise comparison of two Uint8Arrays (-1, 0, 1). */
function compareBytes(a, b) {
  const n = Math.min(a.length, b.length);
  for (let i = 0; i < n; i++) if (a[i] !== b[i]) return a[i] < b[i] ? -1 : 1;
  return a.length === b.length ? 0 : a.length < b.length ? -1 : 1;
}

/**
 * Parse a header block (§2.2).
 * @returns {{codec, subdivisions, peFrequencies, layers, width, ringLayers, activation,
 *   weightBits, center: number[], scale, baseMeshCoding, baseMeshBits, extra: Object}}
 */
export function parseHeaderBlock(block, minor) {
  const r = new Reader(block, 'header block', CorruptFileError);
  r.need(45);
  const dv = r.dv;
  const h = {
    codec: dv.getUint8(0),
    subdivisions: dv.getUint8(1),
    peFrequencies: dv.getUint8(2),
    layers: dv.getUint16(3, true),
    width: dv.getUint16(5, true),
    ringLayers: dv.getUint16(7, true),
    activation: dv.getUint8(9),
    weightBits: dv.getUint8(10),
    center: [dv.getFloat64(11, true), dv.getFloat64(19, true), dv.getFloat64(27, true)],
    scale: dv.getFloat64(35, true),
    baseMeshCoding: dv.getUint8(43),
    baseMeshBits: dv.getUint8(44),
    extra: {},
  };
  r.pos = 45;
  if (!(h.codec >= 1 && h.codec <= 4)) {
    throw new CorruptFileError(`header: ${h.codec} is not a valid CodecKind; the file is corrupt`);
  }
  if (h.activation > 6) {
    throw new CorruptFileError(`header: ${h.activation} is not a valid ActivationId; the file is corrupt`);
  }
  if (h.baseMeshCoding > 5) {
    throw new CorruptFileError(`header: ${h.baseMeshCoding} is not a valid BaseMeshCoding; the file is corrupt`);
  }
  if (h.baseMeshCoding === 4 && minor < 4) {
    throw new CorruptFileError(`header: base-mesh coding PREDICTIVE in a format 1.${minor} file (it needs 1.4); the file is corrupt`);
  }
  if (h.baseMeshCoding === 5 && minor < 6) {
    throw new CorruptFileError(`header: base-mesh coding VALENCE in a format 1.${minor} file (it needs 1.6); the file is corrupt`);
  }
  if (!h.center.every(Number.isFinite) || !(Number.isFinite(h.scale) && h.scale > 0)) {
    throw new CorruptFileError(`header: normalization center=${h.center}, scale=${h.scale} ` +
      'is not finite/positive');
  }
  const nkv = r.varint(Math.min(MAX_KV_ENTRIES, r.remaining), 'key/value count');
  let prev = null;
  for (let i = 0; i < nkv; i++) {
    const kb = r.blob(MAX_KEY_LENGTH, 'key');
    const key = decodeUtf8(kb);
    if (key === null) throw new CorruptFileError('header: a key/value key is not UTF-8');
    if (kb.length === 0 || (prev !== null && compareBytes(kb, prev) <= 0)) {
      throw new CorruptFileError(`header: key/value keys must be non-empty, unique and sorted (got ${JSON.stringify(key)})`);
    }
    prev = kb;
    const t = r.u8();
    let v;
    if (t === ValueType.INT) v = r.svarint(2 ** 63, `value of '${key}'`);
    else if (t === ValueType.FLOAT) v = { float: r.f64() };
    else if (t === ValueType.STR) {
      v = decodeUtf8(r.blob(r.remaining, `value of '${key}'`));
      if (v === null) throw new CorruptFileError(`header: value of '${key}' is not UTF-8`);
    } else if (t === ValueType.BYTES) v = r.blob(r.remaining, `value of '${key}'`).slice();
    else throw new CorruptFileError(`header: unknown value type ${t} for key '${key}'`);
    h.extra[key] = v;
  }
  if (r.remaining && minor <= FORMAT_VERSION[1]) {
    throw new CorruptFileError(`header block has ${r.remaining} unexplained trailing bytes`);
  }
  return h;
}

/**
 * Read the container (§8.1). Options: `verify` (check section CRCs), `partial` (the data may
 * be a prefix: stop at the section the data ends in).
 * @param {Uint8Array} data
 * @returns {{version: number[], header, headerSize, fileSize, sections: {id, name, offset,
 *   size, crc, payload: Uint8Array}[], complete: boolean,
 *   truncated: {id, payload: Uint8Array, offset} | null}}
 */
export function readContainer(data, { verify = true, partial = false } = {}) {
  const n = data.length;
  const magic = [0x4e, 0x4d, 0x43, 0x00];
  if (n < 4) {
    for (let i = 0; i < n; i++) {
      if (data[i] !== magic[i]) throw new NotAnNMCFileError("not an .nmc file: it does not start with the bytes 'NMC\\0'");
    }
    throw new TruncatedFileError(`file is only ${n} bytes long; an .nmc file has >= 18`);
  }
  for (let i = 0; i < 4; i++) {
    if (data[i] !== magic[i]) {
      throw new NotAnNMCFileError(`not an .nmc file: it starts with bytes ${Array.from(data.subarray(0, 4), (b) => b.toString(16).padStart(2, '0')).join(' ')}, expected 4e 4d 43 00 ("NMC\\0")`);
    }
  }
  if (n < PREAMBLE_SIZE) throw new TruncatedFileError(`file is only ${n} bytes long; the preamble alone has 18`);
  const dv = new DataView(data.buffer, data.byteOffset, data.byteLength);
  const major = data[4];
  const minor = data[5];
  const flags = dv.getUint16(6, true);
  const hsize = dv.getUint32(8, true);
  const nsec = dv.getUint16(12, true);
  const hcrc = dv.getUint32(14, true);
  if (major !== FORMAT_VERSION[0]) {
    throw new UnsupportedVersionError(`file has format version ${major}.${minor}; this decoder reads 1.x (up to ${FORMAT_VERSION.join('.')}): ` +
      (major > 1 ? 'use a newer decoder' : 'the file is corrupt'));
  }
  if (flags && minor <= FORMAT_VERSION[1]) {
    throw new CorruptFileError(`preamble flags 0x${flags.toString(16).padStart(4, '0')} are set; format ${FORMAT_VERSION.join('.')} defines none`);
  }
  if (hsize > MAX_HEADER_SIZE) throw new CorruptFileError(`header size ${hsize} exceeds the limit of ${MAX_HEADER_SIZE}`);
  if (nsec > MAX_SECTIONS) throw new CorruptFileError(`section count ${nsec} exceeds the limit of ${MAX_SECTIONS}`);
  if (PREAMBLE_SIZE + hsize > n) {
    throw new TruncatedFileError(`file ends inside the header: needs ${PREAMBLE_SIZE + hsize} bytes, has ${n}`);
  }
  const crc = crc32(data, crc32(data, 0, 0, 14), PREAMBLE_SIZE, PREAMBLE_SIZE + hsize);
  if (crc !== hcrc) {
    throw new ChecksumError(`header CRC32 mismatch (stored ${hex32(hcrc)}, computed ${hex32(crc)}): the file is corrupt`);
  }
  const header = parseHeaderBlock(data.subarray(PREAMBLE_SIZE, PREAMBLE_SIZE + hsize), minor);
  const out = {
    version: [major, minor], header, headerSize: hsize, fileSize: n, sections: [],
    complete: true, truncated: null,
  };
  let pos = PREAMBLE_SIZE + hsize;
  const seen = new Set();
  for (let i = 0; i < nsec; i++) {
    if (pos + FRAMING_SIZE > n) {
      if (partial) { out.complete = false; return out; }
      throw new TruncatedFileError(`file ends inside the framing of section ${i + 1} of ${nsec} (offset ${pos})`);
    }
    const id = dv.getUint16(pos, true);
    const size = dv.getUint32(pos + 2, true);
    const scrc = dv.getUint32(pos + 6, true);
    const start = pos + FRAMING_SIZE;
    if (size > n - start) {
      if (partial) {
        if (seen.has(id)) throw new CorruptFileError(`section id ${id} occurs twice`);
        out.complete = false;
        out.truncated = { id, payload: data.subarray(start), offset: start, size };
        return out;
      }
      throw new TruncatedFileError(`section ${sectionName(id)} announces ${size} bytes but only ${n - start} remain: the file is truncated`);
    }
    const payload = data.subarray(start, start + size);
    if (verify) {
      const c = crc32(data, crc32(data, 0, pos, pos + 6), start, start + size);
      if (c !== scrc) {
        throw new ChecksumError(`section ${sectionName(id)} CRC32 mismatch (stored ${hex32(scrc)}, computed ${hex32(c)}): the file is corrupt`);
      }
    }
    if (seen.has(id)) throw new CorruptFileError(`section id ${id} occurs twice`);
    seen.add(id);
    out.sections.push({ id, name: sectionName(id), offset: start, size, crc: scrc, payload });
    pos = start + size;
  }
  if (pos !== n) throw new CorruptFileError(`${n - pos} trailing bytes after the last section: the file is corrupt`);
  return out;
}

/** Payload of section `id`, or null. */
export function getSection(c, id) {
  for (const s of c.sections) if (s.id === id) return s.payload;
  return null;
}

/** Payload of a section the codec needs (CorruptFileError when missing). */
export function requireSection(c, id) {
  const p = getSection(c, id);
  if (p === null) throw new CorruptFileError(`the file has no ${sectionName(id)} section, which this codec needs`);
  return p;
}

/**
 * A typed key/value entry (§3.6): kind 'float' or 'int'; `def` undefined means required.
 * Returns the value or throws CorruptFileError.
 */
export function extraValue(extra, key, kind, def) {
  const v = extra[key];
  if (v === undefined) {
    if (def === undefined) throw new CorruptFileError(`header lacks the ${kind} entry '${key}'`);
    return def;
  }
  if (kind === 'float') {
    if (typeof v !== 'object' || v === null || !('float' in v)) throw new CorruptFileError(`header entry '${key}' is not a float`);
    if (!Number.isFinite(v.float)) throw new CorruptFileError(`header entry '${key}' is not finite`);
    return v.float;
  }
  if (typeof v !== 'number') throw new CorruptFileError(`header entry '${key}' is not a int`);
  return v;
}

/** Plain JSON-able view of the key/value area (FLOAT values as numbers, BYTES as hex). */
export function plainExtra(extra) {
  const out = {};
  for (const [k, v] of Object.entries(extra)) {
    if (v instanceof Uint8Array) out[k] = Array.from(v, (b) => b.toString(16).padStart(2, '0')).join('');
    else if (typeof v === 'object' && v !== null) out[k] = v.float;
    else out[k] = v;
  }
  return out;
}
