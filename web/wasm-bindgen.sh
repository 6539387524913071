#!/usr/bin/env bash
# Installs wasm-bindgen-cli at exactly the `wasm-bindgen` version of Cargo.lock unless that version
# is already on the PATH (web/build.sh needs it; .ci/run starts it early, in the background).
set -euo pipefail
cd "$(dirname "$0")/.."
version=$(awk '$0 == "name = \"wasm-bindgen\"" { getline; gsub(/version = |"/, ""); print; exit }' Cargo.lock)
if [ -z "$version" ]; then echo "wasm-bindgen.sh: no wasm-bindgen in Cargo.lock" >&2; exit 2; fi
if command -v wasm-bindgen >/dev/null && [ "$(wasm-bindgen --version | awk '{print $2}')" = "$version" ]; then
  exit 0
fi
echo "wasm-bindgen.sh: installing wasm-bindgen-cli $version" >&2
# Not --locked: its lock file names a webpki-roots release the registry mirror here lacks.
# --force: cargo's install record can list the package while its binaries are gone (then a plain
# install is a silent no-op); reaching this line means the right version is not on the PATH anyway.
cargo install -q --force wasm-bindgen-cli --version "$version"
