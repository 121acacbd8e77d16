"""Logs one agentic-robotics run to MLflow with the real client (`agentic-robot export RUN
--mlflow DIR|URI`). Reads the document the host built (params, metrics by round, tags, files)
as JSON on stdin; prints {"run_id", "experiment_id", "tracking_uri", "replaced"} as JSON.

A folder becomes a SQLite tracking store (DIR/mlflow.db, artifacts under DIR/artifacts): MLflow
3 keeps the file store in maintenance mode. Exporting the same run again replaces its earlier
MLflow run (found by the tag agentic.run_id in any experiment), so the tracker holds one live copy
of each run; the earlier one is marked deleted, as MLflow deletes (`mlflow gc` removes it and its
files for good).
"""

import json
import os
import sys
import time


def main():
    doc = json.load(sys.stdin)
    target = doc["target"]
    # A server that does not answer fails in seconds, not after MLflow's default retries.
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "1")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "20")
    if target.startswith("sqlite:///"):
        # Artifacts beside the database, never in the caller's current folder.
        db = os.path.abspath(target[len("sqlite:///"):])
        uri, artifacts = "sqlite:///" + db, os.path.join(os.path.dirname(db), "artifacts")
    elif "://" in target:
        uri, artifacts = target, None
    else:
        root = os.path.abspath(target)
        os.makedirs(root, exist_ok=True)
        uri, artifacts = "sqlite:///" + os.path.join(root, "mlflow.db"), os.path.join(root, "artifacts")

    import mlflow
    from mlflow.entities import Metric, Param, RunTag
    from mlflow.tracking import MlflowClient

    mlflow.set_tracking_uri(uri)
    client = MlflowClient(uri)
    exp = client.get_experiment_by_name(doc["experiment"])
    if exp is None:
        exp_id = client.create_experiment(doc["experiment"], artifact_location=None if artifacts is None else "file://" + os.path.join(artifacts, doc["experiment"].replace("/", "_")))
    else:
        exp_id = exp.experiment_id
    run_id_tag = doc["tags"]["agentic.run_id"]
    every = [e.experiment_id for e in client.search_experiments()]
    replaced = [r.info.run_id for r in client.search_runs(every, filter_string=f"tags.`agentic.run_id` = '{run_id_tag}'")]

    run = client.create_run(exp_id, tags=doc["tags"])
    rid = run.info.run_id
    now = int(time.time() * 1000)
    params = [Param(k, str(v)) for k, v in sorted(doc["params"].items())]
    metrics = [Metric(m["key"], float(m["value"]), now, int(m["step"])) for m in doc["metrics"]]
    metrics += [Metric(f"summary.{k}", float(v), now, 0) for k, v in doc["summary"].items()]
    # MLflow's batch limits: 100 params, 1000 metrics per call.
    for i in range(0, len(params), 100):
        client.log_batch(rid, params=params[i:i + 100])
    for i in range(0, len(metrics), 1000):
        client.log_batch(rid, metrics=metrics[i:i + 1000])
    for f in doc["files"]:
        client.log_artifact(rid, f["path"], f["artifact_path"])
    status = "FINISHED" if doc["tags"].get("agentic.exit_reason") else "RUNNING"
    if status == "FINISHED":
        client.set_terminated(rid, status)
    # Only once the new copy is whole does the earlier one go.
    for old in replaced:
        client.delete_run(old)
    print(json.dumps({"run_id": rid, "experiment_id": exp_id, "tracking_uri": uri, "replaced": replaced}))


if __name__ == "__main__":
    main()
