"""LeRobot checkpoints as one file: a campaign's candidate is bytes, a LeRobot policy a folder.

``pack`` stores a ``pretrained_model`` folder as a deterministic zip (sorted members, fixed
timestamps, no compression) named by its sha256, with ``agentic.json`` beside the folder: the
policy type, the steps, the dataset it was trained on and the checkpoint it resumed from (what
``calibrator describe`` reports for our own checkpoints). ``folder_of`` unpacks one, once per
digest (the cache is named by the sha256 of the bytes it came from), into the user cache, and
loading it needs the optional LeRobot venv.
"""

import hashlib
import io
import json
import os
import shutil
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from . import checkpoint

MANIFEST = "agentic.json"
MODEL = "pretrained_model/"


def pack(folder, meta, store):
    """Packs `folder` (a pretrained_model) with `meta`; returns (path, digest)."""
    folder = Path(folder)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr(zipfile.ZipInfo(MANIFEST, date_time=(1980, 1, 1, 0, 0, 0)), json.dumps(dict(meta, policy="lerobot"), sort_keys=True))
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            z.writestr(zipfile.ZipInfo(MODEL + path.relative_to(folder).as_posix(), date_time=(1980, 1, 1, 0, 0, 0)), path.read_bytes())
    return checkpoint.put(buf.getvalue(), store, ".zip")


def manifest(path):
    """The manifest of a packed LeRobot checkpoint, or None for any other file."""
    path = Path(path)
    if not path.is_file() or not zipfile.is_zipfile(path):
        return None
    with zipfile.ZipFile(path) as z:
        if MANIFEST not in z.namelist():
            return None
        return json.loads(z.read(MANIFEST))


def folder_of(path):
    """The pretrained_model folder of a LeRobot checkpoint (a folder, or a packed file), or None."""
    path = Path(path)
    if path.is_dir() and (path / "config.json").is_file():
        return path
    if manifest(path) is None:
        return None
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "agentic-robotics" / "lerobot" / digest
    if not (cache / "config.json").is_file():
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".unpacking-", dir=cache.parent))
        try:
            with zipfile.ZipFile(path) as z:
                for name in z.namelist():
                    if not name.startswith(MODEL) or name.endswith("/"):
                        continue
                    rel = PurePosixPath(name.removeprefix(MODEL))
                    # A member is a plain relative path inside the folder, or the file is refused.
                    if rel.is_absolute() or not rel.parts or any(p in ("", ".", "..") for p in rel.parts):
                        raise ValueError(f"checkpoint: {path} holds a member outside its model folder: {name!r}")
                    out = tmp.joinpath(*rel.parts)
                    out.parent.mkdir(parents=True, exist_ok=True)
                    out.write_bytes(z.read(name))
            os.rename(tmp, cache)
        except OSError:
            if not (cache / "config.json").is_file():
                raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # gone after the rename; a leftover otherwise
    return cache
