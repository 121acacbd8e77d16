#!/usr/bin/env bash
# Runs the quick campaign end to end on the scripted backend, then shows its status and replays it.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=$1 objective=$2 run=$3
if [ -e "$run" ]; then
  echo "demo: removing the previous demo run $run" >&2
  rm -rf "$run"
fi
"$bin" validate "$objective"
"$bin" run "$objective"
echo
"$bin" status "$run"
echo
"$bin" replay "$run"
