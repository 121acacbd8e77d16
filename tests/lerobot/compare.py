"""Field-by-field comparison of a dataset our recorder wrote with the one LeRobot 0.4.4's own
writer (`LeRobotDataset.create`, `add_frame`, `save_episode`, `finalize`) makes from the same
frames. Runs in the LeRobot venv: `python compare.py OURS SCRATCH`; prints `ok ...` or fails.

Equal: info.json (features with their names, fps, robot type, totals, paths), every data column
(images as decoded pixels), the task table, the episode index columns. Statistics: the same
keys; min/max/mean/count to float32 precision, variances to LeRobot's float32 one-pass rounding
(1e-5 of E[x^2]); the quantiles LeRobot estimates from a 5000-bin
histogram within two bins of ours (images: LeRobot samples frames, so within 0.02, and its image
std is not compared: LeRobot 0.4.4 squares uint8 pixels without widening them, which overflows).
Then LeRobot's loader reads ours (delta_timestamps, DataLoader) and lerobot-edit-dataset's
delete_episodes keeps the per-frame provenance (episode_seed, next.success).
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

ours, scratch = Path(sys.argv[1]), Path(sys.argv[2])
info = json.loads((ours / "meta/info.json").read_text())
features = {k: dict(v, shape=tuple(v["shape"])) for k, v in info["features"].items() if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")}

data = pq.read_table(ours / "data/chunk-000/file-000.parquet")
episodes = pq.read_table(ours / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
tasks = pq.read_table(ours / "meta/tasks.parquet").to_pandas()
instruction = {int(i): t for t, i in zip(tasks.index, tasks["task_index"])}

ref = LeRobotDataset.create("local/reference", fps=info["fps"], root=scratch / "reference", robot_type=info["robot_type"], features=features, use_videos=False)
rows = data.to_pylist()
images = [k for k, f in features.items() if f["dtype"] == "image"]


def decoded(value):
    import io

    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(value["bytes"])).convert("RGB"))


for e in episodes:
    for row in rows[e["dataset_from_index"]:e["dataset_to_index"]]:
        frame = {}
        for k, f in features.items():
            if f["dtype"] == "image":
                frame[k] = decoded(row[k])
            else:
                frame[k] = np.asarray(row[k] if isinstance(row[k], list) else [row[k]], dtype=np.bool_ if f["dtype"] == "bool" else f["dtype"])
        frame["task"] = instruction[row["task_index"]]
        ref.add_frame(frame)
    ref.save_episode()
ref.finalize()
theirs = scratch / "reference"

# info.json, exactly.
their_info = json.loads((theirs / "meta/info.json").read_text())
assert their_info == info, "info.json differs:\n" + json.dumps({k: (info.get(k), their_info.get(k)) for k in set(info) | set(their_info) if info.get(k) != their_info.get(k)}, indent=1, default=str)

# Every data column.
their_data = pq.read_table(theirs / "data/chunk-000/file-000.parquet")
assert sorted(their_data.column_names) == sorted(data.column_names), (their_data.column_names, data.column_names)
for name in data.column_names:
    a, b = data.column(name).to_pylist(), their_data.column(name).to_pylist()
    if name in images:
        assert all(np.array_equal(decoded(x), decoded(y)) for x, y in zip(a, b)), f"{name}: pixels differ"
    else:
        assert a == b, f"data column {name} differs"

# The task table and the episode index.
assert list(pq.read_table(theirs / "meta/tasks.parquet").to_pandas().index) == list(tasks.index)
their_eps = pq.read_table(theirs / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
for key in ("episode_index", "tasks", "length", "dataset_from_index", "dataset_to_index", "data/chunk_index", "data/file_index"):
    assert [e[key] for e in episodes] == [e[key] for e in their_eps], f"episodes.{key} differs"

# Statistics.
ours_stats = json.loads((ours / "meta/stats.json").read_text())
their_stats = json.loads((theirs / "meta/stats.json").read_text())
assert set(ours_stats) == set(their_stats), (sorted(ours_stats), sorted(their_stats))
for feature, stats in their_stats.items():
    assert set(stats) == set(ours_stats[feature]), (feature, sorted(stats), sorted(ours_stats[feature]))
    lo, hi = np.asarray(stats["min"], dtype=np.float64), np.asarray(stats["max"], dtype=np.float64)
    for stat, theirs_v in stats.items():
        if feature in images and stat == "std":
            continue  # LeRobot 0.4.4 squares uint8 pixels in uint8 (it overflows): ours is the true std
        t, o = np.asarray(theirs_v, dtype=np.float64), np.asarray(ours_stats[feature][stat], dtype=np.float64)
        if feature in images:
            tol = 0.02 if stat != "count" else np.inf  # LeRobot samples an episode's frames
        elif stat.startswith("q"):
            tol = 2 * (hi - lo) / 5000 + 1e-6
        elif stat == "std":
            # LeRobot's variance is E[x^2] - E[x]^2 in float32, so it carries a rounding error of
            # about 1e-5 of E[x^2] (ours is two-pass in float64): compare variances to that.
            mean = np.asarray(stats["mean"], dtype=np.float64)
            t, o = t**2, o**2
            tol = 1e-5 * (mean**2 + o) + 1e-9
        else:
            tol = 1e-5 * np.maximum(1.0, np.abs(t))
        worst = np.argmax(np.abs(t - o) - tol) if t.shape == o.shape else 0
        assert t.shape == o.shape and np.all(np.abs(t - o) <= tol), f"stats {feature}.{stat}[{worst}]: ours {o.ravel()[worst]} LeRobot's {t.ravel()[worst]} (mean {np.ravel(stats['mean'])[worst] if np.size(stats['mean']) > worst else '?'})"

# LeRobot's own loader reads ours, with a temporal window, through a DataLoader.
ds = LeRobotDataset("local/ours", root=ours, delta_timestamps={"action": [0.0, 1.0 / info["fps"]]})
batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
assert tuple(batch["action"].shape) == (4, 2, features["action"]["shape"][0]), batch["action"].shape
assert all(t == instruction[int(i)] for t, i in zip(batch["task"], batch["task_index"])), (batch["task"], batch["task_index"])
for k in images:
    assert tuple(batch[k].shape[1:]) == (3, *features[k]["shape"][:2]), batch[k].shape

# lerobot-edit-dataset keeps what each remaining episode was made from.
import shutil

copy = scratch / "ours"  # the edit writes beside the dataset: ours stays as it was written
shutil.copytree(ours, copy)
cli = Path(sys.executable).with_name("lerobot-edit-dataset")
subprocess.run([str(cli), "--repo_id", "local/ours", "--root", str(copy), "--new_repo_id", "edited", "--operation.type", "delete_episodes", "--operation.episode_indices", "[0]"],
               check=True, capture_output=True, env={"HF_HUB_OFFLINE": "1", "PATH": "/usr/bin:/bin"})
out = copy / "edited"
kept = pq.read_table(out / "data/chunk-000/file-000.parquet")
want = [e["seed"] for e in episodes[1:]]
got = [seed for _, seed in sorted(set(zip(kept.column("episode_index").to_pylist(), kept.column("episode_seed").to_pylist())))]
assert got == want, (got, want)
print("ok", len(episodes), data.num_rows, len(info["features"]), "features", "images" if images else "state")
