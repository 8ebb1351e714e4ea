// The nmc viewer: streams an .nmc file, decodes it in the page with the JavaScript decoder
// (../src/index.js) and draws each level of a progressive file as soon as its bytes are in
// (docs/format.md §3.5 "Prefixes": the first B_L bytes hold levels 0..L).
//
// URL parameters: file=URL of the .nmc file, original=URL of the original mesh in the layout of
// nmc.view.encode_mesh ("NMCM", u32 V, u32 F, f32[3V], u32[3F]), name=label. Without file= the
// page shows a drop zone (and a file picker) and decodes the dropped file the same way.
//
// State for tests and scripts: window.nmcViewer (see `state` below).

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);

const state = {
  status: 'idle', // idle | loading | ready | error
  name: null,
  codec: null,
  level: null, // level on screen
  levels: null, // finest level s of the file (0 for DRACO)
  vertexCount: 0,
  faceCount: 0,
  decodeMs: null, // decode time of the level on screen
  decodedBytes: null, // bytes the level on screen was decoded from
  levelsDrawn: [], // {level, bytes, bytesReceived, totalBytes, vertexCount, faceCount, decodeMs}
  prefixes: null, // B_0..B_s, or [fileSize] for a non-progressive file
  bytesReceived: 0,
  totalBytes: null,
  complete: false, // the whole file has arrived
  truncated: false, // the file ended before its finest level (B_s bytes)
  error: null,
  decodedIn: null, // 'worker' (decode-worker.js) or 'page' (no module worker could start)
  original: null, // {vertexCount, faceCount} when an original is shown
  setLevel: (lv) => showLevel(lv),
  setView: (azimuthDeg, elevationDeg) => setView(azimuthDeg, elevationDeg),
  openBytes: (bytes, name) => openStream(new Blob([bytes]).stream(), bytes.length, name),
};
window.nmcViewer = state;

let decoder = null; // the module ../src/index.js (levelPrefixes; decode where no worker runs)

async function loadDecoder() {
  if (!decoder) decoder = await import('../src/index.js');
  return decoder;
}

// decode() in a module worker (decode-worker.js); in this thread if the worker cannot start.
let worker = null;
let workerFailed = false;
const pending = new Map(); // request id -> {resolve, reject}
let nextId = 0;

function namedError({ name, message }) {
  const e = new Error(message);
  e.name = name;
  return e;
}

function startWorker() {
  if (worker || workerFailed) return worker;
  try {
    worker = new Worker(new URL('decode-worker.js', import.meta.url), { type: 'module' });
  } catch (e) {
    workerFailed = true;
    return null;
  }
  worker.onmessage = (e) => {
    const p = pending.get(e.data.id);
    pending.delete(e.data.id);
    if (!p) return;
    if (e.data.error) p.reject(namedError(e.data.error));
    else p.resolve({ res: e.data.result, ms: e.data.ms });
  };
  worker.onerror = (e) => { // the worker module did not load: decode in this thread from now on
    e.preventDefault();
    console.warn(`decode worker unavailable (${e.message || 'not loaded'}); decoding in the page`);
    workerFailed = true;
    worker.terminate();
    worker = null;
    for (const [, p] of pending) decodeHere(p.bytes, p.opts).then(p.resolve, p.reject);
    pending.clear();
  };
  return worker;
}

async function decodeHere(bytes, opts) {
  const dec = await loadDecoder();
  state.decodedIn = 'page';
  const t0 = performance.now();
  const res = await dec.decode(bytes, opts);
  return { res, ms: performance.now() - t0 };
}

// {res, ms}: decode(bytes, opts) and its time.
function runDecode(bytes, opts) {
  const w = startWorker();
  if (!w) return decodeHere(bytes, opts);
  const id = ++nextId;
  const copy = bytes.slice();
  return new Promise((resolve, reject) => {
    pending.set(id, { resolve: (r) => { state.decodedIn = 'worker'; resolve(r); }, reject, bytes: copy, opts });
    w.postMessage({ id, bytes: copy, opts });
  });
}

// --- rendering ------------------------------------------------------------------------------

const canvas = $('canvas');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setClearColor(0xf4f5f7, 1);
renderer.setScissorTest(true);
const camera = new THREE.PerspectiveCamera(35, 1, 1e-3, 1e3);
const controls = new OrbitControls(camera, canvas);
controls.enableDamping = false;

function makeView(color) {
  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xffffff, 0x404048, 0.8));
  const key = new THREE.DirectionalLight(0xffffff, 2.2);
  const fill = new THREE.DirectionalLight(0xdfe8ff, 0.5);
  scene.add(key, key.target, fill, fill.target);
  const material = new THREE.MeshPhongMaterial({ color, specular: 0x202020, shininess: 25,
    flatShading: false, side: THREE.DoubleSide });
  const wireMaterial = new THREE.MeshBasicMaterial({ color: 0x1d2330, wireframe: true,
    transparent: true, opacity: 0.35 });
  return { scene, key, fill, material, wireMaterial, mesh: null, wire: null };
}
const left = makeView(0x9fb7e0); // decoded
const right = makeView(0xd9c8b0); // original
let showOriginal = false;

function setGeometry(view, positions, faces) {
  if (view.mesh) {
    view.scene.remove(view.mesh, view.wire);
    view.mesh.geometry.dispose();
  }
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(
    positions instanceof Float32Array ? positions : Float32Array.from(positions), 3));
  g.setIndex(new THREE.BufferAttribute(faces, 1));
  g.computeVertexNormals();
  g.computeBoundingSphere();
  g.computeBoundingBox();
  view.mesh = new THREE.Mesh(g, view.material);
  view.wire = new THREE.Mesh(g, view.wireMaterial);
  view.wire.visible = $('wire').checked;
  view.scene.add(view.mesh, view.wire);
}

let framed = false;
let viewDir = new THREE.Vector3(0, 0, 1);

function frameTarget() {
  const m = (showOriginal && right.mesh) || left.mesh;
  if (!m) return null;
  const s = m.geometry.boundingSphere;
  return { center: s.center.clone(), radius: s.radius };
}

// The camera's aspect: that of one view (half the canvas when the original is shown).
function updateAspect() {
  const w = canvas.clientWidth;
  const h = canvas.clientHeight;
  if (w === 0 || h === 0) return;
  camera.aspect = Math.floor(w / (showOriginal ? 2 : 1)) / h;
  camera.updateProjectionMatrix();
}

function frame() {
  const t = frameTarget();
  if (!t) return;
  updateAspect();
  const halfFov = THREE.MathUtils.degToRad(camera.fov / 2);
  const fit = Math.min(halfFov, Math.atan(Math.tan(halfFov) * camera.aspect));
  const dist = (t.radius / Math.sin(fit)) * 1.02;
  controls.target.copy(t.center);
  camera.position.copy(t.center).addScaledVector(viewDir, dist);
  camera.near = dist / 100;
  camera.far = dist * 10;
  camera.updateProjectionMatrix();
  controls.update();
  framed = true;
}

// Unit vector from the target to the camera; azimuth about +y from +z, elevation above the xz plane.
function direction(azimuthDeg, elevationDeg) {
  const az = THREE.MathUtils.degToRad(azimuthDeg);
  const el = THREE.MathUtils.degToRad(elevationDeg);
  return new THREE.Vector3(Math.cos(el) * Math.sin(az), Math.sin(el), Math.cos(el) * Math.cos(az));
}

function setView(azimuthDeg, elevationDeg) {
  viewDir = direction(azimuthDeg, elevationDeg);
  frame();
  render();
}

function placeLights(view) {
  // Lights follow the camera: key from upper left, fill from lower right.
  const t = controls.target;
  const d = camera.position.distanceTo(t);
  const up = camera.up.clone();
  const fwd = t.clone().sub(camera.position).normalize();
  const rightDir = fwd.clone().cross(up).normalize();
  const trueUp = rightDir.clone().cross(fwd).normalize();
  view.key.position.copy(camera.position).addScaledVector(trueUp, d * 0.6).addScaledVector(rightDir, -d * 0.5);
  view.key.target.position.copy(t);
  view.fill.position.copy(camera.position).addScaledVector(trueUp, -d * 0.3).addScaledVector(rightDir, d * 0.7);
  view.fill.target.position.copy(t);
}

function render() {
  const w = canvas.clientWidth;
  const h = canvas.clientHeight;
  if (w === 0 || h === 0) return;
  const pw = Math.floor(w * renderer.getPixelRatio());
  if (canvas.width !== pw) renderer.setSize(w, h, false);
  const vw = Math.floor(w / (showOriginal ? 2 : 1));
  updateAspect();
  const views = showOriginal ? [left, right] : [left];
  views.forEach((view, i) => {
    placeLights(view);
    renderer.setViewport(i * vw, 0, vw, h);
    renderer.setScissor(i * vw, 0, vw, h);
    renderer.render(view.scene, camera);
  });
}

controls.addEventListener('change', render);
new ResizeObserver(() => { if (!framed) frame(); render(); }).observe(canvas);

$('flat').addEventListener('change', () => {
  for (const v of [left, right]) { v.material.flatShading = $('flat').checked; v.material.needsUpdate = true; }
  render();
});
$('wire').addEventListener('change', () => {
  for (const v of [left, right]) if (v.wire) v.wire.visible = $('wire').checked;
  render();
});
let initialDir = viewDir.clone(); // the view of ?az=&el=, or from +z
$('reset').addEventListener('click', () => { viewDir = initialDir.clone(); frame(); render(); });

// --- page state -----------------------------------------------------------------------------

function fmtBytes(n) {
  return n == null ? '?' : `${n.toLocaleString('en-US')} B`;
}

function showError(err) {
  const text = err && err.name && err.message ? `${err.name}: ${err.message}` : String(err);
  state.status = 'error';
  state.error = text;
  $('error').textContent = text;
  $('error').hidden = false;
  $('status').textContent = 'error';
  console.error(err);
}

function clearError() {
  state.error = null;
  $('error').textContent = '';
  $('error').hidden = true;
}

function updateProgress() {
  const total = state.totalBytes;
  const bar = $('progress');
  bar.hidden = false;
  const frac = total ? Math.min(1, state.bytesReceived / total) : 0;
  $('progressfill').style.width = `${(100 * frac).toFixed(1)}%`;
  $('stat-bytes').textContent = state.complete
    ? `file ${fmtBytes(state.totalBytes)}`
    : `received ${fmtBytes(state.bytesReceived)} of ${fmtBytes(total)}`;
}

function drawTicks() {
  const ticks = $('ticks');
  ticks.textContent = '';
  if (!state.prefixes || !state.totalBytes || state.prefixes.length < 2) return;
  for (const b of state.prefixes) {
    const s = document.createElement('span');
    s.style.left = `${(100 * b / state.totalBytes).toFixed(2)}%`;
    s.title = `level bytes: ${b}`;
    ticks.appendChild(s);
  }
}

function updateStats() {
  $('levelout').textContent = state.level == null ? '–' : `${state.level} / ${state.levels}`;
  $('stat-mesh').textContent = `${state.vertexCount.toLocaleString('en-US')} vertices, ` +
    `${state.faceCount.toLocaleString('en-US')} faces`;
  $('stat-time').textContent = state.decodeMs == null ? ''
    : `decoded from ${fmtBytes(state.decodedBytes)} in ${state.decodeMs.toFixed(1)} ms (${state.codec})`;
  $('stat-orig').textContent = state.original
    ? `original: ${state.original.vertexCount.toLocaleString('en-US')} vertices, ` +
      `${state.original.faceCount.toLocaleString('en-US')} faces` : '';
  $('label-left').textContent = state.level == null ? '' : `nmc · level ${state.level} · ` +
    `${state.faceCount.toLocaleString('en-US')} faces · ${fmtBytes(state.decodedBytes)}`;
}

// --- decoding -------------------------------------------------------------------------------

let session = 0; // bumped per opened file; stale decodes are dropped
let fileBytes = null; // the bytes received so far (a view of the whole buffer)
let cache = new Map(); // level -> decoded result, once the whole file is in

function draw(res, bytes, ms) {
  setGeometry(left, res.positions, res.faces);
  state.codec = res.codec;
  state.level = res.level;
  state.levels = res.levels;
  state.vertexCount = res.vertexCount;
  state.faceCount = res.faceCount;
  state.decodeMs = ms;
  state.decodedBytes = bytes;
  $('level').max = String(res.levels);
  $('level').value = String(res.level);
  if (!framed) frame();
  updateStats();
  render();
}

function decodePrefix(level, nbytes, partial) {
  const opts = level == null ? { partial } : { level, partial };
  return runDecode(fileBytes.subarray(0, nbytes), opts);
}

// The finest level whose bytes are all in: {level (null: the file's own), bytes}, or null.
function availableLevel(dec) {
  const n = state.bytesReceived;
  if (!state.prefixes) {
    try {
      state.prefixes = dec.levelPrefixes(fileBytes.subarray(0, n));
    } catch (e) {
      if (e && e.name === 'TruncatedFileError' && !state.complete) return null;
      throw e;
    }
    drawTicks();
  }
  const p = state.prefixes;
  if (p.length === 1) return n >= p[0] ? { level: null, bytes: p[0] } : null;
  let best = null;
  for (let lv = 0; lv < p.length; lv++) if (p[lv] <= n) best = { level: lv, bytes: p[lv] };
  return best;
}

let busy = false;
let again = false;

// Draws the finest level that has arrived, once per level, coarse to fine.
async function pump(id) {
  if (busy) { again = true; return; }
  busy = true;
  try {
    do {
      again = false;
      if (id !== session) return;
      const dec = await loadDecoder();
      const next = availableLevel(dec);
      const drawn = state.levelsDrawn.length ? state.levelsDrawn[state.levelsDrawn.length - 1].bytes : 0;
      if (!next || next.bytes <= drawn) continue; // (prefixes grow strictly with the level)
      const whole = next.bytes === state.totalBytes && state.complete;
      const { res, ms } = await decodePrefix(next.level, next.bytes, !whole);
      if (id !== session) return;
      state.levelsDrawn.push({ level: res.level, bytes: next.bytes, bytesReceived: state.bytesReceived,
        totalBytes: state.totalBytes, complete: state.complete, vertexCount: res.vertexCount,
        faceCount: res.faceCount, decodeMs: ms });
      draw(res, next.bytes, ms);
      if (whole) cache.set(res.level, { res, ms, bytes: next.bytes });
      $('status').textContent = state.complete ? 'decoded' : `streaming: level ${res.level} drawn`;
    } while (again);
  } finally {
    busy = false;
  }
}

// Reads `stream` (a ReadableStream of bytes; `total` its size when known) and decodes as it goes.
async function openStream(stream, total, name) {
  const id = ++session;
  clearError();
  cache = new Map();
  Object.assign(state, { status: 'loading', name, codec: null, level: null, levels: null,
    vertexCount: 0, faceCount: 0, decodeMs: null, decodedBytes: null, levelsDrawn: [],
    prefixes: null, bytesReceived: 0, totalBytes: total ?? null, complete: false, truncated: false });
  $('drop').hidden = true;
  $('name').textContent = name || '';
  $('status').textContent = 'loading…';
  $('level').disabled = true;
  framed = !!(showOriginal && right.mesh);
  let buf = new Uint8Array(total || 1 << 16);
  let n = 0;
  try {
    startWorker();
    loadDecoder().catch(() => {}); // (pump awaits it; reading starts at once)
    const reader = stream.getReader();
    for (;;) {
      const { done, value } = await reader.read();
      if (id !== session) { reader.cancel(); return; }
      if (done) break;
      if (n + value.length > buf.length) {
        const bigger = new Uint8Array(Math.max(buf.length * 2, n + value.length));
        bigger.set(buf.subarray(0, n));
        buf = bigger;
      }
      buf.set(value, n);
      n += value.length;
      fileBytes = buf;
      state.bytesReceived = n;
      updateProgress();
      pump(id).catch((e) => { if (id === session) showError(e); });
    }
    fileBytes = buf.subarray(0, n);
    state.totalBytes = n;
    state.complete = true;
    updateProgress();
    drawTicks();
    while (busy) await new Promise((r) => setTimeout(r, 5));
    if (state.error) return;
    await pump(id);
    if (id !== session || state.error) return;
    if (!state.levelsDrawn.length) {
      // Not even level 0 is in (or no level table): the decoder's own error says what is wrong.
      const { res, ms } = await decodePrefix(null, n, true);
      state.levelsDrawn.push({ level: res.level, bytes: n, bytesReceived: n, totalBytes: n, complete: true,
        vertexCount: res.vertexCount, faceCount: res.faceCount, decodeMs: ms });
      draw(res, n, ms);
    }
    // A truncated file (fewer bytes than B_s) offers the levels it holds completely.
    const p = state.prefixes;
    state.truncated = !!p && p.length > 1 && n < p[p.length - 1];
    const top = state.truncated ? state.level : state.levels;
    const slider = $('level');
    slider.max = String(top);
    slider.value = String(state.level);
    slider.disabled = top === 0;
    state.status = 'ready';
    $('status').textContent = 'decoded';
  } catch (e) {
    if (id === session) showError(e);
  }
}

async function showLevel(level) {
  if (!state.complete || state.error) return;
  const id = session;
  level = Math.max(0, Math.min(Number($('level').max), level));
  try {
    let hit = cache.get(level);
    if (!hit) {
      $('status').textContent = `decoding level ${level}…`;
      const { res, ms } = await decodePrefix(level, fileBytes.length, state.truncated);
      hit = { res, ms, bytes: fileBytes.length };
      cache.set(level, hit);
    }
    if (id !== session) return;
    draw(hit.res, hit.bytes, hit.ms);
    $('level').value = String(hit.res.level);
    $('status').textContent = 'decoded';
  } catch (e) {
    showError(e);
  }
}
$('level').addEventListener('input', () => showLevel(Number($('level').value)));

async function openUrl(url, name) {
  try {
    const res = await fetch(url);
    if (!res.ok) throw new Error(`${url}: HTTP ${res.status} ${res.statusText}`);
    const len = Number(res.headers.get('Content-Length')) || null;
    await openStream(res.body, len, name);
  } catch (e) {
    showError(e);
  }
}

// --- the original mesh ----------------------------------------------------------------------

async function loadOriginal(url) {
  const res = await fetch(url);
  if (!res.ok) throw new Error(`original mesh ${url}: HTTP ${res.status}`);
  const buf = await res.arrayBuffer();
  const dv = new DataView(buf);
  const magic = String.fromCharCode(...new Uint8Array(buf, 0, Math.min(4, buf.byteLength)));
  if (buf.byteLength < 12 || magic !== 'NMCM') throw new Error(`original mesh ${url}: not an NMCM mesh`);
  const nv = dv.getUint32(4, true);
  const nf = dv.getUint32(8, true);
  if (buf.byteLength !== 12 + 12 * nv + 12 * nf) throw new Error(`original mesh ${url}: ${buf.byteLength} bytes, expected ${12 + 12 * nv + 12 * nf}`);
  const positions = new Float32Array(buf, 12, 3 * nv);
  const faces = new Uint32Array(buf, 12 + 12 * nv, 3 * nf);
  showOriginal = true;
  setGeometry(right, positions, faces);
  state.original = { vertexCount: nv, faceCount: nf };
  $('label-right').hidden = false;
  $('label-right').textContent = `original · ${nf.toLocaleString('en-US')} faces`;
  frame();
  updateStats();
  render();
}

// --- drop zone and picker -------------------------------------------------------------------

function openFile(file) {
  if (!file) return;
  openStream(file.stream(), file.size, file.name);
}

const views = $('views');
views.addEventListener('dragover', (e) => { e.preventDefault(); $('drop').classList.add('over'); });
views.addEventListener('dragleave', () => $('drop').classList.remove('over'));
views.addEventListener('drop', (e) => {
  e.preventDefault();
  $('drop').classList.remove('over');
  openFile(e.dataTransfer && e.dataTransfer.files[0]);
});
$('picker').addEventListener('change', () => openFile($('picker').files[0]));

// --- start ----------------------------------------------------------------------------------

const params = new URLSearchParams(location.search);
const fileUrl = params.get('file');
const originalUrl = params.get('original');
if (params.has('az') || params.has('el')) {
  viewDir = direction(Number(params.get('az') || 0), Number(params.get('el') || 0));
  initialDir = viewDir.clone();
}
if (originalUrl) loadOriginal(originalUrl).catch(showError);
if (fileUrl) {
  openUrl(fileUrl, params.get('name') || fileUrl.split('/').pop());
} else {
  $('drop').hidden = false;
  $('status').textContent = 'no file: drop one';
}
render();
