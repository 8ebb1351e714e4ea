// Screenshot of the viewer: `nmc view FILE.nmc ORIGINAL` opened in headless Chromium, written as a
// PNG once the file is decoded (docs/viewer.png is armadillo at 16 KB beside its original).
//
//   node web/viewer/screenshot.mjs FILE.nmc ORIGINAL OUT.png [AZIMUTH ELEVATION]
//   (docs/viewer.png: armadillo_16KB.nmc ../shared/meshes/armadillo.obj docs/viewer.png 200 10)
//
// The Python of NMC_PYTHON (default .venv/bin/python) runs nmc view; Chromium is /usr/bin/chromium.

import { spawn } from 'node:child_process';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const REPO = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '..', '..');
const [file, original, out, az = '20', el = '10'] = process.argv.slice(2);
if (!out) {
  console.error('usage: screenshot.mjs FILE.nmc ORIGINAL OUT.png [AZIMUTH ELEVATION]');
  process.exit(2);
}
const py = process.env.NMC_PYTHON || path.join(REPO, '.venv', 'bin', 'python');
const view = spawn(py, ['-m', 'nmc', 'view', file, original, '--no-open'],
  { env: { ...process.env, PYTHONPATH: path.join(REPO, 'src') }, stdio: ['ignore', 'pipe', 'inherit'] });
const url = await new Promise((resolve, reject) => {
  let text = '';
  view.stdout.on('data', (d) => {
    text += d;
    const m = text.match(/^(http:\S+)$/m);
    if (m) resolve(m[1]);
  });
  view.on('exit', (code) => reject(new Error(`nmc view exited with ${code}`)));
});
const browser = await chromium.launch({ executablePath: process.env.NMC_CHROMIUM || '/usr/bin/chromium',
  args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync',
    '--use-angle=swiftshader', '--enable-unsafe-swiftshader'] });
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 720 }, deviceScaleFactor: 1 });
  await page.goto(`${url}&az=${az}&el=${el}`);
  await page.waitForFunction(() => ['ready', 'error'].includes(window.nmcViewer?.status), null, { timeout: 120000 });
  const st = await page.evaluate(() => ({ ...window.nmcViewer }));
  if (st.error) throw new Error(st.error);
  await page.screenshot({ path: out });
  console.log(`${out}: level ${st.level}, ${st.vertexCount} vertices, ${st.faceCount} faces, ${st.decodeMs.toFixed(1)} ms`);
} finally {
  await browser.close();
  view.kill('SIGINT');
}
