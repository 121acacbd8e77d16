//! Fenced fan-out with real processes: the same evaluation gives the same outcomes on one and
//! two local workers and on Ray; a campaign's signed numbers do not depend on the executor; a
//! campaign on a two-node Ray cluster survives the loss of a node mid-MEASURE with no number
//! changed; a kill during MEASURE resumes only the missing shards (in `crash.rs`, under the
//! failpoints feature).

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agentic_ledger::{EventKind, Ledger};
use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// A metaworld objective over reach and push with `seeds` evaluation seeds, one round (the
/// baseline), and `executor`.
pub fn objective(dir: &Path, seeds: u64, executor: &str) -> PathBuf {
    let text = format!(
        "run_dir: runs/mw\nsuite: quick\nbackend: metaworld\ntools: {}\nskills: {}\nmetric: success_rate\ncomparison: \">=\"\ntarget: 0.99\nevaluator: {{ tool: evaluator }}\ntasks: [reach, push]\nseeds: {{ start: 0, count: {seeds} }}\nepisodes: {}\ngate: {{ rule: fixed, alpha: 0.05, margin: 1.5 }}\nexplore_skills: [collect-demos]\nbudget: {{ max_rounds: 1, max_episodes: 100000, max_wall_time_s: 3600 }}\nallowed_executables: [python]\nexecutor: {executor}\n",
        repo().join("tools").display(),
        repo().join("skills").display(),
        2 * seeds
    );
    let path = dir.join("objective.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Every signed number of a run: per measurement, (round, block, value, successes, episodes,
/// outcomes digest, evaluator provenance), and the evidence digest when `evidence` (MetaWorld's
/// lines carry each episode's wall time, so only a deterministic backend's evidence repeats).
fn numbers(run: &Path, evidence: bool) -> Vec<Value> {
    let ledger = Ledger::open_read_only(run).unwrap();
    ledger
        .measurements()
        .unwrap()
        .into_iter()
        .map(|m| serde_json::json!([m.round, m.block, m.value, m.successes, m.episodes, m.outcomes_digest, m.evaluator, evidence.then_some(m.evidence_digest)]))
        .collect()
}

pub fn accepted(run: &Path) -> Vec<agentic_ledger::schema::Partial> {
    Ledger::open_read_only(run)
        .unwrap()
        .events()
        .unwrap()
        .into_iter()
        .filter_map(|e| match e.kind {
            EventKind::PartialAccepted { partial } => Some(partial),
            _ => None,
        })
        .collect()
}

/// The bench exercises the engine's fan-out on every executor and refuses to report if the
/// outcomes differ; here at a small size, so a change cannot silently break it.
#[test]
fn one_worker_two_workers_and_ray_give_identical_outcomes() {
    let dir = tempfile::tempdir().unwrap();
    let obj = objective(dir.path(), 3, "{ kind: local }");
    let out = common::bin()
        .args(["bench", "measure", "--objective", obj.to_str().unwrap(), "--executors", "local:1,local:2,ray:2", "--partials", "20", "--json"])
        .env("RAY_USAGE_STATS_ENABLED", "0")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v["executors"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    assert_eq!(v["episodes"], 6);
    assert!(rows.iter().all(|r| r["outcomes_digest"] == rows[0]["outcomes_digest"]), "{v}");
    assert_eq!(rows[1]["shards"], 2);
    assert!(rows[2]["ran_on"].as_array().unwrap().iter().all(|s| s.as_str().unwrap().contains("ray node")), "{v}");
    assert!(rows[0]["ran_on"].as_array().unwrap().iter().all(|s| !s.as_str().unwrap().contains("ray")), "{v}");
    assert!(v["aggregator_us_per_partial"].as_f64().unwrap() > 0.0);
    assert!(v["unsharded_s"].as_f64().unwrap() > 0.0);
}

/// A scripted campaign's signed numbers (values, counts, outcome and evidence digests, the
/// evaluator's provenance) are the same with one worker and one shard as with three workers
/// and five shards per reading; only where the shards ran differs.
#[test]
fn a_campaigns_signed_numbers_do_not_depend_on_the_executor() {
    let run_with = |executor: &str| {
        let dir = tempfile::tempdir().unwrap();
        let obj = common::objective(dir.path(), 3);
        std::fs::write(&obj, format!("{}\nexecutor: {executor}\n", std::fs::read_to_string(&obj).unwrap())).unwrap();
        common::bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
        let run = common::run_dir(dir.path());
        common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
        common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
        common::bin().args(["report", run.to_str().unwrap()]).assert().success();
        let html = std::fs::read_to_string(run.join("report.html")).unwrap();
        assert!(html.contains("Where shards ran") && html.contains("in-process"), "the report lists where each shard ran");
        (numbers(&run, true), accepted(&run), dir)
    };
    let (one, one_shards, _a) = run_with("{ workers: 1 }");
    let (many, many_shards, _b) = run_with("{ workers: 3, shards: 5 }");
    assert!(!one.is_empty());
    assert_eq!(one, many);
    // One shard per reading against five: the same readings, assembled from different shards.
    assert!(one_shards.iter().all(|p| p.token.shard < 2), "{one_shards:?}");
    assert!(many_shards.iter().any(|p| p.token.shard >= 5));
    assert_eq!(many_shards.len(), 5 * one_shards.len());
}

/// `ray start` from the backend venv as a node of a test cluster, in its own process group.
fn ray_node(args: &[&str], token: &str, log: &Path) -> Child {
    let log = std::fs::File::create(log).unwrap();
    Command::new(repo().join(".venv/bin/ray"))
        .args(["start", "--block", "--disable-usage-stats", "--node-ip-address=127.0.0.1", "--num-cpus=1"])
        .args(args)
        .env("RAY_AUTH_TOKEN", token)
        .env("RAY_USAGE_STATS_ENABLED", "0")
        .stdin(Stdio::null())
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .process_group(0)
        .spawn()
        .unwrap()
}

/// Kills a test node's whole process group when dropped.
struct Node(Child);
impl Drop for Node {
    fn drop(&mut self) {
        unsafe {
            libc::killpg(self.0.id() as i32, libc::SIGKILL);
        }
        let _ = self.0.wait();
    }
}

/// Process ids under `root` (its descendants) whose command line contains `needle`.
fn descendants_named(root: u32, needle: &str) -> Vec<u32> {
    let mut found = Vec::new();
    let mut frontier = vec![root];
    while let Some(pid) = frontier.pop() {
        for entry in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(child) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
            let stat = std::fs::read_to_string(format!("/proc/{child}/stat")).unwrap_or_default();
            let ppid = stat.rsplit(')').next().and_then(|rest| rest.split_whitespace().nth(1)).and_then(|p| p.parse::<u32>().ok());
            if ppid == Some(pid) {
                frontier.push(child);
                let cmd = std::fs::read_to_string(format!("/proc/{child}/cmdline")).unwrap_or_default();
                if cmd.contains(needle) {
                    found.push(child);
                }
            }
        }
    }
    found
}

use std::os::unix::process::CommandExt;

/// A campaign on a two-node Ray cluster (a head and a second node with its own CPU) completes
/// though the second node's raylet is killed during MEASURE, and every number it records is the
/// one the same campaign records on the local pool.
#[test]
fn a_campaign_on_two_ray_nodes_loses_nothing_when_a_node_dies_mid_measure() {
    let token = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef";
    let dir = tempfile::tempdir().unwrap();
    let temp = tempfile::Builder::new().prefix("ar-ray-test-").tempdir_in("/tmp").unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let address = format!("127.0.0.1:{port}");
    let _head = Node(ray_node(
        &["--head", &format!("--port={port}"), "--include-dashboard=false", "--object-store-memory=80000000", &format!("--temp-dir={}", temp.path().display())],
        token,
        &dir.path().join("head.log"),
    ));
    let began = Instant::now();
    while std::net::TcpStream::connect(&address).is_err() {
        assert!(began.elapsed() < Duration::from_secs(60), "the head did not start: {}", std::fs::read_to_string(dir.path().join("head.log")).unwrap());
        std::thread::sleep(Duration::from_millis(200));
    }
    let second = Node(ray_node(&[&format!("--address={address}"), "--object-store-memory=80000000"], token, &dir.path().join("node.log")));

    let reference = tempfile::tempdir().unwrap();
    let obj = objective(reference.path(), 6, "{ kind: local, workers: 2, shards: 4 }");
    common::bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    let expected = numbers(&reference.path().join("runs/mw"), false);

    let obj = objective(dir.path(), 6, &format!("{{ kind: ray, address: \"{address}\", workers: 2, shards: 4 }}"));
    let run = dir.path().join("runs/mw");
    let mut campaign =
        Command::new(env!("CARGO_BIN_EXE_agentic-robot")).args(["run", obj.to_str().unwrap(), "--quiet"]).env("RAY_AUTH_TOKEN", token).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    // MEASURE has begun once an evaluation scratch folder exists; then the node dies.
    let scratch = run.join("scratch");
    let began = Instant::now();
    let measuring = || std::fs::read_dir(scratch.join("round-0")).into_iter().flatten().flatten().any(|e| e.file_name().to_string_lossy().starts_with("eval-look1"));
    while !measuring() {
        assert!(began.elapsed() < Duration::from_secs(300), "MEASURE never began");
        assert!(campaign.try_wait().unwrap().is_none(), "the campaign ended before MEASURE");
        std::thread::sleep(Duration::from_millis(100));
    }
    let raylets = descendants_named(second.0.id(), "raylet");
    assert!(!raylets.is_empty(), "the second node has no raylet");
    for pid in raylets {
        unsafe {
            libc::kill(pid as i32, libc::SIGKILL);
        }
    }
    let out = campaign.wait_with_output().unwrap();
    assert!(common::finished(&out.status), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(numbers(&run, false), expected, "the node's death changed no number");
    let shards = accepted(&run);
    assert!(shards.iter().all(|p| p.ran_on.contains("ray node")), "{shards:?}");
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
    common::bin().args(["verify", run.to_str().unwrap()]).assert().success();
}

/// The repository's tool descriptors copied into `dir/tools`, every relative path made absolute,
/// with the evaluator replaced by one whose first call (any shard's first attempt to get there)
/// sleeps far longer than its siblings take.
fn tools_with_a_straggler(dir: &Path) -> PathBuf {
    let tools = dir.join("tools");
    std::fs::create_dir_all(&tools).unwrap();
    let (python, venv) = (repo().join("host/python"), repo().join(".venv"));
    for f in std::fs::read_dir(repo().join("tools")).unwrap() {
        let f = f.unwrap().path();
        let mut text = std::fs::read_to_string(&f)
            .unwrap()
            .replace("\"../host/python\"", &format!("{python:?}"))
            .replace("\"../.venv\"", &format!("{venv:?}"))
            .replace("\"../host/", &format!("\"{}/host/", repo().display()));
        if f.file_name().unwrap() == "evaluator.toml" {
            text = text.replace("python = \"agentic_backend.evaluate:main\"", "python = \"slow_eval:main\"").replace(&format!("path = {python:?}"), &format!("path = {dir:?}"));
        }
        std::fs::write(tools.join(f.file_name().unwrap()), text).unwrap();
    }
    let marker = dir.join("straggle-once");
    std::fs::write(&marker, "").unwrap();
    std::fs::write(
        dir.join("slow_eval.py"),
        format!("import os, sys, time\nsys.path.insert(0, {python:?})\nfrom agentic_backend import evaluate\n\ndef main(args):\n    try:\n        os.unlink({marker:?})\n        time.sleep(120)\n    except FileNotFoundError:\n        pass\n    return evaluate.main(args)\n"),
    )
    .unwrap();
    tools
}

/// A shard that runs far past its siblings is started again on a free worker; the re-run's
/// result is the one counted, the straggler is cancelled when the reading is complete, and the
/// numbers are those of a run without a straggler.
#[test]
fn a_straggler_is_started_again_and_the_first_valid_result_wins() {
    let reference = tempfile::tempdir().unwrap();
    let obj = objective(reference.path(), 4, "{ workers: 2, shards: 4 }");
    common::bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    // The evaluator's descriptor differs (it straggles), so compare everything but its provenance.
    let outcomes = |run: &Path| numbers(run, false).into_iter().map(|r| Value::Array(r.as_array().unwrap()[..6].to_vec())).collect::<Vec<_>>();
    let expected = outcomes(&reference.path().join("runs/mw"));

    let dir = tempfile::tempdir().unwrap();
    let tools = tools_with_a_straggler(dir.path());
    let obj = objective(dir.path(), 4, "{ workers: 2, shards: 4 }");
    std::fs::write(&obj, std::fs::read_to_string(&obj).unwrap().replace(&format!("tools: {}", repo().join("tools").display()), &format!("tools: {}", tools.display()))).unwrap();
    let began = Instant::now();
    common::bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    // The straggling call sleeps 120 s: a run that ends sooner did not wait for it (it was cancelled).
    assert!(began.elapsed() < Duration::from_secs(110), "the run waited for the straggler: {:?}", began.elapsed());
    let run = dir.path().join("runs/mw");
    assert!(!dir.path().join("straggle-once").exists(), "the straggling call ran");
    let shards = accepted(&run);
    assert_eq!(shards.len(), 4, "{shards:?}");
    let rerun: Vec<_> = shards.iter().filter(|p| p.token.attempt == 2).collect();
    assert_eq!(rerun.len(), 1, "exactly the straggling shard was counted from its second attempt: {shards:?}");
    assert_eq!(outcomes(&run), expected);
    common::bin().args(["replay", run.to_str().unwrap()]).assert().success();
}

/// A run of a metaworld objective with `executor`, created and bound (one phase), for tool calls.
fn bound_run(dir: &Path, executor: &str) -> PathBuf {
    let obj = objective(dir, 2, executor);
    common::bin().args(["run", obj.to_str().unwrap(), "--max-phases", "1", "--quiet"]).assert().success();
    dir.join("runs/mw")
}

fn call_on(run: &Path, tool: &str, args: Value) -> Value {
    let out = common::bin().args(["tools", "call", tool, "--run", run.to_str().unwrap(), "--args", &args.to_string()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Demonstration collection and DAgger rollouts use the pool: with two workers the recorder and
/// the relabelling rollout run as one part per share of the tasks at once, and write exactly
/// the dataset (same digest) one worker writes.
#[test]
fn split_recorder_and_dagger_calls_write_the_dataset_one_call_writes() {
    let (one, two) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (run1, run2) = (bound_run(one.path(), "{ workers: 1 }"), bound_run(two.path(), "{ workers: 2 }"));
    let record = serde_json::json!({ "tasks": ["reach", "push", "pick-place"], "episodes": 2 });
    let (a, b) = (call_on(&run1, "recorder", record.clone()), call_on(&run2, "recorder", record));
    assert_eq!(a["output"]["digest"], b["output"]["digest"], "{a}\n{b}");
    assert_eq!(a["output"]["expert_success"], b["output"]["expert_success"]);
    assert_eq!(a["argv"].as_array().unwrap().len(), 1, "one worker: one call");
    assert!(b["argv"][1].as_str().unwrap().starts_with("split: 2 parts over tasks"), "{b}");
    for run in [&run1, &run2] {
        std::fs::write(run.join("expert.json"), br#"{"policy": "expert"}"#).unwrap();
    }
    let rollout = serde_json::json!({ "op": "rollout", "checkpoint": "expert.json", "tasks": ["reach", "push"], "seeds": [100000, 100001], "relabel": true });
    let (a, b) = (call_on(&run1, "policy", rollout.clone()), call_on(&run2, "policy", rollout));
    assert_eq!(a["output"]["digest"], b["output"]["digest"], "{a}\n{b}");
    assert_eq!(a["output"]["rollout_success"], b["output"]["rollout_success"]);
    assert_eq!(b["output"]["episodes"], 4);
    // The parts' folders are gone once the call returns.
    assert!(std::fs::read_dir(&run2).unwrap().flatten().all(|e| !e.file_name().to_string_lossy().starts_with(".parts-")));
}

/// `validate` checks the executor: a Ray cluster that does not answer, an address without `kind:
/// ray`, and Ray on the scripted backend are each refused with the field named, and no run is made.
#[test]
fn validate_checks_the_executor() {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let obj = objective(dir.path(), 2, &format!("{{ kind: ray, address: \"127.0.0.1:{port}\" }}"));
    let out = common::bin().args(["validate", obj.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let text = String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(&format!("executor.address: no Ray cluster answers at 127.0.0.1:{port}")), "{text}");
    common::bin().args(["run", obj.to_str().unwrap()]).assert().failure();
    assert!(!dir.path().join("runs/mw").exists(), "no run folder for a run that cannot run");
    let obj = objective(dir.path(), 2, "{ kind: local, address: \"127.0.0.1:6379\" }");
    let out = common::bin().args(["validate", obj.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("executor.address") || String::from_utf8_lossy(&out.stderr).contains("executor.address"));
    let scripted = common::objective(dir.path(), 1);
    std::fs::write(&scripted, format!("{}\nexecutor: {{ kind: ray }}\n", std::fs::read_to_string(&scripted).unwrap())).unwrap();
    let out = common::bin().args(["validate", scripted.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("executor.kind") || String::from_utf8_lossy(&out.stderr).contains("executor.kind"));
}
