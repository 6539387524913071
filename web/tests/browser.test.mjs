// The browser demo in headless Chromium (Debian's, through playwright-core): a URL starts a run
// without clicks; the page's window.regenDemo is checked, a screenshot of both panels must not be
// blank, and the downloaded MCAP must be readable by the official reader and regenerate natively
// (`regen generate --seed-episode`) with the same first block of actions.
// Needs web/dist (web/build.sh) and, for the native comparison, the `regen` binary (REGEN_BIN, else
// target/debug/regen) and .venv's Python `mcap` reader (.ci/setup).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { existsSync, mkdtempSync, readFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { serve, DIST } from './serve.mjs';
import { decodePng, distinctColours } from './png.mjs';

const ROOT = fileURLToPath(new URL('../../', import.meta.url));
const H = 16;
const ARGS = ['--no-sandbox', '--disable-background-networking', '--disable-component-update', '--no-first-run',
  '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--enable-unsafe-webgpu'];
const RUN = { suite: 'object', model: 'object_base', task: '0', seed: 'regen', init: '0', tmax: '48' };

let server; let base; let browser;
let firstBlock = null; // the first test's first block of actions (relaxed-SIMD module, WebGL2)

before(async () => {
  assert.ok(existsSync(join(DIST, 'index.html')), 'web/dist is missing: run web/build.sh first');
  ({ server, url: base } = await serve(DIST));
  browser = await chromium.launch({ executablePath: process.env.CHROMIUM || '/usr/bin/chromium', args: ARGS });
});

after(async () => {
  await browser?.close();
  server?.close();
});

/** Opens the page with `query`, waits for done (or error) and returns [page, regenDemo, seconds]. */
async function runPage(query) {
  const page = await browser.newPage({ acceptDownloads: true, viewport: { width: 1280, height: 900 } });
  const errors = [];
  page.on('pageerror', (e) => errors.push(e.message));
  const t0 = Date.now();
  await page.goto(`${base}index.html?${new URLSearchParams({ ...query, autorun: '1' })}`);
  await page.waitForFunction(() => ['done', 'error'].includes(window.regenDemo?.state), null, { timeout: 240_000 });
  const demo = await page.evaluate(() => window.regenDemo);
  assert.deepEqual(errors, [], 'no uncaught page error');
  assert.equal(demo.state, 'done', `the run ended in ${demo.state}: ${demo.error}`);
  return [page, demo, (Date.now() - t0) / 1000];
}

function checkRun(demo) {
  assert.ok(demo.steps > H, `more than H steps (${demo.steps})`);
  assert.equal(demo.values.length, demo.steps);
  for (const v of demo.values) assert.ok(v >= 0 && v <= 1, `value ${v} in [0, 1]`);
  assert.ok(['value', 'tmax'].includes(demo.stop), `stop ${demo.stop}`);
  // The chunk loop (the default) ends on a block and its terminal step: 2H + 1 steps within 48.
  if (demo.stop === 'tmax') assert.equal(demo.steps, 2 * H + 1);
  assert.equal(demo.simd, true, "the wasm module is built with simd128 and its GEMM runs gemm's simd128 kernels");
  const g = demo.grounded;
  assert.equal(g.steps, demo.steps, 'every imagined action is re-executed');
  assert.equal(g.firstFrameIsSeed, true, 'grounded frame 0 is the seed frame');
  assert.equal(g.psnrPerStep[0], 100, 'frame 0 of both panels is identical (PSNR capped at 100)');
  assert.equal(typeof g.success, 'boolean');
  assert.equal(demo.firstActions.length, H);
}

test('WebGL2 through SwiftShader: imagine, ground, download, regenerate natively', async () => {
  const [page, demo, seconds] = await runPage({ ...RUN, backend: 'webgl2' });
  console.log(`webgl2: ${JSON.stringify({ backend: demo.backend, steps: demo.steps, stop: demo.stop,
    imaginedStepsPerS: demo.imaginedStepsPerS, groundedStepsPerS: demo.groundedStepsPerS,
    firstBlockSeconds: demo.firstBlockSeconds, seedSeconds: demo.seedSeconds, pageSeconds: seconds,
    grounded: { success: demo.grounded.success, psnr: demo.grounded.psnr, sameScene: demo.grounded.sameScene } })}`);
  assert.match(demo.backend, /^WebGL2/);
  assert.equal(demo.wasm, 'relaxed-simd', 'Chromium validates relaxed SIMD, so the page loads pkg-relaxed/');
  checkRun(demo);

  // Both panels, drawn (several hundred distinct colours; a blank or one-colour canvas has few).
  await page.evaluate(() => { document.getElementById('scrubber').value = '20'; document.getElementById('scrubber').dispatchEvent(new Event('input')); });
  const shot = decodePng(await page.locator('#panels').screenshot());
  const colours = distinctColours(shot);
  console.log(`panels screenshot: ${shot.width}x${shot.height}, ${colours} colours`);
  assert.ok(colours >= 300, `the panels show ${colours} distinct colours`);

  // The download, read by the official mcap reader, and the same trajectory generated natively.
  const dir = mkdtempSync(join(tmpdir(), 'regen-web-'));
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#download')]);
  const file = join(dir, 'imagined.mcap');
  await download.saveAs(file);
  const python = join(ROOT, '.venv/bin/python');
  const read = (f) => JSON.parse(execFileSync(python, [join(ROOT, 'tests/python/read_mcap.py'), f, '--actions']));
  const browserEp = read(file);
  assert.equal(browserEp.meta.source, 'pseudo');
  assert.equal(browserEp.num_steps, demo.steps);

  const bin = process.env.REGEN_BIN || join(ROOT, 'target/debug/regen');
  const out = join(dir, 'native');
  const summary = JSON.parse(execFileSync(bin, ['--json', '--quiet', 'generate', '--model', 'models/object_base',
    '--suite', 'object', '--prev-tasks', RUN.task, '--seed-episode', file, '--replays', '1', '--t-max', RUN.tmax,
    '--seed', '0', '--out', out], { cwd: ROOT, env: { ...process.env, RAYON_NUM_THREADS: '1' } }));
  console.log(`native: ${summary.steps} steps at ${summary.steps_per_second.toFixed(2)} steps/s (1 thread)`);
  // The page and regen generate share their generator: the same loop, temperature and flow steps
  // by default (the page's inputs are filled from the wasm module's defaults).
  const nativeEp = read(join(out, 'object/task0/pseudo000.mcap'));
  assert.equal(nativeEp.num_steps, browserEp.num_steps, 'the same trajectory length');
  let worst = 0;
  for (let t = 0; t < H; t++) {
    for (let k = 0; k < 7; k++) worst = Math.max(worst, Math.abs(nativeEp.actions[t][k] - browserEp.actions[t][k]));
  }
  for (let t = 0; t < H; t++) {
    for (let k = 0; k < 7; k++) worst = Math.max(worst, Math.abs(demo.firstActions[t][k] - browserEp.actions[t][k]));
  }
  console.log(`first block of actions: native vs browser max |diff| = ${worst.toExponential(2)}`);
  assert.ok(worst <= 1e-3, `first block of actions differs by ${worst}`);
  firstBlock = demo.firstActions;
  await page.close();
});

test('WebGPU is tried on the simd128 fallback module, and the page reports what it used', async () => {
  const [page, demo] = await runPage({ ...RUN, wasm: 'simd128' });
  console.log(`default backend, wasm=simd128: backend ${demo.backend}, module ${demo.wasm}, ${demo.imaginedStepsPerS.toFixed(2)} imagined steps/s`);
  assert.match(demo.backend, /^(WebGPU|WebGL2)/);
  assert.equal(demo.wasm, 'simd128', '?wasm=simd128 loads the fallback module');
  checkRun(demo);
  // The fallback imagines the same first block as the relaxed module did (same seed and noise;
  // only the rounding of the multiply-adds and the renderer of the seed frames differ).
  if (firstBlock) {
    let worst = 0;
    for (let t = 0; t < H; t++) {
      for (let k = 0; k < 7; k++) worst = Math.max(worst, Math.abs(demo.firstActions[t][k] - firstBlock[t][k]));
    }
    console.log(`first block of actions: simd128 vs relaxed-simd module max |diff| = ${worst.toExponential(2)}`);
    assert.ok(worst <= 1e-3, `the fallback's first block differs by ${worst}`);
  }
  await page.close();
});

test('several replays at once, one worker each: replay 0 is the single run, the others start from the next inits', async () => {
  const [page, demo] = await runPage({ ...RUN, backend: 'webgl2', chains: '2' });
  const rates = demo.chains.map((c) => c.imaginedStepsPerS.toFixed(2));
  console.log(`2 replays: ${demo.chainsImaginedStepsPerS.toFixed(2)} imagined steps/s together (each: ${rates.join(', ')}); ` +
    `inits ${demo.chains.map((c) => c.init).join(', ')}, steps ${demo.chains.map((c) => c.steps).join(', ')}`);
  checkRun(demo);
  assert.equal(demo.chains.length, 2);
  assert.deepEqual(demo.chains.map((c) => c.init), [0, 1]);
  for (const c of demo.chains) {
    assert.equal(c.state, 'done');
    assert.ok(c.steps > H && c.firstActions.length === H, `replay from init ${c.init}: ${c.steps} steps`);
    assert.equal(typeof c.success, 'boolean');
  }
  assert.ok(demo.chainsImaginedStepsPerS > 0);
  const diff = (a, b) => Math.max(...a.flatMap((row, t) => row.map((v, k) => Math.abs(v - b[t][k]))));
  // Replay 0 is what the page imagines alone (same module, backend, init and noise).
  assert.deepEqual(demo.chains[0].firstActions, demo.firstActions);
  if (firstBlock) {
    const worst = diff(demo.chains[0].firstActions, firstBlock);
    assert.ok(worst <= 1e-6, `replay 0 differs from the single run by ${worst}`);
  }
  // Replay 1 starts from another initial state, so it imagines other actions.
  const apart = diff(demo.chains[1].firstActions, demo.chains[0].firstActions);
  assert.ok(apart > 1e-4, `replays from inits 0 and 1 agree to ${apart}`);
  const items = await page.locator('#chainList li').count();
  assert.equal(items, 2, 'the page lists both replays');
  await page.close();
});

test('a model picked with "load your own model" runs after a click', async () => {
  const page = await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(e.message));
  await page.goto(`${base}index.html?suite=goal&tmax=20`);
  await page.waitForFunction(() => window.regenDemo?.state === 'ready', null, { timeout: 60_000 });
  await page.setInputFiles('#own', [join(ROOT, 'models/goal_base.safetensors'), join(ROOT, 'models/goal_base.json')]);
  await page.waitForFunction(() => document.getElementById('model').value === '__own', null, { timeout: 30_000 });
  await page.selectOption('#task', '3');
  await page.click('#run');
  await page.waitForFunction(() => ['done', 'error'].includes(window.regenDemo.state), null, { timeout: 240_000 });
  const demo = await page.evaluate(() => window.regenDemo);
  assert.equal(demo.state, 'done', demo.error);
  assert.ok(demo.steps >= 3 && demo.steps <= 20, `${demo.steps} steps`);
  assert.equal(demo.grounded.sameScene, true, 'goal tasks share one scene');
  assert.deepEqual(errors, []);
  await page.close();
});
