"""The policy tool: load a checkpoint and act; roll it out, optionally relabelling with the expert.

The MLP is 2 hidden ReLU layers and a tanh output, on normalised observations; actions are in
MetaWorld's [-1, 1]^4.
"""

import numpy as np

from . import checkpoint, dataset, effects, progress, suite


class Mlp:
    """Forward pass of a trained checkpoint."""

    def __init__(self, arrays):
        self.w = [arrays[f"w{i}"] for i in range(3)]
        self.b = [arrays[f"b{i}"] for i in range(3)]
        self.mean, self.std = arrays["obs_mean"], arrays["obs_std"]

    def act(self, obs):
        h = (np.asarray(obs, dtype=np.float32) - self.mean) / self.std
        for w, b in zip(self.w[:2], self.b[:2]):
            h = np.maximum(h @ w + b, 0.0)
        return np.tanh(h @ self.w[2] + self.b[2])


class Expert:
    """The scripted experts behind the same interface (for reference evaluations)."""

    def __init__(self):
        self._by_task = {}

    def for_task(self, task):
        if task not in self._by_task:
            self._by_task[task] = suite.expert(task)
        return self._by_task[task].get_action


class LeRobotPolicy:
    """A LeRobot checkpoint folder (`.../pretrained_model`, as lerobot-train writes it), with its
    saved pre- and post-processors (normalisation). Needs the optional LeRobot venv."""

    def __init__(self, path):
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        config = PreTrainedConfig.from_pretrained(str(path))
        config.device = "cpu"
        self.policy = get_policy_class(config.type).from_pretrained(str(path), config=config)
        self.policy.eval()
        self.pre, self.post = make_pre_post_processors(config, pretrained_path=str(path), preprocessor_overrides={"device_processor": {"device": "cpu"}})

    def reset(self):
        self.policy.reset()

    def __call__(self, obs):
        import torch

        obs = np.asarray(obs, dtype=np.float32)
        batch = {"observation.state": torch.from_numpy(obs)[None], "observation.environment_state": torch.from_numpy(obs[dataset.ENV_STATE])[None]}
        with torch.inference_mode():
            action = self.post(self.policy.select_action(self.pre(batch)))
        return action[0].cpu().numpy()


def load(path):
    """A function task -> (obs -> action) for the checkpoint at `path`: our `.npz`, the expert
    marker, or a LeRobot checkpoint folder."""
    from pathlib import Path

    if Path(path).is_dir() and (Path(path) / "config.json").is_file():
        lerobot = LeRobotPolicy(path)
        return lambda _task: lerobot
    arrays, config = checkpoint.load(path)
    if config.get("policy") == "expert":
        return Expert().for_task
    mlp = Mlp(arrays)
    return lambda _task: mlp.act


def seeds_of(args, key="seeds"):
    seeds = args.get(key)
    if isinstance(seeds, dict):
        return list(range(int(seeds["start"]), int(seeds["start"]) + int(seeds["count"])))
    if not isinstance(seeds, list) or not seeds:
        raise ValueError(f"{key}: expected a non-empty list of integers or {{start, count}}")
    return [int(s) for s in seeds]


@effects.keyed
def main(args):
    """args: op (act|rollout), checkpoint; act: task, observation; rollout: tasks, seeds,
    relabel (write the visited states with expert labels as a dataset, for DAgger), store."""
    op = args.get("op", "rollout")
    act_for = load(args["checkpoint"])
    if op == "act":
        obs = np.asarray(args["observation"], dtype=np.float32)
        if obs.shape != (dataset.OBS_DIM,):
            raise ValueError(f"observation: expected {dataset.OBS_DIM} numbers, got shape {list(obs.shape)}")
        return {"action": act_for(suite.check_task(args["task"]))(obs).tolist()}
    if op != "rollout":
        raise ValueError(f"op: unknown operation {op!r}; expected act or rollout")
    tasks = [suite.check_task(t) for t in args["tasks"]]
    seeds = seeds_of(args)
    relabel = bool(args.get("relabel", False))
    episodes, success = [], {}
    for ti, task in enumerate(tasks):
        label = suite.expert(task).get_action if relabel else None
        wins = 0
        for k, seed in enumerate(seeds):
            ep = suite.rollout(task, seed, act_for(task), label=label)
            wins += ep["success"]
            episodes.append(ep)
            progress(ti * len(seeds) + k + 1, len(tasks) * len(seeds), f"rolling out {task}")
        success[task] = wins / len(seeds)
    if "_part_dir" in args:
        return {"part": dataset.leave_part(args["_part_dir"], episodes if relabel else []), "rollout_success": success, "episodes": len(episodes)}
    return _rollout_output(episodes, success, args)


@effects.keyed_merge
def merge(m):
    """The split rollout's output: the parts' episodes in order, as the unsplit call returns them."""
    episodes, success, count = [], {}, 0
    for part in m["parts"]:
        episodes.extend(dataset.take_part(part["part"]))
        success.update(part["rollout_success"])
        count += part["episodes"]
    out = _rollout_output(episodes, success, m["args"])
    out["episodes"] = count
    return out


def _rollout_output(episodes, success, args):
    out = {"rollout_success": success, "episodes": len(episodes)}
    if bool(args.get("relabel", False)):
        params = {"tasks": [suite.check_task(t) for t in args["tasks"]], "seeds": seeds_of(args), "checkpoint": checkpoint.file_digest(args["checkpoint"])}
        out.update(dataset.write(episodes, args.get("store", "datasets"), {"tool": "policy.relabel", "params": params}))
    return out
