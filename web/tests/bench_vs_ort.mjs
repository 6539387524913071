// The browser half of web/tests/bench_vs_ort.sh: `node web/tests/bench_vs_ort.mjs SITE ITERS ROUNDS
// STEPS` serves SITE (the page of web/tests/peer/ with the wasm module, onnxruntime-web and the
// dump), opens it in headless Chromium and prints the page's result as one JSON line.
import { resolve } from 'node:path';
import { chromium } from 'playwright-core';
import { serve } from './serve.mjs';

// Chromium compiles every wasm function with its optimising tier up front
// (--no-wasm-dynamic-tiering), for both contenders: the timings are of optimised code, not of a
// tier-up racing the first rounds.
const [site, iters = '5', rounds = '7', steps = '5'] = process.argv.slice(2);
if (!site) { console.error('usage: node web/tests/bench_vs_ort.mjs SITE [ITERS] [ROUNDS] [STEPS]'); process.exit(2); }
const args = ['--no-sandbox', '--disable-background-networking', '--disable-component-update', '--no-first-run',
  '--js-flags=--no-wasm-dynamic-tiering'];
const { server, url } = await serve(resolve(site));
const browser = await chromium.launch({ executablePath: process.env.CHROMIUM || '/usr/bin/chromium', args });
try {
  const page = await browser.newPage();
  page.on('console', (m) => { if (m.type() === 'error') console.error(`page: ${m.text()}`); });
  await page.goto(`${url}index.html?${new URLSearchParams({ iters, rounds, steps, pkgs: 'pkg-relaxed,pkg' })}`);
  await page.waitForFunction(() => window.peerResult !== undefined, null, { timeout: 900_000, polling: 500 });
  console.log(JSON.stringify(await page.evaluate(() => window.peerResult)));
} finally {
  await browser.close();
  server.close();
}
