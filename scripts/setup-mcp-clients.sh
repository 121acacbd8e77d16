#!/usr/bin/env bash
# Installs the two real MCP clients the tests drive `agentic-robot mcp` with, both pinned:
# the official Python SDK (mcp, from tests/mcp/requirements.lock) in .venv-mcp, and the MCP
# Inspector CLI (npm, from tests/mcp/package-lock.json) in tests/mcp/node_modules.
# Idempotent: reinstalls only when a lock changed.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYO3_PYTHON:-python3}
venv=.venv-mcp
lock=tests/mcp/requirements.lock
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
if ! cmp -s "$lock" "$venv/.installed-lock"; then
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$lock"
  cp "$lock" "$venv/.installed-lock"
  echo "setup: MCP Python client ready ($venv)"
fi
if ! command -v npm >/dev/null; then
  echo "setup: npm not found; install Node.js 20+ for the MCP Inspector CLI test" >&2
  exit 1
fi
npm_lock=tests/mcp/package-lock.json
if ! cmp -s "$npm_lock" tests/mcp/node_modules/.installed-lock 2>/dev/null; then
  # --ignore-scripts: only the CLI is used; the web UI's postinstall is not needed.
  (cd tests/mcp && npm ci --silent --no-audit --no-fund --ignore-scripts)
  cp "$npm_lock" tests/mcp/node_modules/.installed-lock
  echo "setup: MCP Inspector CLI ready (tests/mcp/node_modules)"
fi
