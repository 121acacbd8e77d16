//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

/// The shipped quick objective with a different round budget, written into `dir`.
pub fn objective(dir: &Path, max_rounds: u64) -> PathBuf {
    let text = agentic_objective::EXAMPLE.replace("max_rounds: 12", &format!("max_rounds: {max_rounds}"));
    let path = dir.join("objective.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

/// A run of the shipped objective that also allows `python3` (the fixture tools' interpreter),
/// stopped after `phases` phases. Returns the run folder.
pub fn paused_run_allowing_python3(dir: &Path, phases: u64) -> PathBuf {
    let obj = objective(dir, 3);
    std::fs::write(&obj, std::fs::read_to_string(&obj).unwrap().replace("allowed_executables: [python]", "allowed_executables: [python, python3]")).unwrap();
    bin().args(["run", obj.to_str().unwrap(), "--max-phases", &phases.to_string()]).assert().success();
    run_dir(dir)
}

/// The run folder the shipped objective names, relative to its file.
pub fn run_dir(dir: &Path) -> PathBuf {
    dir.join("runs/quick")
}

pub fn bin() -> assert_cmd::Command {
    assert_cmd::Command::cargo_bin("agentic-robot").unwrap()
}

/// Points in-process backend calls at the `agentic-robot` binary (a test binary cannot serve
/// `backend-worker` itself). Set once for the whole test process, before any worker starts.
pub fn serve_workers_from_the_binary() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    // SAFETY: every caller sets the same value, once, through this Once; no test reads it before.
    ONCE.call_once(|| unsafe { std::env::set_var(agentic_backend::WORKER_BIN_ENV, env!("CARGO_BIN_EXE_agentic-robot")) });
}

/// Runs `c` with every file the process writes limited to `limit` bytes: past it a write fails
/// with EFBIG (SIGXFSZ is ignored), which is how a full disk reaches the host.
pub fn output_with_file_limit(mut c: std::process::Command, limit: u64) -> std::process::Output {
    use std::os::unix::process::CommandExt;
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        c.pre_exec(move || {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit { rlim_cur: limit, rlim_max: limit };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
        });
    }
    c.output().unwrap()
}

/// `tools call NAME` with `args` on the descriptors in `tools`, placed by `at` (`--dir DIR` or
/// `--run RUN`); asserts a clean envelope (exit 0, no error, a valid output) and returns the
/// tool's output.
pub fn tool_output(tools: &Path, name: &str, args: &serde_json::Value, at: &[&str]) -> serde_json::Value {
    let out = bin().args(["tools", "call", name, "--tools", tools.to_str().unwrap(), "--args", &args.to_string()]).args(at).output().unwrap();
    assert!(out.status.success(), "{name}: {}", String::from_utf8_lossy(&out.stderr));
    let e: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(e["exit_code"], 0, "{name} failed: {e}");
    assert!(e["output_error"].is_null() && e["error"].is_null(), "{name}: {e}");
    e["output"].clone()
}

/// The repository's root (the checkout the tests run in).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Loads `page` in Debian's headless Chromium (scripts/setup-browser.sh installs it), writes a
/// full-width screenshot to `png`, and returns every console message the page logged (the
/// report has no script, so any message is a fault: a blocked load, a CSP violation).
pub fn browse(page: &Path, png: &Path) -> Vec<String> {
    let browser = ["chromium-headless-shell", "chromium"]
        .into_iter()
        .find(|b| std::process::Command::new("sh").args(["-c", &format!("command -v {b}")]).output().is_ok_and(|o| o.status.success()))
        .expect("headless Chromium is missing: run scripts/setup-browser.sh (make setup does)");
    let page = std::path::absolute(page).unwrap();
    let out = std::process::Command::new("timeout")
        .args(["120", browser, "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--enable-logging=stderr", "--v=0", "--window-size=1000,4200"])
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    assert!(out.status.success(), "{browser} failed on {}: {}", page.display(), String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::metadata(png).map(|m| m.len() > 10_000).unwrap_or(false), "no screenshot at {}", png.display());
    String::from_utf8_lossy(&out.stderr).lines().filter(|l| l.contains(":CONSOLE")).map(str::to_owned).collect()
}

/// Where `make test` leaves files for a person to look at (screenshots): `target/test-artifacts`.
pub fn artifacts_dir() -> PathBuf {
    let dir = repo_root().join("target/test-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `script` with the MLflow export venv's Python (`.venv-mlflow`, scripts/setup-mlflow.sh)
/// and returns its stdout as JSON.
pub fn mlflow_python(script: &str, args: &[&str]) -> serde_json::Value {
    let python = repo_root().join(".venv-mlflow/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup-mlflow.sh (make setup does)", python.display());
    let out = std::process::Command::new(python).arg("-c").arg(script).args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(out.stdout.trim_ascii()).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&out.stdout)))
}

/// Reads an MLflow store back with MLflow's own client: the runs of one experiment, each with
/// its params, tags, every metric's history and every artifact's path.
pub const MLFLOW_READ_BACK: &str = r#"
import json, sys
from mlflow.tracking import MlflowClient
uri, experiment = sys.argv[1], sys.argv[2]
c = MlflowClient(uri)
exp = c.get_experiment_by_name(experiment)
out = []
for r in c.search_runs([exp.experiment_id]):
    rid = r.info.run_id
    history = {k: [[m.step, m.value] for m in sorted(c.get_metric_history(rid, k), key=lambda m: m.step)] for k in r.data.metrics}
    files, folders = [], [None]
    while folders:
        for f in c.list_artifacts(rid, folders.pop()):
            (folders if f.is_dir else files).append(f.path)
    out.append({"run_id": rid, "status": r.info.status, "params": r.data.params, "tags": {k: v for k, v in r.data.tags.items() if not k.startswith("mlflow.") or k == "mlflow.runName"}, "metrics": history, "files": sorted(files)})
print(json.dumps(out))
"#;

/// Whether a drive (`run`, `resume`) reached its exit condition: the target met (exit 0) or the
/// budget spent without it (exit 5).
pub fn finished(status: &std::process::ExitStatus) -> bool {
    matches!(status.code(), Some(0 | 5))
}
