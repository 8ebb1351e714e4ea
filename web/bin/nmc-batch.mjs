#!/usr/bin/env node
// Decode many .nmc files in one node process (for tests and benchmarks that compare with
// another decoder):
//   node web/bin/nmc-batch.mjs JOBS.json OUT_DIR [--timeout-ms T]
// JOBS.json: [{"path": "...", "level": L?, "partial": bool?, "fill": bool?, "maxFaces": N?}, ...]
// For job i: OUT_DIR/i.f64 (vertices, float64 LE, V x 3) and OUT_DIR/i.u32 (faces, uint32 LE,
// F x 3) when it decodes; OUT_DIR/results.json lists per job {ok, error, message, vertexCount,
// faceCount, level, codedLevel, complete, ms}. Each decode runs in a worker thread that is
// stopped after the time limit (error "TIMEOUT"); an error that is not an NmcError has
// `nmc: false`.

import { Worker } from 'node:worker_threads';
import { readFileSync, writeFileSync, mkdirSync } from 'node:fs';
import { join } from 'node:path';

const WORKER = `
import { parentPort } from 'node:worker_threads';
import { readFileSync } from 'node:fs';
const { decode, NmcError } = await import(${JSON.stringify(new URL('../src/index.js', import.meta.url).href)});
const { dracoModule } = await import(${JSON.stringify(new URL('../src/draco.js', import.meta.url).href)});
await dracoModule();
parentPort.postMessage('ready');
parentPort.on('message', async (job) => {
  const t = performance.now();
  try {
    const data = readFileSync(job.path);
    const r = await decode(new Uint8Array(data.buffer, data.byteOffset, data.byteLength), {
      level: job.level ?? undefined, maxFaces: job.maxFaces ?? undefined,
      partial: !!job.partial, fill: !!job.fill });
    parentPort.postMessage({ ok: true, ms: performance.now() - t, vertexCount: r.vertexCount,
      faceCount: r.faceCount, level: r.level, codedLevel: r.codedLevel, complete: r.complete,
      positions: r.positions, faces: r.faces });
  } catch (e) {
    parentPort.postMessage({ ok: false, ms: performance.now() - t, error: e && e.name,
      message: String(e && e.message).slice(0, 500), nmc: e instanceof NmcError,
      stack: e instanceof NmcError ? undefined : String(e && e.stack).slice(0, 2000) });
  }
});
`;

/** A worker with the decoder loaded (the time limit counts from a job's start only). */
async function startWorker() {
  const w = new Worker(new URL(`data:text/javascript,${encodeURIComponent(WORKER)}`));
  await new Promise((resolve, reject) => {
    w.once('message', resolve);
    w.once('error', reject);
  });
  w.removeAllListeners('error');
  return w;
}

async function main() {
  const args = process.argv.slice(2);
  let timeout = 60000;
  const ti = args.indexOf('--timeout-ms');
  if (ti >= 0) { timeout = Number(args[ti + 1]); args.splice(ti, 2); }
  if (args.length !== 2) {
    process.stderr.write('usage: nmc-batch JOBS.json OUT_DIR [--timeout-ms T]\n');
    process.exit(2);
  }
  const jobs = JSON.parse(readFileSync(args[0], 'utf8'));
  const out = args[1];
  mkdirSync(out, { recursive: true });
  let worker = await startWorker();
  const results = [];
  for (let i = 0; i < jobs.length; i++) {
    const res = await new Promise((resolve) => {
      const timer = setTimeout(() => resolve({ ok: false, error: 'TIMEOUT', nmc: false, ms: timeout,
        message: `no result within ${timeout} ms` }), timeout);
      const onMsg = (m) => { clearTimeout(timer); resolve(m); };
      const onErr = (e) => { clearTimeout(timer); resolve({ ok: false, error: 'WORKER_CRASH', nmc: false, message: String(e && e.message) }); };
      worker.once('message', onMsg);
      worker.once('error', onErr);
      worker.postMessage(jobs[i]);
    });
    worker.removeAllListeners('message');
    worker.removeAllListeners('error');
    if (res.error === 'TIMEOUT' || res.error === 'WORKER_CRASH') {
      await worker.terminate();
      worker = await startWorker();
    }
    if (res.ok) {
      writeFileSync(join(out, `${i}.f64`), new Uint8Array(res.positions.buffer, res.positions.byteOffset, res.positions.byteLength));
      writeFileSync(join(out, `${i}.u32`), new Uint8Array(res.faces.buffer, res.faces.byteOffset, res.faces.byteLength));
      delete res.positions;
      delete res.faces;
    }
    results.push(res);
  }
  await worker.terminate();
  writeFileSync(join(out, 'results.json'), JSON.stringify(results));
}

main().catch((e) => { process.stderr.write(`nmc-batch: ${e && e.message}\n`); process.exit(1); });
