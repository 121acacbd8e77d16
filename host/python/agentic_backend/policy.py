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
    """The suite's demonstrators behind the same interface (for reference evaluations)."""

    def __init__(self, on):
        self.on, self._by_task = on, {}

    def for_task(self, task):
        if task not in self._by_task:
            self._by_task[task] = self.on.expert_act(task)
        return self._by_task[task]


class LeRobotPolicy:
    """A LeRobot checkpoint folder (`.../pretrained_model`, as lerobot-train writes it), with its
    saved pre- and post-processors (normalisation). Needs the optional LeRobot venv."""

    def __init__(self, path, on):
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        self.on = on
        config = PreTrainedConfig.from_pretrained(str(path))
        config.device = device()
        self.policy = get_policy_class(config.type).from_pretrained(str(path), config=config)
        self.policy.eval()
        self.pre, self.post = make_pre_post_processors(config, pretrained_path=str(path), preprocessor_overrides={"device_processor": {"device": config.device}})
        # A policy trained on images sees the suite's rendered frame under its image keys.
        self.image_keys = [k for k in config.input_features if k.startswith("observation.images")]
        self.wants_images = bool(self.image_keys)

    def reset(self):
        self.policy.reset()

    def __call__(self, obs, frame=None):
        import torch

        obs = np.asarray(obs, dtype=np.float32)
        env_state = np.ascontiguousarray(self.on.environment_state(obs), dtype=np.float32)
        batch = {"observation.state": torch.from_numpy(obs)[None], "observation.environment_state": torch.from_numpy(env_state)[None]}
        if self.wants_images:
            if frame is None:
                raise ValueError(f"checkpoint: the policy sees images ({self.image_keys}); suite {self.on.name} renders none (observation: state)")
            image = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).float().div(255.0)[None]
            batch.update({k: image for k in self.image_keys})
        with torch.inference_mode():
            action = self.post(self.policy.select_action(self.pre(batch)))
        return action[0].cpu().numpy()


def device():
    """Where a LeRobot policy runs: `AGENTIC_DEVICE` when the environment sets it (cpu, cuda),
    else a GPU when torch sees one, else the CPU."""
    import os

    import torch

    wanted = os.environ.get("AGENTIC_DEVICE", "auto")
    if wanted == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return wanted


def load(path, on):
    """A function task -> (state -> action) for the checkpoint at `path` on suite `on`: our
    `.npz`, the expert marker, a LeRobot checkpoint folder, or one packed by lerobot_train."""
    from . import lerobot_pack

    folder = lerobot_pack.folder_of(path)
    if folder is not None:
        lerobot = LeRobotPolicy(folder, on)
        return lambda _task: lerobot
    arrays, config = checkpoint.load(path)
    if config.get("policy") == "expert":
        return Expert(on).for_task
    mlp = Mlp(arrays)
    if mlp.mean.shape[0] != on.state_dim():
        raise ValueError(f"checkpoint: {path} takes {mlp.mean.shape[0]} state numbers; suite {on.name}'s state has {on.state_dim()} (trained on another suite?)")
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
    on = suite.of(args.get("suite"))
    act_for = load(args["checkpoint"], on)
    if op == "act":
        obs = np.asarray(args["observation"], dtype=np.float32)
        if obs.shape != (on.state_dim(),):
            raise ValueError(f"observation: expected {on.state_dim()} numbers (suite {on.name}'s state), got shape {list(obs.shape)}")
        act = act_for(on.check_task(args["task"]))
        if isinstance(act, suite.Raw) and on.family != "metaworld":
            raise ValueError(f"checkpoint: the expert marker's demonstrators read {on.name}'s raw observation, and `act` takes a state vector; roll them out instead")
        return {"action": np.asarray(act(obs)).tolist()}
    if op != "rollout":
        raise ValueError(f"op: unknown operation {op!r}; expected act or rollout")
    tasks = [on.check_task(t) for t in args["tasks"]]
    seeds = seeds_of(args)
    relabel = bool(args.get("relabel", False))
    episodes, success = [], {}
    for ti, task in enumerate(tasks):
        label = on.expert(task) if relabel else None
        wins = 0
        for k, seed in enumerate(seeds):
            ep = on.rollout(task, seed, act_for(task), label=label, keep_images=relabel)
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
        on = suite.of(args.get("suite"))
        params = {"tasks": [on.check_task(t) for t in args["tasks"]], "seeds": seeds_of(args), "checkpoint": checkpoint.file_digest(args["checkpoint"])}
        out.update(dataset.write(episodes, args.get("store", "datasets"), {"tool": "policy.relabel", "params": params}, on))
    return out
