//! Suites declared as data and tools chosen by kind, for real: a Fetch (Gymnasium Robotics)
//! campaign round from a suite file whose trainer the objective swaps, the suite bound to the
//! run, `validate` naming an id the venv does not register, and MetaWorld's MT10 protocol.

use crate::common;

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The repository's tool descriptors copied into `dir` with absolute paths, plus `trainer-b`:
/// the numpy trainer under another name (`extends`), for an objective to choose by kind.
fn tools_in(dir: &Path) -> PathBuf {
    let tools = dir.join("tools");
    std::fs::create_dir_all(&tools).unwrap();
    let root = repo().canonicalize().unwrap();
    for entry in std::fs::read_dir(repo().join("tools")).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap().replace("\"../", &format!("\"{}/", root.display()));
        std::fs::write(tools.join(path.file_name().unwrap()), text).unwrap();
    }
    std::fs::write(tools.join("trainer-b.toml"), "extends = \"trainer.toml\"\nname = \"trainer-b\"\ndescription = \"The numpy trainer under another name.\"\n").unwrap();
    tools
}

/// A one-round objective on the suite file `suite` (relative to `dir`), with `extra` lines.
fn objective(dir: &Path, suite: &str, extra: &str) -> PathBuf {
    let text = format!(
        "run_dir: runs/fetch\nsuite: {suite}\nbackend: gymnasium\ntools: tools\nskills: {}\nmetric: success_rate\ncomparison: \">=\"\ntarget: 0.99\nevaluator: {{ tool: evaluator }}\nseeds: {{ start: 0, count: 4 }}\nepisodes: 8\nwork: {{ baseline_demos: 2, train_steps: 150, more_steps: 50 }}\ngate: {{ rule: fixed, alpha: 0.05, margin: 1.5 }}\nexplore_skills: [continue-training]\nbudget: {{ max_rounds: 1, max_episodes: 1000, max_wall_time_s: 900 }}\nallowed_executables: [python]\n{extra}",
        repo().join("skills").display()
    );
    let path = dir.join("objective.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `tools call recorder` with `args` and the call's place (`--run RUN` or `--dir DIR`).
fn recorder(tools: &Path, args: Value, at: &[&str]) -> Value {
    common::tool_output(tools, "recorder", &args, at)
}

#[test]
fn a_fetch_round_runs_from_a_suite_file_with_the_trainer_the_objective_chose() {
    let dir = tempfile::tempdir().unwrap();
    tools_in(dir.path());
    std::fs::copy(repo().join("suites/fetch.toml"), dir.path().join("fetch.toml")).unwrap();
    let obj = objective(dir.path(), "fetch.toml", "kinds: { trainer: trainer-b }\n");
    let out = common::bin().args(["run", obj.to_str().unwrap()]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(common::finished(&out.status), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("round   0  baseline"), "{stdout}");
    let run = dir.path().join("runs/fetch");

    // The skill asked for `trainer`; the campaign's trainer-b ran, and the numpy one never did.
    let ledger = agentic_ledger::Ledger::open_read_only(&run).unwrap();
    let tools: Vec<String> = ledger.calls().unwrap().into_iter().map(|c| c.tool).collect();
    assert!(tools.contains(&"trainer-b".to_string()) && !tools.contains(&"trainer".to_string()), "{tools:?}");
    assert!(tools.contains(&"recorder".to_string()), "{tools:?}");
    let m = ledger.measurements().unwrap();
    assert_eq!((m.len(), m[0].episodes), (1, 8), "the baseline, on both Fetch tasks x 4 seeds");
    drop(ledger);

    // The recorder got the run's suite: Fetch's robot, instructions, names for every dimension.
    let datasets: Vec<PathBuf> = std::fs::read_dir(run.join("datasets")).unwrap().map(|e| e.unwrap().path()).filter(|p| p.join("meta/info.json").is_file()).collect();
    assert_eq!(datasets.len(), 1, "{datasets:?}");
    let info: Value = serde_json::from_slice(&std::fs::read(datasets[0].join("meta/info.json")).unwrap()).unwrap();
    assert_eq!((info["robot_type"].as_str(), info["fps"].as_u64(), info["total_episodes"].as_u64()), (Some("fetch"), Some(25), Some(4)));
    let names = info["features"]["observation.state"]["names"].as_array().unwrap();
    assert_eq!((names.len(), names[0].as_str(), names[27].as_str()), (28, Some("observation.0"), Some("desired_goal.2")), "{names:?}");
    for f in ["next.reward", "next.done", "next.success", "episode_seed"] {
        assert!(info["features"].get(f).is_some(), "{f} missing: {}", info["features"]);
    }
    let provenance: Value = serde_json::from_slice(&std::fs::read(datasets[0].join("meta/provenance.json")).unwrap()).unwrap();
    assert_eq!(provenance["suite"], "fetch");
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();

    // The champion as the demonstrator (`checkpoint:PATH`), declared by an inline suite outside
    // any run.
    let tools = dir.path().join("tools");
    let champion = std::fs::read_dir(run.join("checkpoints")).unwrap().map(|e| e.unwrap().path()).find(|p| p.extension().is_some_and(|e| e == "npz")).unwrap();
    let mut suite: Value = toml::from_str(&std::fs::read_to_string(repo().join("suites/fetch.toml")).unwrap()).unwrap();
    suite["tasks"][0]["expert"] = json!(format!("checkpoint:{}", champion.display()));
    let scratch = tempfile::tempdir().unwrap();
    let out = recorder(&tools, json!({ "suite": suite, "tasks": ["fetch-reach"], "episodes": 2 }), &["--dir", scratch.path().to_str().unwrap()]);
    assert_eq!((out["episodes"].as_u64(), out["frames"].as_u64()), (Some(2), Some(100)), "two 50-step episodes by the champion: {out}");
}

#[test]
fn a_suite_file_edited_after_the_run_bound_it_stops_the_run() {
    let dir = tempfile::tempdir().unwrap();
    tools_in(dir.path());
    let suite = dir.path().join("fetch.toml");
    std::fs::copy(repo().join("suites/fetch.toml"), &suite).unwrap();
    let obj = objective(dir.path(), "fetch.toml", "");
    common::bin().args(["run", obj.to_str().unwrap(), "--max-phases", "1"]).assert().success();
    let run = dir.path().join("runs/fetch");
    // A call into the run plays the run's suite whatever the caller names: `mw10` has no
    // fetch-push, and the recorder still records it.
    let args = json!({ "suite": "mw10", "tasks": ["fetch-push"], "episodes": 1, "seed_start": 200000 });
    let out = recorder(&dir.path().join("tools"), args, &["--run", run.to_str().unwrap()]);
    assert_eq!(out["expert_success"].as_object().unwrap().keys().collect::<Vec<_>>(), ["fetch-push"], "{out}");
    // 150 steps is not what the run bound: the same file, another horizon.
    std::fs::write(&suite, std::fs::read_to_string(&suite).unwrap().replace("horizon = 50", "horizon = 150")).unwrap();
    let out = common::bin().args(["resume", run.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a changed suite must not be run: {stderr}");
    assert!(stderr.contains("fetch.toml declares another suite than the run bound") && stderr.contains("restore the file"), "{stderr}");
    // What the run bound is in its ledger: replay and verify need no suite file at all.
    std::fs::remove_file(&suite).unwrap();
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    // Restored, the run goes on.
    std::fs::copy(repo().join("suites/fetch.toml"), &suite).unwrap();
    common::bin().args(["resume", run.to_str().unwrap()]).assert().code(5);
}

#[test]
fn validate_names_the_field_of_an_id_the_venv_does_not_register_and_a_kind_mapped_wrong() {
    let dir = tempfile::tempdir().unwrap();
    tools_in(dir.path());
    // validate lists the problems on stdout and sums them up on stderr.
    let validate = |obj: &Path| {
        let out = common::bin().args(["validate", obj.to_str().unwrap()]).output().unwrap();
        (out.status.code(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
    };
    let inline = "{ name: mine, family: gymnasium, imports: [gymnasium_robotics], horizon: 50, fps: 25, tasks: [{ name: a, env: FetchReach-v9, instruction: reach }, { name: b, env: FetchPush-v4, instruction: push }] }";
    let (code, said) = validate(&objective(dir.path(), inline, ""));
    assert_eq!(code, Some(1), "{said}");
    assert!(said.contains("suite.tasks[0].env: 'FetchReach-v9' is not registered") && said.contains("FetchReach-v4"), "{said}");
    let (code, said) = validate(&objective(dir.path(), "fetch", "kinds: { trainer: recorder }\n"));
    assert!(code == Some(1) && said.contains("objective.kinds.trainer: \"recorder\" is a recorder tool, not a trainer"), "{said}");
    let (code, said) = validate(&objective(dir.path(), "fetch", "tasks: [fetch-reach, reach]\n"));
    assert!(code == Some(1) && said.contains("tasks[1]: \"reach\" is not a task of suite fetch"), "{said}");
    let (code, said) = validate(&objective(dir.path(), "fetch", ""));
    assert_eq!(code, Some(0), "{said}");
    // An evaluator whose venv is not set up is named with the venv, before any worker starts.
    std::fs::write(dir.path().join("tools/evaluator-gone.toml"), "extends = \"evaluator.toml\"\nname = \"evaluator-gone\"\n[invoke]\nvenv = \"/nonexistent-venv\"\n").unwrap();
    let obj = objective(dir.path(), "fetch", "");
    std::fs::write(&obj, std::fs::read_to_string(&obj).unwrap().replace("tool: evaluator }", "tool: evaluator-gone }")).unwrap();
    let (code, said) = validate(&obj);
    assert!(code == Some(1) && said.contains("evaluator-gone's venv /nonexistent-venv does not exist"), "{said}");
}

/// The state episode (task, seed) starts from, on `suite`, through the worker.
fn initial(suite: &str, task: &str, seed: u64) -> Vec<f64> {
    common::serve_workers_from_the_binary();
    let out = agentic_backend::call(
        &agentic_backend::Config { python_path: repo().join("host/python"), venv: Some(repo().join(".venv")) },
        "agentic_backend.suite:initial_state",
        &json!({ "suite": suite, "task": task, "seed": seed }),
        &std::env::temp_dir(),
        std::time::Duration::from_secs(120),
        &mut agentic_backend::Hooks { on_progress: &mut |_| {}, stop: &|| false },
    );
    let agentic_backend::CallEnd::Answered(agentic_backend::protocol::Outcome::Ok(state)) = out.end else { panic!("{:?}", out.end) };
    serde_json::from_value(state).unwrap()
}

#[test]
fn mt10_plays_the_benchmarks_fifty_variations_and_its_training_seeds_draw_fresh_ones() {
    // MT10's protocol: seed s < 50 plays the benchmark's published variation s, exactly as
    // MetaWorld itself sets it up (computed here without our package).
    let script = "import json, metaworld\nb = metaworld.MT10(seed=0)\nenv = b.train_classes['push-v3']()\nv = [t for t in b.train_tasks if t.env_name == 'push-v3']\nenv.set_task(v[3])\nobs, _ = env.reset()\nprint(json.dumps([float(x) for x in obs]))";
    let out = std::process::Command::new(repo().join(".venv/bin/python")).args(["-c", script]).env("PYTHONWARNINGS", "ignore").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let published: Vec<f64> = serde_json::from_slice(out.stdout.trim_ascii()).unwrap();
    let ours = initial("mt10", "push", 3);
    assert!(ours.iter().zip(&published).all(|(a, b)| (a - b).abs() < 1e-6), "{ours:?}\n{published:?}");
    assert_ne!(ours, initial("mt10", "push", 4));
    // A training seed draws its own variation: no demonstration replays an evaluation episode.
    assert_ne!(initial("mt10", "push", 100_003), ours);
    // Ours: every seed draws its own variation, the same in every process.
    assert_ne!(initial("quick", "push", 3), initial("quick", "push", 53));
    assert_eq!(initial("quick", "push", 3), initial("quick", "push", 3));
}
