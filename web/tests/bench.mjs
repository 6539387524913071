// Measures the demo in headless Chromium: `node web/tests/bench.mjs [DIST] [RUNS]` prints, per run,
// the backend, imagined and grounded steps/s, the seconds from page load (navigation start, empty
// cache) to the first imagined block, and the wasm size. Speed targets live here, not in the tests.
import { statSync } from 'node:fs';
import { join, resolve } from 'node:path';
import { chromium } from 'playwright-core';
import { serve, DIST } from './serve.mjs';

const dist = resolve(process.argv[2] || DIST);
const runs = Number(process.argv[3] || 3);
const args = ['--no-sandbox', '--disable-background-networking', '--disable-component-update', '--no-first-run',
  '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu'];
const { server, url } = await serve(dist);
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM || '/usr/bin/chromium', args });
const wasm = statSync(join(dist, 'pkg/regen_web_bg.wasm')).size;
for (const backend of ['webgl2', 'default']) {
  for (let i = 0; i < runs; i++) {
    const context = await browser.newContext(); // a fresh profile: empty Cache API, weights fetched
    const page = await context.newPage();
    const q = new URLSearchParams({ suite: 'object', model: 'object_base', task: '0', seed: 'regen', init: '0',
      tmax: '48', autorun: '1', ...(backend === 'webgl2' ? { backend } : {}) });
    await page.goto(`${url}index.html?${q}`);
    await page.waitForFunction(() => ['done', 'error'].includes(window.regenDemo?.state), null, { timeout: 300_000 });
    const d = await page.evaluate(() => window.regenDemo);
    console.log(JSON.stringify({ run: i, backend: d.backend, state: d.state, steps: d.steps,
      imaginedStepsPerS: +d.imaginedStepsPerS?.toFixed(2), groundedStepsPerS: +d.groundedStepsPerS?.toFixed(1),
      loadToFirstBlockS: +d.firstBlockSinceLoad?.toFixed(2), seedS: +d.seedSeconds?.toFixed(3), wasmBytes: wasm }));
    await context.close();
  }
}
await browser.close();
server.close();
