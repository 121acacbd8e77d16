#!/usr/bin/env bash
# The README's first command, after setup: a real campaign on MetaWorld (the quick suite), end to
# end, then its replay, its measurement check, and its report. Pass the binary, the objective and
# the run folder the objective names.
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
"$bin" verify "$run"
echo
paths=$("$bin" report "$run")
echo "report: ${paths%%$'\n'*}"
