#!/usr/bin/env bash
# Creates the backend venv (.venv) from host/python/requirements.lock: MetaWorld, MuJoCo,
# numpy, pyarrow, pandas, pinned. Idempotent: reinstalls only when the lock changed.
# The pyo3 worker embeds the Python that built it (PYO3_PYTHON, default python3), so the venv
# must be made from that same interpreter.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYO3_PYTHON:-python3}
venv=.venv
lock=host/python/requirements.lock
stamp=$venv/.installed-lock
want=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
if [ -x "$venv/bin/python" ]; then
  have=$("$venv/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
  if [ "$have" != "$want" ]; then
    echo "setup: $venv was made with Python $have, the worker embeds $want; recreating it" >&2
    rm -rf "$venv"
  fi
fi
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
if ! cmp -s "$lock" "$stamp"; then
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$lock"
  cp "$lock" "$stamp"
  echo "setup: backend venv ready ($venv, $(wc -l < "$lock") pinned lines)"
fi
