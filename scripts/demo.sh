#!/usr/bin/env bash
# The README's first command, after setup: a real campaign on MetaWorld (the quick suite), end to
# end, then its replay, its measurement check, and its report. Pass the binary, the objective and
# the run folder the objective names. The demo starts from a clean slate every time: earlier demo
# runs (RUN, RUN-2, ...) and the objective's notebook, which would steer the autopilot, go first.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=$1 objective=$2 run=$3
for old in "$run" "$run"-[0-9]*; do
  if [ -e "$old" ]; then
    echo "demo: removing the previous demo run $old" >&2
    rm -rf "$old"
  fi
done
notebooks="$(dirname "$objective")/notebooks"
if [ -e "$notebooks" ]; then
  echo "demo: removing the demo's notebook $notebooks" >&2
  rm -rf "$notebooks"
fi
"$bin" validate "$objective"
# Exit 0: the target was met; 5: the budget ran out first (a run that tells its story either way).
status=0
"$bin" run "$objective" || status=$?
if [ "$status" -ne 0 ] && [ "$status" -ne 5 ]; then
  exit "$status"
fi
echo
"$bin" status "$run"
echo
"$bin" replay "$run"
"$bin" verify "$run"
echo
paths=$("$bin" report "$run")
echo "report: ${paths%%$'\n'*}"
echo "next: export PATH=\"$PWD/target/release:\$PATH\" to call agentic-robot by name (README: A real campaign on MetaWorld)"
