//! The invocation pipeline against real processes: hostile arguments, caps, timeouts, process
//! groups, launch failures, schemas, and the ledger's call log.

use crate::common;

use std::path::Path;

use agentic_engine::replay::{self, Snapshot};
use agentic_ledger::Ledger;
use agentic_tools::invoke::{self, CallContext, Refusal};
use agentic_tools::registry::{self, Registry};
use serde_json::json;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/tools");

fn registry() -> Registry {
    let r = Registry::load(Path::new(FIXTURES), None).unwrap();
    assert!(r.rejected.is_empty(), "{:?}", r.rejected);
    r
}

fn ctx(dir: &Path) -> CallContext {
    CallContext::new("test", dir)
}

#[test]
fn hostile_values_stay_one_literal_argument() {
    let reg = registry();
    let dir = tempfile::tempdir().unwrap();
    let canary = dir.path().join("pwned");
    let hostile = format!("a; touch {0} $(touch {0}) `touch {0}` | cat && echo & {{x}}", canary.display());
    let e = invoke::call(reg.get("echo").unwrap(), &json!({ "value": hostile }), &ctx(dir.path())).unwrap();
    assert!(e.clean(), "{e:#?}");
    let argv = e.output.unwrap()["argv"].clone();
    assert_eq!(argv[0], json!(hostile), "the value reached the tool as one literal element");
    assert_eq!(argv[1], json!(format!("--path={}", dir.path().join("out").display())), "defaults applied, run path resolved");
    assert_eq!(argv[2], "3");
    assert!(!canary.exists(), "nothing was interpreted by a shell");
    assert_eq!(e.args["count"], 3, "the envelope records the arguments after defaults");
}

#[test]
fn run_path_arguments_cannot_escape_the_run_dir() {
    let reg = registry();
    let dir = tempfile::tempdir().unwrap();
    for escape in ["../../etc/passwd", "/etc/passwd", "ok/../../x"] {
        match invoke::call(reg.get("echo").unwrap(), &json!({ "value": "v", "path": escape }), &ctx(dir.path())) {
            Err(Refusal::PathEscape { arg, value, .. }) => assert_eq!((arg.as_str(), value.as_str()), ("path", escape)),
            other => panic!("{escape}: expected a refusal, got {other:?}"),
        }
    }
    assert!(invoke::call(reg.get("echo").unwrap(), &json!({ "value": "v", "path": "a/./b/../c" }), &ctx(dir.path())).is_ok());
}

#[test]
fn invalid_arguments_are_refused_naming_the_argument() {
    let reg = registry();
    let dir = tempfile::tempdir().unwrap();
    let Err(Refusal::InvalidArgs { problems, .. }) = invoke::call(reg.get("echo").unwrap(), &json!({ "value": 5, "count": -1, "extra": 1 }), &ctx(dir.path())) else { panic!("expected InvalidArgs") };
    let fields: Vec<&str> = problems.iter().map(|p| p.field.as_str()).collect();
    assert!(fields.contains(&"args.value") && fields.contains(&"args.count") && fields.contains(&"args"), "{problems:?}");
    let Err(Refusal::InvalidArgs { problems, .. }) = invoke::call(reg.get("echo").unwrap(), &json!({}), &ctx(dir.path())) else { panic!() };
    assert!(problems[0].message.contains("\"value\" is a required property"), "{problems:?}");
}

#[test]
fn oversize_output_is_truncated_with_its_full_size_and_digest() {
    let reg = registry();
    let dir = tempfile::tempdir().unwrap();
    let mut c = ctx(dir.path());
    c.output_cap = 1000;
    let e = invoke::call(reg.get("flood").unwrap(), &json!({ "bytes": 3_000_000 }), &c).unwrap();
    assert_eq!(e.exit_code, Some(0));
    assert_eq!((e.stdout.bytes, e.stdout.text.len(), e.stdout.truncated), (3_000_000, 1000, true));
    assert_eq!(e.stdout.digest, agentic_core::digest::sha256("x".repeat(3_000_000).as_bytes()));
}

/// Running (not exited; a killed process may linger as a zombie until its new parent reaps it).
fn alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !matches!(stat.rsplit(')').next().and_then(|rest| rest.split_whitespace().next()), Some("Z") | Some("X")),
        Err(_) => false,
    }
}

#[test]
fn a_hanging_tool_is_killed_with_its_children() {
    let reg = registry();
    let dir = tempfile::tempdir().unwrap();
    let e = invoke::call(reg.get("forker").unwrap(), &json!({ "mode": "hang" }), &ctx(dir.path())).unwrap();
    assert!(e.timed_out, "{e:#?}");
    assert_eq!(e.signal, Some(libc::SIGKILL));
    assert!(e.duration_ms < 5_000.0, "killed near its 0.5 s timeout, took {} ms", e.duration_ms);
    let grandchild: i32 = e.stdout.text.trim().parse().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(100));
    assert!(!alive(grandchild), "the grandchild {grandchild} outlived the call");
    // A tool that exits normally but leaves a child behind: the child is reaped too.
    let e = invoke::call(reg.get("forker").unwrap(), &json!({ "mode": "exit" }), &ctx(dir.path())).unwrap();
    assert!(!e.timed_out && e.exit_code == Some(0), "{e:#?}");
    let grandchild: i32 = e.stdout.text.trim().parse().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(100));
    assert!(!alive(grandchild));
}

#[test]
fn launch_failures_are_results_not_errors() {
    let reg = registry();
    let dir = tempfile::tempdir().unwrap();
    let e = invoke::call(reg.get("missing").unwrap(), &json!({}), &ctx(dir.path())).unwrap();
    assert!(e.launch_error.as_deref().unwrap().starts_with("cannot start `/nonexistent/agentic-robot-tool`"));
    assert!(!e.clean() && e.exit_code.is_none());
}

#[test]
fn the_allowlist_is_enforced_at_call_time() {
    let reg = registry();
    let dir = tempfile::tempdir().unwrap();
    let mut c = ctx(dir.path());
    c.allowlist = Some(vec!["python".into()]);
    assert_eq!(invoke::call(reg.get("echo").unwrap(), &json!({ "value": "v" }), &c), Err(Refusal::NotAllowed { tool: "echo".into(), exe: "python3".into() }));
}

#[test]
fn output_schema_violations_are_reported_in_the_envelope() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(Path::new(FIXTURES).join("echo.toml")).unwrap().replace("required = [\"argv\"]", "required = [\"argv\", \"stats\"]");
    std::fs::write(dir.path().join("echo.toml"), text).unwrap();
    std::fs::create_dir(dir.path().join("bin")).unwrap();
    std::fs::copy(Path::new(FIXTURES).join("bin/echo.py"), dir.path().join("bin/echo.py")).unwrap();
    let reg = Registry::load(dir.path(), None).unwrap();
    let e = invoke::call(reg.get("echo").unwrap(), &json!({ "value": "v" }), &ctx(dir.path())).unwrap();
    assert_eq!(e.exit_code, Some(0));
    assert!(e.output_error.as_deref().unwrap().contains("\"stats\" is a required property"), "{:?}", e.output_error);
    assert!(!e.clean());
}

#[test]
fn the_evaluator_is_never_invocable() {
    let reg = Registry::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../tools")), None).unwrap();
    let dir = tempfile::tempdir().unwrap();
    match invoke::call(reg.get("evaluator").unwrap(), &json!({ "checkpoint": "c", "eval_dir": "e" }), &ctx(dir.path())) {
        Err(Refusal::NotInvocable { tool, reason }) => assert!(tool == "evaluator" && reason.contains("measurement")),
        other => panic!("{other:?}"),
    }
}

#[test]
fn every_call_is_recorded_and_reliability_is_derived_from_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    let (run, _) = agentic_robotics::campaign::run(&obj, None, &agentic_robotics::campaign::RunOptions { max_phases: Some(3), quiet: true }).unwrap();
    let reg = registry();
    let ledger = Ledger::open(&run).unwrap();
    let mut c = CallContext::new("cli", &run);
    c.generation = 1;
    for tool in ["echo", "echo", "missing"] {
        let mut e = invoke::call(reg.get(tool).unwrap(), &json!({ "value": "v" }), &c).unwrap_or_else(|_| invoke::call(reg.get(tool).unwrap(), &json!({}), &c).unwrap());
        invoke::record(&ledger, &mut e, &Default::default()).unwrap();
        assert!(e.call_id.is_some());
    }
    let refusal = invoke::call(reg.get("echo").unwrap(), &json!({}), &c).unwrap_err();
    invoke::record_refusal(&ledger, &c, "echo", &refusal).unwrap();
    let calls = ledger.calls().unwrap();
    assert_eq!(calls.iter().map(|c| c.call_id).collect::<Vec<_>>(), vec![1, 2, 3]);
    let echo: Vec<_> = calls.iter().filter(|c| c.tool == "echo").cloned().collect();
    let (ok, n, lb) = registry::reliability(&echo).unwrap();
    assert_eq!((ok, n), (2, 2));
    assert!((lb - 0.3424).abs() < 5e-5, "Wilson lower bound of 2/2");
    assert_eq!(registry::reliability(&calls[2..]).unwrap().0, 0);
    drop(ledger);
    let snap = Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap();
    replay::check(&snap).unwrap();
}
