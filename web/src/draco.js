// The Draco mesh decoder (docs/format.md §3.2): draco3d 1.5.7's WebAssembly decoder, loaded once
// per process. In node it is the `draco3d` package; in a browser (web/ served as the HTTP root)
// its files are fetched from ../node_modules/draco3d/ relative to this module. The decoded
// order is Draco's own: faces from GetTrianglesUInt32Array, positions (float32, widened to
// binary64 exactly) from GetAttributeDataArrayForAllPoints.

import { CorruptFileError } from './errors.js';

let modulePromise = null;

const isNode = typeof process === 'object' && process !== null &&
  typeof process.versions === 'object' && process.versions !== null &&
  typeof process.versions.node === 'string' && typeof window === 'undefined';

async function loadNode() {
  const mod = await import('draco3d');
  const draco3d = mod.default ?? mod;
  return draco3d.createDecoderModule({});
}

async function loadBrowser() {
  const dir = new URL('../node_modules/draco3d/', import.meta.url);
  const [jsText, wasm] = await Promise.all([
    fetch(new URL('draco_decoder_nodejs.js', dir)).then((r) => {
      if (!r.ok) throw new Error(`cannot load the Draco decoder from ${r.url} (HTTP ${r.status})`);
      return r.text();
    }),
    fetch(new URL('draco_decoder.wasm', dir)).then((r) => {
      if (!r.ok) throw new Error(`cannot load the Draco decoder from ${r.url} (HTTP ${r.status})`);
      return r.arrayBuffer();
    }),
  ]);
  // The file is a UMD script: evaluate it with a local `module` to receive its factory.
  const module = { exports: {} };
  new Function('module', 'exports', jsText)(module, module.exports);
  const factory = module.exports;
  return factory({ wasmBinary: wasm });
}

/** The initialized draco3d decoder module (cached). */
export function dracoModule() {
  if (modulePromise === null) {
    modulePromise = (isNode ? loadNode() : loadBrowser()).catch((e) => {
      modulePromise = null;
      throw e;
    });
  }
  return modulePromise;
}

/**
 * Decode a Draco triangle mesh.
 * @param {Uint8Array} bytes  the Draco bitstream
 * @returns {Promise<{positions: Float64Array, faces: Uint32Array, vertexCount: number,
 *   faceCount: number}>}
 */
export async function decodeDraco(bytes) {
  const draco = await dracoModule();
  return decodeDracoWith(draco, bytes);
}

/** decodeDraco with an already loaded module (synchronous). */
export function decodeDracoWith(draco, bytes) {
  const decoder = new draco.Decoder();
  if (decoder.GetEncodedGeometryType(bytes) !== draco.TRIANGULAR_MESH) {
    draco.destroy(decoder);
    throw new CorruptFileError(bytes.length >= 8 && bytes[7] === 0
      ? 'the Draco data holds a point cloud, not a triangle mesh'
      : 'BASE_MESH is not a Draco triangle mesh bitstream');
  }
  const mesh = new draco.Mesh();
  let ptr = 0;
  try {
    const status = decoder.DecodeArrayToMesh(bytes, bytes.length, mesh);
    if (!status.ok() || mesh.ptr === 0) {
      throw new CorruptFileError(`BASE_MESH does not decode as Draco: ${status.error_msg()}`);
    }
    const nf = mesh.num_faces();
    const nv = mesh.num_points();
    if (nf === 0 || nv === 0) throw new CorruptFileError('the Draco mesh has no faces');
    const id = decoder.GetAttributeId(mesh, draco.POSITION);
    if (id < 0) throw new CorruptFileError('the Draco mesh has no POSITION attribute');
    const att = decoder.GetAttribute(mesh, id);
    const nc = att.num_components();
    if (nc !== 3) throw new CorruptFileError(`the Draco POSITION attribute has ${nc} components, not 3`);
    // faces
    const fBytes = nf * 3 * 4;
    ptr = draco._malloc(fBytes);
    if (!decoder.GetTrianglesUInt32Array(mesh, fBytes, ptr)) {
      throw new CorruptFileError('the Draco faces cannot be read');
    }
    const faces = new Uint32Array(draco.HEAPF32.buffer, ptr, nf * 3).slice();
    draco._free(ptr);
    ptr = 0;
    // positions
    const pBytes = nv * 3 * 4;
    ptr = draco._malloc(pBytes);
    if (!decoder.GetAttributeDataArrayForAllPoints(mesh, att, draco.DT_FLOAT32, pBytes, ptr)) {
      throw new CorruptFileError('the Draco positions cannot be read');
    }
    const f32 = new Float32Array(draco.HEAPF32.buffer, ptr, nv * 3);
    const positions = new Float64Array(nv * 3);
    for (let i = 0; i < positions.length; i++) positions[i] = f32[i];
    draco._free(ptr);
    ptr = 0;
    return { positions, faces, vertexCount: nv, faceCount: nf };
  } finally {
    if (ptr) draco._free(ptr);
    draco.destroy(mesh);
    draco.destroy(decoder);
  }
}
