#!/usr/bin/env bash
# ReGen's browser build beside onnxruntime-web on the same network, inputs and Chromium tab.
#
#   web/tests/bench_vs_ort.sh [--model models/object_base] [--iters N] [--rounds N] [--native-iters N]
#
# 1. A Python venv with torch, onnx and onnxruntime (native/scripts/torch_venv.sh:
#    ${REGEN_TORCH_VENV:-target/torch-venv}, filled when it lacks them).
# 2. `regen bench parity --batch 1` dumps one prediction's inputs and outputs for the model and
#    times that prediction natively at one thread (`--time`, RAYON_NUM_THREADS=1), before and after
#    the browser run (native_1t is the mean of the two).
# 3. The PyTorch twin exports the same prediction (tokenizer encode, 5 Euler steps, decode) to ONNX
#    (`torch_twin.py export-onnx`, checked against the dump and under onnxruntime).
# 4. web/build.sh builds the wasm module; onnxruntime-web (npm, pinned ORT_WEB_VERSION) is
#    installed under target/bench-ort; web/tests/peer/ is the page.
# 5. In headless Chromium both of ReGen's modules (pkg-relaxed/, which the demo loads where relaxed
#    SIMD validates, and the simd128 fallback pkg/) and ORT (wasm backend, SIMD, one thread) run the
#    prediction; outputs are compared (flat sample within 1e-3, else exit 1), then timed in
#    interleaved rounds, all wasm compiled by the optimising tier up front.
#
# Speeds are imagined steps/s of the page's generator: predictions/s x batch (1) x the steps one
# prediction stands for (the chunk loop's H). The last line of stdout is
#   {"regen":S,"ort":S,"ratio":R,"native_1t":S}
# with ratio = regen / ort (regen: the relaxed-SIMD module); the line before it holds the details
# (the simd128 module's speed, agreement, per-round rates).
set -euo pipefail

die() { echo "bench_vs_ort: error: $*" >&2; exit 1; }

MODEL=models/object_base ITERS=5 ROUNDS=7 NATIVE_ITERS=40 STEPS=5
ORT_WEB_VERSION=${ORT_WEB_VERSION:-1.31.1}
while [ $# -gt 0 ]; do
    case "$1" in
        --model) MODEL=${2:?--model needs a value}; shift ;;
        --iters) ITERS=${2:?--iters needs a value}; shift ;;
        --rounds) ROUNDS=${2:?--rounds needs a value}; shift ;;
        --native-iters) NATIVE_ITERS=${2:?--native-iters needs a value}; shift ;;
        -h|--help) sed -n '2,24p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) die "unknown argument $1 (expected --model M, --iters N, --rounds N, --native-iters N)" ;;
    esac
    shift
done
for v in "$ITERS" "$ROUNDS" "$NATIVE_ITERS"; do [[ "$v" =~ ^[1-9][0-9]*$ ]] || die "expected a positive integer, got $v"; done

cd "$(dirname "$0")/../.."
for f in native/scripts/torch_twin.py "$MODEL.json" "$MODEL.safetensors"; do [ -f "$f" ] || die "missing file $f"; done
WORK=target/bench-ort
SITE=$WORK/site
rm -rf "$SITE"
mkdir -p "$SITE/dump" "$SITE/ort"

# --- 1. venv ---
. native/scripts/torch_venv.sh
torch_venv bench_vs_ort 'import torch, numpy, safetensors, onnx, onnxruntime' torch numpy safetensors onnx onnxruntime

# --- 2. dump + native timing ---
cargo build --release -p regen-native >&2 || die "cargo build --release -p regen-native failed"
# Run before and after the browser (this host's speed drifts): the native figure is their mean.
native_run() {
    RAYON_NUM_THREADS=1 target/release/regen --json bench parity --model "$MODEL" --batch 1 --flow-steps "$STEPS" \
        --out "$SITE/dump" --time "$NATIVE_ITERS" >"$WORK/native.$1.json" || die "regen bench parity failed"
}
native_run before

# --- 3. ONNX export ---
"$PY" -W ignore native/scripts/torch_twin.py export-onnx --dump "$SITE/dump" --out "$SITE/dump/model.onnx" \
    --steps "$STEPS" >"$WORK/export.out" || { cat "$WORK/export.out" >&2; die "the ONNX export failed"; }
tail -n 1 "$WORK/export.out" >"$WORK/export.json"
cat "$WORK/export.json" >&2

# --- 4. wasm module, onnxruntime-web, page ---
web/build.sh >&2 || die "web/build.sh failed"
cp -r web/dist/pkg web/dist/pkg-relaxed "$SITE/"
cp web/tests/peer/* "$SITE/"
if [ ! -f "$WORK/npm/node_modules/onnxruntime-web/package.json" ] ||
    ! grep -q "\"version\": \"$ORT_WEB_VERSION\"" "$WORK/npm/node_modules/onnxruntime-web/package.json"; then
    mkdir -p "$WORK/npm"
    npm install --prefix "$WORK/npm" --no-save --no-audit --no-fund "onnxruntime-web@$ORT_WEB_VERSION" >&2 \
        || die "npm install onnxruntime-web@$ORT_WEB_VERSION failed"
fi
ORT_DIST=$WORK/npm/node_modules/onnxruntime-web/dist
for f in ort.wasm.min.mjs ort-wasm-simd-threaded.mjs ort-wasm-simd-threaded.wasm; do
    cp "$ORT_DIST/$f" "$SITE/ort/" || die "onnxruntime-web $ORT_WEB_VERSION lacks dist/$f"
done
[ -d web/node_modules/playwright-core ] || (cd web && npm ci --no-audit --no-fund >&2) || die "npm ci in web/ failed"

# --- 5. the browser run ---
node web/tests/bench_vs_ort.mjs "$SITE" "$ITERS" "$ROUNDS" "$STEPS" >"$WORK/browser.json" \
    || die "the browser run failed"
native_run after
python3 - "$WORK" <<'PY'
import json, sys
from pathlib import Path

sys.path.insert(0, "native/scripts")
import bench_json  # noqa: E402

work = Path(sys.argv[1])

def last_json(path):
    return bench_json.last_json(path, "bench_vs_ort")

runs = [last_json(work / f"native.{w}.json") for w in ("before", "after")]
export, browser = (last_json(work / f) for f in ("export.json", "browser.json"))
native = dict(runs[0], predictions_per_s=sum(r["predictions_per_s"] for r in runs) / 2,
              runs=[r["predictions_per_s"] for r in runs])
if "error" in browser:
    sys.exit(f"bench_vs_ort: error: the page failed: {browser['error']}")
per = browser["stepsPerPrediction"] * browser["batch"]
mods = browser["modules"]
# `regen` is the module the demo loads in this Chromium (relaxed SIMD validates here); the
# simd128 fallback's figure is in the details line.
out = {
    "regen": mods["pkg-relaxed"]["predictionsPerS"] * per,
    "ort": browser["ort"]["predictionsPerS"] * per,
    "native_1t": native["predictions_per_s"] * per,
}
out["ratio"] = out["regen"] / out["ort"]
details = {
    "steps_per_prediction": per,
    "regen_simd128": mods["pkg"]["predictionsPerS"] * per,
    "ratio_simd128": mods["pkg"]["predictionsPerS"] * per / out["ort"],
    "regen_vs_native_1t": out["regen"] / out["native_1t"],
    "native": native, "export": export, "browser": browser,
}
print(json.dumps(details))
tol = 1e-3
for name, m in mods.items():
    if m["sample_vs_ort"] > tol:
        sys.exit(f"bench_vs_ort: error: {name} and onnxruntime-web disagree by {m['sample_vs_ort']:.3g} (> {tol:g})")
print(json.dumps({k: round(out[k], 3) for k in ("regen", "ort", "ratio", "native_1t")}))
PY
