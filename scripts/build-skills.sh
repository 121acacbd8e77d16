#!/usr/bin/env bash
# Builds the skills' core modules for wasm32-unknown-unknown (no WASI). `agentic-robot skill build`
# wraps them into components and installs them into skills/. Paths are remapped so the bytes do
# not depend on where the clone lives (the committed components' digests must reproduce).
set -euo pipefail
cd "$(dirname "$0")/.."
export RUSTFLAGS="--remap-path-prefix=$(pwd)/skills-wasm=/skills-wasm --remap-path-prefix=${CARGO_HOME:-$HOME/.cargo}=/cargo"
cargo build --release --locked --target wasm32-unknown-unknown --manifest-path skills-wasm/Cargo.toml
