"""The recorder tool: roll out MetaWorld's scripted experts and write a LeRobot v3.0 dataset.

Demonstration seeds default to 100000 and up, far from the evaluation seeds objectives use.
"""

from . import dataset, progress, suite


def main(args):
    """args: tasks (or suite), episodes (per task), seed_start, store, successful_only."""
    tasks = [suite.check_task(t) for t in args.get("tasks") or suite.tasks_of(args.get("suite", "quick"))]
    per_task = int(args["episodes"])
    seed_start = int(args.get("seed_start", 100000))
    successful_only = bool(args.get("successful_only", False))
    episodes, success = [], {}
    total = per_task * len(tasks)
    for ti, task in enumerate(tasks):
        expert = suite.expert(task)
        wins = 0
        for k in range(per_task):
            ep = suite.rollout(task, seed_start + k, expert.get_action)
            wins += ep["success"]
            if ep["success"] or not successful_only:
                episodes.append(ep)
            progress(ti * per_task + k + 1, total, f"recording {task}")
        success[task] = wins / per_task
    params = {"tasks": tasks, "episodes": per_task, "seed_start": seed_start, "successful_only": successful_only}
    out = dataset.write(episodes, args.get("store", "datasets"), {"tool": "recorder", "params": params})
    out["expert_success"] = success
    return out
