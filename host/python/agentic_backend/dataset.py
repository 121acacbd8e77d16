"""Datasets in the LeRobot v3.0 layout, content-addressed, and the dataset editor tool.

Layout (readable by LeRobot's ``LeRobotDataset(repo_id, root=...)`` and by plain pyarrow)::

    data/chunk-000/file-000.parquet          one row per frame
    meta/info.json                           codebase_version v3.0, features, totals, paths
    meta/tasks.parquet                       task string (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet one row per episode: tasks, length, frame range, stats
    meta/stats.json                          per-feature min/max/mean/std/count
    meta/provenance.json                     (ours) what the dataset was made from

A dataset is written once into ``STORE/<sha256 of its files>`` and never changed: every edit
writes a new dataset, and writing the same content twice yields the same path.
"""

import hashlib
import json
import pickle
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import effects

FPS = 80  # MetaWorld steps at 12.5 ms (frame_skip 5 x 2.5 ms)
OBS_DIM, ACT_DIM = 39, 4
# The part of MetaWorld's observation that describes the world rather than the robot: the two
# objects' positions and orientations (4:18) and the goal (36:39). LeRobot policies such as ACT
# need it as `observation.environment_state` when there are no images.
ENV_STATE = np.r_[4:18, 36:39]
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": [OBS_DIM], "names": None},
    "observation.environment_state": {"dtype": "float32", "shape": [len(ENV_STATE)], "names": None},
    "action": {"dtype": "float32", "shape": [ACT_DIM], "names": None},
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
DATA = "data/chunk-000/file-000.parquet"
EPISODES = "meta/episodes/chunk-000/file-000.parquet"


def tree_digest(root):
    """sha256 over the sorted (relative path, file sha256) pairs of a directory."""
    root = Path(root)
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        h.update(f"{rel}\0{hashlib.sha256(path.read_bytes()).hexdigest()}\n".encode())
    return "sha256:" + h.hexdigest()


def _stats(x):
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    return {
        "min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
        "std": x.std(0).tolist(), "count": [int(x.shape[0])],
    }


def _vector(rows, dim):
    flat = pa.array(np.asarray(rows, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, dim)


def write(episodes, store, provenance):
    """Writes `episodes` (dicts with task, seed, observations, actions, success) as one dataset
    under `store`; returns a summary with its path and digest."""
    if not episodes:
        raise ValueError("episodes: a dataset needs at least one episode")
    store = Path(store)
    store.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".writing-", dir=store))
    try:
        _write_layout(tmp, episodes, provenance)
        digest = tree_digest(tmp)
        final = store / digest.removeprefix("sha256:")
        # Visible once the call's receipt is durable; the same content stored already is a no-op.
        effects.publish(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    frames = sum(len(e["actions"]) for e in episodes)
    return {"dataset": str(final), "digest": digest, "episodes": len(episodes), "frames": frames}


def _write_layout(root, episodes, provenance):
    import pandas as pd

    task_names = sorted({e["task"] for e in episodes})
    task_index = {t: i for i, t in enumerate(task_names)}
    obs, act, ts, frame, ep_idx, index, tidx = [], [], [], [], [], [], []
    ep_rows = {k: [] for k in ("episode_index", "tasks", "length", "seed", "success", "dataset_from_index", "dataset_to_index")}
    ep_stats = {}
    start = 0
    for i, e in enumerate(episodes):
        n = len(e["actions"])
        obs.extend(e["observations"])
        act.extend(e["actions"])
        ts.extend(np.arange(n, dtype=np.float32) / FPS)
        frame.extend(range(n))
        ep_idx.extend([i] * n)
        index.extend(range(start, start + n))
        tidx.extend([task_index[e["task"]]] * n)
        for key, value in (("episode_index", i), ("tasks", [e["task"]]), ("length", n), ("seed", int(e["seed"])),
                           ("success", bool(e["success"])), ("dataset_from_index", start), ("dataset_to_index", start + n)):
            ep_rows[key].append(value)
        ep_obs = np.asarray(e["observations"], dtype=np.float32)
        for name, values in (("observation.state", ep_obs), ("observation.environment_state", ep_obs[:, ENV_STATE]), ("action", e["actions"])):
            for stat, v in _stats(values).items():
                ep_stats.setdefault(f"stats/{name}/{stat}", []).append(v)
        start += n
    (root / "data/chunk-000").mkdir(parents=True)
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    env_state = np.asarray(obs, dtype=np.float32)[:, ENV_STATE]
    data = pa.table({
        "observation.state": _vector(obs, OBS_DIM),
        "observation.environment_state": _vector(env_state, len(ENV_STATE)),
        "action": _vector(act, ACT_DIM),
        "timestamp": pa.array(ts, pa.float32()), "frame_index": pa.array(frame, pa.int64()),
        "episode_index": pa.array(ep_idx, pa.int64()), "index": pa.array(index, pa.int64()),
        "task_index": pa.array(tidx, pa.int64()),
    })
    pq.write_table(data, root / DATA)
    ep_table = {k: v for k, v in ep_rows.items()}
    ep_table["data/chunk_index"] = [0] * len(episodes)
    ep_table["data/file_index"] = [0] * len(episodes)
    ep_table["meta/episodes/chunk_index"] = [0] * len(episodes)
    ep_table["meta/episodes/file_index"] = [0] * len(episodes)
    ep_table.update(ep_stats)
    pq.write_table(pa.table(ep_table), root / EPISODES)
    tasks = pd.DataFrame({"task_index": list(range(len(task_names)))}, index=pd.Index(task_names, name="task"))
    tasks.to_parquet(root / "meta/tasks.parquet")
    stats = {"observation.state": _stats(obs), "observation.environment_state": _stats(env_state), "action": _stats(act)}
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        stats[name] = _stats(data.column(name).to_numpy())
    _json(root / "meta/stats.json", stats)
    _json(root / "meta/info.json", {
        "codebase_version": "v3.0", "robot_type": "sawyer", "total_episodes": len(episodes),
        "total_frames": start, "total_tasks": len(task_names), "chunks_size": 1000,
        "data_files_size_in_mb": 100, "video_files_size_in_mb": 500, "fps": FPS,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None, "features": FEATURES,
    })
    _json(root / "meta/provenance.json", provenance)


def leave_part(part_dir, episodes):
    """Leaves a split call's part's episodes in its folder, exactly (the merge writes the dataset
    from them, so it is the one the unsplit call writes); returns the file."""
    path = Path(part_dir) / "episodes.pickle"
    with open(path, "wb") as f:
        pickle.dump(episodes, f, protocol=pickle.HIGHEST_PROTOCOL)
    return str(path)


def take_part(path):
    """The episodes a part left (a file the host made under the run's own folder)."""
    with open(path, "rb") as f:
        return pickle.load(f)


def _json(path, value):
    path.write_text(json.dumps(value, indent=2, sort_keys=True) + "\n")


def read(path):
    """Reads a dataset back into episode dicts (in episode order)."""
    root = Path(path)
    if not (root / "meta/info.json").is_file():
        raise ValueError(f"dataset: {root} is not a LeRobot v3.0 dataset (no meta/info.json)")
    info = json.loads((root / "meta/info.json").read_text())
    if info.get("codebase_version") != "v3.0":
        raise ValueError(f"dataset: {root} has codebase_version {info.get('codebase_version')!r}; expected 'v3.0'")
    data = pq.read_table(root / DATA)
    eps = pq.read_table(root / EPISODES).to_pylist()
    obs = np.asarray(data.column("observation.state").combine_chunks().flatten(), dtype=np.float32).reshape(-1, OBS_DIM)
    act = np.asarray(data.column("action").combine_chunks().flatten(), dtype=np.float32).reshape(-1, ACT_DIM)
    out = []
    for e in eps:
        a, b = e["dataset_from_index"], e["dataset_to_index"]
        out.append({"task": e["tasks"][0], "seed": e["seed"], "success": e["success"],
                    "observations": list(obs[a:b]), "actions": list(act[a:b])})
    return out


def arrays(path):
    """The (observations, actions) matrices of a dataset, for training."""
    root = Path(path)
    data = pq.read_table(root / DATA, columns=["observation.state", "action"])
    obs = np.asarray(data.column(0).combine_chunks().flatten(), dtype=np.float32).reshape(-1, OBS_DIM)
    act = np.asarray(data.column(1).combine_chunks().flatten(), dtype=np.float32).reshape(-1, ACT_DIM)
    return obs, act


@effects.keyed
def main(args):
    """The dataset editor: merge, filter, subsample or append relabelled episodes.

    args: op (merge|filter|subsample|add), inputs (datasets; `add` takes the base first and the
    relabelled episodes after), tasks / episodes (filter), every / keep (subsample), store.
    """
    op = args["op"]
    inputs = args["inputs"]
    store = args.get("store", "datasets")
    if not inputs:
        raise ValueError("inputs: give at least one dataset")
    sources = [tree_digest(p) for p in inputs]
    loaded = [read(p) for p in inputs]
    if op in ("merge", "add"):
        if op == "add" and len(inputs) < 2:
            raise ValueError("inputs: `add` takes the base dataset and at least one dataset of relabelled episodes")
        episodes = [e for ds in loaded for e in ds]
    elif op == "filter":
        if len(inputs) != 1:
            raise ValueError("inputs: `filter` takes exactly one dataset")
        tasks = set(args.get("tasks") or [])
        keep = set(args.get("episodes") or [])
        if not tasks and not keep:
            raise ValueError("tasks/episodes: `filter` needs a task list or an episode-index list")
        episodes = [e for i, e in enumerate(loaded[0]) if (not tasks or e["task"] in tasks) and (not keep or i in keep)]
    elif op == "subsample":
        if len(inputs) != 1:
            raise ValueError("inputs: `subsample` takes exactly one dataset")
        every = int(args.get("every", 1))
        if every < 1:
            raise ValueError(f"every: expected an integer >= 1, got {every}")
        episodes = loaded[0][::every][: args.get("keep") or None]
    else:
        raise ValueError(f"op: unknown operation {op!r}; expected merge, filter, subsample or add")
    if not episodes:
        raise ValueError(f"{op}: the edit leaves no episodes")
    params = {k: v for k, v in args.items() if k not in ("inputs", "store")}
    return write(episodes, store, {"tool": "dataset-editor", "params": params, "sources": sources})
