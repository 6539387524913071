#!/usr/bin/env bash
# Builds the browser demo into web/dist/ (self-contained: serve it with any static server, e.g.
# `python3 -m http.server -d web/dist 8080`): the two wasm modules (profile `web`: fat LTO; simd128
# from .cargo/config.toml; pkg-relaxed/ adds relaxed-SIMD FMAs), their wasm-bindgen JavaScript glue,
# the page, index.json and the shipped models. REGEN_WASM_NAMES=1 keeps function names (profiling).
# Installs wasm-bindgen-cli at exactly the version in Cargo.lock when it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never

web/wasm-bindgen.sh
rustup target list --installed 2>/dev/null | grep -q wasm32-unknown-unknown || rustup target add wasm32-unknown-unknown

rm -rf web/dist.tmp
mkdir -p web/dist.tmp/pkg web/dist.tmp/pkg-relaxed web/dist.tmp/models
# Two modules from one build of the dependencies: pkg/ (simd128) and pkg-relaxed/ (the fused
# products with relaxed-SIMD FMAs, feature relaxed-simd); the worker loads pkg-relaxed/ where the
# browser validates relaxed SIMD. The feature changes only regen-core and regen-web.
for variant in pkg:default pkg-relaxed:relaxed-simd; do
  dir=${variant%%:*} features=${variant#*:}
  if [ "$features" = default ]; then
    cargo build -q -p regen-web --target wasm32-unknown-unknown --profile web
  else
    cargo build -q -p regen-web --target wasm32-unknown-unknown --profile web --features "$features"
  fi
  names=(--remove-name-section)
  [ -z "${REGEN_WASM_NAMES:-}" ] || names=()
  wasm-bindgen --target web --no-typescript "${names[@]}" --remove-producers-section \
    --out-dir "web/dist.tmp/$dir" target/wasm32-unknown-unknown/web/regen_web.wasm
done
cp web/www/* web/dist.tmp/
# index.json: the model pairs under models/ with the tasks each model's JSON says it was trained on
# (the page adds their suites, regen_web::catalog).
{
  printf '{"models": ['
  sep=''
  for w in models/*.safetensors; do
    name=$(basename "$w" .safetensors)
    [ -f "models/$name.json" ] || continue
    trained=$(python3 -c 'import json, sys; print(json.dumps(json.load(open(sys.argv[1])).get("wam", {}).get("trained_tasks")))' \
      "models/$name.json")
    printf '%s\n  {"name": "%s", "weights": "models/%s.safetensors", "config": "models/%s.json", "bytes": %s, "trained_tasks": %s}' \
      "$sep" "$name" "$name" "$name" "$(stat -c %s "$w")" "$trained"
    sep=','
  done
  printf '\n]}\n'
} > web/dist.tmp/index.json
cp models/*.safetensors models/*.json web/dist.tmp/models/
rm -rf web/dist
mv web/dist.tmp web/dist

for wasm in web/dist/pkg/regen_web_bg.wasm web/dist/pkg-relaxed/regen_web_bg.wasm; do
  echo "build.sh: $wasm $(stat -c %s "$wasm") bytes ($(gzip -9 -c "$wasm" | wc -c) gzipped)"
done
echo "build.sh: web/dist ready"
