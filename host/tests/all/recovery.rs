//! Recovery, fencing, immutability and locking through the library API.

use crate::common;

use agentic_engine::replay::{self, Snapshot};
use agentic_engine::round::{Engine, Phase, Wait};
use agentic_engine::scripted::ScriptedBackend;
use agentic_ledger::{EventKind, Ledger, LedgerError};
use agentic_objective::{self as objective, BackendKind};
use agentic_robotics::autopilot::Autopilot;
use agentic_robotics::campaign::{self, Outcome, RunOptions};

fn paused(n: u64) -> RunOptions {
    RunOptions { max_phases: Some(n), quiet: true }
}
fn to_exit() -> RunOptions {
    RunOptions { max_phases: None, quiet: true }
}

#[test]
fn a_late_completion_from_an_older_generation_is_refused_and_logged() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let (run, _) = campaign::run(&obj, None, &paused(2)).unwrap(); // BIND, ANALYZE done
    let loaded = objective::load(&obj).unwrap();

    // Generation 2 launches ACT's wait and dies before completing it.
    let (mut c, mut b) = (Autopilot::for_backend(BackendKind::Scripted), ScriptedBackend::default());
    let engine = Engine::start(Ledger::open(&run).unwrap(), loaded.clone(), &mut c, &mut b).unwrap();
    assert_eq!(engine.generation(), 2);
    let wait = engine.launch("act").unwrap();
    drop(engine);

    // Generation 3 abandons it at start; its completion, arriving late, is refused.
    let (mut c, mut b) = (Autopilot::for_backend(BackendKind::Scripted), ScriptedBackend::default());
    let engine = Engine::start(Ledger::open(&run).unwrap(), loaded.clone(), &mut c, &mut b).unwrap();
    let mut state = engine.ledger().state().unwrap();
    assert!(state.round.waits.is_empty(), "stale waits are closed at controller start");
    let err = engine.accept(&state, wait).unwrap_err().to_string();
    assert_eq!(err, format!("completion refused: wait {wait} is not open in round 0"));
    // A wait still open under an older generation is refused too.
    state.round.waits.insert(99, Wait { id: 99, generation: 1, purpose: "timer".into(), fanout: None });
    let err = engine.accept(&state, 99).unwrap_err().to_string();
    assert_eq!(err, "completion refused: wait 99 was launched by generation 1, the current generation is 3");

    let events = engine.ledger().events().unwrap();
    assert!(events.iter().any(|e| matches!(e.kind, EventKind::WaitAbandoned { wait: w, wait_generation: 2 } if w == wait)));
    assert_eq!(events.iter().filter(|e| matches!(e.kind, EventKind::StaleCompletionRefused { .. })).count(), 2);
    drop(engine);

    // The run still completes and replays.
    assert!(matches!(campaign::resume(&run, &to_exit()).unwrap(), Outcome::Exited(_)));
    let report = replay::check(&Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap()).unwrap();
    assert_eq!(report.rounds, 3);
    assert_eq!(report.generations, 4);
}

#[test]
fn a_changed_objective_halts_the_run_with_an_event() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let (run, _) = campaign::run(&obj, None, &paused(11)).unwrap(); // exactly round 0
    let original = std::fs::read(&obj).unwrap();
    std::fs::write(&obj, [original.as_slice(), b"\n# sneaky edit\n"].concat()).unwrap();
    let err = campaign::resume(&run, &to_exit()).unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("changed since the run bound it"), "{msg}");
    let ledger = Ledger::open_read_only(&run).unwrap();
    assert_eq!(ledger.state().unwrap().round.round, 1, "nothing advanced");
    assert!(ledger.events().unwrap().iter().any(|e| matches!(e.kind, EventKind::ObjectiveChanged { .. })));
    drop(ledger);
    // Restoring the exact bytes lets the run continue.
    std::fs::write(&obj, &original).unwrap();
    assert!(matches!(campaign::resume(&run, &to_exit()).unwrap(), Outcome::Exited(_)));
    replay::check(&Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap()).unwrap();
}

#[test]
fn a_second_controller_is_refused_by_the_lock() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    let (run, _) = campaign::run(&obj, None, &paused(3)).unwrap();
    let first = Ledger::open(&run).unwrap();
    match Ledger::open(&run) {
        Err(LedgerError::Locked(p)) => assert_eq!(p, run),
        other => panic!("expected the lock to refuse, got {:?}", other.map(|_| ())),
    }
    let err = campaign::resume(&run, &to_exit()).unwrap_err().to_string();
    assert!(err.contains("already being driven by another controller"), "{err}");
    drop(first);
    assert!(matches!(campaign::resume(&run, &to_exit()).unwrap(), Outcome::Exited(_)));
}

#[test]
fn resume_completes_the_first_missing_phase_after_every_phase() {
    // Stop after each possible phase count of a 2-round run; each resumed run must end in the
    // same state as an uninterrupted one.
    let golden_dir = tempfile::tempdir().unwrap();
    let (golden_run, _) = campaign::run(&common::objective(golden_dir.path(), 2), None, &to_exit()).unwrap();
    let golden = Ledger::open_read_only(&golden_run).unwrap().state().unwrap();
    let phases_per_run = 2 * Phase::ALL.len() as u64;
    for stop in 1..=phases_per_run {
        let dir = tempfile::tempdir().unwrap();
        let (run, outcome) = campaign::run(&common::objective(dir.path(), 2), None, &paused(stop)).unwrap();
        if outcome == Outcome::Paused {
            campaign::resume(&run, &to_exit()).unwrap();
        }
        let state = Ledger::open_read_only(&run).unwrap().state().unwrap();
        assert_eq!(state.champion, golden.champion, "stop after {stop}");
        assert_eq!((state.round.round, state.stagnation, state.episodes_spent), (golden.round.round, golden.stagnation, golden.episodes_spent));
        let rows = agentic_engine::notebook::read(&agentic_engine::notebook::of_run(&run).unwrap()).unwrap();
        assert_eq!(rows.len(), 2, "one notebook row per round (stop after {stop})");
    }
}

#[test]
fn an_objective_edited_at_a_round_boundary_is_caught_before_any_decision() {
    // The baseline meets this target, so the next step at the boundary would take the exit read
    // and exit: an edit made there must halt the run first, on every entry path that starts a
    // controller (run, resume, MCP round.run all go through Engine::start and Engine::step).
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let low = std::fs::read_to_string(&obj).unwrap().replace("target: 0.8", "target: 0.1").replace("exit_criterion: lower-bound", "exit_criterion: point");
    std::fs::write(&obj, &low).unwrap();
    let (run, _) = campaign::run(&obj, None, &paused(11)).unwrap(); // round 0 committed, at the boundary
    assert_eq!(Ledger::open_read_only(&run).unwrap().state().unwrap().round.round, 1);
    std::fs::write(&obj, low.replace("target: 0.1", "target: 0.05")).unwrap();
    let err = campaign::resume(&run, &to_exit()).unwrap_err();
    assert!(format!("{err:#}").contains("changed since the run bound it"), "{err:#}");
    let events = Ledger::open_read_only(&run).unwrap().events().unwrap();
    assert!(events.iter().any(|e| matches!(e.kind, EventKind::ObjectiveChanged { .. })));
    assert!(!events.iter().any(|e| matches!(e.kind, EventKind::AcceptanceMeasured { .. } | EventKind::Exited { .. })), "no exit read and no exit under an edited objective");
    replay::check(&Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap()).unwrap();
    // The run resumes with the exact bytes it bound (read from its artifacts), once the file matches.
    std::fs::write(&obj, &low).unwrap();
    assert!(matches!(campaign::resume(&run, &to_exit()).unwrap(), Outcome::Exited(_)));
    let loaded = campaign::bound_objective(&Ledger::open_read_only(&run).unwrap()).unwrap();
    assert_eq!(loaded.objective.target, 0.1);
    replay::check(&Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap()).unwrap();
}
