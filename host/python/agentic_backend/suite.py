"""The benchmark suites: MetaWorld v3 tasks, state observations, binary per-episode success.

An episode is identified by (task, seed). MetaWorld's MT1 ignores ``reset(seed=...)`` when it
picks a task variation, so the episode's initial state is drawn here from the environment's own
reset distribution seeded by the episode seed alone: the same (task, seed) gives the same
initial state in every process, whatever ran before, and evaluations are paired.
"""

import numpy as np

HORIZON = 150

MW10 = [
    "reach", "push", "pick-place", "peg-insert-side", "assembly",
    "pick-place-wall", "push-wall", "coffee-push", "shelf-place", "box-close",
]
SUITES = {
    "mw10": MW10,
    "quick": ["reach", "push", "pick-place"],
}

_envs = {}  # task -> env; the worker keeps them warm across calls


def tasks_of(suite):
    try:
        return list(SUITES[suite])
    except KeyError:
        raise ValueError(f"suite: unknown suite {suite!r}; expected one of {sorted(SUITES)}") from None


def check_task(task):
    if task not in MW10:
        raise ValueError(f"task: unknown task {task!r}; expected one of {MW10}")
    return task


def _env(task):
    check_task(task)
    env = _envs.get(task)
    if env is None:
        import metaworld  # imported lazily: a cold import costs about a second

        name = f"{task}-v3"
        bench = metaworld.MT1(name, seed=0)
        env = bench.train_classes[name]()
        env.set_task(bench.train_tasks[0])
        # Sample the variation from env.np_random, which `seed` resets: (task, seed) -> state.
        env._freeze_rand_vec = False
        env.seeded_rand_vec = True
        _envs[task] = env
    return env


def reset(task, seed):
    """The environment for `task`, reset to episode `seed`'s initial state; returns (env, obs)."""
    env = _env(task)
    env.seed(int(seed))
    obs, _ = env.reset()
    return env, obs


def reset_for_bench(args):
    """Builds and resets one task's environment (the cold cost of a first call)."""
    reset(args["task"], 0)
    return args["task"]


def expert(task):
    """MetaWorld's scripted expert for `task`."""
    from metaworld.policies import ENV_POLICY_MAP

    return ENV_POLICY_MAP[f"{check_task(task)}-v3"]()


def rollout(task, seed, act, label=None, horizon=HORIZON):
    """Runs one episode with `act(obs) -> action`; success is success at any step.

    With `label(obs) -> action`, also records that labeller's action at every visited state
    (DAgger relabelling). Returns a dict with the observations, actions (or labels), success,
    steps and return.
    """
    env, obs = reset(task, seed)
    if hasattr(act, "reset"):
        act.reset()  # policies with internal state (action chunking) start each episode fresh
    observations, actions = [], []
    success, total, steps = False, 0.0, 0
    for steps in range(1, horizon + 1):
        action = np.clip(np.asarray(act(obs), dtype=np.float64), -1.0, 1.0)
        observations.append(np.asarray(obs, dtype=np.float32))
        actions.append(np.clip(label(obs), -1.0, 1.0).astype(np.float32) if label else action.astype(np.float32))
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        success = success or bool(info.get("success", 0.0))
        if terminated or truncated:
            break
    return {
        "task": task, "seed": int(seed), "observations": observations, "actions": actions,
        "success": success, "steps": steps, "return": total,
    }
