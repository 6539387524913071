// The page: pickers, two panels on one scrubber, the value and PSNR curves, the status line.
// All computing happens in worker.js; the page only draws. Scripts read window.regenDemo.
// Several replays ("Replays" > 1) run at once, one worker each (wasm has no threads here, so this
// is how the page uses more than one core): replay k starts from init + k; the panels show
// replay 0, and #chainList lists every replay's outcome.

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const H = 16;

const demo = {
  state: 'loading', error: null, backend: null, simd: null, wasm: null, steps: 0, values: [], stop: null,
  grounded: null, imaginedStepsPerS: null, firstBlockSeconds: null, firstBlockSinceLoad: null,
  firstActions: null, seedSeconds: null, groundedStepsPerS: null,
  chains: [], chainsImaginedStepsPerS: null, warmSeconds: null,
};
window.regenDemo = demo;

let index = null;
let res = 64;
let imagined = [];
let groundedFrames = [];
let psnrPerStep = [];
let ownModel = null;
let playing = null;
let runStarted = 0;
let mcapWanted = null;

const MAX_CHAINS = 8;
const INITS = 50; // initial states per task (the Init input's range)
let initMsg = null;

// A worker and what it has loaded; `once(type)` resolves on its next message of that type.
function spawn(label, onmessage) {
  const w = new Worker(new URL('./worker.js', import.meta.url), { type: 'module' });
  const wrap = { w, loadedKey: null, waiters: [] };
  wrap.once = (type) => new Promise((resolve) => wrap.waiters.push({ type, resolve }));
  w.onerror = (e) => setState('error', `${label}: ${e.message || 'failed'}`);
  w.onmessage = (e) => {
    const msg = e.data;
    const ready = wrap.waiters.filter((x) => x.type === msg.type);
    wrap.waiters = wrap.waiters.filter((x) => x.type !== msg.type);
    ready.forEach((x) => x.resolve(msg));
    onmessage(msg);
  };
  return wrap;
}

const main0 = spawn('worker', (msg) => onMain(msg));
const worker = main0.w;
const call = (msg, transfer = []) => worker.postMessage(msg, transfer);
const extra = []; // the workers of replays 1.. (made on first use)

function extraWorker(i) {
  if (!extra[i]) {
    extra[i] = spawn(`replay ${i + 1}'s worker`, (msg) => onChain(i + 1, msg));
    extra[i].w.postMessage(initMsg);
  }
  return extra[i];
}

function setState(state, error = null) {
  demo.state = state;
  demo.error = error;
  $('run').disabled = state === 'loading' || state === 'running';
  $('stop').disabled = state !== 'running';
  $('download').disabled = state !== 'done';
  statusLine();
}

function statusLine(extra = '') {
  const parts = [`state: ${demo.state}`];
  if (demo.backend) parts.push(`backend: ${demo.backend}`);
  if (demo.simd !== null) parts.push(`SIMD: ${demo.simd ? 'on' : 'off'}`);
  if (demo.wasm) parts.push(`wasm: ${demo.wasm}`);
  if (demo.imaginedStepsPerS) parts.push(`imagined ${demo.imaginedStepsPerS.toFixed(2)} steps/s`);
  if (demo.chainsImaginedStepsPerS) {
    parts.push(`${demo.chains.length} replays together: ${demo.chainsImaginedStepsPerS.toFixed(2)} imagined steps/s`);
  }
  if (demo.groundedStepsPerS) parts.push(`grounded ${demo.groundedStepsPerS.toFixed(0)} steps/s`);
  if (demo.error) parts.push(`error: ${demo.error}`);
  if (extra) parts.push(extra);
  $('status').textContent = parts.join(' · ');
}

// --- pickers -------------------------------------------------------------------------------
function fillSelect(sel, items, value) {
  sel.innerHTML = '';
  for (const [v, label] of items) {
    const o = document.createElement('option');
    o.value = v; o.textContent = label; sel.appendChild(o);
  }
  if (value !== undefined && items.some(([v]) => String(v) === String(value))) sel.value = String(value);
}

function modelsOf(suite) { return index.models.filter((m) => m.suite === suite); }

function fillTasks() {
  const suite = $('suite').value;
  const names = index.suites[suite].instructions;
  const items = names.map((n, i) => [i, `${i}: ${n}`]);
  fillSelect($('task'), items, $('task').value || 0);
  const m = currentModel();
  const trained = m ? m.trained : [];
  const firstNew = names.findIndex((_, i) => !trained.includes(i));
  fillSelect($('current'), items, firstNew < 0 ? 0 : firstNew);
}

function fillModels() {
  const suite = $('suite').value;
  const items = modelsOf(suite).map((m) => [m.name, m.name]);
  if (ownModel && ownModel.suite === suite) items.push(['__own', `your model (${ownModel.name})`]);
  fillSelect($('model'), items);
  fillTasks();
}

function currentModel() {
  const name = $('model').value;
  if (name === '__own') return ownModel;
  return index.models.find((m) => m.name === name) || null;
}

function settings() {
  return {
    suite: $('suite').value,
    task: Number($('task').value),
    current: Number($('current').value),
    seed: $('seedKind').value,
    init: Number($('init').value),
    feedback: $('loop').value,
    t_max: Number($('tmax').value),
    temperature: Number($('temp').value),
    flow_steps: Number($('flow').value),
    noise_seed: Number($('noiseSeed').value),
  };
}

// --- drawing -------------------------------------------------------------------------------
function drawPair(canvas, pair) {
  const ctx = canvas.getContext('2d');
  if (!pair) { ctx.clearRect(0, 0, canvas.width, canvas.height); return; }
  const img = ctx.createImageData(2 * res, res);
  for (const [k, src] of [[0, pair.a], [1, pair.w]]) {
    for (let y = 0; y < res; y++) {
      for (let x = 0; x < res; x++) {
        const s = 3 * (y * res + x);
        const d = 4 * (y * 2 * res + k * res + x);
        img.data[d] = src[s]; img.data[d + 1] = src[s + 1]; img.data[d + 2] = src[s + 2]; img.data[d + 3] = 255;
      }
    }
  }
  ctx.putImageData(img, 0, 0);
}

function splitFrames(bytes, count) {
  const n = res * res * 3;
  const out = [];
  for (let i = 0; i < count; i++) {
    out.push({ a: bytes.subarray(2 * i * n, (2 * i + 1) * n), w: bytes.subarray((2 * i + 1) * n, (2 * i + 2) * n) });
  }
  return out;
}

function polyline(values, lo, hi, width, color) {
  if (values.length === 0) return '';
  const tmax = Math.max(Number($('tmax').value), values.length);
  const pts = values.map((v, i) => {
    const x = (i / Math.max(tmax - 1, 1)) * 400;
    const y = 120 - ((Math.min(Math.max(v, lo), hi) - lo) / (hi - lo)) * 116 - 2;
    return `${x.toFixed(1)},${y.toFixed(1)}`;
  });
  return `<polyline fill="none" stroke="${color}" stroke-width="${width}" points="${pts.join(' ')}"/>`;
}

function xOf(t) { return (t / Math.max(Math.max(Number($('tmax').value), demo.steps) - 1, 1)) * 400; }

function drawCharts(t) {
  const v = demo.values;
  const thr = 120 - 0.99 * 116 - 2;
  let svg = `<line x1="0" x2="400" y1="${thr}" y2="${thr}" stroke="#c33" stroke-dasharray="4 3"/>`;
  if (demo.stop === 'value' && v.length >= 3) {
    const x0 = xOf(v.length - 3); const x1 = xOf(v.length - 1);
    svg += `<rect x="${x0}" y="0" width="${Math.max(x1 - x0, 2)}" height="120" fill="#c33" opacity="0.15"/>`;
  }
  if (demo.stop) svg += `<line x1="${xOf(v.length - 1)}" x2="${xOf(v.length - 1)}" y1="0" y2="120" stroke="#c33"/>`;
  svg += polyline(v, 0, 1, 2, '#2456a6');
  svg += `<line x1="${xOf(t)}" x2="${xOf(t)}" y1="0" y2="120" stroke="#888"/>`;
  $('valueChart').innerHTML = svg;
  let p = polyline(psnrPerStep.map((x) => Math.min(x, 40)), 5, 40, 2, '#2a8a3a');
  p += `<line x1="${xOf(H)}" x2="${xOf(H)}" y1="0" y2="120" stroke="#aaa" stroke-dasharray="2 2"/>`;
  p += `<line x1="${xOf(t)}" x2="${xOf(t)}" y1="0" y2="120" stroke="#888"/>`;
  $('psnrChart').innerHTML = p;
}

function show(t) {
  const last = Math.max(imagined.length, groundedFrames.length) - 1;
  t = Math.max(0, Math.min(t, last));
  $('scrubber').value = String(t);
  drawPair($('imagined'), imagined[t]);
  drawPair($('grounded'), groundedFrames[t]);
  const psnr = psnrPerStep[t] !== undefined ? ` · PSNR ${psnrPerStep[t].toFixed(1)} dB` : '';
  const value = demo.values[t] !== undefined ? ` · value ${demo.values[t].toFixed(3)}` : '';
  $('stepLabel').textContent = `step ${t} / ${Math.max(last, 0)}${value}${psnr}`;
  drawCharts(t);
}

function setScrubber() {
  const n = Math.max(imagined.length, groundedFrames.length);
  $('scrubber').max = String(Math.max(n - 1, 0));
  $('scrubber').disabled = n === 0;
  $('play').disabled = n === 0;
}

function togglePlay() {
  if (playing) { clearInterval(playing); playing = null; $('play').textContent = 'Play'; return; }
  $('play').textContent = 'Pause';
  playing = setInterval(() => {
    const t = Number($('scrubber').value) + 1;
    if (t > Number($('scrubber').max)) { togglePlay(); return; }
    show(t);
  }, 100);
}

// --- running -------------------------------------------------------------------------------
function modelKey(m) { return m === ownModel ? `own:${m.name}` : m.name; }

// A load message for model `m`; unless ?warm=0, with the settings of a one-call warm-up run (the
// worker's `load`): a ReGen-dagger seed is one rendered scene, and T_max H + 1 is one model call.
function loadMsg(m) {
  const warm = params.get('warm') === '0' ? null : { ...settings(), seed: 'dagger', t_max: H + 1 };
  if (m === ownModel) return { type: 'load', name: m.name, files: { weights: m.weights.slice(0), json: m.json }, warm };
  return { type: 'load', name: m.name, weights: m.weights, config: m.config, warm };
}

function chainCount() {
  const n = Math.floor(Number($('chains').value));
  return Number.isFinite(n) ? Math.min(Math.max(n, 1), MAX_CHAINS) : 1;
}

// Loads the model where it is missing, then starts every replay at once (so that the replays'
// imagination overlaps and their summed rate means something).
async function start() {
  const m = currentModel();
  if (!m) { setState('error', 'no model for this suite'); return; }
  imagined = []; groundedFrames = []; psnrPerStep = [];
  const s = settings();
  const n = chainCount();
  Object.assign(demo, { steps: 0, values: [], stop: null, grounded: null, imaginedStepsPerS: null,
    firstBlockSeconds: null, firstActions: null, seedSeconds: null, groundedStepsPerS: null,
    chainsImaginedStepsPerS: null,
    chains: Array.from({ length: n }, (_, k) => ({ init: (s.init + k) % INITS, state: 'running', steps: 0,
      stop: null, imaginedStepsPerS: null, success: null, firstActions: null, startedAt: null, imaginedAt: null })) });
  $('badgeImagined').textContent = ''; $('badgeGrounded').textContent = '';
  $('badgeImagined').className = 'badge'; $('badgeGrounded').className = 'badge';
  setState('running');
  drawChains();
  runStarted = performance.now();
  const workers = [main0, ...Array.from({ length: n - 1 }, (_, i) => extraWorker(i))];
  const key = modelKey(m);
  await Promise.all(workers.map((x) => {
    if (x.loadedKey === key) return null;
    x.loadedKey = key;
    const loaded = x.once('loaded');
    x.w.postMessage(loadMsg(m));
    return loaded;
  }));
  if (demo.state !== 'running') return; // an error while loading
  workers.forEach((x, k) => x.w.postMessage({ type: 'run', settings: { ...s, init: demo.chains[k].init } }));
}

// What every replay's worker reports, replay 0's included.
function onChain(k, msg) {
  const c = demo.chains[k];
  if (!c) { if (msg.type === 'error') setState('error', `replay ${k}: ${msg.error}`); return; }
  switch (msg.type) {
    case 'seeded': c.startedAt = performance.now(); break;
    case 'imagined':
      c.imaginedAt = performance.now(); c.steps = msg.status.steps; c.stop = msg.status.stop;
      c.firstActions = msg.status.firstActions;
      c.imaginedStepsPerS = msg.status.steps / Math.max(msg.genSeconds, 1e-9);
      break;
    case 'grounded': c.success = msg.grounded.success; break;
    case 'done': c.state = 'done'; break;
    case 'cancelled': c.state = 'cancelled'; break;
    case 'error': if (k > 0) setState('error', `replay ${k}: ${msg.error}`); return;
    default: return;
  }
  drawChains();
  if (['done', 'cancelled'].includes(msg.type)) finish();
}

// Once every replay has ended: their summed rate over the span from the first one's start of
// imagination to the last one's end, and the page's state.
function finish() {
  const cs = demo.chains;
  if (cs.some((c) => c.state === 'running')) return;
  if (cs.some((c) => c.state === 'cancelled')) { setState('ready'); return; }
  if (cs.length > 1) {
    const t0 = Math.min(...cs.map((c) => c.startedAt));
    const t1 = Math.max(...cs.map((c) => c.imaginedAt));
    demo.chainsImaginedStepsPerS = cs.reduce((a, c) => a + c.steps, 0) / Math.max((t1 - t0) / 1000, 1e-9);
  }
  setState('done');
}

function drawChains() {
  const list = $('chainList');
  list.innerHTML = '';
  if (demo.chains.length < 2) return;
  for (const c of demo.chains) {
    const li = document.createElement('li');
    const parts = [`init ${c.init}`, c.state];
    if (c.imaginedAt) parts.push(`${c.steps} steps, ${c.stop === 'value' ? 'value stop' : 'T_max'}, ${c.imaginedStepsPerS.toFixed(2)} steps/s`);
    if (c.success !== null) parts.push(c.success ? 'grounded: success' : 'grounded: no success');
    li.textContent = parts.join(' · ');
    list.appendChild(li);
  }
}

function onMain(msg) {
  switch (msg.type) {
    case 'catalog': index = msg.catalog; setupPickers(); break;
    case 'ready':
      demo.backend = msg.backend; demo.simd = msg.simd; demo.wasm = msg.wasm;
      setState('ready');
      if (params.get('autorun') === '1') start();
      break;
    case 'loaded':
      res = msg.res; demo.warmSeconds = msg.warmSeconds;
      statusLine(`model ${msg.name}: ${(msg.params / 1e6).toFixed(2)} M parameters`);
      break;
    case 'seeded': demo.seedSeconds = msg.seconds; break;
    case 'block': {
      const count = msg.to - msg.from;
      imagined.push(...splitFrames(msg.frames, count));
      demo.steps = msg.status.steps; demo.values = msg.status.values; demo.firstActions = msg.status.firstActions;
      demo.imaginedStepsPerS = msg.status.steps / Math.max(msg.genSeconds, 1e-9);
      if (demo.firstBlockSeconds === null) {
        demo.firstBlockSeconds = (performance.now() - runStarted) / 1000;
        demo.firstBlockSinceLoad = performance.now() / 1000;
      }
      setScrubber(); show(imagined.length - 1); statusLine();
      break;
    }
    case 'grounded': {
      const g = msg.grounded;
      groundedFrames = splitFrames(msg.frames, g.steps);
      psnrPerStep = g.psnrPerStep;
      demo.groundedStepsPerS = g.steps / Math.max(msg.groundSeconds, 1e-9);
      demo.grounded = { success: g.success, steps: g.steps, successStep: g.successStep, psnr: g.psnr,
        psnrPerStep: g.psnrPerStep, firstFrameIsSeed: g.firstFrameIsSeed, seededFrom: g.seededFrom,
        sameScene: g.sameScene };
      const gb = $('badgeGrounded');
      gb.textContent = g.success ? `grounded: task predicate true at t=${g.successStep}` : 'grounded: task predicate never true';
      if (!g.sameScene) gb.textContent += " (the seed's scene lacks this task's objects)";
      gb.className = `badge ${g.success ? 'ok' : 'no'}`;
      break;
    }
    case 'done': {
      demo.steps = msg.status.steps; demo.values = msg.status.values; demo.stop = msg.status.stop;
      demo.firstActions = msg.status.firstActions;
      demo.imaginedStepsPerS = msg.status.steps / Math.max(msg.genSeconds, 1e-9);
      const ib = $('badgeImagined');
      ib.textContent = demo.stop === 'value' ? `imagined: value stop at t=${demo.steps - 1}` : `imagined: T_max reached (${demo.steps} steps)`;
      ib.className = `badge ${demo.stop === 'value' ? 'ok' : 'no'}`;
      setScrubber(); show(0);
      break;
    }
    case 'mcap': {
      const blob = new Blob([msg.bytes], { type: 'application/octet-stream' });
      const a = document.createElement('a');
      a.href = URL.createObjectURL(blob);
      a.download = mcapWanted || 'imagined.mcap';
      document.body.appendChild(a); a.click(); a.remove();
      break;
    }
    case 'error': setState('error', msg.error); break;
    default: break;
  }
  onChain(0, msg);
}

async function loadOwn(files) {
  const list = Array.from(files);
  const w = list.find((f) => f.name.endsWith('.safetensors'));
  const j = list.find((f) => f.name.endsWith('.json'));
  if (!w || !j) { setState('error', 'pick both files of a model: NAME.safetensors and NAME.json'); return; }
  const json = await j.text();
  let suite = $('suite').value;
  try { JSON.parse(json); } catch (err) { setState('error', `${j.name} is not JSON: ${err.message}`); return; }
  ownModel = { name: w.name.replace(/\.safetensors$/, ''), suite, trained: [], weights: await w.arrayBuffer(), json };
  fillModels();
  $('model').value = '__own';
  setState(demo.state === 'error' ? 'ready' : demo.state);
}

// The pickers, once the worker has turned index.json into the catalog (regen_web::catalog).
function setupPickers() {
  const suites = Object.keys(index.suites).filter((s) => modelsOf(s).length > 0);
  // Goal first: its tasks share one scene, so a replay of an old task seeded with a new task's frames
  // can succeed when grounded (object and spatial scenes lack the other tasks' objects).
  const first = suites.includes('goal') ? 'goal' : suites[0];
  fillSelect($('suite'), suites.map((s) => [s, s]), params.get('suite') || first);
  fillModels();
  if (params.get('model')) $('model').value = params.get('model');
  fillTasks();
  // The generator's defaults come from the wasm module (regen generate's), then the URL.
  const d = index.defaults;
  $('loop').value = d.feedback; $('tmax').value = d.t_max; $('temp').value = d.temperature; $('flow').value = d.flow_steps;
  const set = (id, key) => { if (params.get(key) !== null) $(id).value = params.get(key); };
  set('task', 'task'); set('current', 'current'); set('seedKind', 'seed'); set('init', 'init'); set('tmax', 'tmax');
  set('loop', 'loop');
  set('temp', 'temperature'); set('flow', 'flow'); set('noiseSeed', 'noise'); set('chains', 'chains');
  const seedKindShown = () => { $('currentLabel').style.display = $('seedKind').value === 'dagger' ? 'none' : ''; };
  $('seedKind').onchange = seedKindShown;
  seedKindShown();
  $('suite').onchange = fillModels;
  $('model').onchange = fillTasks;
  $('run').onclick = start;
  $('stop').onclick = () => [main0, ...extra].forEach((x) => x.w.postMessage({ type: 'cancel' }));
  $('play').onclick = togglePlay;
  $('scrubber').oninput = () => show(Number($('scrubber').value));
  $('own').onchange = () => loadOwn($('own').files);
  $('download').onclick = () => {
    const s = settings();
    mcapWanted = `${s.suite}_task${s.task}_${s.seed}_init${s.init}.mcap`;
    call({ type: 'mcap' });
  };
}

async function main() {
  let text;
  try {
    const res = await fetch('index.json');
    if (!res.ok) throw new Error(`HTTP ${res.status}`);
    text = await res.text();
  } catch (err) { setState('error', `cannot read index.json: ${err.message}`); return; }
  initMsg = { type: 'init', index: text, res, webgl2Only: params.get('backend') === 'webgl2',
    wasm: params.get('wasm') || undefined };
  call(initMsg);
}

main();
