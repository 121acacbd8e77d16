#!/usr/bin/env bash
# Installs the MLflow client `agentic-robot export RUN --mlflow DIR` logs runs with, pinned
# (host/python/export/requirements.lock), in its own venv .venv-mlflow: the export is optional
# and the backend venv stays free of MLflow's dependencies. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/locked-install.sh
venv_from_lock "${PYO3_PYTHON:-python3}" .venv-mlflow host/python/export/requirements.lock "MLflow export client"
