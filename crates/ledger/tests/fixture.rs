//! A ledger written by the host before the workspace split (format 1, `tests/fixtures/ledgers/
//! format-1-quick`: a two-round quick campaign on the scripted backend) still opens and decodes
//! table by table, value for value as it was written. The stored types moved between modules and
//! crates; their serde forms must not have moved with them.

use std::path::{Path, PathBuf};

use agentic_ledger::schema::{ExitReason, Phase, RunState};
use agentic_ledger::{Counter, Event, EventKind, Ledger, MeasurementRecord, Receipt};
use redb::{ReadableDatabase, ReadableTable, TableDefinition};
use serde::de::DeserializeOwned;

fn from() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/ledgers/format-1-quick")
}

/// A copy of the fixture's run folder: a test never risks the committed bytes.
fn fixture() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for name in ["ledger.redb", "ledger.tip"] {
        std::fs::copy(from().join(name), dir.path().join(name)).unwrap();
    }
    dir
}

#[test]
fn a_format_1_ledger_written_before_the_split_reads_value_for_value() {
    let dir = fixture();
    let ledger = Ledger::open_read_only(dir.path()).unwrap();
    assert!(!ledger.is_recovered_copy(), "the fixture was closed cleanly");

    let header = ledger.header().unwrap();
    assert_eq!(header.format_version, 1, "the format this fixture was written in");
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

/// Every stored value of a table as (key, bytes), read with redb itself, not the ledger's code.
fn raw<K: redb::Key + 'static>(db: &redb::Database, table: TableDefinition<K, &[u8]>) -> Vec<Vec<u8>> {
    let txn = db.begin_read().unwrap();
    let t = txn.open_table(table).unwrap();
    t.iter().unwrap().map(|row| row.unwrap().1.value().to_vec()).collect()
}

/// Decoding each stored value into today's type and encoding it again gives back the exact bytes.
fn reencodes<T: DeserializeOwned + serde::Serialize>(what: &str, stored: &[Vec<u8>]) {
    assert!(!stored.is_empty(), "{what}: the fixture has values");
    for (i, bytes) in stored.iter().enumerate() {
        let value: T = serde_json::from_slice(bytes).unwrap_or_else(|e| panic!("{what} #{i} no longer decodes: {e}"));
        assert_eq!(String::from_utf8(serde_json::to_vec(&value).unwrap()).unwrap(), String::from_utf8(bytes.clone()).unwrap(), "{what} #{i}");
    }
}

#[test]
fn every_stored_value_reencodes_to_the_bytes_it_was_written_as() {
    // A renamed, dropped or newly defaulted field in any stored type changes these bytes.
    let dir = fixture();
    let db = redb::Database::open(dir.path().join("ledger.redb")).unwrap();
    reencodes::<Event>("event", &raw(&db, TableDefinition::<u64, &[u8]>::new("events")));
    reencodes::<RunState>("state", &raw(&db, TableDefinition::<&str, &[u8]>::new("state")));
    reencodes::<Receipt>("receipt", &raw(&db, TableDefinition::<(&str, &str), &[u8]>::new("receipts")));
    reencodes::<MeasurementRecord>("measurement", &raw(&db, TableDefinition::<u64, &[u8]>::new("measurements")));
}
