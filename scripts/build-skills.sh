#!/usr/bin/env bash
# Builds the skills' core modules for wasm32-unknown-unknown (no WASI). The host wraps them into
# components (`skills::componentize`) when it admits them.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --target wasm32-unknown-unknown --manifest-path skills-wasm/Cargo.toml
