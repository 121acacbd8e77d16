//! `agentic-robot tools ...` end to end: check, list, show, call (recorded in a run), quality.

use crate::common;

use crate::common::bin;
use predicates::prelude::*;
use serde_json::Value;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn path(rel: &str) -> String {
    format!("{ROOT}/{rel}")
}

#[test]
fn check_accepts_the_seeded_tools_and_lists_every_broken_one() {
    bin().args(["tools", "check", "--tools", &path("tools"), "--objective", &path("examples/quick/objective.yaml")]).assert().success().stdout("OK 6 tool(s)\n");
    let out = bin().args(["tools", "check", "--tools", &path("tests/fixtures/tools-broken"), "--objective", &path("examples/quick/objective.yaml")]).assert().code(1).get_output().stdout.clone();
    let out = String::from_utf8(out).unwrap();
    assert!(out.lines().any(|l| l.contains("bad-name.toml: name:")), "{out}");
    assert!(out.lines().any(|l| l.contains("no-timeout.toml: (root):") && l.contains("timeout_s")), "{out}");
    assert!(out.lines().any(|l| l.contains("huge-timeout.toml: timeout_s:") && l.contains("604800")), "{out}");
    assert!(out.lines().any(|l| l.contains("shell.toml: invoke.argv[0]: executable `bash` is not in allowed_executables")), "{out}");
    // The objective allows `python`, not `python3`: the good fixture is refused too, by name.
    assert!(out.lines().any(|l| l.contains("good.toml: invoke.argv[0]: executable `python3`")), "{out}");
}

#[test]
fn list_and_show_report_kind_status_and_artifact() {
    let out = bin().args(["tools", "list", "--json", "--tools", &path("tools"), "--objective", &path("examples/quick/objective.yaml")]).assert().success().get_output().stdout.clone();
    let v: Value = serde_json::from_slice(&out).unwrap();
    let tools = v["tools"].as_array().unwrap();
    assert_eq!(tools.len(), 6);
    assert!(tools.iter().all(|t| t["quality"]["status"] == "unvalidated" && t["quality"]["benchmark"] == "quick"));
    let show = bin().args(["tools", "show", "evaluator", "--tools", &path("tools")]).assert().success().get_output().stdout.clone();
    let show: Value = serde_json::from_slice(&show).unwrap();
    assert_eq!(show["invocable"], false);
    assert!(show["descriptor_digest"].as_str().unwrap().starts_with("sha256:"));
    bin().args(["tools", "show", "nope", "--tools", &path("tools")]).assert().code(1).stderr(predicate::str::contains("no tool named \"nope\""));
}

#[test]
fn calls_into_a_run_are_recorded_and_refusals_logged() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::paused_run_allowing_python3(dir.path(), 4);
    let run_s = run.to_str().unwrap();
    let tools = path("tests/fixtures/tools");
    let out = bin().args(["tools", "call", "echo", "--tools", &tools, "--run", run_s, "--args", r#"{"value": "$(whoami)"}"#]).assert().success().get_output().stdout.clone();
    let env: Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(env["call_id"], 1);
    assert_eq!(env["caller"], "cli");
    assert_eq!(env["output"]["argv"][0], "$(whoami)");
    bin()
        .args(["tools", "call", "echo", "--tools", &tools, "--run", run_s, "--args", r#"{"value": "x", "path": "../../outside"}"#])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("argument path = \"../../outside\" is outside the run directory"));
    // Input that does not parse is exit 2 (README's table), naming the flag.
    bin().args(["tools", "call", "echo", "--tools", &tools, "--run", run_s, "--args", "{not json"]).assert().code(2).stderr(predicate::str::contains("--args is not JSON"));
    bin().args(["tools", "call", "echo", "--tools", &tools, "--run", run_s, "--args", "[1]"]).assert().code(2).stderr(predicate::str::contains("--args must be a JSON object"));
    let list = bin().args(["tools", "list", "--json", "--tools", &tools, "--run", run_s]).assert().success().get_output().stdout.clone();
    let list: Value = serde_json::from_slice(&list).unwrap();
    let echo = list["tools"].as_array().unwrap().iter().find(|t| t["name"] == "echo").unwrap().clone();
    assert_eq!(echo["reliability"]["calls"], 1);
    assert_eq!(echo["reliability"]["clean"], 1);
    let events = bin().args(["export", run_s, "--jsonl"]).assert().success().get_output().stdout.clone();
    let events = String::from_utf8(events).unwrap();
    assert_eq!(events.lines().filter(|l| l.contains("\"event\":\"tool_called\"")).count(), 1);
    assert_eq!(events.lines().filter(|l| l.contains("\"event\":\"tool_call_refused\"")).count(), 1);
    // A run named by a relative path: run-path arguments still resolve inside the run, as an
    // absolute path the tool (which runs in the run folder) can open.
    let out = bin()
        .current_dir(dir.path())
        .args(["tools", "call", "echo", "--tools", &tools, "--run", "runs/quick", "--args", r#"{"value": "x", "path": "sub/f"}"#])
        .assert()
        .success()
        .get_output()
        .stdout
        .clone();
    let env: Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(env["output"]["argv"][1], format!("--path={}", std::fs::canonicalize(&run).unwrap().join("sub/f").display()), "{env}");
    // The run continues to its exit and still replays.
    bin().args(["resume", run_s, "--quiet"]).assert().code(5);
    bin().args(["replay", run_s]).assert().success();
    bin().args(["tools", "call", "echo", "--tools", &tools, "--run", run_s, "--args", r#"{"value": "x"}"#]).assert().code(1).stderr(predicate::str::contains("its ledger is sealed"));
    bin().args(["tools", "quality", "echo", "--tools", &tools, "--run", run_s]).assert().success().stdout(predicate::str::contains("echo: unvalidated on quick — never measured on quick"));
}

/// The trainer's `resume` read another run's checkpoint and opened /etc/passwd: it is a run path now.
#[test]
fn the_trainers_resume_must_stay_inside_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::paused_run_allowing_python3(dir.path(), 2);
    for resume in ["/etc/passwd", "../../other-run/checkpoints/x.npz"] {
        let args = serde_json::json!({ "dataset": "datasets/d", "resume": resume }).to_string();
        bin()
            .args(["tools", "call", "trainer", "--tools", &path("tools"), "--run", run.to_str().unwrap(), "--args", &args])
            .assert()
            .code(1)
            .stderr(predicate::str::contains(format!("argument resume = {resume:?} is outside the run directory")));
    }
}

/// A call record's `clean` repeats its `tool_called` event's; replay refuses a record edited to
/// disagree (reliability reads the record).
#[test]
fn a_call_record_that_disagrees_with_its_event_fails_replay() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::paused_run_allowing_python3(dir.path(), 2);
    let run_s = run.to_str().unwrap();
    bin().args(["tools", "call", "echo", "--tools", &path("tests/fixtures/tools"), "--run", run_s, "--args", r#"{"value": "x"}"#]).assert().success();
    bin().args(["replay", run_s]).assert().success();
    {
        use redb::ReadableTable;
        let db = redb::Database::create(run.join("ledger.redb")).unwrap();
        let txn = db.begin_write().unwrap();
        {
            let mut t = txn.open_table(redb::TableDefinition::<u64, &[u8]>::new("calls")).unwrap();
            let mut record: Value = serde_json::from_slice(t.get(1).unwrap().unwrap().value()).unwrap();
            assert_eq!(record["clean"], true);
            record["clean"] = false.into();
            t.insert(1, serde_json::to_vec(&record).unwrap().as_slice()).unwrap();
        }
        txn.commit().unwrap();
    }
    bin().args(["replay", run_s]).assert().code(1).stdout(predicate::str::contains("call 1 in the calls table differs from its log entry"));
}

/// A folder named on the command line that cannot be read is input error (exit 2), naming the flag.
#[test]
fn a_missing_tools_or_skills_folder_names_its_flag() {
    bin().args(["tools", "list", "--tools", "/nonexistent/tools"]).assert().code(2).stderr(predicate::str::contains("--tools /nonexistent/tools: cannot read the tool descriptors"));
    bin().args(["skill", "list", "--skills", "/nonexistent/skills"]).assert().code(2).stderr(predicate::str::contains("--skills /nonexistent/skills: cannot read the skill library"));
    bin().args(["skill", "run", "x", "--skills", "/nonexistent/skills", "--input", "{}"]).assert().code(2).stderr(predicate::str::contains("--skills /nonexistent/skills"));
}
