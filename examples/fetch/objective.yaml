# A campaign on a second real suite: Gymnasium Robotics' Fetch arm (reach, push), declared as
# data in suites/fetch.toml (Gymnasium ids, dict observation keys, horizon, `info["is_success"]`),
# with the scripted experts it names as the demonstrators. No Rust, no WebAssembly: a suite of
# your own is one more file like it (or the same table inline under `suite:`).

run_dir: runs/fetch

suite: ../../suites/fetch.toml

backend: gymnasium
tools: ../../tools
skills: ../../skills

metric: success_rate
comparison: ">="
target: 0.9

evaluator:
  tool: evaluator

# `tasks` defaults to the suite's (fetch-reach, fetch-push): 20 seeds each per look.
seeds: { start: 0, count: 20 }
episodes: 40

gate:
  rule: e-process
  alpha: 0.05
  max_looks: 4

stagnation_rounds: 2
explore_skills: [continue-training, collect-demos, dagger-relabel]

budget:
  max_rounds: 4
  max_episodes: 4000
  max_wall_time_s: 1800

allowed_executables: [python]
