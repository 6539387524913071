// The demo's Web Worker: the WAM, the simulator and the renderer run here (wasm), so the page never
// freezes. Messages in: init (index, res, webgl2Only, wasm), load, run, cancel, mcap. Messages out: catalog, ready, loaded, seeded,
// block, imagined (the imagination is over; grounding follows), grounded, done, mcap, error.

// Two builds of the same module (web/build.sh): pkg-relaxed/ runs its products with relaxed-SIMD
// fused multiply-adds, pkg/ (simd128 only) is the fallback. `relaxedSimd` validates a function
// that computes one f32x4.relaxed_madd; init's `wasm` ('relaxed-simd' | 'simd128') overrides.
const SPLAT_ONE = [0x43, 0x00, 0x00, 0x80, 0x3f, 0xfd, 0x13]; // f32.const 1; f32x4.splat
const MADD_BODY = [0x00, ...SPLAT_ONE, ...SPLAT_ONE, ...SPLAT_ONE, 0xfd, 0x85, 0x02, 0x0b];
const RELAXED_PROBE = new Uint8Array([0x00, 0x61, 0x73, 0x6d, 0x01, 0x00, 0x00, 0x00, // header
  0x01, 0x05, 0x01, 0x60, 0x00, 0x01, 0x7b, // type: () -> v128
  0x03, 0x02, 0x01, 0x00, // one function of that type
  0x0a, MADD_BODY.length + 2, 0x01, MADD_BODY.length, ...MADD_BODY]);
const relaxedSimd = () => { try { return WebAssembly.validate(RELAXED_PROBE); } catch (_) { return false; } };

let Demo = null;
let catalog = null;
let wasmModule = null;

async function loadModule(choice) {
  const relaxed = choice ? choice === 'relaxed-simd' : relaxedSimd();
  const m = await import(relaxed ? './pkg-relaxed/regen_web.js' : './pkg/regen_web.js');
  await m.default();
  ({ Demo, catalog } = m);
  wasmModule = Demo.wasm_module();
}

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
  // One hidden model call (msg.warm: settings whose seed is a single rendered scene) so that V8
  // compiles the hot wasm functions with its optimising tier now, at load, rather than during the
  // first replay's calls. The next run replaces this session.
  let warmSeconds = null;
  if (msg.warm) {
    const w0 = performance.now();
    await demo.start(JSON.stringify(msg.warm));
    demo.step_block();
    warmSeconds = (performance.now() - w0) / 1000;
  }
  post({ type: 'loaded', name: msg.name, ...info, warmSeconds });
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
  post({ type: 'imagined', status, genSeconds });
  const g0 = performance.now();
  const grounded = JSON.parse(await demo.ground());
  const groundSeconds = (performance.now() - g0) / 1000;
  const frames = demo.grounded_frames(0, grounded.steps);
  post({ type: 'grounded', grounded, groundSeconds, frames }, [frames.buffer]);
  post({ type: 'done', status, genSeconds });
}

const handlers = {
  async init(msg) {
    await loadModule(msg.wasm);
    post({ type: 'catalog', catalog: JSON.parse(catalog(msg.index)) });
    demo = await Demo.create(msg.res || 64, Boolean(msg.webgl2Only));
    post({ type: 'ready', backend: demo.backend(), simd: Demo.simd(), wasm: wasmModule });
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
