// ReGen's wasm module and onnxruntime-web (wasm backend, SIMD, one thread) run one prediction of the
// same network on the same inputs (`regen bench parity`'s dump, the twin's ONNX export): outputs are
// compared, then predictions are timed in interleaved rounds. Query: iters (per round), rounds, steps.
// The result (or {error}) is left in window.peerResult.
import init, { Peer } from './pkg/regen_web.js';
import * as ort from './ort/ort.wasm.min.mjs';

const q = new URLSearchParams(location.search);
const iters = Number(q.get('iters') || 5);
const rounds = Number(q.get('rounds') || 5);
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
  await init();
  const [weights, config, inputs, expected, onnx] = await Promise.all([
    bytes('dump/model.safetensors'), fetch('dump/model.json').then((r) => r.text()),
    bytes('dump/inputs.safetensors'), bytes('dump/expected.safetensors'), bytes('dump/model.onnx')]);
  const peer = new Peer(weights, config, inputs, steps);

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
  const ortRun = () => session.run(feeds);

  // Agreement (first runs, also the warm-up).
  const ours = peer.run();
  const oursFrames = peer.frames();
  const theirs = await ortRun();
  const ref = safetensors(expected);
  const check = {
    sample_regen_vs_ort: maxAbs(ours, theirs.sample.data),
    frames_regen_vs_ort: maxAbs(oursFrames, theirs.frames.data),
    sample_wasm_vs_native: maxAbs(ours, ref.sample.data),
    frames_wasm_vs_native: maxAbs(oursFrames, ref.frames.data),
  };
  peer.run(); await ortRun();

  // Interleaved rounds: `iters` predictions of each, alternating which goes first.
  const regen = [], theirsRate = [];
  for (let r = 0; r < rounds; r++) {
    const timeRegen = () => { const s = performance.now(); for (let i = 0; i < iters; i++) peer.run(); return performance.now() - s; };
    const timeOrt = async () => { const s = performance.now(); for (let i = 0; i < iters; i++) await ortRun(); return performance.now() - s; };
    let a, b;
    if (r % 2 === 0) { a = timeRegen(); b = await timeOrt(); } else { b = await timeOrt(); a = timeRegen(); }
    regen.push(iters * 1000 / a); theirsRate.push(iters * 1000 / b);
  }
  return {
    batch: peer.batch(), steps, iters, rounds, stepsPerPrediction: Peer.steps_per_prediction(),
    regenPredictionsPerS: median(regen), ortPredictionsPerS: median(theirsRate),
    regenRounds: regen, ortRounds: theirsRate, ortVersion: ort.env.versions?.web ?? null,
    crossOriginIsolated: self.crossOriginIsolated, ...check,
  };
}

main().then((r) => { window.peerResult = r; document.getElementById('out').textContent = JSON.stringify(r, null, 1); },
  (e) => { window.peerResult = { error: String(e?.stack || e) }; document.getElementById('out').textContent = String(e); });
