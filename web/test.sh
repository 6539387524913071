#!/usr/bin/env bash
# The browser test: builds web/dist (web/build.sh), then runs web/tests/*.test.mjs under `node --test`
# in headless Chromium. The native comparison uses REGEN_BIN (default: target/debug/regen, which
# `cargo test --workspace` builds; built here when missing).
set -euo pipefail
cd "$(dirname "$0")/.."
web/build.sh
export REGEN_BIN="${REGEN_BIN:-$PWD/target/debug/regen}"
[ -x "$REGEN_BIN" ] || cargo build -q -p regen-native
cd web
exec node --test --test-reporter=spec tests/browser.test.mjs
