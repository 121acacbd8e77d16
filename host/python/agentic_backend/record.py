"""The recorder tool: roll out the suite's demonstrators and write a LeRobot v3.0 dataset.

Demonstration seeds default to 100000 and up, far from the evaluation seeds objectives use.
"""

from . import dataset, effects, progress, suite


@effects.keyed
def main(args):
    """args: suite, tasks (default: all of the suite's), episodes (per task), seed_start, store,
    successful_only. With
    `_part_dir` (the host split the call over tasks) the episodes are left there for `merge`."""
    on = suite.of(args.get("suite"))
    tasks = _tasks(args, on)
    per_task = int(args["episodes"])
    seed_start = int(args.get("seed_start", 100000))
    successful_only = bool(args.get("successful_only", False))
    episodes, success = [], {}
    total = per_task * len(tasks)
    for ti, task in enumerate(tasks):
        expert = on.expert_act(task)
        wins = 0
        for k in range(per_task):
            ep = on.rollout(task, seed_start + k, expert)
            wins += ep["success"]
            if ep["success"] or not successful_only:
                episodes.append(ep)
            progress(ti * per_task + k + 1, total, f"recording {task}")
        success[task] = wins / per_task
    if "_part_dir" in args:
        return {"part": dataset.leave_part(args["_part_dir"], episodes), "expert_success": success}
    return _write(episodes, success, args)


@effects.keyed_merge
def merge(m):
    """The split call's output: every part's episodes in order, written as the unsplit call writes them."""
    episodes, success = [], {}
    for part in m["parts"]:
        episodes.extend(dataset.take_part(part["part"]))
        success.update(part["expert_success"])
    return _write(episodes, success, m["args"])


def _tasks(args, on):
    return [on.check_task(t) for t in args.get("tasks") or on.tasks]


def _write(episodes, success, args):
    on = suite.of(args.get("suite"))
    params = {"tasks": _tasks(args, on), "episodes": int(args["episodes"]), "seed_start": int(args.get("seed_start", 100000)),
              "successful_only": bool(args.get("successful_only", False))}
    out = dataset.write(episodes, args.get("store", "datasets"), {"tool": "recorder", "params": params}, on)
    out["expert_success"] = success
    return out
