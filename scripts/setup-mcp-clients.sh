#!/usr/bin/env bash
# Installs the two real MCP clients the tests drive `agentic-robot mcp` with, both pinned:
# the official Python SDK (mcp, from tests/mcp/requirements.lock) in .venv-mcp, and the MCP
# Inspector CLI (npm, from tests/mcp/package-lock.json) in tests/mcp/node_modules.
# Idempotent: reinstalls only when a lock changed.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/locked-install.sh
venv_from_lock "${PYO3_PYTHON:-python3}" .venv-mcp tests/mcp/requirements.lock "MCP Python client"
npm_from_lock tests/mcp "the MCP Inspector CLI"
