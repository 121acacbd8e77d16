# The full campaign: MetaWorld v3, the ten mw10 tasks, 20 paired evaluation seeds each.
# Check it with `agentic-robot validate FILE`; start it with `agentic-robot run FILE`.

run_dir: runs/mw10

suite: mw10

# `metaworld` runs actions with the registry's tools (recorder, trainer, policy, dataset-editor,
# calibrator) in the pyo3 backend worker, and measures with the registry evaluator below.
backend: metaworld
tools: ../../tools
# Each round's strategy class runs as the skill of that name from this library.
skills: ../../skills

metric: success_rate
comparison: ">="
target: 0.7

# The host runs this (non-invocable) tool itself and recomputes the metric from its
# per-episode lines; the measurement is signed.
evaluator:
  tool: evaluator

# One look: 20 seeds on every task, read by the candidate and the champion alike (paired). Each
# look takes a fresh block of seeds from the evaluation pool; demonstrations and rollouts come
# from the training pool (the defaults: 0..100000 and 100000..1000000).
tasks: [reach, push, pick-place, peg-insert-side, assembly, pick-place-wall, push-wall, coffee-push, shelf-place, box-close]
seeds: { start: 0, count: 20 }
episodes: 200

# The anytime-valid e-process, continued across up to 6 fresh looks (1,200 paired episodes) per
# challenger; alpha bounds any false promotion over the whole campaign.
gate:
  rule: e-process
  alpha: 0.05
  max_looks: 6

stagnation_rounds: 2

# Unattended rounds use only validated skills (>= 3 rounds, >= 50% improving), plus the candidate
# skills listed here, which the objective allows for exploration. A deprecated skill never runs.
explore_skills: [continue-training, collect-demos, dagger-relabel]

budget:
  max_rounds: 12
  max_episodes: 40000
  max_wall_time_s: 7200

allowed_executables: [python]

# The locked holdout: 10 seeds per task outside both seed pools, that no round selects or trains
# on. It is the champion's exit read: read once per champion whose selection reads meet the
# target, and the run ends only if it passes the exit criterion here (by default its one-sided
# Wilson lower bound at the read's share of alpha); ACCEPTANCE_FAILED records the figure and the
# campaign continues. Any other read (a tool call or skill naming these seeds) is refused and logged.
acceptance:
  evaluator: { tool: evaluator }
  tasks: [reach, push, pick-place, peg-insert-side, assembly, pick-place-wall, push-wall, coffee-push, shelf-place, box-close]
  seeds: { start: 2000000, count: 10 }
  episodes: 100
  target: 0.7
