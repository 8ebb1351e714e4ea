#!/usr/bin/env node
// Runs web/src/neural.js and web/src/seams.js unchanged in Chromium (served over HTTP with web/
// as the root) and compares their results with the same calls in node.
//
//   node web/test/tools/chromium_check.mjs [path to chromium, default /usr/bin/chromium]
import { createServer } from 'node:http';
import { readFile } from 'node:fs/promises';
import { extname, join, normalize } from 'node:path';
import { fileURLToPath } from 'node:url';

// `node --test test/` loads every file under test/: this tool is not a test.
if (process.env.NODE_TEST_CONTEXT) process.exit(0);

const { chromium } = await import('playwright-core');
const WEB = fileURLToPath(new URL('../../', import.meta.url));
const TYPES = { '.js': 'text/javascript', '.mjs': 'text/javascript', '.html': 'text/html' };

// Inputs built once in node (Math.sin differs in the last bit between V8 versions).
const { randomNetwork, wavySheet } = await import('./synthetic.mjs');
const sheet = wavySheet(60);
const n0 = sheet.p.length / 3;
const fin = [], finFaces = []; // a fin hovering 1e-3 above the sheet along y = 0.013
for (let i = 0; i < 12; i++) {
  const x = -0.3 + 0.05 * i;
  fin.push(x, 0.013, 0.1 * Math.sin(7 * x) * Math.cos(5 * 0.013) + 1e-3, x, 0.013, 0.2);
}
for (let i = 0; i + 1 < 12; i++) {
  const a = n0 + 2 * i;
  finFaces.push(a, a + 2, a + 3, a, a + 3, a + 1);
}
const INPUT = {
  p: Array.from(sheet.p), faces: Array.from(sheet.faces),
  tensors: randomNetwork(6, 3, 24, 2, 0.3, 9).map((t) => Array.from(t)),
  pos: [...sheet.p, ...fin], fc: [...sheet.faces, ...finFaces],
};

// The computation, as source evaluated in both places (it imports by URL path from web/).
const JOB = async ([base, inp]) => {
  const { neuralDisplacements, GELU } = await import(`${base}/src/neural.js`);
  const { closeSeams } = await import(`${base}/src/seams.js`);
  const p = Float64Array.from(inp.p);
  const header = {
    peFrequencies: 6, layers: 3, width: 24, ringLayers: 2, activation: GELU,
    extra: { 'f.cx': 0, 'f.cy': 0, 'f.cz': 0, 'f.s': 1, 'f.e': 50, 'f.o': 0.01 },
  };
  const d = neuralDisplacements(header, inp.tensors.map((t) => Float32Array.from(t)), p,
    Uint32Array.from(inp.faces), p.length / 3);
  const s = closeSeams(Float64Array.from(inp.pos), Uint32Array.from(inp.fc));
  return { d: Array.from(d), v: Array.from(s.positions), f: Array.from(s.faces) };
};

const server = createServer(async (req, res) => {
  const path = normalize(decodeURIComponent(new URL(req.url, 'http://x').pathname)).replace(/^(\.\.[/\\])+/, '');
  try {
    const body = path === '/' ? '<!doctype html><title>check</title>' : await readFile(join(WEB, path));
    res.writeHead(200, { 'content-type': TYPES[extname(path)] ?? 'text/html' });
    res.end(body);
  } catch {
    res.writeHead(404);
    res.end();
  }
});
await new Promise((ok) => server.listen(0, '127.0.0.1', ok));
const url = `http://127.0.0.1:${server.address().port}`;
const browser = await chromium.launch({ executablePath: process.argv[2] ?? '/usr/bin/chromium' });
try {
  const page = await browser.newPage();
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  await page.goto(`${url}/`);
  const inPage = await page.evaluate(JOB, ['', INPUT]);
  const inNode = await JOB([new URL('../..', import.meta.url).href.replace(/\/$/, ''), INPUT]);
  let same = pageErrors.length === 0;
  for (const key of ['d', 'v', 'f']) {
    const a = inPage[key], b = inNode[key];
    const diff = a.length === b.length ? a.reduce((m, x, i) => Math.max(m, Math.abs(x - b[i])), 0) : Infinity;
    console.log(`${key}: ${a.length} values, max |chromium - node| = ${diff}`);
    if (diff !== 0) same = false;
  }
  console.log(`seams added ${(inNode.v.length - INPUT.pos.length) / 3} vertices; page errors: ${pageErrors.length}`);
  console.log(same ? 'chromium and node agree bit for bit' : 'MISMATCH');
  process.exitCode = same ? 0 : 1;
} finally {
  await browser.close();
  server.close();
}
