"""The evaluator: N episodes per task on the given seeds, one JSON line per episode.

Only the host runs it (the descriptor is not invocable), and the host recomputes the metric
from ``EVAL_DIR/episodes.jsonl``; this module's return value is provenance only.
"""

import json
import os
import socket
import time
from pathlib import Path

from . import policy, progress, suite

EPISODES_FILE = "episodes.jsonl"


def main(args):
    """args: suite, checkpoint, eval_dir, tasks, seeds (list or {start, count})."""
    on = suite.of(args.get("suite"))
    act_for = policy.load(args["checkpoint"], on)
    tasks = [on.check_task(t) for t in args["tasks"]]
    seeds = policy.seeds_of(args)
    out_dir = Path(args["eval_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".{EPISODES_FILE}.writing"
    total = len(tasks) * len(seeds)
    with open(tmp, "w") as f:
        for ti, task in enumerate(tasks):
            act = act_for(task)
            for k, seed in enumerate(seeds):
                started = time.perf_counter()
                ep = on.rollout(task, seed, act, keep_images=False)
                line = {"task": task, "seed": seed, "success": ep["success"], "steps": ep["steps"],
                        "return": round(ep["return"], 6), "wall_s": round(time.perf_counter() - started, 6)}
                f.write(json.dumps(line) + "\n")
                progress(ti * len(seeds) + k + 1, total, f"evaluating {task}")
        f.flush()
        os.fsync(f.fileno())
    os.rename(tmp, out_dir / EPISODES_FILE)
    return {"file": str(out_dir / EPISODES_FILE), "episodes": total, "ran_on": ran_on()}


def ran_on():
    """Where this call ran: the host and process (a Ray task adds its node: ray_executor)."""
    return f"{socket.gethostname()} pid {os.getpid()}"
