"""Runs a backend entry point as a Ray task: the host's `ray` executor.

The host calls :func:`run` in an ordinary backend worker, which acts as a Ray driver: it connects
to the cluster once per process, submits the entry point as a task that asks for one CPU, and
waits for its return value. The task imports the entry point from the backend package on the node
that runs it (the package reaches the nodes through ``PYTHONPATH`` in the task's runtime
environment), so a node needs this project's venv and sees the run directory at the same path
(the same machine, or a shared filesystem). A task lost with its node is retried by Ray; the host
retries a shard whose call still fails, and counts a result only under its fence.
"""

import importlib
import os

_connected = None  # the address this driver process is connected to
_task = None


def _remote():
    import ray

    @ray.remote(num_cpus=1, max_retries=3, retry_exceptions=False)
    def task(entry, args, cwd):
        module, _, func = entry.partition(":")
        os.chdir(cwd)
        result = getattr(importlib.import_module(module), func)(args)
        if isinstance(result, dict) and isinstance(result.get("ran_on"), str):
            result["ran_on"] += f" ray node {ray.get_runtime_context().get_node_id()[:12]}"
        return result

    return task


def run(args):
    """args: entry, args, cwd, address, python_path, and token (a cluster the run started)."""
    global _connected, _task
    import ray

    if _connected != args["address"]:
        if ray.is_initialized():
            ray.shutdown()
        if args.get("token"):
            os.environ["RAY_AUTH_TOKEN"] = args["token"]
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        env = {"PYTHONPATH": args["python_path"], "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
        ray.init(address=args["address"], runtime_env={"env_vars": env}, log_to_driver=False, logging_level="ERROR")
        _connected = args["address"]
        _task = _remote()
    return ray.get(_task.remote(args["entry"], args["args"], args["cwd"]))
