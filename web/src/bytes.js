// Bounds-checked little-endian reader of the .nmc primitives (docs/format.md §1): u8, u16, u32,
// f32, f64, varint (unsigned LEB128, at most 10 bytes), svarint (zigzag) and blob.

import { CorruptFileError } from './errors.js';

const U64_MAX = (1n << 64n) - 1n;

export class Reader {
  /**
   * @param {Uint8Array} bytes
   * @param {string} what  name of the structure, for messages
   * @param {Function} error  NmcError subclass thrown when the data ends early
   */
  constructor(bytes, what = 'data', error = CorruptFileError, start = 0, end = bytes.length) {
    this.b = bytes;
    this.pos = start;
    this.end = end;
    this.what = what;
    this.error = error;
    this.dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  }

  get remaining() {
    return this.end - this.pos;
  }

  need(n) {
    if (n < 0 || n > this.end - this.pos) {
      throw new this.error(`${this.what} ends early: needs ${n} more bytes at offset ` +
        `${this.pos}, ${this.end - this.pos} left; the file is truncated or corrupt`);
    }
  }

  u8() { this.need(1); return this.b[this.pos++]; }
  u16() { this.need(2); const v = this.dv.getUint16(this.pos, true); this.pos += 2; return v; }
  u32() { this.need(4); const v = this.dv.getUint32(this.pos, true); this.pos += 4; return v; }
  f32() { this.need(4); const v = this.dv.getFloat32(this.pos, true); this.pos += 4; return v; }
  f64() { this.need(8); const v = this.dv.getFloat64(this.pos, true); this.pos += 8; return v; }

  /** `n` bytes as a view (no copy). */
  bytes(n) {
    this.need(n);
    const out = this.b.subarray(this.pos, this.pos + n);
    this.pos += n;
    return out;
  }

  /**
   * Unsigned LEB128 of at most `maxBytes` bytes whose value must not exceed `maxValue`
   * (a Number or BigInt). Returns a Number (exact up to 2^53; larger values are only compared).
   */
  varint(maxValue = U64_MAX, name = 'value', maxBytes = 10) {
    let v = 0;
    let mul = 1;
    for (let i = 0; i < maxBytes; i++) {
      const b = this.u8();
      if (i >= 7) return this._longVarint(i, maxValue, name, maxBytes, b);
      v += (b & 0x7f) * mul;
      mul *= 128;
      if (b < 0x80) {
        if (v > maxValue) this._tooLarge(name, v, maxValue);
        return v;
      }
    }
    throw new CorruptFileError(`${this.what}: varint ${name} is longer than ${maxBytes} bytes`);
  }

  _longVarint(i, maxValue, name, maxBytes, b) {
    // bytes 0..i-1 are already consumed; recompute exactly with BigInt
    let p = this.pos - 1 - i;
    let v = 0n;
    for (let k = 0; k < i; k++) v |= BigInt(this.b[p + k] & 0x7f) << BigInt(7 * k);
    let k = i;
    for (;;) {
      v |= BigInt(b & 0x7f) << BigInt(7 * k);
      if (b < 0x80) break;
      k++;
      if (k >= maxBytes) {
        throw new CorruptFileError(`${this.what}: varint ${name} is longer than ${maxBytes} bytes`);
      }
      b = this.u8();
    }
    if (v > BigInt(maxValue)) this._tooLarge(name, v, maxValue);
    this.lastBig = v;
    return Number(v);
  }

  _tooLarge(name, v, maxValue) {
    throw new CorruptFileError(`${this.what}: ${name} = ${v} exceeds its limit ${maxValue}; ` +
      'the file is corrupt');
  }

  /** Zigzag varint; |value| must not exceed `limit`. */
  svarint(limit = 2 ** 63, name = 'value') {
    const z = this.varint(U64_MAX, name);
    let v;
    if (z <= Number.MAX_SAFE_INTEGER) {
      v = z % 2 === 0 ? z / 2 : -(z + 1) / 2;
    } else {
      const big = this.lastBig;
      v = Number(big & 1n ? -((big + 1n) >> 1n) : big >> 1n);
    }
    if (Math.abs(v) > limit) {
      throw new CorruptFileError(`${this.what}: ${name} = ${v} is outside +-${limit}`);
    }
    return v;
  }

  /** varint length (at most `maxSize`), then that many bytes. */
  blob(maxSize, name = 'blob') {
    const n = this.varint(maxSize, `length of ${name}`);
    return this.bytes(n);
  }
}

/** Strict UTF-8 decoding; null when the bytes are not UTF-8. */
const utf8 = new TextDecoder('utf-8', { fatal: true, ignoreBOM: true });
export function decodeUtf8(bytes) {
  try {
    return utf8.decode(bytes);
  } catch {
    return null;
  }
}
