"""The conformance suite's effect (docs/effects.md): one line per physical application.

``apply`` appends ``TOKEN NONCE`` to ``conformance/effects.log`` in the call's folder, through
``effects.append`` (so under a keyed call the line is written once, after the receipt), and
returns the token and a fresh nonce: a replay returns the stored nonce, a second execution a new
one. ``hold_ms`` waits first (so concurrent callers and random kills overlap it); ``fail_once``
names a marker file: the first call that finds it missing creates it and raises (a transient
error), later calls succeed.
"""

import os
import secrets
import time
from pathlib import Path

from . import effects

LOG = Path("conformance/effects.log")


def apply(args):
    token = str(args["token"])
    if args.get("hold_ms"):
        time.sleep(int(args["hold_ms"]) / 1000)
    marker = args.get("fail_once")
    if marker and not Path(marker).exists():
        Path(marker).parent.mkdir(parents=True, exist_ok=True)
        Path(marker).write_text("failed once\n")
        raise RuntimeError(f"transient failure of {token} (marker {marker} now exists)")
    nonce = secrets.token_hex(8)
    effects.append(LOG, f"{token} {nonce}")
    return {"token": token, "nonce": nonce, "pid": os.getpid()}


main = effects.keyed(apply)
