"""The calibrator tool: normalisation statistics for a dataset, and an action-scale check.

`stats` computes per-feature mean/std/min/max/count (the shape of LeRobot's meta/stats.json)
and stores them as a new file ``STORE/<sha256>.json``. `describe` returns a checkpoint's
config (width, steps, the dataset it was trained on). `check` runs a checkpoint on the initial
states of a few episodes and compares its actions with the environment's action space.
"""

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from . import checkpoint, dataset, effects, policy, suite


@effects.keyed
def main(args):
    op = args.get("op", "stats")
    if op == "stats":
        obs, act = dataset.arrays(args["dataset"])
        stats = {"observation.state": dataset._stats(obs), "action": dataset._stats(act),
                 "dataset_digest": dataset.tree_digest(args["dataset"])}
        data = (json.dumps(stats, sort_keys=True, indent=2) + "\n").encode()
        digest = "sha256:" + hashlib.sha256(data).hexdigest()
        store = Path(args.get("store", "calibration"))
        store.mkdir(parents=True, exist_ok=True)
        path = store / f"{digest.removeprefix('sha256:')}.json"
        tmp = store / f".writing-{digest.removeprefix('sha256:')}-{os.getpid()}"
        tmp.write_bytes(data)
        effects.publish(tmp, path)  # visible once the call's receipt is durable
        return {"stats": str(path), "digest": digest, "frames": int(len(obs))}
    if op == "describe":
        _, config = checkpoint.load(args["checkpoint"])
        return dict(config, digest=checkpoint.file_digest(args["checkpoint"]))
    if op != "check":
        raise ValueError(f"op: unknown operation {op!r}; expected stats, check or describe")
    on = suite.of(args.get("suite"))
    act_for = policy.load(args["checkpoint"], on)
    tasks = [on.check_task(t) for t in args.get("tasks") or on.tasks]
    samples = int(args.get("samples", 5))
    report, ok = {}, True
    for task in tasks:
        env, _ = on.reset(task, 0)
        low, high = env.action_space.low, env.action_space.high
        actions = np.array([on.act(act_for(task), on.reset(task, s)[1]) for s in range(samples)])
        outside = int(np.sum((actions < low) | (actions > high)))
        saturated = float(np.mean(np.abs(actions) > 0.99 * np.maximum(np.abs(low), np.abs(high))))
        ok = ok and outside == 0
        report[task] = {"low": low.tolist(), "high": high.tolist(), "max_abs_action": float(np.abs(actions).max()),
                        "outside": outside, "saturated_fraction": saturated}
    return {"ok": ok, "tasks": report}
