//! The pyo3 backend worker: warm reuse, exceptions with tracebacks, crashes, timeouts, stray
//! output, progress; against a fixture package that misbehaves on purpose (no venv needed).

use crate::common;

use std::path::PathBuf;
use std::time::Duration;

use agentic_backend::protocol::Outcome;
use agentic_backend::{self as backend, CallEnd, Config};
use serde_json::{Value, json};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures")
}

fn config() -> Config {
    common::serve_workers_from_the_binary();
    Config { python_path: fixtures().join("python"), venv: None }
}

fn call(entry: &str, args: Value, timeout_s: f64) -> backend::Finished {
    call_on(&config(), entry, args, timeout_s)
}

fn call_on(config: &Config, entry: &str, args: Value, timeout_s: f64) -> backend::Finished {
    let cwd = tempfile::tempdir().unwrap();
    backend::call(config, entry, &args, cwd.path(), Duration::from_secs_f64(timeout_s), &mut backend::Hooks { on_progress: &mut |_| {}, stop: &|| false })
}

#[test]
fn overlapping_calls_each_keep_a_warm_worker() {
    // A config of its own (the package through a link), so no other test shares its workers.
    let dir = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink(fixtures().join("python/faulty"), dir.path().join("faulty")).unwrap();
    common::serve_workers_from_the_binary();
    let own = Config { python_path: dir.path().to_path_buf(), venv: None };
    let overlapping = || {
        std::thread::scope(|s| {
            let calls: Vec<_> = (0..2).map(|_| s.spawn(|| call_on(&own, "faulty:hang", json!({"seconds": 0.5}), 30.0))).collect();
            calls.into_iter().map(|c| c.join().unwrap()).collect::<Vec<_>>()
        })
    };
    let first = overlapping();
    assert!(first.iter().all(|f| ok(f) == json!("woke")));
    // Both workers were kept: the next two overlapping calls start none.
    let second = overlapping();
    assert!(second.iter().all(|f| ok(f) == json!("woke")));
    assert_eq!(second.iter().map(|f| f.start).collect::<Vec<_>>(), [Duration::ZERO; 2], "both calls found a warm worker");
}

fn ok(f: &backend::Finished) -> Value {
    match &f.end {
        CallEnd::Answered(Outcome::Ok(v)) => v.clone(),
        other => panic!("expected a value, got {other:?} (stderr {})", String::from_utf8_lossy(&f.stderr)),
    }
}

// The worker pool is per process; these run in one test so the order of events is fixed.
#[test]
fn the_worker_survives_nothing_it_should_not_and_the_host_survives_everything() {
    // Warm reuse: the same worker serves consecutive calls.
    let first = call("faulty:pid", json!({}), 30.0);
    let pid = ok(&first);
    assert!(first.start > Duration::ZERO, "the first call starts a worker");
    let second = call("faulty:pid", json!({}), 30.0);
    assert_eq!(ok(&second), pid, "a warm worker is reused");
    assert_eq!(second.start, Duration::ZERO);

    // The call runs in the requested directory with the arguments it was given.
    let cwd = tempfile::tempdir().unwrap();
    let echoed = backend::call(&config(), "faulty:echo", &json!({"a": [1, 2]}), cwd.path(), Duration::from_secs(30), &mut backend::Hooks { on_progress: &mut |_| {}, stop: &|| false });
    let echoed = ok(&echoed);
    assert_eq!(echoed["args"], json!({"a": [1, 2]}));
    assert_eq!(PathBuf::from(echoed["cwd"].as_str().unwrap()).canonicalize().unwrap(), cwd.path().canonicalize().unwrap());

    // An exception is an answer with its traceback; the worker stays warm.
    let boom = call("faulty:boom", json!({"why": "testing"}), 30.0);
    let CallEnd::Answered(Outcome::Exception { kind, message, traceback }) = &boom.end else { panic!("{:?}", boom.end) };
    assert_eq!((kind.as_str(), message.as_str()), ("ValueError", "bad thing: testing"));
    assert!(traceback.contains("Traceback (most recent call last)") && traceback.contains("in boom"), "{traceback}");
    assert_eq!(ok(&call("faulty:pid", json!({}), 30.0)), pid);

    // Stray output to stdout (Python's and fd 1's) lands in stderr, never in the protocol.
    let chatty = call("faulty:chatty", json!({}), 30.0);
    assert_eq!(ok(&chatty), json!({"fine": true}));
    let stderr = String::from_utf8_lossy(&chatty.stderr);
    for line in ["stray print to stdout", "raw write to fd 1", "a note on stderr"] {
        assert!(stderr.contains(line), "{line:?} missing from the call's stderr: {stderr:?}");
    }

    // Progress reaches the host in order.
    let mut seen = Vec::new();
    let cwd = tempfile::tempdir().unwrap();
    let reported =
        backend::call(&config(), "faulty:report", &json!({"n": 4}), cwd.path(), Duration::from_secs(30), &mut backend::Hooks { on_progress: &mut |p| seen.push((p.done, p.total)), stop: &|| false });
    assert_eq!(ok(&reported), json!(4));
    assert_eq!(seen, vec![(1, 4), (2, 4), (3, 4), (4, 4)]);

    // A result JSON cannot carry is an exception, not a broken protocol.
    let odd = call("faulty:unserialisable", json!({}), 30.0);
    assert!(matches!(&odd.end, CallEnd::Answered(Outcome::Exception { kind, .. }) if kind == "TypeError"), "{:?}", odd.end);

    // A crash is reported with its exit code and stderr; the next call gets a fresh worker.
    let died = call("faulty:die", json!({}), 30.0);
    assert!(matches!(died.end, CallEnd::Crashed { exit_code: Some(7), .. }), "{:?}", died.end);
    assert!(String::from_utf8_lossy(&died.stderr).contains("about to die"));
    let after = ok(&call("faulty:pid", json!({}), 30.0));
    assert_ne!(after, pid, "a fresh worker after the crash");

    // A timeout kills the worker (the call returns promptly), and the next call works again.
    let began = std::time::Instant::now();
    let hung = call("faulty:hang", json!({"seconds": 60}), 1.0);
    assert_eq!(hung.end, CallEnd::TimedOut);
    assert!(began.elapsed() < Duration::from_secs(10), "the timeout was enforced: {:?}", began.elapsed());
    let pid_after = ok(&call("faulty:pid", json!({}), 30.0)).as_u64().unwrap();
    assert_ne!(json!(pid_after), after);
    assert!(!std::path::Path::new(&format!("/proc/{}", after.as_u64().unwrap())).exists(), "the timed-out worker is gone");

    // A caller's stop kills the worker mid-call (an MCP cancel), and the next call works again.
    let began = std::time::Instant::now();
    let stop_at = began + Duration::from_millis(300);
    let cancelled = backend::call(
        &config(),
        "faulty:hang",
        &json!({"seconds": 60}),
        std::env::temp_dir().as_path(),
        Duration::from_secs(30),
        &mut backend::Hooks { on_progress: &mut |_| {}, stop: &|| std::time::Instant::now() >= stop_at },
    );
    assert_eq!(cancelled.end, CallEnd::Cancelled);
    assert!(began.elapsed() < Duration::from_secs(5), "stopped promptly: {:?}", began.elapsed());
    assert!(!std::path::Path::new(&format!("/proc/{pid_after}")).exists(), "the cancelled worker is gone");
    assert_ne!(ok(&call("faulty:pid", json!({}), 30.0)).as_u64().unwrap(), pid_after);

    // Bad entry points are answered, not fatal.
    let bad = call("faulty", json!({}), 30.0);
    assert!(matches!(&bad.end, CallEnd::Answered(Outcome::BadRequest(m)) if m.contains("package.module:function")), "{:?}", bad.end);
    let missing = call("faulty:nope", json!({}), 30.0);
    assert!(matches!(&missing.end, CallEnd::Answered(Outcome::Exception { kind, .. }) if kind == "AttributeError"));
}

#[test]
fn python_tools_give_error_envelopes_through_tools_call() {
    let tools = fixtures().join("tools-python");
    let dir = tempfile::tempdir().unwrap();
    let out = common::bin().args(["tools", "call", "boom", "--tools", tools.to_str().unwrap(), "--dir", dir.path().to_str().unwrap(), "--args", r#"{"why":"on purpose"}"#]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "a tool that failed is exit 1, its envelope on stdout: {}", String::from_utf8_lossy(&out.stderr));
    let e: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(e["exit_code"], 1);
    assert_eq!(e["error"], "ValueError: bad thing: on purpose");
    assert!(e["stderr"]["text"].as_str().unwrap().contains("Traceback"), "{e}");
    assert_eq!(e["argv"], json!(["python:faulty:boom"]));

    let out = common::bin().args(["tools", "call", "hang", "--tools", tools.to_str().unwrap(), "--dir", dir.path().to_str().unwrap()]).output().unwrap();
    let e: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(e["timed_out"], true, "{e}");
    assert!(e["duration_ms"].as_f64().unwrap() < 10_000.0);
}
