#!/usr/bin/env bash
# Installs and checks everything the project needs. Idempotent; `make demo` and `make test` call it.
set -euo pipefail
cd "$(dirname "$0")/.."

need_rust="1.95"
if ! command -v cargo >/dev/null; then
  echo "setup: cargo not found; install Rust $need_rust or newer (rustup.rs)" >&2
  exit 1
fi
have=$(rustc --version | awk '{print $2}')
if [ "$(printf '%s\n%s\n' "$need_rust" "$have" | sort -V | head -1)" != "$need_rust" ]; then
  echo "setup: rustc $have is older than the required $need_rust" >&2
  exit 1
fi
# Skills are compiled for wasm32-unknown-unknown (no WASI imports).
if ! rustup target list --installed | grep -qx wasm32-unknown-unknown; then
  rustup target add wasm32-unknown-unknown
fi
# Fetch crates once, so the build and the tests work offline afterwards.
cargo fetch --locked >/dev/null
cargo fetch --locked --manifest-path skills-wasm/Cargo.toml >/dev/null
scripts/build-skills.sh
scripts/setup-skill-toolchains.sh
scripts/setup-python.sh
scripts/setup-gl.sh
scripts/setup-mcp-clients.sh
scripts/setup-mlflow.sh
scripts/setup-browser.sh
