//! The optional LeRobot extra, for real, whenever `.venv-lerobot` exists (scripts/setup-lerobot.sh;
//! without it each test says it skipped): our datasets against LeRobot 0.4.4's own writer field
//! by field (`tests/lerobot/compare.py`), with and without images, and a campaign whose trainer,
//! policy and evaluator are LeRobot's.

use crate::common;

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The LeRobot venv's interpreter, or `None` (and a note on stderr) when the extra is not set up.
fn lerobot() -> Option<PathBuf> {
    let python = repo().join(".venv-lerobot/bin/python");
    if python.exists() {
        Some(python)
    } else {
        eprintln!("skipped: {} is missing; scripts/setup-lerobot.sh sets up the LeRobot extra", python.display());
        None
    }
}

/// Records with the real recorder outside any run (`suite` named or inline) and compares the
/// dataset with the one LeRobot's writer makes from the same frames.
fn record_and_compare(python: &Path, suite: Value, tasks: Value) -> String {
    let dir = tempfile::tempdir().unwrap();
    let args = json!({ "suite": suite, "tasks": tasks, "episodes": 2 });
    let demos = common::tool_output(&repo().join("tools"), "recorder", &args, &["--dir", dir.path().to_str().unwrap()]);
    let root = dir.path().join(demos["dataset"].as_str().unwrap());
    let scratch = dir.path().join("compare");
    std::fs::create_dir_all(&scratch).unwrap();
    let out = std::process::Command::new(python).arg(repo().join("tests/lerobot/compare.py")).arg(&root).arg(&scratch).env("HF_HUB_OFFLINE", "1").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "our dataset differs from LeRobot's writer:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    stdout
}

#[test]
fn a_state_dataset_matches_lerobots_own_writer_field_by_field() {
    let Some(python) = lerobot() else { return };
    let said = record_and_compare(&python, json!("quick"), json!(["reach", "push"]));
    assert!(said.contains("ok 4 600") && said.contains("state"), "{said}");
}

#[test]
fn an_image_dataset_matches_lerobots_own_writer_field_by_field() {
    let Some(python) = lerobot() else { return };
    let toml: Value = toml::from_str(&std::fs::read_to_string(repo().join("suites/fetch.toml")).unwrap()).unwrap();
    let mut suite = toml;
    suite["name"] = json!("fetch-pixels");
    suite["observation"] = json!("both");
    suite["camera"] = json!({ "name": "front", "width": 64, "height": 48 });
    let said = record_and_compare(&python, suite, json!(["fetch-reach"]));
    assert!(said.contains("ok 2 100") && said.contains("images"), "{said}");
}

/// `examples/lerobot/objective.yaml` in `dir`, made small: reach only, `seeds` seeds, `demos`
/// demonstrations, `steps` baseline and `more` later training steps, `rounds` rounds.
fn small_campaign(dir: &Path, seeds: u64, demos: u64, steps: u64, more: u64, rounds: u64) -> PathBuf {
    let text = std::fs::read_to_string(repo().join("examples/lerobot/objective.yaml"))
        .unwrap()
        .replace("../../", &format!("{}/", repo().canonicalize().unwrap().display()))
        .replace("tasks: [reach, push]", "tasks: [reach]")
        .replace("seeds: { start: 0, count: 20 }\nepisodes: 40", &format!("seeds: {{ start: 0, count: {seeds} }}\nepisodes: {seeds}"))
        .replace("baseline_demos: 10", &format!("baseline_demos: {demos}"))
        .replace("train_steps: 600", &format!("train_steps: {steps}"))
        .replace("more_steps: 400", &format!("more_steps: {more}"))
        .replace("max_rounds: 3", &format!("max_rounds: {rounds}"));
    let obj = dir.join("objective.yaml");
    std::fs::write(&obj, text).unwrap();
    obj
}

#[test]
fn a_lerobot_campaign_trains_rolls_out_and_measures_act() {
    if lerobot().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let obj = small_campaign(dir.path(), 6, 3, 60, 30, 2);
    let out = common::bin().args(["run", obj.to_str().unwrap()]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(common::finished(&out.status), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.path().join("runs/lerobot");
    let ledger = agentic_ledger::Ledger::open_read_only(&run).unwrap();
    let tools: Vec<String> = ledger.calls().unwrap().into_iter().map(|c| c.tool).collect();
    assert!(tools.iter().filter(|t| *t == "lerobot-train").count() >= 2 && !tools.contains(&"trainer".to_string()), "{tools:?}");
    let measured = ledger.measurements().unwrap();
    assert!(measured.len() >= 2 && measured.iter().all(|m| m.episodes == 6), "{measured:?}");
    drop(ledger);
    // The main venv (no torch) describes a packed checkpoint, as the backend does to find a
    // champion's dataset: a resumed one names the checkpoint it started from.
    let describe = |zip: &Path| {
        let args = json!({ "op": "describe", "checkpoint": zip.file_name().unwrap().to_str().unwrap() });
        common::tool_output(&repo().join("tools"), "calibrator", &args, &["--dir", run.join("checkpoints").to_str().unwrap()])
    };
    let zips: Vec<PathBuf> = std::fs::read_dir(run.join("checkpoints")).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "zip")).collect();
    let described: Vec<Value> = zips.iter().map(|z| describe(z)).collect();
    let baseline = described.iter().find(|d| d["steps"] == 60).unwrap_or_else(|| panic!("{described:?}"));
    assert_eq!((baseline["policy"].as_str(), baseline["type"].as_str(), baseline["resumed_from"].clone()), (Some("lerobot"), Some("act"), Value::Null));
    assert!(described.iter().any(|d| d["steps"] == 90 && d["resumed_from"] == baseline["digest"]), "a later round resumes the baseline: {described:?}");
    // Every candidate is a packed LeRobot checkpoint, and the numbers re-derive from them.
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
}

#[test]
fn a_lerobot_campaign_killed_during_training_resumes_without_recording_again() {
    if lerobot().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let obj = small_campaign(dir.path(), 4, 2, 200, 400, 1);
    let marker = dir.path().to_string_lossy().into_owned();
    let training = || std::process::Command::new("pgrep").args(["-f", &format!("lerobot-train.*{marker}")]).output().unwrap().stdout;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_agentic-robot")).args(["run", obj.to_str().unwrap(), "--quiet"]).spawn().unwrap();
    let started = std::time::Instant::now();
    while training().is_empty() {
        assert!(started.elapsed().as_secs() < 300 && child.try_wait().unwrap().is_none(), "lerobot-train never started");
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    std::thread::sleep(std::time::Duration::from_secs(2));
    child.kill().unwrap(); // SIGKILL: no handler runs
    child.wait().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(2));
    assert!(training().is_empty(), "a training outlived the host that ran it");

    let run = dir.path().join("runs/lerobot");
    assert!(common::finished(&common::bin().args(["resume", run.to_str().unwrap(), "--quiet"]).output().unwrap().status), "the resumed campaign reaches its exit");
    let ledger = agentic_ledger::Ledger::open_read_only(&run).unwrap();
    let calls = ledger.calls().unwrap();
    let recorded: Vec<_> = calls.iter().filter(|c| c.tool == "recorder").collect();
    // The demonstrations finished before the kill: the resumed round replays them, never records again.
    assert!(recorded.len() >= 2 && recorded.iter().skip(1).all(|c| c.effect.as_ref().is_some_and(|e| e.replayed)), "{recorded:?}");
    let trained = calls.iter().filter(|c| c.tool == "lerobot-train" && c.clean()).count();
    assert_eq!(trained, 1, "one finished training");
    drop(ledger);
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
}

#[test]
fn an_act_trained_on_images_sees_the_suites_rendered_frames_when_measured() {
    if lerobot().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let tools = repo().join("tools-lerobot");
    let mut suite: Value = toml::from_str(&std::fs::read_to_string(repo().join("suites/fetch.toml")).unwrap()).unwrap();
    suite["name"] = json!("fetch-pixels");
    suite["observation"] = json!("both");
    suite["camera"] = json!({ "name": "front", "width": 64, "height": 48 });
    let call = |tool: &str, args: Value| common::tool_output(&tools, tool, &args, &["--dir", dir.path().to_str().unwrap()]);
    let demos = call("recorder", json!({ "suite": suite, "tasks": ["fetch-reach"], "episodes": 2 }));
    let trained = call("lerobot-train", json!({ "dataset": demos["dataset"], "steps": 10 }));
    // The objective's evaluator plays the pixels suite: the policy gets a frame at every step.
    let objective = format!(
        "run_dir: runs/px\nsuite: {suite}\nbackend: gymnasium\ntools: {}\nskills: {}\nmetric: success_rate\ncomparison: \">=\"\ntarget: 0.5\nevaluator: {{ tool: lerobot-evaluator }}\ntasks: [fetch-reach]\nseeds: {{ start: 0, count: 2 }}\nepisodes: 2\nexplore_skills: [continue-training]\nbudget: {{ max_rounds: 1 }}\nallowed_executables: [python]\n",
        tools.display(),
        repo().join("skills").display()
    );
    let obj = dir.path().join("objective.yaml");
    std::fs::write(&obj, objective).unwrap();
    let checkpoint = dir.path().join(trained["checkpoint"].as_str().unwrap());
    let out = common::bin().args(["measure", checkpoint.to_str().unwrap(), "--objective", obj.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(m["episodes"], 2, "{m}");
    // The same policy on the state-only suite is refused by name: it has nothing to look at.
    std::fs::write(&obj, std::fs::read_to_string(&obj).unwrap().replace(&suite.to_string(), "fetch")).unwrap();
    let out = common::bin().args(["measure", checkpoint.to_str().unwrap(), "--objective", obj.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("renders none"), "{}", String::from_utf8_lossy(&out.stderr));
}
