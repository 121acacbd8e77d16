//! Crash safety, proved by injection on the real binary.
//!
//! Every named boundary in `crash::BOUNDARIES` is hit in turn, at every pass of a scripted
//! campaign (`FAILPOINTS="<b>=<k>*off->return"` aborts on the (k+1)-th pass). Each crashed run is
//! resumed to its exit and compared with an uninterrupted golden run: zero lost effects, zero
//! duplicated effects, replay OK. A second test kills runs with SIGKILL at random instants.
//!
//! `CRASH_INJECTIONS=N` sizes the sweep (default: one full sweep of a 3-round campaign, a few
//! hundred injections); the ignored `paper_scale` test runs 14,000.

use crate::common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use agentic_core::crash::BOUNDARIES;
use agentic_engine::notebook;
use agentic_engine::replay::{self, Snapshot};
use agentic_engine::round::Phase;
use agentic_ledger::{EventKind, Ledger};

const BIN: &str = env!("CARGO_BIN_EXE_agentic-robot");

/// What a finished run did, per round: the facts that must match the golden run exactly.
#[derive(Debug, Clone, PartialEq)]
struct Outcome {
    rounds: Vec<(u64, String, String, u64)>, // (round, verdict, candidate digest, its successes in the deciding look)
    champion: Option<String>,
    episodes_spent: u64,
    /// Host measurements: one per look and arm, and one per exit read.
    measurements: u64,
}

/// Effect accounting for one finished run.
#[derive(Debug, Default)]
struct Tally {
    injections: u64,
    lost: u64,
    duplicated: u64,
}

fn write_objective(dir: &Path, rounds: u64, seed_start: u64) -> std::path::PathBuf {
    let text =
        agentic_objective::EXAMPLE.replace("max_rounds: 12", &format!("max_rounds: {rounds}")).replace("seeds: { start: 0, count: 50 }", &format!("seeds: {{ start: {seed_start}, count: 50 }}"));
    let path = dir.join("objective.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

fn run_cmd(args: &[&str], failpoints: Option<&str>) -> std::process::ExitStatus {
    let mut c = Command::new(BIN);
    c.args(args).arg("--quiet").stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null());
    match failpoints {
        Some(f) => c.env("FAILPOINTS", f),
        None => c.env_remove("FAILPOINTS"),
    };
    c.status().unwrap()
}

fn resume_to_exit(run: &Path) {
    for _ in 0..5 {
        if common::finished(&run_cmd(&["resume", run.to_str().unwrap()], None)) {
            return;
        }
    }
    panic!("resume of {} did not reach an exit", run.display());
}

/// Drives a crashed run to its exit: `resume` if the ledger exists, else the crash came before
/// the run existed and `run` starts it afresh.
fn finish(run: &Path, objective: &Path) {
    if run.join("ledger.redb").exists() {
        resume_to_exit(run);
    } else {
        assert!(common::finished(&run_cmd(&["run", objective.to_str().unwrap()], None)), "re-run after a crash before creation");
    }
}

/// Reads a finished run and counts lost/duplicated effects against `golden`.
fn audit(run: &Path, golden: &Outcome, tally: &mut Tally, what: &str) -> Outcome {
    let ledger = Ledger::open_read_only(run).unwrap_or_else(|e| panic!("{what}: {e}"));
    let snap = Snapshot::read(&ledger).unwrap();
    if let Err(v) = replay::check(&snap) {
        panic!("{what}: REPLAY VIOLATION: {v}");
    }
    let outcome = outcome_of(&snap);
    // Effects: one notebook row per committed round, under that round's commit key.
    let rows = notebook::read(&notebook::of_run(run).unwrap()).unwrap();
    let mut per_key: BTreeMap<String, u64> = BTreeMap::new();
    for r in rows.iter().filter_map(|r| r.commit_key.clone()) {
        *per_key.entry(r).or_default() += 1;
    }
    let keys: Vec<String> = snap.receipts.iter().filter(|r| r.phase == Phase::LedgerCommitted).map(|r| r.key.clone()).collect();
    for k in &keys {
        match per_key.get(k).copied().unwrap_or(0) {
            0 => tally.lost += 1,
            1 => {}
            n => tally.duplicated += n - 1,
        }
    }
    tally.duplicated += per_key.keys().filter(|k| !keys.contains(k)).count() as u64;
    // Ledger effects: the golden run's measurements (one per look and arm), and the same
    // per-round facts as the golden run.
    tally.duplicated += outcome.measurements.saturating_sub(golden.measurements);
    tally.lost += golden.measurements.saturating_sub(outcome.measurements);
    let missing = golden.rounds.iter().filter(|g| !outcome.rounds.contains(g)).count() as u64;
    tally.lost += missing;
    assert_eq!(&outcome, golden, "{what}: final state differs from the uninterrupted run");
    outcome
}

fn outcome_of(snap: &Snapshot) -> Outcome {
    let mut rounds = Vec::new();
    for r in snap.receipts.iter().filter(|r| r.phase == Phase::ScoreApplied) {
        let measure = snap.receipts.iter().find(|m| m.round == r.round && m.phase == Phase::Measure).expect("a MEASURE per round");
        let id = measure.effect["measurement"].as_u64().expect("the deciding look's reading");
        let m = snap.measurements.iter().find(|m| m.id == id).expect("the reading is recorded");
        rounds.push((r.round, r.effect["verdict"].as_str().unwrap().to_string(), m.candidate_digest.to_string(), m.successes));
    }
    rounds.sort();
    Outcome { rounds, champion: snap.state.champion.as_ref().map(|c| c.candidate_digest.to_string()), episodes_spent: snap.state.episodes_spent, measurements: snap.measurements.len() as u64 }
}

fn golden(rounds: u64, seed_start: u64) -> Outcome {
    let dir = tempfile::tempdir().unwrap();
    let obj = write_objective(dir.path(), rounds, seed_start);
    assert!(common::finished(&run_cmd(&["run", obj.to_str().unwrap()], None)));
    let snap = Snapshot::read(&Ledger::open_read_only(&common::run_dir(dir.path())).unwrap()).unwrap();
    outcome_of(&snap)
}

/// Injects a crash at every pass of every boundary (until `budget` injections).
fn sweep(rounds: u64, seed_start: u64, budget: u64, tally: &mut Tally) {
    let golden = golden(rounds, seed_start);
    for boundary in BOUNDARIES {
        for k in 0.. {
            if tally.injections >= budget {
                return;
            }
            let dir = tempfile::tempdir().unwrap();
            let obj = write_objective(dir.path(), rounds, seed_start);
            let run = common::run_dir(dir.path());
            let status = run_cmd(&["run", obj.to_str().unwrap()], Some(&format!("{boundary}={k}*off->return")));
            if common::finished(&status) {
                break; // the boundary is passed fewer than k+1 times in this campaign
            }
            assert_eq!(std::os::unix::process::ExitStatusExt::signal(&status), Some(6), "{boundary} pass {k}: expected an abort, got {status}");
            tally.injections += 1;
            finish(&run, &obj);
            audit(&run, &golden, tally, &format!("{boundary} pass {k}"));
        }
    }
}

fn budget() -> u64 {
    std::env::var("CRASH_INJECTIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(u64::MAX)
}

#[test]
fn a_crash_at_every_boundary_loses_and_duplicates_nothing() {
    let started = Instant::now();
    let mut tally = Tally::default();
    sweep(3, 0, budget(), &mut tally);
    eprintln!("crash sweep: {} injections, {} lost, {} duplicated, {:.1} s", tally.injections, tally.lost, tally.duplicated, started.elapsed().as_secs_f64());
    assert!(tally.injections >= 100 || budget() < 100, "the sweep hit only {} boundaries", tally.injections);
    assert_eq!((tally.lost, tally.duplicated), (0, 0));
}

#[test]
#[ignore = "paper scale: 14,000 injections, about 15 minutes here; run with --ignored"]
fn paper_scale() {
    let target = std::env::var("CRASH_INJECTIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(14_000);
    let mut tally = Tally::default();
    let mut seed_start = 0;
    while tally.injections < target {
        let before = tally.injections;
        sweep(12, seed_start, target, &mut tally);
        assert!(tally.injections > before, "a sweep injected nothing: is the binary built with --features failpoints?");
        seed_start += 1000;
    }
    eprintln!("paper-scale sweep: {} injections, {} lost, {} duplicated", tally.injections, tally.lost, tally.duplicated);
    assert_eq!((tally.lost, tally.duplicated), (0, 0));
}

#[test]
fn sigkill_at_random_instants_loses_and_duplicates_nothing() {
    let kills: u64 = std::env::var("SIGKILL_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(40);
    let golden = golden(6, 0);
    // Time an uninterrupted run so kill instants cover all of it.
    let dir = tempfile::tempdir().unwrap();
    let obj = write_objective(dir.path(), 6, 0);
    let t = Instant::now();
    assert!(common::finished(&run_cmd(&["run", obj.to_str().unwrap()], None)));
    let span_us = t.elapsed().as_micros() as u64;
    let mut rng = 0x9e3779b97f4a7c15u64;
    let mut tally = Tally::default();
    let mut landed = 0;
    for i in 0..kills {
        let dir = tempfile::tempdir().unwrap();
        let obj = write_objective(dir.path(), 6, 0);
        let run = common::run_dir(dir.path());
        let mut args = vec!["run".to_string(), obj.to_str().unwrap().to_string()];
        // Up to three kills per run: the first on `run`, later ones on `resume`.
        for _ in 0..3 {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let delay = Duration::from_micros((rng >> 33) % span_us.max(1));
            let mut child = Command::new(BIN).args(&args).arg("--quiet").stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
            std::thread::sleep(delay);
            let _ = child.kill();
            let status = child.wait().unwrap();
            if common::finished(&status) {
                break;
            }
            landed += 1;
            args = vec!["resume".to_string(), run.to_str().unwrap().to_string()];
            if !run.join("ledger.redb").exists() {
                args = vec!["run".to_string(), obj.to_str().unwrap().to_string()];
            }
        }
        finish(&run, &obj);
        audit(&run, &golden, &mut tally, &format!("sigkill run {i}"));
    }
    eprintln!("sigkill: {kills} runs, {landed} kills landed mid-run, {} lost, {} duplicated", tally.lost, tally.duplicated);
    assert!(landed > 0, "no kill landed inside a run");
    assert_eq!((tally.lost, tally.duplicated), (0, 0));
}

fn run_with_file_limit(args: &[&str], limit: u64) -> std::process::Output {
    let mut c = Command::new(BIN);
    c.args(args).env_remove("FAILPOINTS");
    common::output_with_file_limit(c, limit)
}

/// A full disk at any point of a campaign: the host stops with an error that says so (never a
/// panic or an abort, never "damaged"), a run that could not be created leaves nothing behind,
/// read-only commands still read it, and once there is space `resume` finishes it exactly as
/// the uninterrupted run, nothing lost or duplicated.
#[test]
fn a_full_disk_stops_the_run_cleanly_and_resume_loses_nothing() {
    let golden = golden(3, 0);
    let mut tally = Tally::default();
    let (mut at_creation, mut mid_run) = (0, 0);
    for limit in (8u64..).step_by(8).map(|k| k << 10) {
        let dir = tempfile::tempdir().unwrap();
        let obj = write_objective(dir.path(), 3, 0);
        let run = common::run_dir(dir.path());
        let out = run_with_file_limit(&["run", obj.to_str().unwrap(), "--quiet"], limit);
        if common::finished(&out.status) {
            break; // the whole campaign fits under this limit
        }
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "limit {limit}: {stderr}");
        assert!(!stderr.contains("panicked") && !stderr.contains("damaged"), "limit {limit}: {stderr}");
        if stderr.contains("no space to create the run's ledger") {
            at_creation += 1;
            assert!(!run.join("ledger.redb").exists() && !run.join("ledger.redb.creating").exists(), "limit {limit}: a failed creation left a file");
        } else {
            assert!(stderr.contains("ran out of space") && stderr.contains("agentic-robot resume"), "limit {limit}: {stderr}");
            mid_run += 1;
            Command::new(BIN).args(["status", run.to_str().unwrap()]).output().unwrap().status.success().then_some(()).expect("status reads a run stopped by a full disk");
        }
        tally.injections += 1;
        finish(&run, &obj);
        audit(&run, &golden, &mut tally, &format!("file limit {limit}"));
    }
    eprintln!("full disk: {} limits ({at_creation} at creation, {mid_run} mid-run), {} lost, {} duplicated", tally.injections, tally.lost, tally.duplicated);
    // A report that cannot be written leaves the last one whole and no temporary behind.
    let dir = tempfile::tempdir().unwrap();
    let obj = write_objective(dir.path(), 1, 0);
    let run = common::run_dir(dir.path());
    assert!(common::finished(&run_cmd(&["run", obj.to_str().unwrap()], None)));
    assert!(Command::new(BIN).args(["report", run.to_str().unwrap()]).output().unwrap().status.success());
    let report = std::fs::read(run.join("report.html")).unwrap();
    let out = run_with_file_limit(&["report", run.to_str().unwrap()], 1024);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("report.html"), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(run.join("report.html")).unwrap(), report);
    assert!(!run.join(".report.html.tmp").exists());
    assert!(at_creation > 0 && mid_run > 5, "the sweep must hit creation and the run ({at_creation}, {mid_run})");
    assert_eq!((tally.lost, tally.duplicated), (0, 0));
}

/// A kill during MEASURE once two of a reading's four shards are durable (the host aborts as the
/// third arrives, before its transaction): resume evaluates only the two missing shards, and
/// replay and verify pass.
#[test]
fn a_kill_during_measure_resumes_only_the_missing_shards() {
    let dir = tempfile::tempdir().unwrap();
    let obj = crate::fanout::objective(dir.path(), 4, "{ workers: 1, shards: 4 }");
    let run = dir.path().join("runs/mw");
    let status = run_cmd(&["run", obj.to_str().unwrap()], Some("fanout.before_offer=2*off->return"));
    assert_eq!(std::os::unix::process::ExitStatusExt::signal(&status), Some(6), "expected the injected abort, got {status}");
    let before = crate::fanout::accepted(&run);
    assert_eq!(before.iter().map(|p| p.token.shard).collect::<Vec<_>>(), vec![0, 1], "two shards were durable before the kill");
    assert!(common::finished(&run_cmd(&["resume", run.to_str().unwrap()], None)));
    let events = agentic_ledger::Ledger::open_read_only(&run).unwrap().events().unwrap();
    let dead = before[0].token.generation;
    // Every result that arrived after the kill, accepted or refused: each is one evaluation.
    let arrivals: Vec<(u32, u64)> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::PartialAccepted { partial } if partial.token.generation > dead => Some((partial.token.shard, partial.token.generation)),
            EventKind::PartialRefused { token, .. } if token.generation > dead => Some((token.shard, token.generation)),
            _ => None,
        })
        .collect();
    assert_eq!(arrivals.iter().map(|a| a.0).collect::<Vec<_>>(), vec![2, 3], "resume evaluated only the missing shards: {arrivals:?}");
    assert!(Command::new(BIN).args(["replay", run.to_str().unwrap()]).status().unwrap().success());
    assert!(Command::new(BIN).args(["verify", run.to_str().unwrap()]).status().unwrap().success());
}
