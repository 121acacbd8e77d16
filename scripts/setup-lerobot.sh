#!/usr/bin/env bash
# Optional: LeRobot 0.4.4 (the last release for Python 3.11) in its own venv, .venv-lerobot.
# It pulls CUDA torch (about 8.4 GB, a few minutes); nothing in `make test` needs it. With it,
# `cargo test --release --test all -- --ignored lerobot` loads our recorded datasets with
# LeRobotDataset, and tools-lerobot/ (lerobot-train, ACT on CPU) can be used as a tool folder.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYO3_PYTHON:-python3}
venv=.venv-lerobot
if [ ! -x "$venv/bin/python" ]; then
  "$python" -m venv "$venv"
fi
# The backend pins of requirements.txt except numpy and gymnasium, which lerobot pins itself.
"$venv/bin/pip" install --quiet --disable-pip-version-check lerobot==0.4.4 mujoco==3.3.0 metaworld==3.1.1 gymnasium-robotics==1.4.2 pyarrow==25.0.1 pandas packaging
echo "setup: $venv ready ($("$venv/bin/python" -c 'import lerobot; print("lerobot", lerobot.__version__)'))"
