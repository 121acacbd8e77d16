"""The Python backend of agentic-robotics: the MetaWorld suites and the six tools.

Every tool is a function ``main(args: dict) -> dict`` in one module of this package. The host
runs it in its backend worker (``agentic-robot backend-worker``), which embeds CPython, keeps
imports warm across calls, and turns an exception into an error envelope with the traceback.
A tool's return value is provenance for the ledger; it is never a measurement: the host
recomputes every metric from the evaluator's per-episode lines.
"""

import json
import sys

_progress_sink = None  # set by the worker: a callable (done, total, message) -> None


def progress(done, total, message=""):
    """Reports progress of long work (training steps, episodes) to whoever runs the tool."""
    if _progress_sink is not None:
        _progress_sink(int(done), int(total), str(message))
    else:
        sys.stderr.write(json.dumps({"progress": [int(done), int(total), str(message)]}) + "\n")
