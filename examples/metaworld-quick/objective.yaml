# A small real campaign: MetaWorld v3 (reach, push, pick-place) through the Python backend.
# Check it with `agentic-robot validate FILE`; start it with `agentic-robot run FILE`.

run_dir: runs/quick

# A shipped suite (suites/quick.toml); a suite file or an inline one works the same (docs/suites.md).
suite: quick

# `metaworld` runs actions with the registry's tools (recorder, trainer, policy, dataset-editor,
# calibrator) in the pyo3 backend worker, and measures with the registry evaluator below.
backend: metaworld
tools: ../../tools
# Each round's strategy class runs as the skill of that name from this library.
skills: ../../skills

metric: success_rate
comparison: ">="
target: 0.8

# The host runs this (non-invocable) tool itself and recomputes the metric from its
# per-episode lines; the measurement is signed.
evaluator:
  tool: evaluator

# One look: 20 seeds on each task, read by the candidate and the champion alike (paired); every
# look takes a fresh block of seeds from the evaluation pool (default 0..100000).
tasks: [reach, push, pick-place]
seeds: { start: 0, count: 20 }
episodes: 60

# The anytime-valid e-process over up to 4 fresh looks (240 paired episodes) per challenger, so
# the demo stays short; alpha bounds any false promotion over the whole campaign.
gate:
  rule: e-process
  alpha: 0.05
  max_looks: 4

stagnation_rounds: 2

# Unattended rounds use only validated skills (>= 3 rounds, >= 50% improving), plus the candidate
# skills listed here, which the objective allows for exploration. A deprecated skill never runs.
explore_skills: [continue-training, collect-demos, dagger-relabel]

budget:
  max_rounds: 4
  max_episodes: 4000
  max_wall_time_s: 1800

allowed_executables: [python]
