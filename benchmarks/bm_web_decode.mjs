#!/usr/bin/env node
// Decode speed of the JavaScript decoder (web/src/index.js) against draco3d on the QS-DRC file of
// the same byte budget, in node and in headless Chromium.
//
// The files are those of benchmarks/bm_decode.py (benchmarks/results/rd/meshes/<mesh>_<kb>KB.nmc
// and .drc: `python -m nmc compress MESH -o F --size B` and `python -m nmc baseline qsdrc MESH
// --size B -o X.drc`); missing ones are made through bm_decode.ensure_files with the Python of
// NMC_PYTHON (default: .venv/bin/python), which takes minutes per file.
//
// Per environment (node, then Chromium through playwright-core), in one process each: nmc's
// `decode(bytes)` (the finest level, as `nmc decompress`) and draco3d alone on the .drc bytes
// (DecodeArrayToMesh, then the triangles and float32 positions as typed arrays; the wasm module
// loaded as web/src/draco.js loads it), each after one warm-up call, taking turns, best of
// --repeats wall times (and their median); output triangles, triangles per second, and nmc's
// throughput over draco3d's (`ratio` >= 1: nmc decodes more triangles per second); in node also
// the best CPU times of the process and their ratio (`ratio_cpu`), steadier on a busy machine.
// The Chromium page is cross-origin isolated (COOP/COEP): its performance.now() has microsecond
// resolution.
//
// Usage:
//   node benchmarks/bm_web_decode.mjs                          # armadillo at 16 and 32 KB
//   node benchmarks/bm_web_decode.mjs --meshes armadillo,lucy --budgets 8,16,32 --repeats 5
//   node benchmarks/bm_web_decode.mjs --no-browser             # node only
//
// Writes benchmarks/results/web_decode.json and prints a Markdown table.

import { execFileSync } from 'node:child_process';
import { existsSync, readFileSync, writeFileSync } from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath, pathToFileURL } from 'node:url';

const REPO = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const WEB = path.join(REPO, 'web');
const CACHE = path.join(REPO, 'benchmarks', 'results', 'rd', 'meshes');
const OUT = path.join(REPO, 'benchmarks', 'results', 'web_decode.json');
const CHROMIUM = process.env.NMC_CHROMIUM || '/usr/bin/chromium';
const CHROMIUM_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync',
  '--use-angle=swiftshader', '--enable-unsafe-swiftshader'];
const MIME = { '.js': 'text/javascript', '.mjs': 'text/javascript', '.wasm': 'application/wasm',
  '.json': 'application/json', '.html': 'text/html' };

function parseArgs(argv) {
  const a = { meshes: ['armadillo'], budgets: [16, 32], repeats: 5, browser: true, out: OUT };
  for (let i = 0; i < argv.length; i++) {
    const k = argv[i];
    const v = () => {
      if (i + 1 >= argv.length) throw new Error(`${k} needs a value`);
      return argv[++i];
    };
    if (k === '--meshes') a.meshes = v().split(',');
    else if (k === '--budgets') a.budgets = v().split(',').map(Number);
    else if (k === '--repeats') a.repeats = Number(v());
    else if (k === '--no-browser') a.browser = false;
    else if (k === '--out') a.out = path.resolve(v());
    else throw new Error(`unknown argument ${k}; see the header of ${path.basename(fileURLToPath(import.meta.url))}`);
  }
  if (!(a.repeats >= 1) || a.budgets.some((b) => !(b > 0))) throw new Error('--repeats and --budgets must be positive');
  return a;
}

// The cached .nmc and .drc files of (mesh, kb), made by bm_decode.ensure_files when missing.
function ensureFiles(mesh, kb) {
  const nmc = path.join(CACHE, `${mesh}_${kb}KB.nmc`);
  const drc = path.join(CACHE, `${mesh}_${kb}KB.drc`);
  if (!existsSync(nmc) || !existsSync(drc)) {
    const py = process.env.NMC_PYTHON || path.join(REPO, '.venv', 'bin', 'python');
    const src = path.join(REPO, 'src');
    console.log(`  making ${mesh} at ${kb} KB with ${py} (benchmarks/bm_decode.py) ...`);
    execFileSync(py, ['-c', `import sys; sys.path.insert(0, ${JSON.stringify(path.join(REPO, 'benchmarks'))}); ` +
      `from bm_decode import ensure_files; ensure_files(${JSON.stringify(mesh)}, ${kb})`],
    { stdio: 'inherit', env: { ...process.env, PYTHONPATH: src + (process.env.PYTHONPATH ? path.delimiter + process.env.PYTHONPATH : '') } });
  }
  return { nmc, drc };
}

// Runs in node and, serialized, in the page: best-of-`repeats` wall times of both decoders, the
// decodes taking turns (nmc and draco3d of every file, then again) so that all see the same load.
// `nmcUrl`/`dracoUrl` are the module URLs of web/src/index.js and web/src/draco.js (the latter
// only for its loader of the draco3d wasm module, the same one nmc's BASE_MESH decode uses).
async function measure({ nmcUrl, dracoUrl, files, repeats }) {
  const { decode } = await import(nmcUrl);
  const { dracoModule } = await import(dracoUrl);
  const draco = await dracoModule();
  // draco3d alone, as a viewer uses it: the mesh, then its triangles and float32 positions.
  const dracoDecode = (bytes) => {
    const decoder = new draco.Decoder();
    const mesh = new draco.Mesh();
    try {
      const status = decoder.DecodeArrayToMesh(bytes, bytes.length, mesh);
      if (!status.ok()) throw new Error(`draco3d: ${status.error_msg()}`);
      const nf = mesh.num_faces();
      const nv = mesh.num_points();
      const fptr = draco._malloc(12 * nf);
      decoder.GetTrianglesUInt32Array(mesh, 12 * nf, fptr);
      const faces = new Uint32Array(draco.HEAPF32.buffer, fptr, 3 * nf).slice();
      draco._free(fptr);
      const att = decoder.GetAttribute(mesh, decoder.GetAttributeId(mesh, draco.POSITION));
      const pptr = draco._malloc(12 * nv);
      decoder.GetAttributeDataArrayForAllPoints(mesh, att, draco.DT_FLOAT32, 12 * nv, pptr);
      const positions = new Float32Array(draco.HEAPF32.buffer, pptr, 3 * nv).slice();
      draco._free(pptr);
      return { faceCount: nf, vertexCount: nv, positions, faces };
    } finally {
      draco.destroy(mesh);
      draco.destroy(decoder);
    }
  };
  // CPU time of this process (node only: steadier than wall time on a busy machine).
  const cpu = typeof process === 'object' && process && typeof process.cpuUsage === 'function'
    ? () => { const u = process.cpuUsage(); return (u.user + u.system) / 1e3; } : null;
  const timed = async (fn, acc) => {
    const c0 = cpu ? cpu() : 0;
    const t0 = performance.now();
    acc.out = await fn();
    acc.wall.push(performance.now() - t0);
    if (cpu) acc.cpu.push(cpu() - c0);
  };
  const jobs = files.map((f) => ({ f, nmcBytes: Uint8Array.from(f.nmc), drcBytes: Uint8Array.from(f.drc),
    n: { wall: [], cpu: [], out: null }, d: { wall: [], cpu: [], out: null } }));
  for (const j of jobs) { await decode(j.nmcBytes); dracoDecode(j.drcBytes); } // warm-up
  for (let i = 0; i < repeats; i++) {
    for (const j of jobs) {
      await timed(() => decode(j.nmcBytes), j.n);
      await timed(() => dracoDecode(j.drcBytes), j.d);
    }
  }
  const min = (a) => (a.length ? Math.min(...a) / 1000 : null);
  const median = (a) => { const b = [...a].sort((x, y) => x - y); return b[b.length >> 1] / 1000; };
  return jobs.map(({ f, nmcBytes, drcBytes, n, d }) => ({ mesh: f.mesh, budget_kb: f.kb,
    nmc_bytes: nmcBytes.length, drc_bytes: drcBytes.length, nmc_level: n.out.level,
    nmc_triangles: n.out.faceCount, nmc_decode_s: min(n.wall), nmc_decode_median_s: median(n.wall),
    nmc_decode_cpu_s: min(n.cpu), drc_triangles: d.out.faceCount, drc_decode_s: min(d.wall),
    drc_decode_median_s: median(d.wall), drc_decode_cpu_s: min(d.cpu) }));
}

function finish(rows, env) {
  return rows.map((r) => {
    const nmcTps = r.nmc_triangles / r.nmc_decode_s;
    const drcTps = r.drc_triangles / r.drc_decode_s;
    const cpuRatio = r.nmc_decode_cpu_s && r.drc_decode_cpu_s
      ? (r.nmc_triangles / r.nmc_decode_cpu_s) / (r.drc_triangles / r.drc_decode_cpu_s) : null;
    return { env, ...r, nmc_tri_per_s: nmcTps, drc_tri_per_s: drcTps, ratio: nmcTps / drcTps, ratio_cpu: cpuRatio };
  });
}

// A static server of web/ (COOP/COEP for precise timers) with /__bench/ for the blank page.
function serveWeb() {
  const server = http.createServer((req, res) => {
    const headers = { 'Cross-Origin-Opener-Policy': 'same-origin', 'Cross-Origin-Embedder-Policy': 'require-corp',
      'Cache-Control': 'no-cache' };
    const url = new URL(req.url, 'http://x');
    if (url.pathname === '/__bench/') {
      res.writeHead(200, { ...headers, 'Content-Type': 'text/html' });
      res.end('<!doctype html><title>bm_web_decode</title>');
      return;
    }
    const file = path.join(WEB, path.normalize(decodeURIComponent(url.pathname)).replace(/^(\.\.[/\\])+/, ''));
    if (!file.startsWith(WEB + path.sep) || !existsSync(file)) {
      res.writeHead(404, headers);
      res.end();
      return;
    }
    res.writeHead(200, { ...headers, 'Content-Type': MIME[path.extname(file)] || 'application/octet-stream' });
    res.end(readFileSync(file));
  });
  return new Promise((resolve) => server.listen(0, '127.0.0.1', () => resolve(server)));
}

async function inChromium(files, repeats) {
  const { chromium } = await import(pathToFileURL(path.join(WEB, 'node_modules', 'playwright-core', 'index.mjs')).href);
  const server = await serveWeb();
  const origin = `http://127.0.0.1:${server.address().port}`;
  const browser = await chromium.launch({ executablePath: CHROMIUM, args: CHROMIUM_ARGS });
  try {
    const page = await browser.newPage();
    page.on('pageerror', (e) => console.log(`  page error: ${e.message}`));
    await page.goto(`${origin}/__bench/`);
    const isolated = await page.evaluate(() => self.crossOriginIsolated);
    const measureSrc = measure.toString();
    const rows = await page.evaluate(async ([src, args]) => {
      const fn = (0, eval)(`(${src})`);
      return fn(args);
    }, [measureSrc, { nmcUrl: `${origin}/src/index.js`, dracoUrl: `${origin}/src/draco.js`,
      files: files.map((f) => ({ ...f, nmc: [...f.nmc], drc: [...f.drc] })), repeats }]);
    return { rows, version: browser.version(), isolated };
  } finally {
    await browser.close();
    server.close();
  }
}

function table(rows) {
  const lines = ['| env | mesh | KB | nmc triangles | nmc ms | nmc Mtri/s | draco3d triangles | draco3d ms | draco3d Mtri/s | ratio | ratio (CPU time) |',
    '|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|'];
  for (const r of rows) {
    lines.push(`| ${r.env} | ${r.mesh} | ${r.budget_kb} | ${r.nmc_triangles} | ${(1e3 * r.nmc_decode_s).toFixed(2)} | ` +
      `${(r.nmc_tri_per_s / 1e6).toFixed(2)} | ${r.drc_triangles} | ${(1e3 * r.drc_decode_s).toFixed(2)} | ` +
      `${(r.drc_tri_per_s / 1e6).toFixed(2)} | ${r.ratio.toFixed(2)} | ${r.ratio_cpu == null ? '-' : r.ratio_cpu.toFixed(2)} |`);
  }
  return lines.join('\n');
}

async function main() {
  const args = parseArgs(process.argv.slice(2));
  const files = [];
  for (const mesh of args.meshes) {
    for (const kb of args.budgets) {
      const f = ensureFiles(mesh, kb);
      files.push({ mesh, kb, nmc: readFileSync(f.nmc), drc: readFileSync(f.drc) });
    }
  }
  const load = os.loadavg()[0];
  const nodeRows = finish(await measure({ nmcUrl: pathToFileURL(path.join(WEB, 'src', 'index.js')).href,
    dracoUrl: pathToFileURL(path.join(WEB, 'src', 'draco.js')).href, files, repeats: args.repeats }), 'node');
  const result = { node: process.version, chromium: null, cross_origin_isolated: null, cpus: os.cpus().length,
    load_average_1min: load, repeats: args.repeats, rows: nodeRows };
  if (args.browser) {
    if (!existsSync(CHROMIUM)) {
      console.log(`  no Chromium at ${CHROMIUM}: node only`);
    } else {
      const c = await inChromium(files, args.repeats);
      result.chromium = c.version;
      result.cross_origin_isolated = c.isolated;
      result.rows = nodeRows.concat(finish(c.rows, 'chromium'));
    }
  }
  result.load_average_1min_after = os.loadavg()[0];
  writeFileSync(args.out, `${JSON.stringify(result, null, 2)}\n`);
  console.log(table(result.rows));
  console.log(`\nnode ${result.node}, Chromium ${result.chromium ?? '-'}, ${result.cpus} CPUs, load ` +
    `${load.toFixed(2)} -> ${result.load_average_1min_after.toFixed(2)}; wrote ${path.relative(process.cwd(), args.out)}`);
}

main().catch((e) => {
  console.error(`bm_web_decode: ${e.message}`);
  process.exit(1);
});
