//! `agentic-robot export RUN`: the ledger as JSON lines (the default), or the run logged to
//! MLflow with the real client (`--mlflow DIR|URI`), run by the optional venv `.venv-mlflow`
//! (`scripts/setup-mlflow.sh`) so the backend's venv never carries MLflow.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

use agentic_engine::report::{self, tracking};
use agentic_ledger::Ledger;

/// The exporter, compiled in so the binary needs no source tree beside it.
const MLFLOW_EXPORTER: &str = include_str!("../../python/export/mlflow_export.py");

/// Overrides where the MLflow venv's Python is.
pub const MLFLOW_PYTHON_ENV: &str = "AGENTIC_ROBOT_MLFLOW_PYTHON";

#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    #[command(flatten)]
    run: super::RunArg,
    /// JSON lines, one ledger event per line (the default format).
    #[arg(long, conflicts_with = "mlflow")]
    jsonl: bool,
    /// Log the run to MLflow instead: a folder (a SQLite tracking store DIR/mlflow.db, artifacts
    /// under DIR/artifacts) or a tracking URI (`http://HOST:PORT`; `sqlite:////ABSOLUTE/FILE`,
    /// artifacts beside it). Exporting a run again replaces its earlier MLflow run, in any
    /// experiment (MLflow marks it deleted).
    #[arg(long, value_name = "DIR|URI")]
    mlflow: Option<String>,
    /// The MLflow experiment (default: the objective's folder and file name, `metaworld-quick/objective`).
    #[arg(long, requires = "mlflow")]
    experiment: Option<String>,
    /// Write the JSON lines to this file instead of stdout.
    #[arg(long, conflicts_with = "mlflow")]
    out: Option<PathBuf>,
}

impl ExportArgs {
    pub fn to_mlflow(&self) -> bool {
        self.mlflow.is_some()
    }
}

pub fn run(args: &ExportArgs, json: bool) -> Result<i32> {
    let run = args.run.path();
    match &args.mlflow {
        Some(target) => mlflow(&run, target, args.experiment.as_deref(), json),
        None => {
            // Never inside the run folder: `--out RUN/ledger.redb` would empty the ledger it reads.
            if let Some(out) = &args.out
                && let (Ok(o), Ok(r)) = (std::path::absolute(out), std::path::absolute(&run))
                && agentic_objective::preflight::normalize(&o).starts_with(agentic_objective::preflight::normalize(&r))
            {
                return Err(super::BadInput(format!("--out {}: inside the run folder {}; write the export elsewhere", out.display(), run.display())).into());
            }
            let events = jsonl(&run, args.out.as_deref())?;
            // With --out, stdout is free for the answer; without, it holds the events.
            if json && let Some(out) = &args.out {
                println!("{}", json!({ "ok": true, "out": out, "events": events }));
            }
            Ok(super::code::OK)
        }
    }
}

/// Writes every ledger event as a JSON line to `out` (or stdout); returns how many.
fn jsonl(run: &Path, out: Option<&Path>) -> Result<u64> {
    let ledger = Ledger::open_read_only(run)?;
    let mut sink: Box<dyn Write> = match out {
        Some(p) => Box::new(std::io::BufWriter::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    let mut n = 0;
    for e in ledger.events()? {
        serde_json::to_writer(&mut sink, &e)?;
        sink.write_all(b"\n")?;
        n += 1;
    }
    sink.flush()?;
    Ok(n)
}

/// The MLflow venv's Python: the override, else `.venv-mlflow` in the current folder or in a
/// folder above the binary (a checkout's `target/release/agentic-robot`).
fn mlflow_python() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os(MLFLOW_PYTHON_ENV) {
        return Ok(PathBuf::from(p));
    }
    let exe = std::env::current_exe().ok();
    let candidates = std::iter::once(PathBuf::from(".")).chain(exe.iter().flat_map(|e| e.ancestors().skip(1).map(Path::to_path_buf)));
    for dir in candidates {
        let python = dir.join(".venv-mlflow/bin/python");
        if python.is_file() {
            return Ok(python);
        }
    }
    bail!("--mlflow: no MLflow client found: run scripts/setup-mlflow.sh in the checkout (it makes .venv-mlflow), or set {MLFLOW_PYTHON_ENV} to a Python that has mlflow")
}

/// `metaworld-quick/objective` for `examples/metaworld-quick/objective.yaml`.
fn default_experiment(objective_path: &str) -> String {
    let p = Path::new(objective_path);
    let stem = p.file_stem().map_or_else(|| "objective".into(), |s| s.to_string_lossy().into_owned());
    match p.parent().and_then(Path::file_name) {
        Some(dir) => format!("{}/{stem}", dir.to_string_lossy()),
        None => stem,
    }
}

fn mlflow(run: &Path, target: &str, experiment: Option<&str>, json: bool) -> Result<i32> {
    let ledger = Ledger::open_read_only(run)?;
    let header = ledger.header()?;
    let facts = report::gather_from(&ledger)?;
    let run_abs = std::path::absolute(run)?;
    // The reports go along: written fresh into a scratch folder, never over the run's own.
    let scratch = tempfile::tempdir()?;
    let (html, md) = report::write_facts(&facts, scratch.path())?;
    let events = scratch.path().join("ledger.jsonl");
    jsonl(run, Some(&events))?;
    let experiment = experiment.map_or_else(|| default_experiment(&header.objective_path), str::to_owned);
    let mut doc = tracking::document(&facts, &run_abs, &experiment);
    doc["target"] = json!(target);
    if let Some(files) = doc["files"].as_array_mut() {
        for (path, at) in [(&html, "report"), (&md, "report"), (&events, "ledger")] {
            files.push(json!({ "path": path, "artifact_path": at }));
        }
    }
    let python = mlflow_python()?;
    let mut child = Command::new(&python)
        .arg("-c")
        .arg(MLFLOW_EXPORTER)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting the MLflow client {}", python.display()))?;
    child.stdin.take().context("the exporter's stdin")?.write_all(serde_json::to_string(&doc)?.as_bytes())?;
    let out = child.wait_with_output()?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message");
        bail!("--mlflow {target}: the MLflow client failed ({}): {last}", out.status);
    }
    let answer: Value = serde_json::from_slice(out.stdout.trim_ascii()).with_context(|| format!("the MLflow client's answer: {}", String::from_utf8_lossy(&out.stdout)))?;
    if json {
        println!(
            "{}",
            json!({ "ok": true, "mlflow": answer, "experiment": experiment, "metrics": doc["metrics"].as_array().map_or(0, Vec::len), "files": doc["files"].as_array().map_or(0, Vec::len) })
        );
    } else {
        println!(
            "logged {} to MLflow: experiment \"{experiment}\", run {} ({} metric point(s), {} file(s)) at {}",
            run.display(),
            answer["run_id"].as_str().unwrap_or("?"),
            doc["metrics"].as_array().map_or(0, Vec::len),
            doc["files"].as_array().map_or(0, Vec::len),
            answer["tracking_uri"].as_str().unwrap_or(target)
        );
    }
    Ok(super::code::OK)
}
