//! The `agentic-robot` binary: exit codes, stdout/stderr split, and every command of the foundation.

use crate::common;

use crate::common::bin;
use predicates::prelude::*;
use serde_json::{Value, json};

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/objectives");

#[test]
fn validate_ok_prints_the_digest_of_the_exact_bytes() {
    let path = format!("{FIXTURES}/../../../examples/quick/objective.yaml");
    let digest = agentic_core::digest::sha256(&std::fs::read(&path).unwrap());
    bin().args(["validate", &path]).assert().success().stdout(format!("OK {digest}\n"));
}

#[test]
fn validate_lists_every_problem_with_its_field_and_exits_1() {
    let out = bin().args(["validate", &format!("{FIXTURES}/many-problems.yaml")]).assert().code(1).get_output().stdout.clone();
    let out = String::from_utf8(out).unwrap();
    for field in ["comparison:", "gate.alpha:", "evaluator.command[0]:", "evaluator.command[2]:", "evaluator.command[3]:", "evaluator.command[5]:", "episodes:", "acceptance.seeds:"] {
        assert!(out.lines().any(|l| l.starts_with(field)), "missing {field} in\n{out}");
    }
    bin()
        .args(["validate", "--json", &format!("{FIXTURES}/many-problems.yaml")])
        .assert()
        .code(1)
        .stdout(predicate::str::contains("\"ok\":false").and(predicate::str::contains("\"field\":\"gate.alpha\"")));
}

#[test]
fn validate_exits_2_with_line_and_column_for_unparseable_files() {
    bin().args(["validate", &format!("{FIXTURES}/unparseable.toml")]).assert().code(2).stderr(predicate::str::contains("at line 3, column"));
    bin().args(["validate", "/no/such/objective.yaml"]).assert().code(2).stderr(predicate::str::contains("cannot read objective"));
}

#[test]
fn init_writes_a_valid_example_and_refuses_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("objective.yaml");
    bin().args(["init", path.to_str().unwrap()]).assert().success();
    bin().args(["validate", path.to_str().unwrap()]).assert().success();
    std::fs::write(&path, "mine").unwrap();
    bin().args(["init", path.to_str().unwrap()]).assert().code(1).stderr(predicate::str::contains("never overwrites"));
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "mine");
    // `init x.toml` wrote YAML that `validate` then refused; each extension gets its own format.
    for name in ["objective.toml", "objective.json"] {
        let p = dir.path().join(name);
        bin().args(["init", p.to_str().unwrap()]).assert().success();
        bin().args(["validate", p.to_str().unwrap()]).assert().success().stdout(predicate::str::starts_with("OK sha256:"));
    }
}

#[test]
fn run_status_export_replay_resume_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let run = common::run_dir(dir.path());
    let run_s = run.to_str().unwrap();
    bin()
        .args(["run", obj.to_str().unwrap(), "--max-phases", "14"])
        .assert()
        .success()
        .stdout(predicate::str::contains("round   0  baseline").and(predicate::str::contains("paused; continue with `agentic-robot resume")));
    let status = bin().args(["status", run_s, "--json"]).assert().success().get_output().stdout.clone();
    let status: serde_json::Value = serde_json::from_slice(&status).unwrap();
    assert_eq!(status["round"], 1);
    assert_eq!(status["next_phase"], "MEASURE");
    assert_eq!(status["stagnation"], 0);
    assert!(status["champion"]["candidate_digest"].as_str().unwrap().starts_with("sha256:"));

    // A second `run` of the same objective refuses to clobber the run.
    bin().args(["run", obj.to_str().unwrap()]).assert().code(1).stderr(predicate::str::contains("a run already exists"));

    bin().args(["resume", run_s, "--quiet"]).assert().code(5).stdout(predicate::str::contains("EXIT_BUDGET_SPENT"));
    bin().args(["replay", run_s]).assert().success().stdout(predicate::str::starts_with("OK — 3 round(s) replay consistently"));
    // Resuming an exited run does nothing and says so.
    bin().args(["resume", run_s]).assert().code(5).stdout(predicate::str::contains("EXIT_BUDGET_SPENT"));

    let out = bin().args(["export", run_s, "--jsonl"]).assert().success().get_output().stdout.clone();
    let lines: Vec<serde_json::Value> = String::from_utf8(out).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines[0]["event"], "run_created");
    assert_eq!(lines.last().unwrap()["event"], "exited");
    assert!(lines.iter().enumerate().all(|(i, e)| e["seq"] == i));
    assert_eq!(lines.iter().filter(|e| e["event"] == "controller_started").count(), 2);
}

#[test]
fn tampering_with_the_ledger_file_is_reported_by_replay() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    let run = common::run_dir(dir.path());
    bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    // Forge a measurement owner directly in the redb file, as an attacker with file access could.
    {
        let db = redb::Database::create(run.join("ledger.redb")).unwrap();
        let txn = db.begin_write().unwrap();
        {
            let def: redb::TableDefinition<u64, &[u8]> = redb::TableDefinition::new("events");
            let mut t = txn.open_table(def).unwrap();
            let (seq, mut event) = {
                use redb::ReadableTable;
                t.iter()
                    .unwrap()
                    .map(|e| e.unwrap())
                    .map(|(k, v)| (k.value(), serde_json::from_slice::<serde_json::Value>(v.value()).unwrap()))
                    .find(|(_, e)| e["event"] == "measurement_recorded")
                    .unwrap()
            };
            event["owner"] = "skill:evil".into();
            t.insert(seq, serde_json::to_vec(&event).unwrap().as_slice()).unwrap();
        }
        txn.commit().unwrap();
    }
    bin().args(["replay", run.to_str().unwrap()]).assert().code(1).stdout(predicate::str::starts_with("REPLAY VIOLATION: controller-owned-measurement at event"));
}

/// Resume (and the MCP server) drove more rounds onto a ledger that replay rejects. Now a ledger
/// that replay would reject, or whose events no longer decode, is refused with how to inspect it.
#[test]
fn a_ledger_replay_rejects_is_never_driven_forward() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let run = common::run_dir(dir.path());
    let run_s = run.to_str().unwrap();
    bin().args(["run", obj.to_str().unwrap(), "--max-phases", "14"]).assert().success();
    let file = run.join("ledger.redb");
    let pristine = std::fs::read(&file).unwrap();
    let edit = |seq_of: &dyn Fn(&serde_json::Value) -> bool, with: &dyn Fn(&mut Vec<u8>)| {
        let db = redb::Database::create(&file).unwrap();
        let txn = db.begin_write().unwrap();
        {
            use redb::ReadableTable;
            let def: redb::TableDefinition<u64, &[u8]> = redb::TableDefinition::new("events");
            let mut t = txn.open_table(def).unwrap();
            let (seq, mut bytes) = t.iter().unwrap().map(|e| e.unwrap()).map(|(k, v)| (k.value(), v.value().to_vec())).find(|(_, v)| seq_of(&serde_json::from_slice(v).unwrap())).unwrap();
            with(&mut bytes);
            t.insert(seq, bytes.as_slice()).unwrap();
        }
        txn.commit().unwrap();
    };
    // An event that no longer decodes.
    edit(&|e| e["event"] == "measurement_recorded", &|b| b.truncate(b.len() / 2));
    let before = std::fs::read(&file).unwrap();
    bin().args(["resume", run_s]).assert().code(1).stderr(predicate::str::contains("is not driven forward").and(predicate::str::contains(format!("agentic-robot replay {run_s}"))));
    bin().args(["mcp", "--run", run_s]).write_stdin("").assert().code(1).stderr(predicate::str::contains("is not driven forward"));
    assert_eq!(std::fs::read(&file).unwrap().len(), before.len(), "nothing was driven onto it");
    // An event that decodes but breaks an invariant.
    std::fs::write(&file, &pristine).unwrap();
    edit(&|e| e["event"] == "measurement_recorded", &|b| {
        let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
        v["owner"] = "skill:evil".into();
        *b = serde_json::to_vec(&v).unwrap();
    });
    bin().args(["resume", run_s]).assert().code(1).stderr(predicate::str::contains("fails replay (controller-owned-measurement"));
    // The entry points that write call records onto a run refuse it the same way.
    let tools = format!("{}/../tests/fixtures/tools", env!("CARGO_MANIFEST_DIR"));
    let skills = format!("{}/../skills", env!("CARGO_MANIFEST_DIR"));
    bin()
        .args(["tools", "call", "echo", "--tools", &tools, "--run", run_s, "--args", r#"{"value": "x"}"#])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("fails replay (controller-owned-measurement"));
    bin()
        .args(["skill", "run", "continue-training", "--skills", &skills, "--tools", &tools, "--run", run_s, "--input", "{}"])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("fails replay (controller-owned-measurement"));
}

/// A run folder restored from an older copy, with `ledger.tip` deleted too, is caught by the
/// notebook rows the lost rounds wrote (the notebook lives outside the run).
#[test]
fn a_ledger_restored_from_an_older_copy_is_refused_without_its_tip() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 4);
    let run = common::run_dir(dir.path());
    let run_s = run.to_str().unwrap();
    bin().args(["run", obj.to_str().unwrap(), "--max-phases", "14"]).assert().success();
    let old = std::fs::read(run.join("ledger.redb")).unwrap();
    bin().args(["resume", run_s, "--max-phases", "30"]).assert().success();
    std::fs::write(run.join("ledger.redb"), old).unwrap();
    std::fs::remove_file(run.join("ledger.tip")).unwrap();
    bin().args(["resume", run_s]).assert().code(1).stderr(predicate::str::contains("but the ledger has no such round (restored from an older copy?)"));
}

/// After a SIGKILL the file is not closed cleanly; read-only commands said "damaged ... repair
/// aborted" until a writer opened it. They now read its last committed state and leave it as is.
#[test]
fn read_only_commands_read_a_killed_runs_last_committed_state() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 200);
    let run = common::run_dir(dir.path());
    let run_s = run.to_str().unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_agentic-robot")).args(["run", obj.to_str().unwrap(), "--quiet"]).stdout(std::process::Stdio::null()).spawn().unwrap();
    let rounds = |run: &std::path::Path| agentic_ledger::Ledger::open_read_only(run).ok().and_then(|l| l.state().ok()).map_or(0, |s| s.round.round);
    let started = std::time::Instant::now();
    while rounds(&run) < 2 && started.elapsed() < std::time::Duration::from_secs(60) {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let bytes = std::fs::read(run.join("ledger.redb")).unwrap();
    bin().args(["status", run_s]).assert().success().stderr(predicate::str::contains("was not closed cleanly"));
    bin().args(["replay", run_s]).assert().success().stdout(predicate::str::starts_with("OK"));
    bin().args(["export", run_s, "--jsonl"]).assert().success();
    bin().args(["report", run_s, "--out", dir.path().join("report").to_str().unwrap()]).assert().success();
    bin().args(["verify", run_s]).assert().success();
    assert_eq!(std::fs::read(run.join("ledger.redb")).unwrap(), bytes, "reading changed nothing");
    bin().args(["resume", run_s, "--max-phases", "1"]).assert().success();
}

#[test]
fn missing_runs_and_locked_runs_have_clear_errors() {
    bin().args(["status", "/no/such/run"]).assert().code(2).stderr(predicate::str::contains("no run at /no/such/run"));
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    let run = common::run_dir(dir.path());
    bin().args(["run", obj.to_str().unwrap(), "--max-phases", "3"]).assert().success();
    let _held = agentic_ledger::Ledger::open(&run).unwrap();
    bin().args(["resume", run.to_str().unwrap()]).assert().code(3).stderr(predicate::str::contains("already being driven by another controller"));
    // Readers work beside the writer.
    bin().args(["status", run.to_str().unwrap()]).assert().success().stdout(predicate::str::contains("phase      next MEASURE, last completed ACT"));
    bin().args(["replay", run.to_str().unwrap()]).assert().success();
}

/// Two runs of one suite share its notebook: the second run reads the first one's rows at BIND
/// (as data), and each run's rows are its own.
#[test]
fn runs_of_a_suite_share_its_notebook() {
    let dir = tempfile::tempdir().unwrap();
    let first = common::objective(dir.path(), 2);
    let second = dir.path().join("second.yaml");
    std::fs::write(&second, std::fs::read_to_string(&first).unwrap().replace("run_dir: runs/quick", "run_dir: runs/quick-2")).unwrap();
    for obj in [&first, &second] {
        bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    }
    let notebook = dir.path().join("notebooks/quick.jsonl");
    let rows = agentic_engine::notebook::read(&notebook).unwrap();
    let runs: Vec<String> = rows.iter().map(|r| r.run_id.clone().unwrap()).collect();
    assert_eq!(runs.len(), 4, "{rows:#?}");
    assert!(runs[0] == runs[1] && runs[2] == runs[3] && runs[0] != runs[2], "two rows per run: {runs:?}");
    assert_eq!(agentic_engine::notebook::of_run(&dir.path().join("runs/quick-2")).unwrap(), notebook);
    let ledger = agentic_ledger::Ledger::open_read_only(&dir.path().join("runs/quick-2")).unwrap();
    let binds: Vec<u64> = ledger
        .events()
        .unwrap()
        .iter()
        .filter_map(|e| match &e.kind {
            agentic_ledger::EventKind::PhaseCompleted { receipt } if receipt.phase.as_str() == "BIND" => receipt.effect["notebook_rows"].as_u64(),
            _ => None,
        })
        .collect();
    assert_eq!(binds, [2, 3], "the second run's rounds saw the first run's rows, then its own too");
}

#[test]
fn a_run_that_never_completed_a_phase_replays_verifies_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    common::bin().args(["run", obj.to_str().unwrap(), "--max-phases", "0"]).assert().success();
    let run = common::run_dir(dir.path());
    let run_s = run.to_str().unwrap();
    common::bin().args(["replay", run_s]).assert().success().stdout(predicates::str::contains("OK"));
    common::bin().args(["status", run_s]).assert().success();
    common::bin().args(["report", run_s]).assert().success();
    common::bin().args(["resume", run_s, "--quiet"]).assert().code(5);
    common::bin().args(["replay", run_s]).assert().success();
}

/// Every class closed by earlier evidence: the run stops in a named, resumable state (exit 4,
/// a `needs_person` event, the phase left open) instead of failing, and stays there on resume.
#[test]
fn a_run_with_every_class_closed_stops_for_a_person_and_resumes_there() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 5);
    std::fs::create_dir_all(dir.path().join("notebooks")).unwrap();
    let mut rows = String::new();
    for (class, _) in agentic_engine::scripted::CLASSES {
        for i in 0..agentic_robotics::autopilot::CLOSE_AFTER {
            let row = json!({ "round": i + 1, "commit_key": null, "did": format!("{class}: an earlier try"), "learned": "NoProgress", "source": "an earlier run" });
            rows.push_str(&format!("{row}\n"));
        }
    }
    std::fs::write(dir.path().join("notebooks/quick.jsonl"), rows).unwrap();
    let run = common::run_dir(dir.path());
    let run_s = run.to_str().unwrap();
    let stopped = bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(4).get_output().stdout.clone();
    let stopped = String::from_utf8(stopped).unwrap();
    assert!(stopped.contains("NEEDS_PERSON") && stopped.contains("collect-demos is closed (4 notebook rows, none improving)"), "{stopped}");
    assert!(stopped.contains(&format!("agentic-robot resume {run_s}")), "{stopped}");
    let status: Value = serde_json::from_slice(&bin().args(["status", run_s, "--json"]).assert().success().get_output().stdout).unwrap();
    assert_eq!((status["round"].as_u64(), status["next_phase"].as_str()), (Some(1), Some("ANALYZE")), "the baseline ran; round 1 waits at ANALYZE");
    bin().args(["resume", run_s, "--quiet"]).assert().code(4).stdout(predicate::str::contains("NEEDS_PERSON"));
    bin().args(["replay", run_s]).assert().success();
    let events = agentic_ledger::Ledger::open_read_only(&run).unwrap().events().unwrap();
    let stops = events.iter().filter(|e| matches!(&e.kind, agentic_ledger::EventKind::NeedsPerson { reason } if reason.contains("closed"))).count();
    assert_eq!(stops, 2, "each stop is on record");
}

/// `validate` said OK on an objective whose `tools:` folder did not exist, and `run` then made a
/// run folder it could not run. Both now refuse, and nothing is left behind.
#[test]
fn a_run_is_created_only_when_it_can_run() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    std::fs::write(&obj, std::fs::read_to_string(&obj).unwrap().replace("allowed_executables: [python]", "allowed_executables: [python]\ntools: no-such-folder")).unwrap();
    bin().args(["validate", obj.to_str().unwrap()]).assert().code(1).stdout(predicate::str::contains("tools: the folder").and(predicate::str::contains("no-such-folder does not exist")));
    bin().args(["run", obj.to_str().unwrap()]).assert().code(1).stderr(predicate::str::contains("no-such-folder does not exist"));
    assert!(!common::run_dir(dir.path()).exists(), "no run folder was made");
}

/// A run written before the workspace split (tests/fixtures/ledgers/format-1-quick, with what
/// that binary printed for it) reads through today's commands exactly as it did then.
#[test]
fn a_run_written_before_the_split_reads_as_it_did() {
    let from = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/ledgers/format-1-quick");
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(run.join("artifacts")).unwrap();
    for name in ["ledger.redb", "ledger.tip"] {
        std::fs::copy(from.join(name), run.join(name)).unwrap();
    }
    for a in std::fs::read_dir(from.join("artifacts")).unwrap() {
        let a = a.unwrap();
        std::fs::copy(a.path(), run.join("artifacts").join(a.file_name())).unwrap();
    }
    let said = |args: &[&str]| String::from_utf8(common::bin().args(args).arg(&run).assert().success().get_output().stdout.clone()).unwrap();
    let then = |name: &str| std::fs::read_to_string(from.join(name)).unwrap();
    assert_eq!(said(&["export", "--jsonl"]), then("export.jsonl"));
    assert_eq!(said(&["status"]), then("status.txt"));
    assert_eq!(said(&["replay"]), then("replay.txt"));
    common::bin().arg("report").arg(&run).assert().success();
}

/// A reader whose pipe closes (`status RUN | head -1`) ends quietly, never with a panic; a
/// campaign whose stdout closes (`run | head`) stops printing, not running.
#[test]
fn a_closed_pipe_ends_a_reader_quietly_and_never_stops_a_campaign() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_agentic-robot")).arg("run").arg(&obj).stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    assert!(common::finished(&out.status), "{}", String::from_utf8_lossy(&out.stderr));
    let run = common::run_dir(dir.path());
    bin().arg("status").arg(&run).assert().success().stdout(predicate::str::contains("EXIT_BUDGET_SPENT"));
    for command in ["status", "export", "replay"] {
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_agentic-robot"))
            .args(if command == "export" { vec![command, "--jsonl"] } else { vec![command] })
            .arg(&run)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked") && out.status.code() != Some(101), "{command}: {stderr}");
    }
}

/// A run is named the same way everywhere: first argument or `--run`, and the two agree.
#[test]
fn every_command_on_a_run_takes_it_as_the_first_argument_or_as_run() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    let run = common::run_dir(dir.path());
    let run_s = run.to_str().unwrap();
    for command in [&["status"][..], &["replay"], &["verify"], &["export"]] {
        let positional = bin().args(command).arg(run_s).assert().success().get_output().stdout.clone();
        let flag = bin().args(command).args(["--run", run_s]).assert().success().get_output().stdout.clone();
        assert_eq!(positional, flag, "{command:?}");
    }
    bin().args(["status", run_s, "--run", run_s]).assert().code(2).stderr(predicate::str::contains("cannot be used with"));
    // An objective likewise: `validate OBJECTIVE` or `validate --objective OBJECTIVE`.
    bin().args(["validate", "--objective", obj.to_str().unwrap()]).assert().success().stdout(predicate::str::starts_with("OK sha256:"));
    bin().args(["runs", "--objective", obj.to_str().unwrap()]).assert().success().stdout(predicate::str::contains("EXITED: EXIT_BUDGET_SPENT"));
}

/// The exit status says how a run ended: 0 when the target was met, 5 when the budget ran out;
/// `--json` prints the ending as one object, and an error as one too (on stdout, with its code).
#[test]
fn exit_codes_and_json_say_how_a_run_ended() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    let out = bin().args(["run", obj.to_str().unwrap(), "--json"]).assert().code(5).get_output().stdout.clone();
    let end: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!((end["outcome"].as_str(), end["exit"]["reason"].as_str(), end["exit_code"].as_i64(), end["ok"].as_bool()), (Some("exited"), Some("EXIT_BUDGET_SPENT"), Some(5), Some(false)), "{end}");
    assert_eq!(end["rounds"], 2);

    // A target the baseline meets: its exit read passes and the run ends with 0.
    let met = tempfile::tempdir().unwrap();
    let obj = common::objective(met.path(), 4);
    std::fs::write(&obj, std::fs::read_to_string(&obj).unwrap().replace("target: 0.8", "target: 0.05")).unwrap();
    let out = bin().args(["run", obj.to_str().unwrap()]).assert().code(0).get_output().stdout.clone();
    assert!(String::from_utf8_lossy(&out).contains("EXIT_TARGET_MET"), "{}", String::from_utf8_lossy(&out));

    // Errors under --json: the message and the code as a JSON object on stdout.
    let out = bin().args(["status", "/no/such/run", "--json"]).assert().code(2).get_output().stdout.clone();
    let err: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!((err["ok"].as_bool(), err["error"]["exit_code"].as_i64()), (Some(false), Some(2)), "{err}");
    assert!(err["error"]["message"].as_str().unwrap().contains("no run at /no/such/run"), "{err}");
    let out = bin().args(["status", "--json", "--no-such-flag"]).assert().code(2).get_output().stdout.clone();
    let err: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert!(err["error"]["message"].as_str().unwrap().contains("--no-such-flag"), "a usage error names the argument: {err}");
    // Every command a script calls answers --json with one document.
    let reported = bin().args(["report", common::run_dir(dir.path()).to_str().unwrap(), "--json"]).assert().success().get_output().stdout.clone();
    let reported: serde_json::Value = serde_json::from_slice(&reported).unwrap();
    assert!(std::path::Path::new(reported["html"].as_str().unwrap()).is_file(), "{reported}");
    let (tools, skills) = (concat!(env!("CARGO_MANIFEST_DIR"), "/../tools"), concat!(env!("CARGO_MANIFEST_DIR"), "/../skills"));
    for args in [&["tools", "check", "--tools", tools][..], &["skill", "check", "--skills", skills]] {
        let out = bin().args(args).arg("--json").assert().success().get_output().stdout.clone();
        let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["ok"], true, "{args:?}: {v}");
    }
}

/// Once the objective's run has exited, `run` starts the next one beside it (so the README's
/// commands work in the order it gives them after `make demo`); `runs` lists both; `compare`
/// pairs the two champions on the episodes both were read on.
#[test]
fn a_second_run_of_an_objective_goes_beside_the_first_and_compares_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5).stderr(predicate::str::contains("this run is").and(predicate::str::contains("runs/quick-2")));
    let listed = bin().args(["runs", obj.to_str().unwrap(), "--json"]).assert().success().get_output().stdout.clone();
    let listed: serde_json::Value = serde_json::from_slice(&listed).unwrap();
    let dirs: Vec<&str> = listed["runs"].as_array().unwrap().iter().map(|r| r["dir"].as_str().unwrap()).collect();
    assert_eq!(dirs.len(), 2, "{listed}");
    assert!(dirs[0].ends_with("runs/quick") && dirs[1].ends_with("runs/quick-2"), "oldest first: {dirs:?}");
    assert!(listed["runs"].as_array().unwrap().iter().all(|r| r["exited"] == true && r["objective_unchanged"] == true));
    // The same objective on the same seeds: the scripted backend reads the same episodes alike.
    let (a, b) = (common::run_dir(dir.path()), dir.path().join("runs/quick-2"));
    let out = bin().args(["compare", a.to_str().unwrap(), b.to_str().unwrap(), "--out", dir.path().to_str().unwrap(), "--json"]).assert().success().get_output().stdout.clone();
    let c: serde_json::Value = serde_json::from_slice(&out).unwrap();
    let p = &c["paired"][0]["detail"];
    assert!(p["episodes"].as_u64().unwrap() > 0 && p["only_a"] == 0 && p["only_b"] == 0, "{c}");
    assert_eq!(p["test"]["method"], "inconclusive");
    let page = std::fs::read_to_string(dir.path().join("compare.html")).unwrap();
    assert!(page.contains(">quick<") && page.contains(">quick-2<") && page.contains("champion per round, each run"), "both curves, named");
    // A file in the way of the next name is passed over, never written into.
    std::fs::write(dir.path().join("runs/quick-3"), "not a run").unwrap();
    bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5).stderr(predicate::str::contains("runs/quick-4"));
    // An export never writes inside the run it reads (`--out RUN/ledger.redb` would empty it).
    let ledger = std::fs::read(a.join("ledger.redb")).unwrap();
    bin().args(["export", a.to_str().unwrap(), "--out", a.join("ledger.redb").to_str().unwrap()]).assert().code(2).stderr(predicate::str::contains("inside the run folder"));
    assert_eq!(std::fs::read(a.join("ledger.redb")).unwrap(), ledger);
    // A run that has not exited is resumed, never passed over.
    let paused = tempfile::tempdir().unwrap();
    let obj = common::objective(paused.path(), 2);
    bin().args(["run", obj.to_str().unwrap(), "--max-phases", "3"]).assert().success();
    bin().args(["run", obj.to_str().unwrap()]).assert().code(1).stderr(predicate::str::contains("has not exited: continue it with `agentic-robot resume"));
    // `--run DIR` puts a run where it is told.
    let elsewhere = paused.path().join("elsewhere");
    bin().args(["run", obj.to_str().unwrap(), "--run", elsewhere.to_str().unwrap(), "--quiet"]).assert().code(5);
    assert!(elsewhere.join("ledger.redb").exists());
}

/// `completions SHELL` prints a script that completes every command.
#[test]
fn shell_completions_name_the_commands() {
    let out = bin().args(["completions", "bash"]).assert().success().get_output().stdout.clone();
    let script = String::from_utf8(out).unwrap();
    for command in ["resume", "compare", "runs", "export", "mcp"] {
        assert!(script.contains(command), "{command}");
    }
}
