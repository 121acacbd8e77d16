//! `agentic-robot backend-worker`: CPython embedded with pyo3, serving calls over stdio.
//!
//! The worker is a child of the host, never the host itself: a Python crash, a hang or a
//! runaway extension takes down only the worker, which the host kills on timeout and replaces
//! on the next call. Imports stay warm across calls (MetaWorld and numpy cost about a second
//! to import; a warm call costs well under a millisecond of protocol).

use std::ffi::CString;
use std::fs::File;
use std::io::{BufRead, BufWriter, Write};
use std::os::fd::FromRawFd;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use anyhow::{Context, Result, bail};
use pyo3::prelude::*;
use pyo3::types::{PyCFunction, PyDict, PyTuple};

use agentic_backend::Config;
use agentic_backend::protocol::{Outcome, Progress, Ready, Reply, ReplyBody, Request};

/// Python side of a call: import the entry point, hand the package a progress sink, run it in
/// the request's directory, and report an exception with its traceback. Kept tiny on purpose;
/// everything the host relies on (framing, ids, validation) is on the Rust side.
const DRIVER: &str = r#"
import importlib, json, os, sys, traceback

def call(entry, args_json, cwd, sink):
    module, _, func = entry.partition(":")
    if not module or not func:
        return json.dumps({"bad_request": f"entry {entry!r}: expected 'package.module:function'"})
    try:
        mod = importlib.import_module(module)
        root = sys.modules[module.split(".")[0]]
        if hasattr(root, "_progress_sink"):
            root._progress_sink = sink
        fn = getattr(mod, func)
        os.chdir(cwd)
        result = fn(json.loads(args_json))
        return json.dumps({"ok": result})
    except BaseException as e:
        return json.dumps({"exception": {
            "kind": type(e).__name__, "message": str(e),
            "traceback": "".join(traceback.format_exception(e)),
        }})
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
"#;

/// Runs the worker loop on this process's stdin/stdout until stdin closes.
pub fn serve(config: &Config) -> Result<()> {
    die_with_parent()?;
    let protocol = redirect_stdout()?;
    let out = Arc::new(Mutex::new(BufWriter::new(protocol)));
    Python::attach(|py| -> Result<()> {
        let ready = setup(py, config).context("backend worker: setting up Python")?;
        send(&out, &ready)?;
        let driver = PyModule::from_code(py, &CString::new(DRIVER)?, c"agentic_worker_driver.py", c"agentic_worker_driver")?;
        let call = driver.getattr("call")?;
        for line in std::io::stdin().lock().lines() {
            let line = line.context("backend worker: reading stdin")?;
            if line.trim().is_empty() {
                continue;
            }
            let request: Request = match serde_json::from_str(&line) {
                Ok(r) => r,
                Err(e) => {
                    let reply = Reply { id: 0, body: ReplyBody::Done(Outcome::BadRequest(format!("not a request line: {e}"))) };
                    send(&out, &reply)?;
                    continue;
                }
            };
            let sink = progress_sink(py, request.id, out.clone())?;
            let text: String = call.call1((request.entry.as_str(), request.args.to_string(), request.cwd.as_str(), sink))?.extract()?;
            let outcome: Outcome = serde_json::from_str(&text).unwrap_or_else(|e| Outcome::BadRequest(format!("the result is not JSON-serialisable: {e}")));
            let mut stderr = std::io::stderr().lock();
            stderr.write_all(&agentic_backend::protocol::stderr_marker(request.id))?;
            stderr.flush()?;
            drop(stderr);
            send(&out, &Reply { id: request.id, body: ReplyBody::Done(outcome) })?;
        }
        Ok(())
    })
}

/// A worker outlives nothing: when the host dies (killed, Ctrl-C), the kernel kills the worker
/// too, so no training keeps running orphaned.
fn die_with_parent() -> Result<()> {
    // SAFETY: prctl(PR_SET_PDEATHSIG) and getppid only affect this process.
    unsafe {
        if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
            bail!("backend worker: prctl(PR_SET_PDEATHSIG): {}", std::io::Error::last_os_error());
        }
        if libc::getppid() == 1 {
            bail!("backend worker: the host is already gone");
        }
    }
    Ok(())
}

/// Keeps the real stdout for the protocol and points fd 1 at stderr, before Python starts.
fn redirect_stdout() -> Result<File> {
    // SAFETY: plain descriptor duplication on fds this process owns; checked for errors.
    unsafe {
        let fd = libc::dup(1);
        if fd < 0 || libc::dup2(2, 1) < 0 {
            bail!("backend worker: cannot redirect stdout: {}", std::io::Error::last_os_error());
        }
        Ok(File::from_raw_fd(fd))
    }
}

fn setup(py: Python<'_>, config: &Config) -> Result<Ready> {
    let sys = py.import("sys")?;
    if let Some(venv) = &config.venv {
        let site_packages = site_packages(venv)?;
        // As a venv does (include-system-site-packages = false): the base interpreter's own
        // site-packages would otherwise come first and shadow the pinned packages.
        let path: Vec<String> = sys.getattr("path")?.extract()?;
        let kept: Vec<String> = path.into_iter().filter(|p| !p.ends_with("site-packages") && !p.ends_with("dist-packages")).collect();
        sys.setattr("path", kept)?;
        py.import("site")?.call_method1("addsitedir", (site_packages.to_string_lossy().as_ref(),))?;
        // A backend that spawns processes must get the venv's interpreter, not ours.
        sys.setattr("executable", venv.join("bin/python").to_string_lossy().as_ref())?;
    }
    sys.getattr("path")?.call_method1("insert", (0, config.python_path.to_string_lossy().as_ref()))?;
    Ok(Ready { python: sys.getattr("version")?.extract()?, executable: sys.getattr("executable")?.extract()?, pid: std::process::id() })
}

fn site_packages(venv: &Path) -> Result<PathBuf> {
    let lib = venv.join("lib");
    let entries = std::fs::read_dir(&lib).with_context(|| format!("venv {}: no lib/ folder (create it with scripts/setup-python.sh)", venv.display()))?;
    for e in entries.flatten() {
        let candidate = e.path().join("site-packages");
        if e.file_name().to_string_lossy().starts_with("python") && candidate.is_dir() {
            return Ok(candidate);
        }
    }
    bail!("venv {}: no lib/python*/site-packages", venv.display())
}

/// A Python callable `(done, total, message)` that writes a progress line for request `id`.
fn progress_sink<'py>(py: Python<'py>, id: u64, out: Arc<Mutex<BufWriter<File>>>) -> Result<Bound<'py, PyCFunction>> {
    let f = move |args: &Bound<'_, PyTuple>, _kw: Option<&Bound<'_, PyDict>>| -> PyResult<()> {
        let (done, total, message): (u64, u64, String) = args.extract()?;
        send(&out, &Reply { id, body: ReplyBody::Progress(Progress { done, total, message }) }).map_err(|e| pyo3::exceptions::PyOSError::new_err(e.to_string()))
    };
    Ok(PyCFunction::new_closure(py, Some(c"progress"), None, f)?)
}

fn send(out: &Mutex<BufWriter<File>>, value: &impl serde::Serialize) -> Result<()> {
    let mut w = out.lock().expect("protocol writer lock");
    serde_json::to_writer(&mut *w, value)?;
    w.write_all(b"\n")?;
    w.flush()?;
    Ok(())
}
