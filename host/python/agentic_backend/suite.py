"""Suites declared as data: Gymnasium environment ids, observation, horizon, success rule.

The host passes every tool the run's suite (``schemas/suite.schema.json``) as its ``suite``
argument; :func:`of` builds it once per worker. An episode is identified by (task, seed): the
same pair gives the same initial state in every process, so evaluations are paired.

- ``gymnasium`` family: ``gymnasium.make(env, max_episode_steps=horizon, **kwargs)`` after
  importing the suite's ``imports`` (which register the ids), reset with ``seed``. A dict
  observation is flattened in ``state_keys`` order, each key zero-padded to its widest task, so
  one policy sees one layout across the suite's tasks.
- ``metaworld`` family: MetaWorld v3's classes. ``variations: seeded`` draws the variation from
  the environment's own distribution under the episode seed (MT1 ignores ``reset(seed=...)``);
  ``benchmark`` plays ``MT10(seed=0)``'s published variation ``seed`` for seeds 0..49 (the
  suite's evaluation pool) and a fresh seeded variation for any other seed.

Success is ``info[success.key]`` truthy at any step, or at the last (``success.when``).
"""

import importlib
import json
import os
from pathlib import Path

import numpy as np

# Offscreen rendering on CPU (Mesa's EGL, llvmpipe), read by MuJoCo when it first renders.
os.environ.setdefault("MUJOCO_GL", "egl")

SHIPPED = Path(__file__).resolve().parents[3] / "suites"
DEFAULT = "mw10"

_suites = {}  # canonical JSON -> Suite; the worker keeps environments warm across calls


def of(spec=None):
    """The suite for a tool's ``suite`` argument: a suite object from the host, a shipped name,
    or None (the default suite) when the module is used directly."""
    if spec is None or isinstance(spec, str):
        spec = shipped(spec or DEFAULT)
    key = json.dumps(spec, sort_keys=True)
    if key not in _suites:
        _suites[key] = Suite(spec)
    return _suites[key]


def shipped(name):
    import tomllib

    path = SHIPPED / f"{name}.toml"
    if not path.is_file():
        names = sorted(p.stem for p in SHIPPED.glob("*.toml"))
        raise ValueError(f"suite: unknown suite {name!r}; expected one of {names}")
    return tomllib.loads(path.read_text())


def tasks_of(spec):
    return of(spec).tasks


def reset_for_bench(args):
    """Builds and resets one task's environment (the cold cost of a first call)."""
    s = of(args.get("suite"))
    s.reset(args["task"], 0)
    return args["task"]


def initial_state(args):
    """The state episode (task, seed) of the suite starts from: how a user (or a test) checks
    that two processes play the same episode, and which seeds share a variation."""
    s = of(args.get("suite"))
    return s.state(s.reset(args["task"], args["seed"])[1]).tolist()


def check(args):
    """Whether every environment id of the suite exists in this venv; the problems, by field."""
    spec = args["suite"]
    problems = []
    for module in spec.get("imports", []):
        try:
            importlib.import_module(module)
        except Exception as e:  # a missing package is the user's to install: name it
            problems.append({"field": "suite.imports", "message": f"cannot import {module!r} in this venv: {e}"})
    if spec["family"] == "metaworld":
        import metaworld

        # The published variations are MT10's: only its ten environments have them.
        known = set(_mt10().train_classes) if spec.get("variations") == "benchmark" else set(metaworld.ALL_V3_ENVIRONMENTS)
    else:
        import gymnasium as gym

        known = set(gym.envs.registry)
    for i, t in enumerate(spec["tasks"]):
        if t["env"] not in known:
            near = sorted(k for k in known if k.split("-")[0].lower() == t["env"].split("-")[0].lower())[:5]
            hint = f"; registered ids like it: {near}" if near else ""
            problems.append({"field": f"suite.tasks[{i}].env", "message": f"{t['env']!r} is not registered in this venv{hint}"})
    return {"problems": problems, "ids": len(spec["tasks"])}


class Suite:
    def __init__(self, spec):
        self.spec = spec
        self.name = spec["name"]
        self.family = spec["family"]
        self.horizon = int(spec["horizon"])
        self.fps = int(spec["fps"])
        self.robot_type = spec.get("robot_type", "unknown")
        success = spec.get("success") or {}
        self.success_key = success.get("key", "success")
        self.success_final = success.get("when", "any") == "final"
        self.observation = spec.get("observation", "state")
        self.camera = spec.get("camera")
        self.by_name = {t["name"]: t for t in spec["tasks"]}
        self.tasks = [t["name"] for t in spec["tasks"]]
        self._envs = {}
        self._layout = None
        for module in spec.get("imports", []):
            importlib.import_module(module)

    @property
    def images(self):
        return self.observation in ("pixels", "both")

    def check_task(self, task):
        if task not in self.by_name:
            raise ValueError(f"task: unknown task {task!r} in suite {self.name}; expected one of {self.tasks}")
        return task

    def instruction(self, task):
        return self.by_name[self.check_task(task)]["instruction"]

    # Environments -----------------------------------------------------------------------

    def env(self, task):
        t = self.by_name[self.check_task(task)]
        env = self._envs.get(task)
        if env is None:
            env = self._metaworld(t) if self.family == "metaworld" else self._gymnasium(t)
            self._envs[task] = env
        return env

    def _render_kwargs(self):
        if not self.images:
            return {}
        return {"render_mode": "rgb_array", "width": int(self.camera["width"]), "height": int(self.camera["height"])}

    def _gymnasium(self, t):
        import gymnasium as gym

        kwargs = dict(t.get("kwargs") or {})
        kwargs.update(self._render_kwargs())
        return gym.make(t["env"], max_episode_steps=self.horizon, **kwargs)

    def _metaworld(self, t):
        import metaworld

        name = t["env"]
        render = self._render_kwargs()
        if self.spec.get("variations") == "benchmark":
            bench = _mt10()
            env = bench.train_classes[name](**render)
            env._variations = [v for v in bench.train_tasks if v.env_name == name]
            env.set_task(env._variations[0])
        else:
            bench = metaworld.MT1(name, seed=0)
            env = bench.train_classes[name](**render)
            env.set_task(bench.train_tasks[0])
            # Sample the variation from env.np_random, which `seed` resets: (task, seed) -> state.
            env._freeze_rand_vec = False
            env.seeded_rand_vec = True
        env.max_path_length = max(env.max_path_length, self.horizon)
        return env

    def reset(self, task, seed):
        """The environment for `task`, reset to episode `seed`'s initial state; returns
        (env, raw observation)."""
        env = self.env(task)
        if self.family == "metaworld":
            variations = getattr(env, "_variations", None)
            if variations is not None:
                # The benchmark's variation `seed` for seeds 0..49; any other seed (the training
                # pool's) draws a fresh one, so no demonstration replays an evaluation episode.
                benchmark = int(seed) < len(variations)
                env.set_task(variations[int(seed)] if benchmark else variations[0])
                env._freeze_rand_vec = benchmark
                env.seeded_rand_vec = not benchmark
            env.seed(int(seed))
            obs, _ = env.reset()
        else:
            obs, _ = env.reset(seed=int(seed))
        return env, obs

    # The state vector -------------------------------------------------------------------

    def layout(self):
        """[(key, width)] of the flattened state (key None: the observation is a vector)."""
        if self._layout is None:
            widths = {}
            for task in self.tasks:
                space = self.env(task).observation_space
                if hasattr(space, "spaces"):
                    keys = self.spec.get("state_keys") or sorted(space.spaces)
                    for k in keys:
                        if k not in space.spaces:
                            raise ValueError(f"suite.state_keys: {k!r} is not a key of {task}'s observation ({sorted(space.spaces)})")
                        widths[k] = max(widths.get(k, 0), int(np.prod(space.spaces[k].shape)))
                else:
                    widths[None] = max(widths.get(None, 0), int(np.prod(space.shape)))
            self._layout = list(widths.items())
        return self._layout

    def state(self, obs):
        """The flat, padded float32 state vector of a raw observation."""
        parts = []
        for key, width in self.layout():
            v = np.asarray(obs if key is None else obs[key], dtype=np.float32).reshape(-1)
            parts.append(np.pad(v, (0, width - v.size)))
        return np.concatenate(parts)

    def state_names(self):
        if self.family == "metaworld":
            return METAWORLD_STATE_NAMES
        return [f"{key or 'state'}.{i}" for key, width in self.layout() for i in range(width)]

    def state_dim(self):
        return sum(w for _, w in self.layout())

    def action_dim(self):
        return int(np.prod(self.env(self.tasks[0]).action_space.shape))

    def action_names(self):
        if self.family == "metaworld":
            return ["delta_x", "delta_y", "delta_z", "gripper"]
        return [f"action.{i}" for i in range(self.action_dim())]

    def environment_state(self, state):
        """The part of the state that describes the world rather than the robot (LeRobot's
        ACT needs it as ``observation.environment_state`` without images)."""
        return np.asarray(state)[..., METAWORLD_ENV_STATE] if self.family == "metaworld" else np.asarray(state)

    def environment_names(self):
        names = self.state_names()
        return [names[i] for i in METAWORLD_ENV_STATE] if self.family == "metaworld" else names

    def render(self, env):
        frame = env.render()
        return np.asarray(frame, dtype=np.uint8)

    # Demonstrators ----------------------------------------------------------------------

    def expert(self, task):
        """The task's demonstrator: an object with ``get_action(raw observation)``."""
        declared = self.by_name[self.check_task(task)].get("expert")
        if declared is None and self.family == "metaworld":
            from metaworld.policies import ENV_POLICY_MAP

            return ENV_POLICY_MAP[self.by_name[task]["env"]]()
        if declared is None:
            raise ValueError(f"suite {self.name}: task {task!r} declares no expert (give `expert: module:function` or `checkpoint:PATH`)")
        if declared.startswith("checkpoint:"):
            from . import policy

            act = policy.load(declared.removeprefix("checkpoint:"), self)(task)
            return _OnState(self, act)
        module, function = declared.split(":", 1)
        return getattr(importlib.import_module(module), function)()

    def expert_act(self, task):
        """The task's demonstrator as a rollout policy (it reads the raw observation)."""
        return Raw(self.expert(task))

    def act(self, act, obs, state=None, frame=None):
        """`act`'s action for a raw observation: a :class:`Raw` act reads it, any other the state
        (and the rendered frame, when it `wants_images`)."""
        if isinstance(act, Raw):
            return act(obs)
        state = self.state(obs) if state is None else state
        return act(state, frame) if getattr(act, "wants_images", False) else act(state)

    def rollout(self, task, seed, act, label=None, keep_images=None):
        """Runs one episode with `act(state) -> action` (a :class:`Raw` act gets the raw
        observation; one that `wants_images` also gets each rendered frame).

        With `label` (an expert), also records its action at every visited state (DAgger
        relabelling). Returns the episode: states, actions, per-frame rewards and success, the
        images when the suite renders them and `keep_images` (default: whenever it renders),
        success, steps and return. A frame is rendered only to be kept or seen.
        """
        keep = self.images and (keep_images is None or keep_images)
        render = keep or (self.images and getattr(act, "wants_images", False))
        env, obs = self.reset(task, seed)
        if hasattr(act, "reset"):
            act.reset()  # policies with internal state (action chunking) start each episode fresh
        low, high = env.action_space.low, env.action_space.high
        states, actions, rewards, successes, images = [], [], [], [], []
        success, total, steps = False, 0.0, 0
        for steps in range(1, self.horizon + 1):
            state = self.state(obs)
            frame = self.render(env) if render else None
            if keep:
                images.append(frame)
            action = np.clip(np.asarray(self.act(act, obs, state, frame), dtype=np.float64), low, high)
            states.append(state)
            actions.append(np.clip(label.get_action(obs), low, high).astype(np.float32) if label else action.astype(np.float32))
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            now = bool(info.get(self.success_key, 0.0))
            success = now if self.success_final else (success or now)
            rewards.append(float(reward))
            successes.append(now)
            if terminated or truncated:
                break
        episode = {"task": task, "seed": int(seed), "observations": states, "actions": actions,
                   "rewards": rewards, "successes": successes, "success": success, "steps": steps, "return": total}
        if keep:
            episode["images"] = images
        return episode


class Raw:
    """A demonstrator as a policy that acts on the raw observation (scripted experts read dict
    keys); it is reset with each episode when it keeps state."""

    def __init__(self, expert):
        self.expert = expert

    def reset(self):
        if hasattr(self.expert, "reset"):
            self.expert.reset()

    def __call__(self, obs):
        return self.expert.get_action(obs)


class _OnState:
    """A policy (state -> action) behind the expert interface (raw observation -> action)."""

    def __init__(self, suite, act):
        self.suite, self.act = suite, act

    def reset(self):
        if hasattr(self.act, "reset"):
            self.act.reset()  # a chunking policy starts each demonstration fresh

    def get_action(self, obs):
        return self.act(self.suite.state(obs))


_mt10_bench = None


def _mt10():
    global _mt10_bench
    if _mt10_bench is None:
        import metaworld

        _mt10_bench = metaworld.MT10(seed=0)
    return _mt10_bench


# MetaWorld v3's 39-dimensional observation: the hand and both objects now, the same a step
# ago, and the goal.
_FRAME = ["hand_x", "hand_y", "hand_z", "gripper_distance", "obj1_x", "obj1_y", "obj1_z", "obj1_qw", "obj1_qx", "obj1_qy", "obj1_qz",
          "obj2_x", "obj2_y", "obj2_z", "obj2_qw", "obj2_qx", "obj2_qy", "obj2_qz"]
METAWORLD_STATE_NAMES = _FRAME + [f"prev_{n}" for n in _FRAME] + ["goal_x", "goal_y", "goal_z"]
METAWORLD_ENV_STATE = np.r_[4:18, 36:39]
