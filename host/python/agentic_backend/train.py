"""The trainer tool: numpy MLP behaviour cloning (no torch), seeded and resumable.

2 x `width` ReLU layers, tanh output, MSE to the demonstrated actions, Adam, batch 256. A run
with the same dataset, seed and arguments produces the same checkpoint bytes. Resuming
continues the step count, Adam's moments and the normalisation of the checkpoint it starts from
(the new dataset may differ: that is how DAgger and collect-more rounds retrain).
"""

import numpy as np

from . import checkpoint, dataset, effects, progress

BATCH = 256


def _init(rng, sizes):
    arrays = {}
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        arrays[f"w{i}"] = (rng.standard_normal((n_in, n_out)) * np.sqrt(2.0 / n_in)).astype(np.float32)
        arrays[f"b{i}"] = np.zeros(n_out, dtype=np.float32)
    return arrays


def _grads(p, x, y):
    """Loss and gradients of the MSE for one batch."""
    h0 = x @ p["w0"] + p["b0"]
    a0 = np.maximum(h0, 0)
    h1 = a0 @ p["w1"] + p["b1"]
    a1 = np.maximum(h1, 0)
    out = np.tanh(a1 @ p["w2"] + p["b2"])
    diff = out - y
    loss = float(np.mean(diff * diff))
    d2 = (2.0 / diff.size) * diff * (1 - out * out)
    g = {"w2": a1.T @ d2, "b2": d2.sum(0)}
    d1 = (d2 @ p["w2"].T) * (h1 > 0)
    g["w1"], g["b1"] = a0.T @ d1, d1.sum(0)
    d0 = (d1 @ p["w1"].T) * (h0 > 0)
    g["w0"], g["b0"] = x.T @ d0, d0.sum(0)
    return loss, g


@effects.keyed
def main(args):
    """args: dataset, steps, width, lr, seed, resume (checkpoint or ""), store."""
    steps = int(args.get("steps", 3000))
    lr = float(args.get("lr", 1e-3))
    seed = int(args.get("seed", 0))
    obs, act = dataset.arrays(args["dataset"])
    data_digest = dataset.tree_digest(args["dataset"])
    names = [f"{k}{i}" for i in range(3) for k in ("w", "b")]
    resume = args.get("resume") or ""
    if resume:
        arrays, config = checkpoint.load(resume)
        if config.get("policy") == "expert":
            raise ValueError("resume: the expert marker is not a trainable checkpoint")
        width, done = int(config["width"]), int(config["steps"])
        params = {k: arrays[k] for k in names}
        m = {k: arrays[f"m_{k}"] for k in names}
        v = {k: arrays[f"v_{k}"] for k in names}
        mean, std = arrays["obs_mean"], arrays["obs_std"]
        parent = checkpoint.file_digest(resume)
    else:
        width, done = int(args.get("width", 256)), 0
        params = _init(np.random.default_rng(seed), [obs.shape[1], width, width, act.shape[1]])
        m = {k: np.zeros_like(p) for k, p in params.items()}
        v = {k: np.zeros_like(p) for k, p in params.items()}
        mean = obs.mean(0).astype(np.float32)
        std = np.maximum(obs.std(0), 1e-3).astype(np.float32)
        parent = None
    x_all = (obs - mean) / std
    b1, b2, eps = 0.9, 0.999, 1e-8
    loss = float("nan")
    # The loss every `every` steps, after the parent's curve: the report's training curve.
    curve = [list(p) for p in (config.get("loss_curve") or [])] if resume else []
    every = max(250, steps // 100)
    for i in range(steps):
        t = done + i + 1
        # Batch t depends on (seed, t) alone, so resuming at step k continues exactly.
        idx = np.random.default_rng([seed, t]).integers(0, len(x_all), size=min(BATCH, len(x_all)))
        loss, g = _grads(params, x_all[idx], act[idx])
        for k in names:
            m[k] = b1 * m[k] + (1 - b1) * g[k]
            v[k] = b2 * v[k] + (1 - b2) * g[k] * g[k]
            step = lr * (m[k] / (1 - b1**t)) / (np.sqrt(v[k] / (1 - b2**t)) + eps)
            params[k] = (params[k] - step).astype(np.float32)
        if (i + 1) % 250 == 0 or i + 1 == steps:
            progress(i + 1, steps, f"training (loss {loss:.4f})")
        if ((i + 1) % every == 0 or i + 1 == steps) and not np.isnan(loss):
            curve.append([t, round(loss, 6)])
    # At most 1000 points however long the chain of resumed trainings (halving keeps the ends).
    while len(curve) > 1000:
        curve = curve[:-1:2] + curve[-1:]
    arrays = dict(params, obs_mean=mean, obs_std=std)
    arrays.update({f"m_{k}": m[k].astype(np.float32) for k in names})
    arrays.update({f"v_{k}": v[k].astype(np.float32) for k in names})
    config = {"width": width, "lr": lr, "seed": seed, "steps": done + steps, "dataset_digest": data_digest,
              "resumed_from": parent, "batch": BATCH, "frames": int(len(obs)), "loss": None if np.isnan(loss) else float(loss),
              "loss_curve": curve}
    path, digest = checkpoint.save(arrays, config, args.get("store", "checkpoints"))
    return {"checkpoint": path, "digest": digest, "steps": done + steps, "loss": loss, "dataset_digest": data_digest}
