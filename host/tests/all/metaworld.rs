//! The six tools for real on the quick suite (MetaWorld through the pyo3 worker and the venv
//! `make setup` creates), the host's measurement with the evaluator, and a small real campaign
//! that replays and verifies.

use crate::common;

use std::path::{Path, PathBuf};

use agentic_ledger::{EventKind, Ledger};
use serde_json::{Value, json};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tools() -> PathBuf {
    let venv = repo().join(".venv/bin/python");
    assert!(venv.exists(), "{} is missing: run `make setup` (scripts/setup-python.sh) first", venv.display());
    repo().join("tools")
}

/// `tools call NAME` in `dir`; asserts a clean envelope and returns the tool's output.
fn call(dir: &Path, name: &str, args: Value) -> Value {
    common::tool_output(&tools(), name, &args, &["--dir", dir.to_str().unwrap()])
}

fn digest_ok(v: &Value) -> bool {
    v.as_str().is_some_and(|d| d.len() == 71 && d.starts_with("sha256:"))
}

#[test]
fn each_of_the_six_tools_runs_for_real_on_the_quick_suite() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // recorder: expert demonstrations in the LeRobot v3.0 layout.
    let demos = call(d, "recorder", json!({ "tasks": ["reach", "push"], "episodes": 2 }));
    assert_eq!((demos["episodes"].as_u64(), demos["frames"].as_u64()), (Some(4), Some(600)), "{demos}");
    assert_eq!(demos["expert_success"], json!({ "reach": 1.0, "push": 1.0 }));
    let root = d.join(demos["dataset"].as_str().unwrap());
    let info: Value = serde_json::from_slice(&std::fs::read(root.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!((info["codebase_version"].as_str(), info["total_episodes"].as_u64(), info["total_tasks"].as_u64()), (Some("v3.0"), Some(4), Some(2)));
    for f in ["data/chunk-000/file-000.parquet", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet", "meta/stats.json"] {
        assert!(root.join(f).is_file(), "{f} missing from the dataset");
    }
    assert_eq!(root.file_name().unwrap().to_str().unwrap(), demos["digest"].as_str().unwrap().trim_start_matches("sha256:"), "content-addressed");
    // Recording the same episodes again lands on the same dataset.
    assert_eq!(call(d, "recorder", json!({ "tasks": ["reach", "push"], "episodes": 2 }))["digest"], demos["digest"]);

    // calibrator: statistics, stored as a new file.
    let stats = call(d, "calibrator", json!({ "op": "stats", "dataset": demos["dataset"] }));
    assert_eq!(stats["frames"], 600);
    let s: Value = serde_json::from_slice(&std::fs::read(d.join(stats["stats"].as_str().unwrap())).unwrap()).unwrap();
    assert_eq!(s["action"]["mean"].as_array().unwrap().len(), 4);
    assert_eq!(s["observation.state"]["std"].as_array().unwrap().len(), 39);

    // trainer: seeded, deterministic, resumable.
    let ckpt = call(d, "trainer", json!({ "dataset": demos["dataset"], "steps": 200, "width": 32 }));
    assert!(digest_ok(&ckpt["digest"]) && ckpt["steps"] == 200 && ckpt["dataset_digest"] == demos["digest"], "{ckpt}");
    assert_eq!(call(d, "trainer", json!({ "dataset": demos["dataset"], "steps": 200, "width": 32 }))["digest"], ckpt["digest"], "same seed, same bytes");
    let resumed = call(d, "trainer", json!({ "dataset": demos["dataset"], "steps": 100, "resume": ckpt["checkpoint"] }));
    assert_eq!(resumed["steps"], 300);
    let described = call(d, "calibrator", json!({ "op": "describe", "checkpoint": resumed["checkpoint"] }));
    assert_eq!((described["width"].as_u64(), described["resumed_from"].clone()), (Some(32), ckpt["digest"].clone()));
    let check = call(d, "calibrator", json!({ "op": "check", "checkpoint": ckpt["checkpoint"], "tasks": ["reach"], "samples": 3 }));
    assert_eq!(check["ok"], true, "a tanh policy stays inside [-1, 1]: {check}");

    // policy: act once, then roll out with expert relabelling (DAgger).
    let act = call(d, "policy", json!({ "op": "act", "checkpoint": ckpt["checkpoint"], "task": "reach", "observation": vec![0.0; 39] }));
    assert_eq!(act["action"].as_array().unwrap().len(), 4);
    let relabelled = call(d, "policy", json!({ "checkpoint": ckpt["checkpoint"], "tasks": ["push"], "seeds": { "start": 500, "count": 2 }, "relabel": true }));
    assert!(digest_ok(&relabelled["digest"]) && relabelled["episodes"] == 2, "{relabelled}");

    // dataset-editor: every edit is a new dataset; the inputs are untouched.
    let before = std::fs::read(root.join("data/chunk-000/file-000.parquet")).unwrap();
    let added = call(d, "dataset-editor", json!({ "op": "add", "inputs": [demos["dataset"], relabelled["dataset"]] }));
    assert_eq!(added["episodes"], 6);
    let filtered = call(d, "dataset-editor", json!({ "op": "filter", "inputs": [added["dataset"]], "tasks": ["push"] }));
    assert_eq!(filtered["episodes"], 4);
    let thinned = call(d, "dataset-editor", json!({ "op": "subsample", "inputs": [added["dataset"]], "every": 2 }));
    assert_eq!(thinned["episodes"], 3);
    let merged = call(d, "dataset-editor", json!({ "op": "merge", "inputs": [filtered["dataset"], thinned["dataset"]] }));
    assert_eq!(merged["episodes"], 7);
    assert_ne!(added["digest"], demos["digest"]);
    assert_eq!(std::fs::read(root.join("data/chunk-000/file-000.parquet")).unwrap(), before, "never edited in place");

    // A bad argument is refused before anything runs, naming the argument.
    let out =
        common::bin().args(["tools", "call", "dataset-editor", "--tools", tools().to_str().unwrap(), "--dir", d.to_str().unwrap(), "--args", r#"{"op":"shuffle","inputs":["x"]}"#]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("args.op"), "{}", String::from_utf8_lossy(&out.stderr));

    // evaluator: never through `tools call`; the host runs it in `measure` (and MEASURE).
    let out = common::bin().args(["tools", "call", "evaluator", "--tools", tools().to_str().unwrap(), "--dir", d.to_str().unwrap(), "--args", "{}"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not invocable"));
    let objective = objective_in(d, "[reach, push]", 3, 2);
    let expert = d.join("expert.json");
    std::fs::write(&expert, r#"{"policy": "expert"}"#).unwrap();
    let out = common::bin().args(["measure", expert.to_str().unwrap(), "--objective", objective.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((m["successes"].as_u64(), m["episodes"].as_u64()), (Some(6), Some(6)), "the experts solve reach and push: {m}");
}

/// A metaworld objective over `tasks` with `seeds` evaluation seeds and `rounds` rounds.
pub(crate) fn objective_in(dir: &Path, tasks: &str, seeds: u64, rounds: u64) -> PathBuf {
    let n = tasks.split(',').count() as u64 * seeds;
    let text = format!(
        "run_dir: runs/mw\nsuite: quick\nbackend: metaworld\ntools: {}\nskills: {}\nmetric: success_rate\ncomparison: \">=\"\ntarget: 0.99\nevaluator: {{ tool: evaluator }}\ntasks: {tasks}\nseeds: {{ start: 0, count: {seeds} }}\nepisodes: {n}\ngate: {{ rule: fixed, alpha: 0.05, margin: 1.5 }}\nstagnation_rounds: 2\nexplore_skills: [continue-training, collect-demos, dagger-relabel]\nbudget: {{ max_rounds: {rounds}, max_episodes: 100000, max_wall_time_s: 3600 }}\nallowed_executables: [python]\n",
        tools().display(),
        repo().join("skills").display()
    );
    let path = dir.join("objective.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_small_real_campaign_replays_and_verifies() {
    let dir = tempfile::tempdir().unwrap();
    let objective = objective_in(dir.path(), "[reach]", 10, 2);
    // Round 0, then round 1 resumed from another working directory by a relative path: every
    // path the host hands the worker is absolute (it once staged the champion relative to the
    // caller's cwd, and the worker, elsewhere, did not find it).
    let out = common::bin().args(["run", objective.to_str().unwrap(), "--max-phases", "12"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let first = String::from_utf8_lossy(&out.stdout).into_owned();
    let out = common::bin().current_dir(dir.path()).args(["resume", "runs/mw"]).output().unwrap();
    assert_eq!(out.status.code(), Some(5), "a spent budget without the target is exit 5: {}", String::from_utf8_lossy(&out.stderr));
    let stdout = first + &String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("BASELINE") && stdout.contains("EXIT_BUDGET_SPENT"), "{stdout}");
    // Each round announces itself before its ACT runs (the first line comes at once).
    assert!(stdout.contains("round   1  ") && stdout.contains(" starts: "), "{stdout}");
    let run = dir.path().join("runs/mw");
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
    the_report_of_a_real_run_reads_in_a_browser_and_exports_to_mlflow(&run);
    // The autopilot's rounds record the params their skills got: the backend's defaults.
    let events = agentic_ledger::Ledger::open_read_only(&run).unwrap().events().unwrap();
    let baseline = events.iter().find_map(|e| match &e.kind {
        agentic_ledger::EventKind::PhaseCompleted { receipt } if receipt.phase.as_str() == "ANALYZE" => Some(receipt.effect["action_set"]["actions"][0]["params"].clone()),
        _ => None,
    });
    assert_eq!(baseline, Some(serde_json::json!({ "tasks": ["reach"], "episodes": 5, "steps": 3000 })));
    // The evaluator's descriptor is part of what each measurement was signed with.
    let tools_copy = dir.path().join("tools");
    std::fs::create_dir(&tools_copy).unwrap();
    // The descriptors' Python package beside the copy, where their `path` says it is.
    std::os::unix::fs::symlink(repo().join("host"), dir.path().join("host")).unwrap();
    for f in std::fs::read_dir(tools()).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, tools_copy.join(f.file_name().unwrap())).unwrap();
    }
    common::bin().args(["verify", run.to_str().unwrap(), "--tools", tools_copy.to_str().unwrap()]).assert().success();
    let edited = std::fs::read_to_string(tools_copy.join("evaluator.toml")).unwrap().replace("timeout_s = 3600", "timeout_s = 3599");
    std::fs::write(tools_copy.join("evaluator.toml"), edited).unwrap();
    let out = common::bin().args(["verify", run.to_str().unwrap(), "--tools", tools_copy.to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stdout).contains("evaluator: the evaluator descriptor now hashes to"), "{}", String::from_utf8_lossy(&out.stdout));
}

/// The report of a real MetaWorld run: per-task results, a training-loss curve per trained
/// candidate and the champion's checkpoint, loaded in headless Chromium with no console message
/// (the screenshot stays in target/test-artifacts/ for a person to look at); then the run
/// logged to MLflow and read back with MLflow's own client.
fn the_report_of_a_real_run_reads_in_a_browser_and_exports_to_mlflow(run: &Path) {
    let out = common::bin().args(["report", run.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let paths: Value = serde_json::from_slice(&out.stdout).unwrap();
    let html = PathBuf::from(paths["html"].as_str().unwrap());
    let page = std::fs::read_to_string(&html).unwrap();
    let facts = agentic_engine::report::gather(run).unwrap();
    let champion = facts.champion().unwrap();
    let checkpoint = champion.checkpoint.clone().expect("a MetaWorld champion is a checkpoint file");
    assert!(run.join(&checkpoint).is_file() && page.contains(&format!("agentic-robot measure RUN/{checkpoint} --run RUN")), "{checkpoint}");
    assert!(facts.rounds.iter().all(|r| r.loss_curve.len() >= 2 && r.per_task.contains_key("reach")), "every round trained and was read on reach: {:?}", facts.rounds);
    assert!(page.contains("training loss of each round") && page.contains("<th>task \\ round</th>"), "loss curves and the per-task table");
    // `measure --run RUN` measures as the run's bound objective says, the same as `--objective`.
    let objective = Ledger::open_read_only(run).unwrap().header().unwrap().objective_path;
    let by = |flag: &str, value: &str| -> Value {
        let out = common::bin().args(["measure", run.join(&checkpoint).to_str().unwrap(), flag, value, "--json"]).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let (by_run, by_objective) = (by("--run", run.to_str().unwrap()), by("--objective", &objective));
    assert_eq!((&by_run["outcomes_digest"], &by_run["episodes"]), (&by_objective["outcomes_digest"], &by_objective["episodes"]), "{by_run} {by_objective}");
    let png = common::artifacts_dir().join("report-metaworld.png");
    let console = common::browse(&html, &png);
    assert!(console.is_empty(), "the report logged to the console: {console:#?}");
    eprintln!("report screenshot: {}", png.display());

    let store = tempfile::tempdir().unwrap();
    let out = common::bin().args(["export", run.to_str().unwrap(), "--mlflow", store.path().to_str().unwrap(), "--experiment", "mw-test", "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let uri = format!("sqlite:///{}", store.path().join("mlflow.db").display());
    let runs = common::mlflow_python(common::MLFLOW_READ_BACK, &[&uri, "mw-test"]);
    let [logged] = runs.as_array().unwrap().as_slice() else { panic!("one MLflow run: {runs}") };
    assert_eq!(logged["tags"]["agentic.run_id"], facts.run_id.as_str());
    assert_eq!(logged["params"]["gate.rule"], "fixed");
    assert_eq!(logged["params"]["tasks"], "[\"reach\"]");
    let rounds: Vec<Value> = facts.rounds.iter().map(|r| json!([r.round, r.value.unwrap()])).collect();
    assert_eq!(logged["metrics"]["candidate.success_rate"], json!(rounds), "one step per round, the host's value");
    assert_eq!(logged["metrics"]["candidate.success_rate.reach"].as_array().unwrap().len(), facts.rounds.len());
    assert_eq!(logged["metrics"]["training.loss"].as_array().unwrap().len(), facts.rounds.len());
    for r in &facts.rounds {
        assert_eq!(logged["tags"][format!("round.{}.verdict", r.round)], r.verdict.as_str());
    }
    let files: Vec<&str> = logged["files"].as_array().unwrap().iter().filter_map(Value::as_str).collect();
    let name = Path::new(&checkpoint).file_name().unwrap().to_str().unwrap();
    for f in [
        format!("champion/{name}"),
        "report/report.html".into(),
        "report/report.md".into(),
        "ledger/ledger.jsonl".into(),
        format!("checkpoints/round-0/{}", Path::new(facts.rounds[0].checkpoint.as_deref().unwrap()).file_name().unwrap().to_str().unwrap()),
    ] {
        assert!(files.contains(&f.as_str()), "{f} not among {files:?}");
    }
    assert_eq!(logged["status"], "FINISHED");
    // Exported again: the tracker still holds one copy of the run.
    common::bin().args(["export", run.to_str().unwrap(), "--mlflow", store.path().to_str().unwrap(), "--experiment", "mw-test"]).assert().success();
    assert_eq!(common::mlflow_python(common::MLFLOW_READ_BACK, &[&uri, "mw-test"]).as_array().unwrap().len(), 1);
}

/// A real skill that fails in ACT (here out of fuel under the objective's skill_limits) makes
/// its round ERROR with the failure's class, spends no episodes, and the campaign goes on to
/// its budget instead of stopping with an error a person has to read; replay agrees.
#[test]
fn a_skill_that_fails_in_act_is_an_error_round_and_the_campaign_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let objective = objective_in(dir.path(), "[reach]", 10, 2);
    let text = std::fs::read_to_string(&objective).unwrap().replace("allowed_executables: [python]", "allowed_executables: [python]\nskill_limits: { fuel: 1000 }");
    std::fs::write(&objective, text).unwrap();
    let out = common::bin().args(["run", objective.to_str().unwrap()]).output().unwrap();
    assert_eq!(out.status.code(), Some(5), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("EXIT_BUDGET_SPENT"), "{stdout}");
    let run = dir.path().join("runs/mw");
    let ledger = Ledger::open_read_only(&run).unwrap();
    let acts: Vec<Value> = ledger
        .events()
        .unwrap()
        .into_iter()
        .filter_map(|e| match e.kind {
            EventKind::PhaseCompleted { receipt } if receipt.phase.as_str() == "ACT" => Some(receipt.effect),
            _ => None,
        })
        .collect();
    assert_eq!(acts.len(), 2, "both rounds ran their ACT");
    for act in &acts {
        assert_eq!(act["error"]["class"], "out_of_fuel", "{act}");
        assert!(act["error"]["message"].as_str().unwrap().contains("skill:collect-demos@sha256:"), "{act}");
    }
    let state = ledger.state().unwrap();
    assert_eq!((state.episodes_spent, state.champion.is_none()), (0, true));
    drop(ledger);
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
}

/// On the real backend: the baseline meets a zero target, the champion is read once on the
/// locked holdout (seeds 2000000..2000010, outside both pools) by the host's evaluator, and the run exits with the signed
/// acceptance figure, which `verify` re-derives against the holdout's episodes.
#[test]
fn a_real_champion_is_accepted_on_the_locked_holdout() {
    let dir = tempfile::tempdir().unwrap();
    let objective = objective_in(dir.path(), "[reach]", 10, 3);
    let text = std::fs::read_to_string(&objective).unwrap().replace("target: 0.99", "target: 0.0")
        + "acceptance: { evaluator: { tool: evaluator }, tasks: [reach], seeds: { start: 2000000, count: 10 }, episodes: 10, target: 0.0 }\n";
    std::fs::write(&objective, text).unwrap();
    let out = common::bin().args(["run", objective.to_str().unwrap()]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("exit read of the round-0 champion on the acceptance holdout") && stdout.contains("ACCEPTANCE_PASSED"), "{stdout}");
    assert!(stdout.contains("EXIT_TARGET_MET") && stdout.contains("acceptance holdout"), "{stdout}");
    let run = dir.path().join("runs/mw");
    let ledger = agentic_ledger::Ledger::open_read_only(&run).unwrap();
    let accepted: Vec<_> = ledger.measurements().unwrap().into_iter().filter(|m| m.acceptance_of.is_some()).collect();
    assert_eq!(accepted.len(), 1);
    assert_eq!((accepted[0].episodes, accepted[0].evaluator.argv.iter().any(|a| a.contains("2000000"))), (10, true), "{:?}", accepted[0].evaluator);
    drop(ledger);
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
}

#[test]
fn the_host_and_the_python_package_agree_on_the_suite() {
    common::serve_workers_from_the_binary();
    let out = agentic_backend::call(
        &agentic_backend::Config { python_path: repo().join("host/python"), venv: Some(repo().join(".venv")) },
        "agentic_backend.suite:tasks_of",
        &json!("mw10"),
        &std::env::temp_dir(),
        std::time::Duration::from_secs(60),
        &mut agentic_backend::Hooks { on_progress: &mut |_| {}, stop: &|| false },
    );
    let agentic_backend::CallEnd::Answered(agentic_backend::protocol::Outcome::Ok(tasks)) = out.end else { panic!("{:?}", out.end) };
    assert_eq!(tasks, json!(agentic_robotics::metaworld::MW10));
}

/// (round, verdict, value, candidate digest) of every committed round, from `export --jsonl`.
fn trajectory(run: &Path) -> Vec<(u64, String, String, String)> {
    let out = common::bin().args(["export", run.to_str().unwrap(), "--jsonl"]).output().unwrap();
    let events: Vec<Value> = String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let receipt = |phase: &str, round: u64| events.iter().find(|e| e["event"] == "phase_completed" && e["receipt"]["phase"] == phase && e["round"] == round).map(|e| e["receipt"]["effect"].clone());
    (0..)
        .map_while(|r| {
            let score = receipt("SCORE", r)?;
            let act = receipt("ACT", r)?;
            Some((r, score["score"]["verdict"].to_string(), score["score"]["value"].to_string(), act["candidate"]["digest"].to_string()))
        })
        .collect()
}

#[test]
fn a_real_campaign_killed_mid_round_resumes_to_the_same_final_state() {
    let reference = tempfile::tempdir().unwrap();
    let objective = objective_in(reference.path(), "[reach]", 5, 3);
    common::bin().args(["run", objective.to_str().unwrap(), "--quiet"]).assert().code(5);
    let expected = trajectory(&reference.path().join("runs/mw"));
    assert_eq!(expected.len(), 3, "{expected:?}");

    // The same campaign, SIGKILLed at several instants (inside training, evaluation, commits)
    // and resumed each time until it exits.
    let killed = tempfile::tempdir().unwrap();
    let objective = objective_in(killed.path(), "[reach]", 5, 3);
    let run = killed.path().join("runs/mw");
    let mut kills = 0;
    for (i, delay_ms) in [2500u64, 4000, 6500, 3000, 9000].into_iter().enumerate() {
        let args: Vec<String> = if i == 0 { vec!["run".into(), objective.to_string_lossy().into()] } else { vec!["resume".into(), run.to_string_lossy().into()] };
        let mut child =
            std::process::Command::new(env!("CARGO_BIN_EXE_agentic-robot")).args(&args).arg("--quiet").stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_millis(delay_ms));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            kills += 1;
        }
        child.wait().unwrap();
    }
    assert!(kills >= 3, "at least three kills landed mid-run ({kills})");
    common::bin().args(["resume", run.to_str().unwrap(), "--quiet"]).assert().code(5);
    assert_eq!(trajectory(&run), expected, "the killed campaign ends where the uninterrupted one did");
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
}

/// Every child process of `pid` (all its threads'), from /proc.
fn children(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else { return Vec::new() };
    tasks.flatten().flat_map(|t| std::fs::read_to_string(t.path().join("children")).unwrap_or_default().split_whitespace().filter_map(|p| p.parse().ok()).collect::<Vec<u32>>()).collect()
}

#[test]
fn ctrl_c_says_how_to_resume_and_leaves_no_worker_running() {
    let dir = tempfile::tempdir().unwrap();
    let objective = objective_in(dir.path(), "[reach]", 5, 2);
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_agentic-robot"))
        .args(["run", objective.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the backend worker is up (the baseline round is recording or training).
    let began = std::time::Instant::now();
    let worker = loop {
        if let Some(&w) = children(child.id()).first() {
            break w;
        }
        assert!(began.elapsed() < std::time::Duration::from_secs(60), "no worker started");
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    std::thread::sleep(std::time::Duration::from_millis(1500));
    // SAFETY: sends SIGINT to the child we spawned.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130));
    let run = dir.path().join("runs/mw");
    assert!(String::from_utf8_lossy(&out.stderr).contains(&format!("continue it with `agentic-robot resume {}`", run.display())), "{}", String::from_utf8_lossy(&out.stderr));
    let gone = (0..100).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(20));
        !std::path::Path::new(&format!("/proc/{worker}")).exists() || std::fs::read_to_string(format!("/proc/{worker}/stat")).is_ok_and(|s| s.contains(") Z "))
    });
    assert!(gone, "the worker {worker} outlived the interrupted host");
    let run = dir.path().join("runs/mw");
    common::bin().args(["resume", run.to_str().unwrap(), "--quiet"]).assert().code(5);
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
}
