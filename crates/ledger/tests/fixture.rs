//! A ledger written by the host before the workspace split (format 1, `tests/fixtures/ledgers/
//! format-1-quick`: a two-round quick campaign on the scripted backend) still opens and decodes
//! table by table, value for value as it was written. The stored types moved between modules and
//! crates; their serde forms must not have moved with them.

use std::path::{Path, PathBuf};

use agentic_ledger::schema::{ExitReason, Phase};
use agentic_ledger::{Counter, EventKind, FORMAT_VERSION, Ledger};

fn fixture() -> PathBuf {
    // Opened read-only, but on a copy: a test never risks the committed bytes.
    let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/ledgers/format-1-quick");
    let dir = tempfile::tempdir().unwrap().keep();
    for name in ["ledger.redb", "ledger.tip"] {
        std::fs::copy(from.join(name), dir.join(name)).unwrap();
    }
    dir
}

#[test]
fn a_format_1_ledger_written_before_the_split_reads_value_for_value() {
    let dir = fixture();
    let ledger = Ledger::open_read_only(&dir).unwrap();
    assert!(!ledger.is_recovered_copy(), "the fixture was closed cleanly");

    let header = ledger.header().unwrap();
    assert_eq!(header.format_version, FORMAT_VERSION);
    assert_eq!(header.run_id, "run-3c5790972f56");
    assert_eq!(header.objective_digest, "sha256:c8e901e37bb8cb6da9eeb62f6bb37da14b6ae13611ce5476849d4500b4caa72c");

    let events = ledger.events().unwrap();
    assert_eq!(events.len(), 48);
    assert!(events.iter().enumerate().all(|(i, e)| e.seq == i as u64 && e.txn <= e.seq), "dense sequence, txn stamps");
    assert!(matches!(events[0].kind, EventKind::RunCreated { .. }));
    assert!(matches!(events.last().unwrap().kind, EventKind::Exited { .. }));

    let state = ledger.state().unwrap();
    assert_eq!(state.run_id, header.run_id);
    assert_eq!(state.exit.as_ref().map(|e| e.reason), Some(ExitReason::ExitBudgetSpent));
    let champion = state.champion.as_ref().unwrap();
    assert_eq!((champion.round, champion.successes, champion.episodes), (1, 153, 300));
    assert_eq!(champion.candidate_digest, "sha256:6fc0ab82333cc3932207a2bf59043243b1b2102f8e0299752c26c13b6352ae13");
    assert_eq!(state.episodes_spent, 700);
    assert_eq!(state.strategy_stats["continue-training"].promoted, 1);

    let receipts = ledger.receipts().unwrap();
    // Two committed rounds, each with a receipt for every phase.
    for round in [0, 1] {
        let phases: Vec<Phase> = receipts.iter().filter(|r| r.round == round).map(|r| r.phase).collect();
        assert_eq!(phases.len(), Phase::ALL.len(), "round {round}: {phases:?}");
        assert!(Phase::ALL.iter().all(|p| phases.contains(p)));
    }

    let measurements = ledger.measurements().unwrap();
    assert_eq!(measurements.len(), 7);
    assert!(measurements.iter().all(|m| m.owner == "host" && m.signature.starts_with("hmac-sha256:") && m.block.is_some()));
    assert_eq!(ledger.high_water(Counter::Measurement).unwrap(), 7);
    assert!(ledger.calls().unwrap().is_empty(), "the scripted backend calls no registry tool");
}

#[test]
fn every_event_of_the_fixture_reencodes_to_the_bytes_it_was_read_from() {
    // Decoding and encoding again is the identity on every stored event: no field was renamed,
    // dropped or defaulted by the move.
    let ledger = Ledger::open_read_only(&fixture()).unwrap();
    let exported = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/ledgers/format-1-quick/export.jsonl")).unwrap();
    let events = ledger.events().unwrap();
    assert_eq!(exported.lines().count(), events.len());
    for (line, event) in exported.lines().zip(&events) {
        assert_eq!(serde_json::to_string(event).unwrap(), line, "event {}", event.seq);
    }
    let state = ledger.state().unwrap();
    let again: agentic_ledger::schema::RunState = serde_json::from_str(&serde_json::to_string(&state).unwrap()).unwrap();
    assert_eq!(again, state);
}
