//! Tool quality is set only by a host measurement of the tool's artifact, inside
//! REGISTRATION_COMMITTED, and reads stale as soon as the artifact moves.

use crate::common;

use agentic_engine::replay::{self, Snapshot};
use agentic_engine::round::{Action, ActionSet, Controller, Engine, RoundContext};
use agentic_engine::scripted::ScriptedBackend;
use agentic_ledger::{EventKind, Ledger};
use agentic_robotics::campaign;
use agentic_tools::registry::{Status, derive_quality};

/// Baseline, then measure the `policy` tool directly.
struct EvaluateTool;

impl Controller for EvaluateTool {
    fn name(&self) -> String {
        "test-evaluate-tool".into()
    }
    fn analyze(&mut self, ctx: &RoundContext<'_>) -> anyhow::Result<ActionSet> {
        let class = if ctx.state.champion.is_none() { "baseline" } else { "evaluate-tool" };
        Ok(ActionSet { actions: vec![Action { skill: class.into(), tool: "policy".into(), params: serde_json::Value::Null }], strategy_class: class.into(), rationale: "test".into() })
    }
}

#[test]
fn a_direct_measurement_sets_quality_in_registration_committed() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    let (ledger, loaded) = campaign::create(&obj, None).unwrap();
    let run = loaded.run_dir.clone();
    let (mut c, mut b) = (EvaluateTool, ScriptedBackend::default());
    let mut engine = Engine::start(ledger, loaded, &mut c, &mut b).unwrap();
    engine.run(None, |_, _| {}).unwrap();
    let ledger = engine.into_ledger();

    let state = ledger.state().unwrap();
    let champion = state.champion.clone().unwrap();
    let q = ledger.quality_of("policy", "quick").unwrap().expect("the evaluate-tool round recorded quality");
    let m = ledger.measurements().unwrap().into_iter().find(|m| m.round == 1).unwrap();
    assert_eq!((q.measurement_id, q.round, q.successes, q.trials), (m.id, 1, m.successes, m.episodes));
    assert_eq!(q.artifact_digest, champion.candidate_digest, "bound to the artifact that earned it");
    let events = ledger.events().unwrap();
    let recorded = events.iter().find(|e| matches!(e.kind, EventKind::QualityRecorded { .. })).unwrap();
    assert!(events.iter().any(|e| e.txn == recorded.txn && matches!(&e.kind, EventKind::PhaseCompleted { receipt } if receipt.phase.as_str() == "REGISTRATION_COMMITTED")));

    // Derived at read time: measured on the champion's digest, then "retrained".
    let now = derive_quality(None, Some(&champion.candidate_digest), "quick", Some(&q), 0.1);
    assert_eq!(now.status, Status::Effective, "{}", now.note);
    let moved = derive_quality(None, Some("sha256:retrained"), "quick", Some(&q), 0.1);
    assert_eq!(moved.status, Status::Stale);
    assert!(moved.note.starts_with("not validated after retraining; previous rate"));
    // Another benchmark is untouched.
    assert_eq!(ledger.quality_of("policy", "mw10").unwrap(), None);

    drop(ledger);
    replay::check(&Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap()).unwrap();
}
