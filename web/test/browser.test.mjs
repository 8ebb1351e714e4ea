// The viewer in a real browser: `nmc view` serves a small progressive WAVELET file (made by
// fixtures-for-browser/make_fixture.py, with the Python decoder's counts per level), headless
// Chromium opens the page and the JavaScript decoder decodes it there.
//
// Needs /usr/bin/chromium (or NMC_CHROMIUM) and the repository's Python (NMC_PYTHON, default
// ../.venv/bin/python relative to web/); skips with a message when either is missing.
//
//   cd web && node --test test/browser.test.mjs

import { after, before, describe, test } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, execFileSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const WEB = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..');
const REPO = path.resolve(WEB, '..');
const CHROMIUM = process.env.NMC_CHROMIUM || '/usr/bin/chromium';
const PYTHON = path.resolve(WEB, process.env.NMC_PYTHON || '../.venv/bin/python');
const THROTTLE = 1000; // bytes/s: the fixture's ~4.6 KB take ~4.6 s, its levels ~0.6-1.2 s apart
const CHROMIUM_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync',
  '--use-angle=swiftshader', '--enable-unsafe-swiftshader'];

function skipReason() {
  if (!existsSync(CHROMIUM)) return `no Chromium at ${CHROMIUM}: install it (apt-get install chromium) or set NMC_CHROMIUM to run the browser tests`;
  if (!existsSync(PYTHON)) return `no Python at ${PYTHON}: run make (it creates .venv) or set NMC_PYTHON to run the browser tests`;
  return false;
}
const skip = skipReason();
if (skip) console.log(`# browser tests skipped: ${skip}`);

function pyEnv() {
  const src = path.join(REPO, 'src');
  return { ...process.env, OMP_NUM_THREADS: '1', NUMBA_NUM_THREADS: '1',
    PYTHONPATH: process.env.PYTHONPATH ? `${src}${path.delimiter}${process.env.PYTHONPATH}` : src };
}

// Starts `python -m nmc view ARGS --no-open`; resolves to {proc, url, stderr()} once it printed its URL.
function startView(args) {
  return new Promise((resolve, reject) => {
    const proc = spawn(PYTHON, ['-m', 'nmc', 'view', ...args, '--no-open'], { env: pyEnv(), cwd: REPO });
    let out = '';
    let err = '';
    const timer = setTimeout(() => { proc.kill(); reject(new Error(`nmc view printed no URL in 60 s; stderr: ${err}`)); }, 60000);
    proc.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/^(http:\/\/127\.0\.0\.1:\d+\/\S*)$/m);
      if (m) { clearTimeout(timer); resolve({ proc, url: m[1], stderr: () => err }); }
    });
    proc.stderr.on('data', (d) => { err += d; });
    proc.on('exit', (code) => { clearTimeout(timer); reject(new Error(`nmc view exited with ${code}: ${err}`)); });
  });
}

// Variance of the luminance of a PNG (decoded by the page itself), overall and per half.
async function pngVariance(page, png) {
  return page.evaluate(async (b64) => {
    const blob = await (await fetch(`data:image/png;base64,${b64}`)).blob();
    const bmp = await createImageBitmap(blob);
    const c = new OffscreenCanvas(bmp.width, bmp.height);
    const ctx = c.getContext('2d');
    ctx.drawImage(bmp, 0, 0);
    const { data, width, height } = ctx.getImageData(0, 0, bmp.width, bmp.height);
    const stats = (x0, x1) => {
      let s = 0; let s2 = 0; let n = 0;
      for (let y = 0; y < height; y++) {
        for (let x = x0; x < x1; x++) {
          const i = 4 * (y * width + x);
          const l = 0.299 * data[i] + 0.587 * data[i + 1] + 0.114 * data[i + 2];
          s += l; s2 += l * l; n++;
        }
      }
      return s2 / n - (s / n) ** 2;
    };
    const half = Math.floor(width / 2);
    return { all: stats(0, width), left: stats(0, half), right: stats(half, width) };
  }, png.toString('base64'));
}

const waitReady = (page) => page.waitForFunction(
  () => window.nmcViewer && ['ready', 'error'].includes(window.nmcViewer.status), null, { timeout: 90000 });

describe('viewer in Chromium', { skip, timeout: 240000 }, () => {
  let tmp; let expected; let view; let browser; let page;

  before(async () => {
    tmp = mkdtempSync(path.join(tmpdir(), 'nmc-browser-'));
    execFileSync(PYTHON, [path.join(WEB, 'test', 'fixtures-for-browser', 'make_fixture.py'), tmp],
      { env: pyEnv(), stdio: ['ignore', 'ignore', 'inherit'] });
    expected = JSON.parse(readFileSync(path.join(tmp, 'expected.json'), 'utf8'));
    view = await startView([path.join(tmp, 'torus.nmc'), path.join(tmp, 'torus.ply'), '--throttle', String(THROTTLE)]);
    const { chromium } = await import('playwright-core');
    browser = await chromium.launch({ executablePath: CHROMIUM, args: CHROMIUM_ARGS });
    page = await browser.newPage({ viewport: { width: 1000, height: 600 } });
    page.on('pageerror', (e) => console.log(`# page error: ${e.message}`));
  });

  after(async () => {
    if (browser) await browser.close();
    if (view && view.proc.exitCode === null) {
      const exited = new Promise((r) => view.proc.once('exit', r));
      view.proc.kill('SIGTERM'); // (SIGINT may be ignored when the tests run in the background)
      const t = setTimeout(() => view.proc.kill('SIGKILL'), 5000);
      await exited;
      clearTimeout(t);
    }
    if (tmp) rmSync(tmp, { recursive: true, force: true });
  });

  test('streams the file and draws levels 0..s in increasing order before it has all arrived', async () => {
    await page.goto(view.url);
    await waitReady(page);
    const st = await page.evaluate(() => JSON.parse(JSON.stringify(window.nmcViewer)));
    assert.equal(st.error, null, `the page shows an error: ${st.error}`);
    assert.equal(st.status, 'ready');
    assert.equal(st.totalBytes, expected.file_bytes);
    assert.deepEqual(st.prefixes, expected.level_prefixes, 'level prefixes B_L (docs/format.md §3.5)');
    const levels = st.levelsDrawn.map((d) => d.level);
    for (let i = 1; i < levels.length; i++) assert.ok(levels[i] > levels[i - 1], `levels drawn out of order: ${levels}`);
    const early = st.levelsDrawn.filter((d) => d.bytesReceived < d.totalBytes);
    assert.ok(early.length >= 2, `only ${early.length} level(s) drawn before the whole file arrived: ` +
      JSON.stringify(st.levelsDrawn));
    assert.equal(levels[levels.length - 1], expected.levels.length - 1, 'the finest level is drawn last');
    for (const d of st.levelsDrawn) {
      const want = expected.levels[d.level];
      assert.ok(d.bytes <= d.bytesReceived, `level ${d.level} drawn before its ${d.bytes} bytes were in`);
      assert.equal(d.vertexCount, want.vertices, `vertices of level ${d.level} (Python decoder: ${want.vertices})`);
      assert.equal(d.faceCount, want.faces, `faces of level ${d.level}`);
    }
  });

  test('shows the finest level with the Python decoder\'s counts, beside the original', async () => {
    const st = await page.evaluate(() => JSON.parse(JSON.stringify(window.nmcViewer)));
    const top = expected.levels[expected.levels.length - 1];
    assert.equal(st.level, top.level);
    assert.equal(st.vertexCount, top.vertices);
    assert.equal(st.faceCount, top.faces);
    assert.ok(st.decodeMs > 0);
    assert.equal(st.decodedIn, 'worker', 'decoded off the main thread (web/viewer/decode-worker.js)');
    assert.deepEqual(st.original, { vertexCount: expected.original_vertices, faceCount: expected.original_faces });
    const text = await page.textContent('#stats');
    assert.match(text, new RegExp(top.vertices.toLocaleString('en-US')));
  });

  test('the canvas is not blank, in both views', async () => {
    const png = await page.locator('#canvas').screenshot();
    const v = await pngVariance(page, png);
    // An empty view is one clear colour (variance 0); a shaded mesh on it is far above 20.
    assert.ok(v.left > 20, `decoded view looks blank (luminance variance ${v.left.toFixed(2)})`);
    assert.ok(v.right > 20, `original view looks blank (luminance variance ${v.right.toFixed(2)})`);
  });

  test('the level slider decodes a coarser level with the Python decoder\'s counts', async () => {
    await page.evaluate(() => window.nmcViewer.setLevel(1));
    await page.waitForFunction(() => window.nmcViewer.level === 1, null, { timeout: 30000 });
    const st = await page.evaluate(() => ({ ...window.nmcViewer }));
    assert.equal(st.vertexCount, expected.levels[1].vertices);
    assert.equal(st.faceCount, expected.levels[1].faces);
    for (const id of ['flat', 'wire']) await page.check(`#${id}`);
    const v = await pngVariance(page, await page.locator('#canvas').screenshot());
    assert.ok(v.left > 20, `flat + wireframe view looks blank (variance ${v.left.toFixed(2)})`);
  });

  test('static page: dropped or picked .nmc files are decoded (cut, golden); bad ones show their error', async () => {
    const base = new URL(view.url);
    await page.goto(`${base.origin}/viewer/`);
    await page.waitForFunction(() => window.nmcViewer && window.nmcViewer.status === 'idle');
    assert.equal(await page.isVisible('#drop'), true, 'the drop zone is shown without ?file=');
    const drop = (bytes, name) => page.evaluate(([b, n]) => {
      const file = new File([new Uint8Array(b)], n, { type: 'application/octet-stream' });
      const dt = new DataTransfer();
      dt.items.add(file);
      document.getElementById('views').dispatchEvent(new DragEvent('drop', { dataTransfer: dt, bubbles: true, cancelable: true }));
    }, [bytes, name]);
    await drop([...readFileSync(path.join(tmp, 'torus.nmc'))], 'dropped.nmc');
    await waitReady(page);
    let st = await page.evaluate(() => ({ ...window.nmcViewer }));
    assert.equal(st.error, null, `the page shows an error: ${st.error}`);
    assert.equal(st.name, 'dropped.nmc');
    const top = expected.levels[expected.levels.length - 1];
    assert.equal(st.vertexCount, top.vertices);
    assert.equal(st.faceCount, top.faces);

    // the file picker takes the same path
    await page.setInputFiles('#picker', path.join(tmp, 'torus.nmc'));
    await waitReady(page);
    st = await page.evaluate(() => ({ ...window.nmcViewer }));
    assert.deepEqual([st.error, st.name, st.vertexCount], [null, 'torus.nmc', top.vertices]);

    // A cut file (docs/format.md §3.5: a prefix decodes to the levels it holds completely).
    const whole = readFileSync(path.join(tmp, 'torus.nmc'));
    await drop([...whole.subarray(0, expected.level_prefixes[1] + 10)], 'cut.nmc');
    await waitReady(page);
    st = await page.evaluate(() => ({ ...window.nmcViewer }));
    assert.equal(st.error, null, `cut file: the page shows an error: ${st.error}`);
    assert.deepEqual([st.level, st.truncated, st.vertexCount], [1, true, expected.levels[1].vertices]);
    await page.evaluate(() => window.nmcViewer.setLevel(0));
    await page.waitForFunction(() => window.nmcViewer.level === 0, null, { timeout: 30000 });
    assert.equal(await page.evaluate(() => window.nmcViewer.vertexCount), expected.levels[0].vertices);
    await drop([...whole.subarray(0, 100)], 'stub.nmc'); // not even level 0
    await waitReady(page);
    assert.match(await page.evaluate(() => window.nmcViewer.error), /^TruncatedFileError: /);

    // Every golden file (each codec, formats 1.0-1.2, progressive or not) against its frozen
    // counts; those the JavaScript decoder refuses by design (wavelet coefficients or neural
    // weights coded with constriction's range coder, formats 1.0/1.1) must show that on the page.
    const refusedName = /^(wavelet_\w+|neural)_1_[01]\.nmc$/;
    const refusal = /^UnsupportedError: .*constriction/;
    const golden = JSON.parse(readFileSync(path.join(REPO, 'tests', 'golden', 'expected.json'), 'utf8'));
    for (const [name, want] of Object.entries(golden)) {
      await drop([...readFileSync(path.join(REPO, 'tests', 'golden', name))], name);
      await waitReady(page);
      st = await page.evaluate(() => ({ ...window.nmcViewer }));
      if (refusedName.test(name)) {
        assert.match(st.error ?? '', refusal, `${name}: expected the decoder's refusal on the page`);
        assert.match(await page.textContent('#error'), refusal);
        continue;
      }
      assert.equal(st.error, null, `${name}: the page shows an error: ${st.error}`);
      assert.deepEqual([st.vertexCount, st.faceCount], [want.n_vertices, want.n_faces], `${name}: vertices, faces`);
    }

    await drop([...Buffer.from('this is a text file, not a compressed mesh at all.\n'.repeat(3))], 'notes.nmc');
    await waitReady(page);
    st = await page.evaluate(() => ({ ...window.nmcViewer }));
    assert.equal(st.status, 'error');
    assert.match(st.error, /NotAnNMCFileError/);
    assert.equal(await page.isVisible('#error'), true, 'the error is shown on the page');
    assert.match(await page.textContent('#error'), /NotAnNMCFileError/);
  });
});
