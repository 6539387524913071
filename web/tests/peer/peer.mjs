// ReGen's wasm modules and onnxruntime-web (wasm backend, SIMD, one thread) run one prediction of
// the same network on the same inputs (`regen bench parity`'s dump, the twin's ONNX export):
// outputs are compared, then predictions are timed in interleaved rounds (each round runs every
// contender `iters` times, the starting contender rotating). Query: pkgs (comma-separated module
// folders, default `pkg-relaxed,pkg`), iters, rounds, steps. The result (or {error}) is left in
// window.peerResult.
import * as ort from './ort/ort.wasm.min.mjs';

const q = new URLSearchParams(location.search);
const pkgs = (q.get('pkgs') || 'pkg-relaxed,pkg').split(',');
const iters = Number(q.get('iters') || 5);
const rounds = Number(q.get('rounds') || 7);
const steps = Number(q.get('steps') || 5);

const bytes = async (url) => {
  const res = await fetch(url);
  if (!res.ok) throw new Error(`cannot fetch ${url}: HTTP ${res.status}`);
  return new Uint8Array(await res.arrayBuffer());
};

// The tensors of a safetensors file (F32 only): name -> { shape, data }.
function safetensors(buf) {
  const view = new DataView(buf.buffer, buf.byteOffset, buf.byteLength);
  const n = Number(view.getBigUint64(0, true));
  const header = JSON.parse(new TextDecoder().decode(buf.subarray(8, 8 + n)));
  const out = {};
  for (const [name, t] of Object.entries(header)) {
    if (name === '__metadata__') continue;
    if (t.dtype !== 'F32') throw new Error(`${name}: dtype ${t.dtype}, want F32`);
    const [a, b] = t.data_offsets;
    out[name] = { shape: t.shape, data: new Float32Array(buf.slice(8 + n + a, 8 + n + b).buffer) };
  }
  return out;
}

const maxAbs = (a, b) => {
  if (a.length !== b.length) throw new Error(`lengths ${a.length} vs ${b.length}`);
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
};
const median = (xs) => [...xs].sort((x, y) => x - y)[Math.floor(xs.length / 2)];

async function main() {
  const [weights, config, inputs, expected, onnx] = await Promise.all([
    bytes('dump/model.safetensors'), fetch('dump/model.json').then((r) => r.text()),
    bytes('dump/inputs.safetensors'), bytes('dump/expected.safetensors'), bytes('dump/model.onnx')]);

  ort.env.wasm.numThreads = 1;
  ort.env.wasm.proxy = false;
  ort.env.wasm.wasmPaths = new URL('./ort/', location.href).href;
  const session = await ort.InferenceSession.create(onnx, { executionProviders: ['wasm'],
    graphOptimizationLevel: 'all' });
  const t = safetensors(inputs);
  const feeds = {};
  for (const [name, key] of [['images', 'images'], ['proprio', 'pred_proprio'], ['text', 'pred_text'], ['noise', 'noise']]) {
    feeds[name] = new ort.Tensor('float32', t[key].data, t[key].shape);
  }
  const theirs = await session.run(feeds);
  const ref = safetensors(expected);

  // Each module: loaded, checked against onnxruntime-web and the native dump, run once more.
  const runners = { ort: () => session.run(feeds) };
  const modules = {};
  let stepsPerPrediction = null, batch = null;
  for (const pkg of pkgs) {
    const m = await import(`./${pkg}/regen_web.js`);
    await m.default();
    const peer = new m.Peer(weights, config, inputs, steps);
    const ours = peer.run();
    const frames = peer.frames();
    modules[pkg] = {
      module: m.Demo.wasm_module(),
      sample_vs_ort: maxAbs(ours, theirs.sample.data),
      frames_vs_ort: maxAbs(frames, theirs.frames.data),
      sample_vs_native: maxAbs(ours, ref.sample.data),
      frames_vs_native: maxAbs(frames, ref.frames.data),
    };
    peer.run();
    runners[pkg] = async () => peer.run();
    stepsPerPrediction = m.Peer.steps_per_prediction();
    batch = peer.batch();
  }
  await runners.ort();

  const names = Object.keys(runners);
  const rates = Object.fromEntries(names.map((k) => [k, []]));
  for (let r = 0; r < rounds; r++) {
    for (let i = 0; i < names.length; i++) {
      const k = names[(i + r) % names.length];
      const t0 = performance.now();
      for (let j = 0; j < iters; j++) await runners[k]();
      rates[k].push(iters * 1000 / (performance.now() - t0));
    }
  }
  for (const pkg of pkgs) Object.assign(modules[pkg], { predictionsPerS: median(rates[pkg]), rounds: rates[pkg] });
  return {
    batch, steps, iters, rounds, stepsPerPrediction, modules,
    ort: { predictionsPerS: median(rates.ort), rounds: rates.ort, version: ort.env.versions?.web ?? null },
    crossOriginIsolated: self.crossOriginIsolated,
  };
}

main().then((r) => { window.peerResult = r; document.getElementById('out').textContent = JSON.stringify(r, null, 1); },
  (e) => { window.peerResult = { error: String(e?.stack || e) }; document.getElementById('out').textContent = String(e); });
