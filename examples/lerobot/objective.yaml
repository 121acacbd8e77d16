# A campaign whose policy is LeRobot's: ACT trained by lerobot-train (a small config, CPU or a
# GPU when torch sees one), rolled out and measured in our suite like any checkpoint. Needs the
# optional LeRobot venv: `scripts/setup-lerobot.sh` (8.5 GB with CUDA torch; no CPU-only torch
# is on the registries we reach). No skill changes: `kinds` gives the skills that ask for the
# trainer (or the policy) LeRobot's.

run_dir: runs/lerobot

suite: quick
tasks: [reach, push]

backend: gymnasium
tools: ../../tools-lerobot
skills: ../../skills

kinds:
  trainer: lerobot-train
  policy: lerobot-policy

metric: success_rate
comparison: ">="
target: 0.8

# The LeRobot venv's evaluator runs LeRobot checkpoints; the host recomputes the metric from
# its per-episode lines and signs the measurement, as for every evaluator.
evaluator:
  tool: lerobot-evaluator

seeds: { start: 0, count: 20 }
episodes: 40

# Sizes for ACT at about 0.1 s a step on 2 cores.
work:
  baseline_demos: 10
  more_demos: 10
  train_steps: 600
  more_steps: 400

gate:
  rule: e-process
  alpha: 0.05
  max_looks: 3

stagnation_rounds: 2
explore_skills: [continue-training, collect-demos, dagger-relabel]

budget:
  max_rounds: 3
  max_episodes: 2000
  max_wall_time_s: 3600

allowed_executables: [python]
