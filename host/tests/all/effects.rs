//! Effects that happen once: the conformance suite against the real backend and the five broken
//! ones, a real campaign killed during training (resume re-runs only the trainer), a failed
//! round's compensation (and replay's check of it), the guarded path, and the keys every entry
//! point's calls carry.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use agentic_engine::replay::{Invariant, Snapshot, check};
use agentic_ledger::schema::Contract;
use agentic_ledger::{EventKind, Ledger};
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_agentic-robot");

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn conformance(tool: &str, extra: &[&str]) -> (i32, Value) {
    let tools = repo().join("tests/fixtures/tools-conformance");
    let out = Command::new(BIN).args(["tools", "conformance", tool, "--tools", tools.to_str().unwrap(), "--history", "40", "--json"]).args(extra).output().unwrap();
    let report: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{tool}: {e}\n{}", String::from_utf8_lossy(&out.stderr)));
    (out.status.code().unwrap(), report)
}

fn failed(report: &Value) -> Vec<String> {
    report["properties"].as_array().unwrap().iter().filter(|p| p["passed"] == false).map(|p| p["name"].as_str().unwrap().to_string()).collect()
}

/// The real backend passes all eight properties and loses or repeats nothing under crash
/// injection; each broken backend fails exactly the property its flaw breaks.
#[test]
fn the_real_backend_passes_all_eight_and_each_broken_one_fails_its_own() {
    let (code, real) = conformance("conformance", &["--crashes", "60"]);
    assert_eq!((code, failed(&real)), (0, Vec::<String>::new()), "{real:#}");
    assert_eq!(real["properties"].as_array().unwrap().len(), 8);
    let crashes = &real["crashes"];
    assert_eq!((crashes["injected"].as_u64(), crashes["duplicates"].as_u64(), crashes["lost"].as_u64()), (Some(60), Some(0), Some(0)), "{crashes}");
    assert_eq!(crashes["per_point"].as_object().unwrap().len(), agentic_tools::conformance::CRASH_POINTS.len());
    let history = real["properties"].as_array().unwrap().iter().find(|p| p["name"] == "random-history").unwrap();
    assert!(!history["detail"].as_str().unwrap().contains(" 0 killed"), "the history's kills must land: {history}");
    for (tool, property) in
        [("broken-racy", "dedup"), ("broken-eager", "crash-windows"), ("broken-blind", "fingerprint-conflict"), ("broken-unfenced", "fencing"), ("broken-error-caching", "error-policy")]
    {
        let (code, report) = conformance(tool, &["--crashes", "12"]);
        assert_eq!((code, failed(&report)), (1, vec![property.to_string()]), "{tool}: {report:#}");
        // The tally sees what a backend that applies before its receipt repeats: a kill after the
        // effect and one during the receipt, twice each.
        let duplicates = report["crashes"]["duplicates"].as_u64().unwrap();
        assert_eq!(duplicates, if tool == "broken-eager" { 4 } else { 0 }, "{tool}: {:#}", report["crashes"]);
    }
}

/// The suite refuses a tool that does not claim the contract.
#[test]
fn the_suite_needs_a_keyed_tool() {
    let out = Command::new(BIN).args(["tools", "conformance", "echo", "--tools", repo().join("tests/fixtures/tools").to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("effects.contract is not `keyed`"), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A query on the backend's own store (a real SQLite file) through Python's sqlite3.
fn store_rows(run: &Path, sql: &str) -> Vec<Vec<Value>> {
    let db = run.join("effects/effects.sqlite");
    if !db.exists() {
        return Vec::new();
    }
    let script = "import json, sqlite3, sys\nc = sqlite3.connect(sys.argv[1], timeout=30)\nprint(json.dumps([list(r) for r in c.execute(sys.argv[2])]))";
    let out = Command::new("python3").args(["-c", script, db.to_str().unwrap(), sql]).output().unwrap();
    serde_json::from_slice(&out.stdout).unwrap_or_default()
}

/// The baseline's collect-demos ACT (recorder, then trainer) killed while the trainer runs: the
/// resumed skill makes the same calls under the same keys, the recorder's answer is replayed
/// from the backend's store, only the trainer runs again, and the candidate is the one an
/// uninterrupted run makes.
#[test]
fn a_collect_demos_round_killed_during_training_reruns_only_the_trainer() {
    let reference = tempfile::tempdir().unwrap();
    let objective = crate::metaworld::objective_in(reference.path(), "[reach]", 5, 1);
    common::bin().args(["run", objective.to_str().unwrap(), "--quiet"]).assert().code(5);
    let candidate = |run: &Path| Ledger::open_read_only(run).unwrap().state().unwrap().champion.map(|c| c.candidate_digest);
    let expected = candidate(&reference.path().join("runs/mw"));
    assert!(expected.is_some());

    let dir = tempfile::tempdir().unwrap();
    let objective = crate::metaworld::objective_in(dir.path(), "[reach]", 5, 1);
    let run = dir.path().join("runs/mw");
    let mut child = Command::new(BIN).args(["run", objective.to_str().unwrap(), "--quiet"]).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
    let began = Instant::now();
    while store_rows(&run, "SELECT key FROM effects WHERE effect_type = 'trainer' AND state = 'running'").is_empty() {
        assert!(began.elapsed() < Duration::from_secs(180) && child.try_wait().unwrap().is_none(), "the trainer never started");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    child.kill().unwrap();
    child.wait().unwrap();
    common::bin().args(["resume", run.to_str().unwrap(), "--quiet"]).assert().code(5);

    // The backend's store: the recorder ran once, the trainer twice (the killed run and its redo),
    // and the calibrator once, describing the candidate after the skill returned.
    let runs = store_rows(&run, "SELECT effect_type, runs, state FROM effects ORDER BY effect_type");
    let once = |t: &str| vec![json!(t), json!(1), json!("done")];
    assert_eq!(runs, vec![once("calibrator"), once("recorder"), vec![json!("trainer"), json!(2), json!("done")]], "{runs:?}");
    // The host's record: after the kill, the recorder's call was a replay and only the trainer ran.
    let ledger = Ledger::open_read_only(&run).unwrap();
    let calls = ledger.calls().unwrap();
    assert!(calls.iter().all(|c| c.effect.is_some()), "every call in the run carries a key: {calls:?}");
    let resumed = calls.iter().map(|c| c.generation).max().unwrap();
    let redo: Vec<(&str, bool)> = calls.iter().filter(|c| c.generation == resumed).map(|c| (c.tool.as_str(), c.effect.as_ref().unwrap().replayed)).collect();
    assert_eq!(redo, vec![("recorder", true), ("trainer", false), ("calibrator", false)], "re-executed calls after the kill (then the candidate described)");
    let keys: Vec<&str> = calls.iter().filter(|c| c.tool == "recorder").map(|c| c.effect.as_ref().unwrap().key.as_str()).collect();
    assert!(keys.len() == 2 && keys[0] == keys[1], "the resumed skill's recorder call took the same key: {keys:?}");
    let interrupted = ledger.effects().unwrap().into_iter().find(|e| e.tool == "trainer").unwrap();
    assert!(interrupted.receipt.is_some() && interrupted.newest_generation == resumed && !interrupted.compensated, "{interrupted:?}");
    assert_eq!(ledger.state().unwrap().champion.map(|c| c.candidate_digest), expected, "the resumed round made the uninterrupted run's candidate");
    drop(ledger);
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
}

/// A round whose skill records a dataset and is then stopped (its second call is over the
/// objective's `skill_limits.tool_calls`) is an ERROR round: CLEANUP moves the dataset under
/// `orphaned/`, no tool may name it again, and replay refuses a log without the compensation.
#[test]
fn a_failed_round_compensates_its_effects_and_replay_checks_it() {
    let dir = tempfile::tempdir().unwrap();
    let objective = crate::metaworld::objective_in(dir.path(), "[reach]", 5, 2);
    let text = std::fs::read_to_string(&objective).unwrap().replace("allowed_executables: [python]", "allowed_executables: [python]\nskill_limits: { tool_calls: 1 }");
    std::fs::write(&objective, text).unwrap();
    // Round 0 whole (its MEASURE skips in one step), leaving the run open for a person's call.
    common::bin().args(["run", objective.to_str().unwrap(), "--quiet", "--max-phases", "11"]).assert().success();
    let run = dir.path().join("runs/mw");
    let ledger = Ledger::open_read_only(&run).unwrap();
    let events = ledger.events().unwrap();
    let (key, moved) = events
        .iter()
        .find_map(|e| match &e.kind {
            EventKind::EffectCompensated { key, tool, moved, .. } if tool == "recorder" => Some((key.clone(), moved.clone())),
            _ => None,
        })
        .expect("the recorder's effect was compensated");
    assert_eq!(moved.len(), 1, "{moved:?}");
    assert!(moved[0].starts_with("datasets/") && !run.join(&moved[0]).exists(), "{moved:?}");
    let orphan = Path::new("orphaned").join(agentic_core::digest::hex_of(&key)).join("0").join(&moved[0]);
    assert!(run.join(&orphan).join("meta/info.json").is_file(), "the dataset was set aside whole");
    let record = ledger.effect(&key).unwrap().unwrap();
    assert!(record.compensated && record.in_act && record.contract == Contract::Keyed, "{record:?}");
    let cleanup = events.iter().find_map(|e| match &e.kind {
        EventKind::PhaseCompleted { receipt } if receipt.phase.as_str() == "CLEANUP_COMPLETE" => Some(receipt.effect.clone()),
        _ => None,
    });
    assert_eq!(cleanup.unwrap()["compensated"], json!([key]));
    drop(ledger);
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();

    // Nothing may reuse the orphan.
    let args = json!({ "dataset": orphan, "steps": 1 }).to_string();
    let out = common::bin().args(["tools", "call", "trainer", "--run", run.to_str().unwrap(), "--args", &args]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("a compensated effect's product is never reused"), "{}", String::from_utf8_lossy(&out.stderr));

    // Replay refuses the log without the compensation, or with an effect it never intended.
    let snap = Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap();
    let seq_of = |s: &Snapshot, pred: &dyn Fn(&EventKind) -> bool| s.events.iter().position(|e| pred(&e.kind)).unwrap();
    let mut without = snap.clone();
    let i = seq_of(&without, &|k| matches!(k, EventKind::EffectCompensated { .. }));
    crate::replay::remove_event(&mut without, i);
    let violation = check(&without).unwrap_err();
    assert_eq!(violation.invariant, Invariant::CommitKeyedEffects, "{violation:?}");
    assert!(violation.what.contains("was not compensated"), "{violation:?}");
    let mut unintended = snap.clone();
    let i = seq_of(&unintended, &|k| matches!(k, EventKind::EffectIntended { tool, .. } if tool == "recorder"));
    crate::replay::remove_event(&mut unintended, i);
    let violation = check(&unintended).unwrap_err();
    assert_eq!(violation.invariant, Invariant::CommitKeyedEffects, "{violation:?}");
}

/// The CLI's calls in a run carry keys too: each `tools call` takes a new position (a person's
/// second call is a second request), and a guarded tool's call is recorded with its intent.
#[test]
fn cli_calls_in_a_run_take_fresh_keys() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::paused_run_allowing_python3(dir.path(), 0);
    let tools = repo().join("tests/fixtures/tools");
    for _ in 0..2 {
        common::bin().args(["tools", "call", "echo", "--run", run.to_str().unwrap(), "--tools", tools.to_str().unwrap(), "--args", r#"{"value":"v"}"#]).assert().success();
    }
    let ledger = Ledger::open_read_only(&run).unwrap();
    let stamps: Vec<_> = ledger.calls().unwrap().into_iter().map(|c| c.effect.unwrap()).collect();
    assert_eq!(stamps.iter().map(|s| (s.position, s.contract, s.replayed)).collect::<Vec<_>>(), vec![(0, Contract::Guarded, false), (1, Contract::Guarded, false)]);
    assert_ne!(stamps[0].key, stamps[1].key);
    let intents = ledger.events().unwrap().iter().filter(|e| matches!(e.kind, EventKind::EffectIntended { .. })).count();
    assert_eq!(intents, 2);
    let events = ledger.event_count().unwrap();
    drop(ledger);
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    // No caller chooses a key (or a store, or a part's folder).
    let out = common::bin().args(["tools", "call", "echo", "--run", run.to_str().unwrap(), "--tools", tools.to_str().unwrap(), "--args", r#"{"value":"v","_effect":{"key":"k"}}"#]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("args._effect: is reserved for the host"), "{}", String::from_utf8_lossy(&out.stderr));
    // On a full disk the intent cannot be written, so the call does not run and nothing is lost.
    let mut c = Command::new(BIN);
    c.args(["tools", "call", "echo", "--run", run.to_str().unwrap(), "--tools", tools.to_str().unwrap(), "--args", r#"{"value":"v"}"#]);
    let out = common::output_with_file_limit(c, 4096);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && out.stdout.is_empty() && stderr.contains("space") && !stderr.contains("panicked"), "{stderr}");
    let ledger = Ledger::open_read_only(&run).unwrap();
    assert_eq!(ledger.event_count().unwrap(), events + 1, "the reserved argument's refusal is the only new event: {:?}", ledger.events().unwrap().last());
}
