# A short real campaign: MetaWorld v3 push through the Python backend, two to three minutes on
# 2 cores. Check it with `agentic-robot validate FILE`; start it with `agentic-robot run FILE`.
#
# What it shows: a baseline cloned from 2 expert demos (push: about 3% success), a strategy
# class that does not help (continue-training: NO_PROGRESS after 3 looks), a switch to one that
# does (collect-demos: 20 more demos), its promotion by the e-process on fresh episodes, and the
# exit read of the new champion on the locked holdout (ACCEPTANCE_PASSED, EXIT_TARGET_MET).
# The effect is real, not luck: behaviour cloning on push is data-limited (3000 fresh steps,
# 50 evaluation episodes each: 2 demos 0.02, 10 demos 0.38, 20 demos 0.64, 40 demos 0.74), so
# the gate sees a jump of about 80 points, far above its noise. Demos, training and evaluation
# are all seeded, so every run of this file tells the same story.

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
# A champion whose selection read reaches this gets its exit read; the exit read's one-sided
# Wilson bound must reach the acceptance target below. 0.7 leaves room under a ~0.9 champion.
target: 0.7

# The host runs this (non-invocable) tool itself and recomputes the metric from its
# per-episode lines; the measurement is signed.
evaluator:
  tool: evaluator

# One task: push is the task of the suite whose success rises steeply with demonstrations
# (reach stays at 0.1-0.2 from 2 to 20 demos; pick-place reaches 0.18 at 10).
# One look: 40 seeds of push, read by the candidate and the champion alike (paired); every look
# takes a fresh block of seeds from the evaluation pool (default 0..100000).
tasks: [push]
seeds: { start: 0, count: 40 }
episodes: 40

# The anytime-valid e-process over up to 3 fresh looks (120 paired episodes) per challenger.
# A +80-point challenger wins about 30 of 40 pairs against about 1: one look is enough even at a
# later comparison's smaller share of alpha (the first needs e >= 33, the second e >= 132). A
# challenger that does not help stops after 3 looks (NO_PROGRESS). Alpha bounds any false
# promotion over the whole campaign.
gate:
  rule: e-process
  alpha: 0.05
  max_looks: 3

# A deliberately weak baseline (2 demos), and a collect-demos round that adds 20 demos and
# trains the champion on all of them for 3000 more steps.
work:
  baseline_demos: 2
  more_demos: 20
  train_steps: 3000
  more_steps: 3000

stagnation_rounds: 2

# Unattended rounds use only validated skills (>= 3 rounds, >= 50% improving), plus the candidate
# skills listed here, which the objective allows for exploration. A deprecated skill never runs.
# The autopilot tries them in the backend's order, best promotion record first (this objective's
# notebook remembers earlier runs): continue-training first, then collect-demos.
explore_skills: [continue-training, collect-demos, dagger-relabel]

budget:
  max_rounds: 4
  max_episodes: 2000
  max_wall_time_s: 900

allowed_executables: [python]

# The locked holdout: 100 push seeds outside both seed pools, which no round selects or trains
# on. It is read once per champion whose selection reads meet the target; the run ends only if
# its one-sided Wilson lower bound (at the read's share of alpha) meets the target here, and
# ACCEPTANCE_FAILED records the figure and the campaign goes on.
acceptance:
  evaluator: { tool: evaluator }
  tasks: [push]
  seeds: { start: 2000000, count: 100 }
  episodes: 100
  target: 0.7
