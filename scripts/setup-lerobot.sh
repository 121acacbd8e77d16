#!/usr/bin/env bash
# Optional: LeRobot 0.4.4 (the last release for Python 3.11) in its own venv, .venv-lerobot.
# It pulls CUDA torch (about 8.4 GB, a few minutes); nothing in `make test` needs it. With it,
# `cargo test --release --test metaworld -- --ignored lerobot` loads our recorded datasets with
# LeRobotDataset, and tools-lerobot/ (lerobot-train, ACT on CPU) can be used as a tool folder.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYO3_PYTHON:-python3}
venv=.venv-lerobot
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check -r host/python/requirements.lock lerobot==0.4.4
echo "setup: $venv ready ($("$venv/bin/python" -c 'import lerobot; print("lerobot", lerobot.__version__)'))"
