// The demo's Web Worker: the WAM, the simulator and the renderer run here (wasm), so the page never
// freezes. Messages in: init, load, run, cancel, mcap. Messages out: catalog, ready, loaded, seeded,
// block, grounded, done, mcap, error.
import init, { Demo, catalog } from './pkg/regen_web.js';

const CACHE = 'regen-models-v1';
let demo = null;
let cancelled = false;

const post = (msg, transfer = []) => self.postMessage(msg, transfer);
const yieldToEvents = () => new Promise((r) => setTimeout(r, 0));

// Model files are fetched once and kept in the Cache API (where the browser offers it).
async function fetchCached(url) {
  let cache = null;
  try { cache = await caches.open(CACHE); } catch (_) { cache = null; }
  let res = cache ? await cache.match(url) : undefined;
  if (!res) {
    res = await fetch(url);
    if (!res.ok) throw new Error(`cannot fetch ${url}: HTTP ${res.status}`);
    if (cache) await cache.put(url, res.clone());
  }
  return res;
}

async function load(msg) {
  let weights, json;
  if (msg.files) {
    weights = new Uint8Array(msg.files.weights);
    json = msg.files.json;
  } else {
    const [w, j] = await Promise.all([fetchCached(msg.weights), fetchCached(msg.config)]);
    weights = new Uint8Array(await w.arrayBuffer());
    json = await j.text();
  }
  const info = JSON.parse(demo.load_model(weights, json));
  post({ type: 'loaded', name: msg.name, ...info });
}

async function run(settings) {
  cancelled = false;
  const t0 = performance.now();
  await demo.start(JSON.stringify(settings));
  post({ type: 'seeded', seconds: (performance.now() - t0) / 1000 });
  let shown = 0;
  let genSeconds = 0;
  for (;;) {
    const b0 = performance.now();
    const more = demo.step_block();
    genSeconds += (performance.now() - b0) / 1000;
    if (!more) break;
    const status = JSON.parse(demo.status());
    const frames = demo.imagined_frames(shown, status.steps);
    post({ type: 'block', status, from: shown, to: status.steps, frames, genSeconds,
      sinceStart: (performance.now() - t0) / 1000 }, [frames.buffer]);
    shown = status.steps;
    await yieldToEvents();
    if (cancelled) { post({ type: 'cancelled' }); return; }
  }
  const status = JSON.parse(demo.status());
  const g0 = performance.now();
  const grounded = JSON.parse(await demo.ground());
  const groundSeconds = (performance.now() - g0) / 1000;
  const frames = demo.grounded_frames(0, grounded.steps);
  post({ type: 'grounded', grounded, groundSeconds, frames }, [frames.buffer]);
  post({ type: 'done', status, genSeconds });
}

const handlers = {
  async init(msg) {
    await init();
    post({ type: 'catalog', catalog: JSON.parse(catalog(msg.index)) });
    demo = await Demo.create(msg.res || 64, Boolean(msg.webgl2Only));
    post({ type: 'ready', backend: demo.backend(), simd: Demo.simd() });
  },
  load,
  async run(msg) { await run(msg.settings); },
  async mcap() {
    const bytes = demo.mcap();
    post({ type: 'mcap', bytes }, [bytes.buffer]);
  },
};

// One message at a time: each call finishes before the next starts (cancel is the exception: it
// only sets a flag the running loop reads between blocks).
let queue = Promise.resolve();
self.onmessage = (e) => {
  const msg = e.data;
  if (msg.type === 'cancel') { cancelled = true; return; }
  queue = queue.then(() => handlers[msg.type](msg)).catch((err) => {
    post({ type: 'error', error: String((err && err.message) || err) });
  });
};
