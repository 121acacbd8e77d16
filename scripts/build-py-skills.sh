#!/usr/bin/env bash
# Builds the Python skills (componentize-py, pinned in skills-py/requirements.txt) into
# components with no WASI imports (--stub-wasi). Their bytes differ from build to build, so they
# are built here rather than committed; tests admit them into a scratch library.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=.venv-skills
if [ ! -x "$venv/bin/componentize-py" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet -r skills-py/requirements.txt
fi
for dir in skills-py/*/; do
  name=$(basename "$dir")
  if [ ! -f "$dir/skill.wasm" ] || [ "$dir/app.py" -nt "$dir/skill.wasm" ] || [ wit/skill.wit -nt "$dir/skill.wasm" ]; then
    "$venv/bin/componentize-py" -d wit -w skill componentize app -p "$dir" --stub-wasi -o "$dir/skill.wasm" >/dev/null
    echo "built $dir/skill.wasm"
  fi
done
