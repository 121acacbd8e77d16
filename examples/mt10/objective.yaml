# MetaWorld MT10 under its published evaluation protocol (suites/mt10.toml): the benchmark's own
# 50 variations per task and 500-step episodes, so the champion's per-task success sits next to
# a paper's table. One look is every variation of every task once: 10 x 50 = 500 episodes.
# (Our default suites draw fresh variations per seed and stop at 150 steps: docs/suites.md.)

run_dir: runs/mt10

suite: mt10

backend: gymnasium
tools: ../../tools
skills: ../../skills

metric: success_rate
comparison: ">="
target: 0.8

evaluator:
  tool: evaluator

# Seeds 0..49 are the 50 variations and the suite's whole evaluation pool (deterministic
# episodes: one look of them). This objective is for scoring a checkpoint under the protocol:
#   agentic-robot measure CHECKPOINT --objective examples/mt10/objective.yaml
# A campaign on it measures its baseline and stops: no fresh block is left for a challenger.
seeds: { start: 0, count: 50 }
episodes: 500

gate:
  rule: e-process
  alpha: 0.05
  max_looks: 1

stagnation_rounds: 2
explore_skills: [continue-training, collect-demos, dagger-relabel]

budget:
  max_rounds: 1
  max_episodes: 20000
  max_wall_time_s: 14400

allowed_executables: [python]
