#!/usr/bin/env bash
# Installs the pinned toolchains `agentic-robot skill build` and `skill new` use for skills not
# written in Rust: componentize-py (skills-py/requirements.txt) in skills-py/.venv, and
# componentize-js with the Agent Skills validator skills-ref (skills-js/package-lock.json) in
# skills-js/node_modules. Idempotent: reinstalls only when a lock changed. The library's Python and
# JavaScript components are committed (those toolchains do not rebuild the same bytes), so a
# clone runs them without building; these are for authors and for the tests that build.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=skills-py/.venv
lock=skills-py/requirements.txt
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
if ! cmp -s "$lock" "$venv/.installed-lock"; then
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$lock"
  cp "$lock" "$venv/.installed-lock"
  echo "setup: componentize-py ready ($venv)"
fi
if ! command -v npm >/dev/null; then
  echo "setup: npm not found; install Node.js 20+ to build JavaScript skills" >&2
  exit 1
fi
npm_lock=skills-js/package-lock.json
if ! cmp -s "$npm_lock" skills-js/node_modules/.installed-lock 2>/dev/null; then
  # --ignore-scripts: the toolchain's binaries (wizer, weval) come as platform packages.
  (cd skills-js && npm ci --silent --no-audit --no-fund --ignore-scripts)
  cp "$npm_lock" skills-js/node_modules/.installed-lock
  echo "setup: componentize-js and skills-ref ready (skills-js/node_modules)"
fi
