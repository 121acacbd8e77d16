#!/usr/bin/env bash
# Installs the pinned toolchains `agentic-robot skill build` and `skill new` use for skills not
# written in Rust: componentize-py (skills-py/requirements.txt) in skills-py/.venv, and
# componentize-js with the Agent Skills validator skills-ref (skills-js/package-lock.json) in
# skills-js/node_modules. Idempotent: reinstalls only when a lock changed. The library's Python and
# JavaScript components are committed (those toolchains do not rebuild the same bytes), so a
# clone runs them without building; these are for authors and for the tests that build.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/locked-install.sh
venv_from_lock python3 skills-py/.venv skills-py/requirements.txt "componentize-py"
npm_from_lock skills-js "componentize-js and skills-ref"
