//! The locked acceptance holdout, end to end on the scripted backend: read once per champion and
//! only at exit, signed, verified; ACCEPTANCE_FAILED continues the run; every other read (a tool
//! call, a skill, the controller) is refused and logged; a kill mid-acceptance recovers to one
//! reading.

use crate::common;

use std::path::{Path, PathBuf};

use agentic_engine::replay::{self, Snapshot};
use agentic_ledger::{AcceptanceVerdict, EventKind, Ledger};
use predicates::prelude::*;

const SKILLS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../skills");
const TOOLS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../tools");

/// The quick objective with a low selection target (the baseline meets it), and a holdout of
/// 50 episodes (seeds 2000000..2000025 on both tasks, outside both pools) with `holdout_target`.
fn objective(dir: &Path, max_rounds: u64, holdout_target: f64) -> PathBuf {
    let path = common::objective(dir, max_rounds);
    let text = std::fs::read_to_string(&path).unwrap().replace("target: 0.8", "target: 0.1").replace(
        "allowed_executables: [python]",
        &format!(
            "allowed_executables: [python]\ntools: {TOOLS}\nskills: {SKILLS}\nacceptance:\n  evaluator: {{ tool: scripted.evaluate }}\n  tasks: [reach, push]\n  seeds: {{ start: 2000000, count: 25 }}\n  episodes: 50\n  target: {holdout_target}\n"
        ),
    );
    std::fs::write(&path, text).unwrap();
    path
}

struct Run {
    dir: tempfile::TempDir,
}

impl Run {
    fn new() -> Run {
        Run { dir: tempfile::tempdir().unwrap() }
    }
    fn bin(&self) -> assert_cmd::Command {
        let mut c = common::bin();
        c.env("AGENTIC_ROBOTICS_KEY", self.dir.path().join("config/measurement.key"));
        c.env_remove("FAILPOINTS");
        c
    }
    fn run_dir(&self) -> PathBuf {
        common::run_dir(self.dir.path())
    }
    fn events(&self) -> Vec<EventKind> {
        Ledger::open_read_only(&self.run_dir()).unwrap().events().unwrap().into_iter().map(|e| e.kind).collect()
    }
    fn replay_and_verify(&self) {
        replay::check(&Snapshot::read(&Ledger::open_read_only(&self.run_dir()).unwrap()).unwrap()).unwrap();
        self.bin().args(["verify", self.run_dir().to_str().unwrap()]).assert().success();
    }
}

fn acceptances(events: &[EventKind]) -> Vec<(u64, u64, AcceptanceVerdict)> {
    events
        .iter()
        .filter_map(|e| match e {
            EventKind::AcceptanceMeasured { measurement, champion_round, verdict, .. } => Some((*measurement, *champion_round, *verdict)),
            _ => None,
        })
        .collect()
}

#[test]
fn the_target_ends_the_run_only_once_the_holdout_accepts_the_champion() {
    let r = Run::new();
    let obj = objective(r.dir.path(), 6, 0.05);
    let out = r.bin().args(["run", obj.to_str().unwrap()]).assert().success().get_output().stdout.clone();
    let out = String::from_utf8(out).unwrap();
    assert!(out.contains("exit read of the round-0 champion on the acceptance holdout: success_rate"), "{out}");
    assert!(out.contains("ACCEPTANCE_PASSED"), "{out}");
    assert!(out.contains("EXIT_TARGET_MET") && out.contains("its exit read on the acceptance holdout gives"), "{out}");

    let events = r.events();
    let acc = acceptances(&events);
    assert_eq!(acc.len(), 1, "read exactly once");
    let (id, champion_round, verdict) = acc[0];
    assert_eq!((champion_round, verdict), (0, AcceptanceVerdict::AcceptancePassed));
    let ledger = Ledger::open_read_only(&r.run_dir()).unwrap();
    let m = ledger.measurements().unwrap().into_iter().find(|m| m.id == id).unwrap();
    assert_eq!((m.acceptance_of, m.episodes, m.round), (Some(0), 50, 1), "signed as a holdout reading of round 0's champion, at round 1's boundary");
    assert!(m.signature.starts_with("hmac-sha256:"));
    let state = ledger.state().unwrap();
    let a = state.acceptance.clone().unwrap();
    assert_eq!((a.successes, a.episodes), (m.successes, 50));
    assert!(a.lower <= a.value && a.value <= a.upper && a.upper - a.lower > 0.1, "a 50-episode interval is wide: {a:?}");
    drop(ledger);
    r.replay_and_verify();
    r.bin().args(["report", r.run_dir().to_str().unwrap()]).assert().success();
    let md = std::fs::read_to_string(r.run_dir().join("report.md")).unwrap();
    assert!(md.contains(&format!("Exit read: ACCEPTANCE_PASSED, round-0 champion: {}", a.figure())), "{md}");
    assert!(std::fs::read_to_string(r.run_dir().join("report.html")).unwrap().contains("Decided by the exit read round-0 champion"));
}

#[test]
fn acceptance_failed_continues_and_each_champion_is_read_once() {
    let r = Run::new();
    let obj = objective(r.dir.path(), 5, 0.99);
    let out = r.bin().args(["run", obj.to_str().unwrap()]).assert().code(5).get_output().stdout.clone();
    let out = String::from_utf8(out).unwrap();
    assert!(out.contains("ACCEPTANCE_FAILED (the campaign continues)"), "{out}");
    assert!(out.contains("EXIT_BUDGET_SPENT"), "{out}");

    let ledger = Ledger::open_read_only(&r.run_dir()).unwrap();
    let champions: std::collections::BTreeSet<u64> = ledger
        .events()
        .unwrap()
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::PhaseCompleted { receipt } if receipt.phase.as_str() == "SCORE_APPLIED" && receipt.effect["champion_before"] != receipt.effect["champion_after"] => Some(receipt.round),
            _ => None,
        })
        .collect();
    drop(ledger);
    let acc = acceptances(&r.events());
    let tested: Vec<u64> = acc.iter().map(|a| a.1).collect();
    assert_eq!(tested, champions.iter().copied().collect::<Vec<_>>(), "one reading per champion, in order");
    assert!(acc.iter().all(|a| a.2 == AcceptanceVerdict::AcceptanceFailed));
    assert!(r.events().iter().any(|e| matches!(e, EventKind::PhaseCompleted { receipt } if receipt.round == 4)), "the run went on to its round budget");
    r.replay_and_verify();
}

#[test]
fn a_kill_mid_acceptance_resumes_to_one_reading() {
    let r = Run::new();
    let obj = objective(r.dir.path(), 6, 0.05);
    // Launches: round 0's ACT and MEASURE, then the acceptance evaluation: abort on the third.
    let status = r.bin().args(["run", obj.to_str().unwrap(), "--quiet"]).env("FAILPOINTS", "round.after_launch=2*off->return").output().unwrap().status;
    assert!(!status.success(), "the failpoint aborted the run");
    r.bin().args(["resume", r.run_dir().to_str().unwrap()]).assert().success().stdout(predicate::str::contains("EXIT_TARGET_MET"));
    let events = r.events();
    assert_eq!(acceptances(&events).len(), 1);
    assert!(events.iter().any(|e| matches!(e, EventKind::WaitAbandoned { .. })), "the killed generation's acceptance wait was abandoned");
    r.replay_and_verify();
}

#[test]
fn reads_of_the_holdout_outside_acceptance_are_refused_and_logged() {
    let r = Run::new();
    let obj = objective(r.dir.path(), 6, 0.05);
    r.bin().args(["run", obj.to_str().unwrap(), "--max-phases", "3"]).assert().success();
    let run = r.run_dir();
    let run_s = run.to_str().unwrap();
    // A tool call: refused before anything runs (no Python starts), and logged.
    let refused_call = |tool: &str, args: &str, why: &str| {
        r.bin().args(["tools", "call", tool, "--tools", TOOLS, "--run", run_s, "--args", args]).assert().code(1).stderr(predicate::str::contains(why));
    };
    refused_call("recorder", r#"{"tasks": ["push"], "episodes": 3, "seed_start": 2000010}"#, "seed 2000010 of task push is in the acceptance holdout");
    refused_call("policy", r#"{"checkpoint": "c.npz", "tasks": ["reach"], "seeds": {"start": 2000020, "count": 2}}"#, "seed 2000020 of task reach is in the acceptance holdout");
    // However the seed is written: 2000010.0 passes JSON Schema's `integer` and Python's int(),
    // so the host normalises it before the guard; a string is no seed at all.
    refused_call("recorder", r#"{"tasks": ["push"], "episodes": 3, "seed_start": 2000010.0}"#, "seed 2000010 of task push is in the acceptance holdout");
    refused_call("recorder", r#"{"tasks": ["push"], "episodes": 3, "seed_start": "2000010"}"#, "seed_start: \"2000010\" is not a seed; an episode seed is a non-negative integer");
    // The evaluation pool is the host's too: no tool call collects data on evaluation episodes.
    refused_call("policy", r#"{"checkpoint": "c.npz", "tasks": ["reach"], "seeds": [7.0]}"#, "seed 7 of task reach is an evaluation seed (seed_pools.evaluation 0..100000)");
    // A skill: its recorder call is refused the same way, and the skill fails.
    let input = r#"{"round": 1, "benchmark": "quick", "champion": null, "workdir": "scratch/round-1", "params": {"tasks": ["reach"], "episodes": 2, "steps": 10, "seed_start": 1999999}}"#;
    r.bin().args(["skill", "run", "collect-demos", "--skills", SKILLS, "--tools", TOOLS, "--run", run_s, "--input", input]).assert().code(1);
    let refused: Vec<(String, String)> = r
        .events()
        .into_iter()
        .filter_map(|e| match e {
            EventKind::ToolCallRefused { caller, reason, tool } if reason.contains("acceptance holdout") => Some((format!("{caller} {tool}"), reason)),
            _ => None,
        })
        .collect();
    assert_eq!(refused.len(), 4, "{refused:#?}");
    assert!(refused[3].0.starts_with("skill:collect-demos@sha256:") && refused[3].0.ends_with(" recorder"), "{refused:#?}");
    assert!(refused[3].1.contains("seed 2000000 of task reach"), "{refused:#?}");
    let evaluation = r.events().into_iter().filter(|e| matches!(e, EventKind::ToolCallRefused { reason, .. } if reason.contains("is an evaluation seed"))).count();
    assert_eq!(evaluation, 1, "the evaluation-pool read is logged too");
    // The run itself is untouched and finishes.
    r.bin().args(["resume", run_s, "--quiet"]).assert().success();
    r.replay_and_verify();
}

/// Editing the objective file after the run was created does not move the guard: `tools call
/// --run` and `skill run --run` guard by the objective the run bound (the run itself halts at its
/// next boundary when its file changed).
#[test]
fn an_edited_objective_file_does_not_unlock_the_holdout() {
    let r = Run::new();
    let obj = objective(r.dir.path(), 6, 0.05);
    r.bin().args(["run", obj.to_str().unwrap(), "--max-phases", "3"]).assert().success();
    let run = r.run_dir();
    let run_s = run.to_str().unwrap();
    let text = std::fs::read_to_string(&obj).unwrap();
    // Drop the `acceptance:` block (the example's commented-out one stays).
    let (head, rest) = text.split_once("\nacceptance:\n").unwrap();
    let tail = &rest[rest.find("  target: ").unwrap()..];
    let edited = format!("{head}\n{}", &tail[tail.find('\n').unwrap() + 1..]);
    assert!(!edited.contains("\nacceptance:\n") && edited.len() < text.len());
    std::fs::write(&obj, edited).unwrap();
    r.bin().args(["validate", obj.to_str().unwrap()]).assert().success();
    r.bin()
        .args(["tools", "call", "recorder", "--tools", TOOLS, "--run", run_s, "--args", r#"{"tasks": ["push"], "episodes": 3, "seed_start": 2000010}"#])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("seed 2000010 of task push is in the acceptance holdout"));
    let input = r#"{"round": 1, "benchmark": "quick", "champion": null, "workdir": "scratch/round-1", "params": {"tasks": ["reach"], "episodes": 2, "steps": 10, "seed_start": 1999999}}"#;
    r.bin().args(["skill", "run", "collect-demos", "--skills", SKILLS, "--tools", TOOLS, "--run", run_s, "--input", input]).assert().code(1);
    let refused = r.events().into_iter().filter(|e| matches!(e, EventKind::ToolCallRefused { reason, .. } if reason.contains("acceptance holdout"))).count();
    assert_eq!(refused, 2, "both reads were refused against the bound holdout");
    // Nor does a copy of the descriptors (one whose episode-seed marks could be edited out): a
    // call on the run uses the run's own tools folder.
    let copy = r.dir.path().join("my-tools");
    std::fs::create_dir_all(&copy).unwrap();
    std::fs::copy(Path::new(TOOLS).join("recorder.toml"), copy.join("recorder.toml")).unwrap();
    let elsewhere = copy.to_str().unwrap();
    r.bin()
        .args(["tools", "call", "recorder", "--tools", elsewhere, "--run", run_s, "--args", r#"{"tasks": ["push"], "episodes": 1, "seed_start": 100000}"#])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("uses the run's own tool descriptors"));
    r.bin()
        .args(["skill", "run", "collect-demos", "--skills", SKILLS, "--tools", elsewhere, "--run", run_s, "--input", input])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("uses the run's own tool descriptors"));
    // Leaving --tools out takes the run's folder.
    r.bin().args(["tools", "list", "--run", run_s]).assert().success().stdout(predicate::str::contains("recorder"));
}

/// The controller is handed the objective without its holdout.
#[test]
fn the_controller_never_sees_the_holdout() {
    use agentic_engine::round::{ActionSet, Controller, Engine, RoundContext};
    struct Spy(Vec<bool>);
    impl Controller for Spy {
        fn name(&self) -> String {
            "spy".into()
        }
        fn analyze(&mut self, ctx: &RoundContext<'_>) -> anyhow::Result<ActionSet> {
            self.0.push(ctx.objective.acceptance.is_some());
            agentic_robotics::autopilot::Autopilot::for_backend(ctx.objective.backend).analyze(ctx)
        }
    }
    let r = Run::new();
    let obj = objective(r.dir.path(), 3, 0.99);
    let (ledger, loaded) = agentic_robotics::campaign::create(&obj, None).unwrap();
    assert!(loaded.objective.acceptance.is_some());
    let (mut spy, mut backend) = (Spy(Vec::new()), agentic_engine::scripted::ScriptedBackend::default());
    let mut engine = Engine::start(ledger, loaded, &mut spy, &mut backend).unwrap();
    engine.run(None, |_, _| {}).unwrap();
    drop(engine);
    assert_eq!(spy.0, vec![false; 3], "three rounds analysed, none saw the holdout");
}
