// Measures the demo in headless Chromium: `node web/tests/bench.mjs [DIST] [RUNS] [REPLAYS]` prints, per
// run, the backend, imagined and grounded steps/s, the seconds from page load (navigation start, empty
// cache) to the first imagined block, and the wasm size. REPLAYS (default 1; a list such as 1,2) runs
// that many replays at once, one worker each, and adds their summed imagined steps/s
// (`togetherStepsPerS`, over the span from the first one's start to the last one's end) and each
// one's rate. BENCH_TMAX sets T_max (default 48), BENCH_WARM=0 skips the page's warm-up call at
// model load. Speed targets live here, not in the tests.
import { statSync } from 'node:fs';
import { join, resolve } from 'node:path';
import { chromium } from 'playwright-core';
import { serve, DIST } from './serve.mjs';

const dist = resolve(process.argv[2] || DIST);
const runs = Number(process.argv[3] || 3);
const replays = (process.argv[4] || '1').split(',').map(Number);
// A short replay (the page's default T_max 48: three model calls with the chunk loop) runs mostly
// in V8's baseline tier; BENCH_TMAX=400 measures closer to the steady state.
const tmax = process.env.BENCH_TMAX || '48';
// BENCH_WARM=0: no warm-up call at model load (the page's ?warm=0), to see the cold figure.
const warm = process.env.BENCH_WARM === '0' ? { warm: '0' } : {};
if (!replays.every((n) => Number.isInteger(n) && n >= 1 && n <= 8)) {
  console.error(`bench.mjs: REPLAYS must be integers in 1..8, got ${process.argv[4]}`);
  process.exit(2);
}
const args = ['--no-sandbox', '--disable-background-networking', '--disable-component-update', '--no-first-run',
  '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu'];
const { server, url } = await serve(dist);
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM || '/usr/bin/chromium', args });
const wasm = statSync(join(dist, 'pkg/regen_web_bg.wasm')).size;
for (const backend of ['webgl2', 'default']) {
  for (let i = 0; i < runs; i++) for (const chains of replays) {
    const context = await browser.newContext(); // a fresh profile: empty Cache API, weights fetched
    const page = await context.newPage();
    const q = new URLSearchParams({ suite: 'object', model: 'object_base', task: '0', seed: 'regen', init: '0',
      tmax, autorun: '1', chains: String(chains), ...warm, ...(backend === 'webgl2' ? { backend } : {}) });
    await page.goto(`${url}index.html?${q}`);
    await page.waitForFunction(() => ['done', 'error'].includes(window.regenDemo?.state), null, { timeout: 300_000 });
    const d = await page.evaluate(() => window.regenDemo);
    const together = chains > 1 ? { replays: chains, togetherStepsPerS: +d.chainsImaginedStepsPerS?.toFixed(2),
      eachStepsPerS: d.chains.map((c) => +c.imaginedStepsPerS.toFixed(2)) } : { replays: 1 };
    console.log(JSON.stringify({ run: i, ...together, backend: d.backend, state: d.state, steps: d.steps,
      imaginedStepsPerS: +d.imaginedStepsPerS?.toFixed(2), groundedStepsPerS: +d.groundedStepsPerS?.toFixed(1),
      loadToFirstBlockS: +d.firstBlockSinceLoad?.toFixed(2), warmS: d.warmSeconds === null ? null : +d.warmSeconds.toFixed(2), seedS: +d.seedSeconds?.toFixed(3), wasmBytes: wasm }));
    await context.close();
  }
}
await browser.close();
server.close();
