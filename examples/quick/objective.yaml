# An agentic-robotics objective. It is immutable for the life of a run: the run binds this
# file's sha256 at start and halts, with a ledger event, if the file changes.
# Check it with `agentic-robot validate FILE`; start a run with `agentic-robot run FILE`.

# Where the run lives (ledger, artifacts, notebook). Relative to this file's folder.
run_dir: runs/quick

# The benchmark the metric is measured on; tool quality is keyed by it.
suite: quick

# Which backend executes actions and evaluations. `scripted` is the deterministic in-process
# backend (a latent-skill model with paired per-episode noise) used for demos and crash tests.
backend: scripted

# What is optimised, in which direction, and the exit threshold: the run ends when the champion's
# measured metric satisfies `metric <comparison> target` (and the acceptance holdout, if any, passes).
metric: success_rate
comparison: ">="
target: 0.8

# How a candidate is measured: a registry tool (the host runs it; skills never can), or an argv
# template whose only placeholders are {checkpoint} and {eval_dir}, e.g.
#   evaluator: { command: ["python", "-m", "agentic_backend.evaluate", "--checkpoint", "{checkpoint}", "--out", "{eval_dir}"] }
evaluator:
  tool: scripted.evaluate

# One look: every (task, seed) pair, read by the candidate and the champion alike (paired).
# episodes must equal len(tasks) x len(seeds). These seeds are evaluation block 0; every later
# look and exit read takes a fresh block, these seeds shifted by whole spans, from the evaluation
# pool. Demonstrations and rollouts come from the training pool, which never meets it.
tasks: [reach, push]
seeds: { start: 0, count: 50 }
episodes: 100
seed_pools:
  evaluation: { start: 0, count: 100000 }
  training: { start: 100000, count: 900000 }

# The promotion gate: `e-process` (default) or `msprt` continue one anytime-valid test across
# fresh looks until it decides or the challenger's cap (max_looks, max_episodes) is reached;
# `fixed` screens with the Agresti-Caffo margin and confirms on one fresh look with McNemar.
# alpha bounds the probability of ANY false promotion over the whole campaign: the i-th
# comparison spends alpha * 6 / (pi^2 i^2).
gate:
  rule: e-process
  alpha: 0.05
  max_looks: 12

# The read that decides EXIT_TARGET_MET is the champion's exit read on a fresh block (or the
# acceptance holdout): `lower-bound` (its one-sided Wilson bound at the read's share of alpha
# must clear the target) or `point`.
exit_criterion: lower-bound

# After this many non-improving rounds in a row the next action set must switch strategy class.
stagnation_rounds: 2

# Unattended rounds use only validated skills (>= 3 rounds, >= 50% improving), plus the candidate
# skills listed here, which the objective allows for exploration. A deprecated skill never runs.
explore_skills: [continue-training, collect-demos, dagger-relabel]

# The run also ends when any budget is spent.
budget:
  max_rounds: 12
  max_episodes: 40000
  max_wall_time_s: 3600

# Executables a command in this objective (or a tool descriptor) may start. No shell is ever used.
allowed_executables: [python]

# Optional locked holdout, read only in the acceptance phase. Give it with its own evaluator:
# acceptance:
#   evaluator: { tool: scripted.evaluate }
#   tasks: [reach, push]
#   seeds: { start: 2000000, count: 25 }   # outside both pools
#   episodes: 50
#   target: 0.75
