"""Checkpoints: one deterministic .npz file, content-addressed as ``STORE/<sha256>.npz``.

Arrays: the MLP's weights and biases, the observation normalisation, Adam's moments, and
``config`` (JSON bytes: width, lr, seed, steps, the digest of the dataset it was trained on,
the checkpoint it resumed from). The same bytes always get the same name. A checkpoint may
instead be a JSON file ``{"policy": "expert"}``: the scripted experts, for reference runs.
"""

import hashlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from . import effects


def file_digest(path):
    return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save(arrays, config, store):
    """Writes the checkpoint deterministically (fixed zip timestamps); returns (path, digest)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        items = dict(arrays)
        items["config"] = np.frombuffer(json.dumps(config, sort_keys=True).encode(), dtype=np.uint8)
        for name in sorted(items):
            member = io.BytesIO()
            np.lib.format.write_array(member, np.ascontiguousarray(items[name]), allow_pickle=False)
            z.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0)), member.getvalue())
    return put(buf.getvalue(), store, ".npz")


def put(data, store, suffix):
    """Stores `data` as ``STORE/<sha256><suffix>`` (written once, fsynced, published with the
    call's receipt); returns (path, digest). The same bytes always get the same name."""
    digest = "sha256:" + hashlib.sha256(data).hexdigest()
    store = Path(store)
    store.mkdir(parents=True, exist_ok=True)
    final = store / f"{digest.removeprefix('sha256:')}{suffix}"
    if not final.exists():
        fd, tmp = tempfile.mkstemp(prefix=".writing-", dir=store)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        effects.publish(tmp, final)  # visible once the call's receipt is durable
    return str(final), digest


def load(path):
    """(arrays, config) of a checkpoint; config is {"policy": "expert"} for the expert marker and a
    packed LeRobot checkpoint's manifest (no arrays) for one."""
    from . import lerobot_pack

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint: {path} does not exist")
    packed = lerobot_pack.manifest(path)
    if packed is not None:
        return {}, packed  # a LeRobot policy: its weights are loaded by policy.load
    head = path.read_bytes()[:1]
    if head == b"{":
        config = json.loads(path.read_text())
        if config.get("policy") != "expert":
            raise ValueError(f"checkpoint: {path} is JSON but not an expert marker ({{\"policy\": \"expert\"}})")
        return {}, config
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    config = json.loads(arrays.pop("config").tobytes().decode())
    return arrays, config
