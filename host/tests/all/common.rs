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
