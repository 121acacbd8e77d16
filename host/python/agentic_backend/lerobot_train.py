"""The LeRobot trainer tool (optional LeRobot venv): lerobot-train on a dataset our recorder or
editor wrote, packed into one content-addressed checkpoint file (``lerobot_pack``).

It takes the trainer kind's arguments (dataset, steps, seed, resume), so a skill that asks for
"the trainer" runs it unchanged when an objective maps ``trainer: lerobot-train``. Resuming
starts from the champion's weights (``--policy.path``). The device is the tool's ``device``
argument: ``auto`` is a GPU when torch sees one, else the CPU.
"""

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from . import checkpoint, dataset, effects, lerobot_pack, progress

# A small ACT: 2 cores train it at about 0.1 s a step at batch 8 (the default is 50M parameters).
SMALL_ACT = ["--policy.dim_model=128", "--policy.n_heads=4", "--policy.dim_feedforward=512", "--policy.n_encoder_layers=2",
             "--policy.n_decoder_layers=1", "--policy.n_vae_encoder_layers=2", "--policy.chunk_size=20", "--policy.n_action_steps=20"]
LOSS = re.compile(r"\bstep:(\S+).*\bloss:([0-9.eE+-]+)")


def resolve_device(wanted):
    if wanted != "auto":
        return wanted
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


@effects.keyed
def main(args):
    """args: dataset, steps, seed, resume (a packed checkpoint or ""), batch_size, policy
    (act | diffusion), device (auto | cpu | cuda), store."""
    steps, seed, batch = int(args.get("steps", 300)), int(args.get("seed", 0)), int(args.get("batch_size", 8))
    kind, device = args.get("policy", "act"), resolve_device(args.get("device", "auto"))
    store = Path(args.get("store", "checkpoints"))
    store.mkdir(parents=True, exist_ok=True)
    resume = args.get("resume") or ""
    done, parent = 0, None
    argv = [str(Path(sys.executable).with_name("lerobot-train")), f"--dataset.repo_id=local/{Path(args['dataset']).name[:16]}", f"--dataset.root={args['dataset']}",
            f"--policy.device={device}", "--policy.push_to_hub=false", "--wandb.enable=false", "--num_workers=0", f"--steps={steps}",
            f"--batch_size={batch}", f"--save_freq={steps}", f"--log_freq={max(1, min(50, steps // 4))}", f"--seed={seed}"]
    if resume:
        folder = lerobot_pack.folder_of(resume)
        if folder is None:
            raise ValueError(f"resume: {resume} is not a LeRobot checkpoint (this trainer resumes only its own)")
        started = lerobot_pack.manifest(resume)
        done, parent, kind = int(started.get("steps", 0)), checkpoint.file_digest(resume), started.get("type", kind)
        argv.append(f"--policy.path={folder}")
    else:
        argv.append(f"--policy.type={kind}")
        if kind == "act":
            # A fresh vision backbone: ImageNet weights would be a download, and nothing is.
            argv.extend(SMALL_ACT + ["--policy.pretrained_backbone_weights=null"])
    work = Path(tempfile.mkdtemp(prefix=".training-", dir=store))
    out = work / "out"  # lerobot-train refuses an existing output folder
    argv.append(f"--output_dir={out}")
    loss = float("nan")
    env = dict(os.environ, HF_HUB_OFFLINE="1", TOKENIZERS_PARALLELISM="false")
    try:
        with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, preexec_fn=_die_with_parent) as proc:
            tail = []
            for line in proc.stdout:
                tail = (tail + [line])[-40:]
                m = LOSS.search(line)
                if m:
                    loss = float(m.group(2))
                    progress(_steps(m.group(1), steps), steps, f"lerobot-train {kind} (loss {loss:.4f})")
            if proc.wait() != 0:
                raise RuntimeError(f"lerobot-train exited {proc.returncode}:\n{''.join(tail)}")
        model = out / "checkpoints" / "last" / "pretrained_model"
        meta = {"type": kind, "steps": done + steps, "dataset_digest": dataset.tree_digest(args["dataset"]), "resumed_from": parent,
                "seed": seed, "batch": batch, "device": device, "loss": loss}
        path, digest = lerobot_pack.pack(model, meta, store)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"checkpoint": path, "digest": digest, "steps": done + steps, "loss": loss, "dataset_digest": meta["dataset_digest"], "device": device}


def _die_with_parent():
    """In the child before exec: SIGKILL when this worker dies (the host killed or cancelled
    it), so a training never outlives the call it belongs to (Linux's PR_SET_PDEATHSIG)."""
    import ctypes
    import signal

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)


def _steps(text, total):
    """lerobot's step counter (`200`, `1K`) as an int, at most `total`."""
    scale = {"K": 1_000, "M": 1_000_000}.get(text[-1:], 1)
    try:
        return min(total, int(float(text.rstrip("KM")) * scale))
    except ValueError:
        return 0
