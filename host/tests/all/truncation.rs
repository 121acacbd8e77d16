//! A ledger file cut short at any byte offset of its last transaction either opens with every
//! committed round intact (redb's repair) or fails with a clear error; it never opens silently
//! missing a committed round.
//!
//! `TRUNCATE_STRIDE=1` tries every offset (the default samples so the test takes seconds).

use crate::common;

use agentic_engine::round::Phase;
use agentic_ledger::{LEDGER_FILE, Ledger, LedgerError, TIP_FILE};
use agentic_robotics::campaign::{self, RunOptions};

#[test]
fn truncation_at_every_offset_of_the_last_transaction_never_loses_a_committed_round() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    // Stop just before round 1's ROUND_ADVANCED, snapshot, then commit exactly that transaction.
    let run = stop_before(&obj, |s| s.round.round == 1 && s.round.completed == Some(Phase::LedgerCommitted));
    let before = std::fs::read(run.join(LEDGER_FILE)).unwrap();
    campaign::resume(&run, &RunOptions { max_phases: Some(1), quiet: true }).unwrap();
    let after = std::fs::read(run.join(LEDGER_FILE)).unwrap();
    let tip = std::fs::read(run.join(TIP_FILE)).unwrap();
    let committed = Ledger::open_read_only(&run).unwrap().state().unwrap();
    assert_eq!(committed.round.round, 2, "round 1 is committed");

    let first_changed = before.iter().zip(&after).position(|(a, b)| a != b).unwrap_or(before.len().min(after.len()));
    let offsets = first_changed..after.len();
    let stride: usize = std::env::var("TRUNCATE_STRIDE").ok().and_then(|v| v.parse().ok()).unwrap_or_else(|| (offsets.len() / 1500).max(1));
    let (mut opened, mut refused) = (0, 0);
    let mut reasons = std::collections::BTreeMap::<String, u32>::new();
    for cut in offsets.clone().step_by(stride) {
        let case = tempfile::tempdir().unwrap();
        std::fs::write(case.path().join(LEDGER_FILE), &after[..cut]).unwrap();
        std::fs::write(case.path().join(TIP_FILE), &tip).unwrap();
        match Ledger::open(case.path()).and_then(|l| l.state()) {
            Ok(state) => {
                assert_eq!(state, committed, "cut at {cut}: opened but the committed state differs");
                opened += 1;
            }
            Err(LedgerError::Damaged { reason, .. }) => {
                assert!(!reason.is_empty());
                *reasons.entry(reason.chars().take(60).collect()).or_default() += 1;
                refused += 1;
            }
            Err(LedgerError::LostCommits { found, .. }) => {
                assert!(!found.is_empty());
                refused += 1;
            }
            Err(other) => panic!("cut at {cut}: unclear error {other}"),
        }
    }
    eprintln!(
        "truncation: last transaction spans bytes {}..{} of {}; tried {} cuts (stride {stride}): {opened} opened intact, {refused} refused clearly",
        offsets.start,
        offsets.end,
        after.len(),
        opened + refused
    );
    eprintln!("refusal reasons: {reasons:#?}");
    assert!(opened + refused > 0);
}

#[test]
fn a_ledger_rolled_back_behind_its_tip_witness_is_refused() {
    // The failure redb's repair cannot see: the file is a valid older ledger (a restored backup,
    // a lost write-back cache) but a round had been committed. The tip witness catches it.
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let run = stop_before(&obj, |s| s.round.round == 1 && s.round.completed.is_none());
    let older = std::fs::read(run.join(LEDGER_FILE)).unwrap();
    while Ledger::open_read_only(&run).unwrap().state().unwrap().round.round < 2 {
        campaign::resume(&run, &RunOptions { max_phases: Some(1), quiet: true }).unwrap();
    }
    std::fs::write(run.join(LEDGER_FILE), &older).unwrap();
    match Ledger::open(&run) {
        Err(e @ LedgerError::LostCommits { .. }) => assert!(e.to_string().contains("lost committed transactions"), "{e}"),
        other => panic!("expected LostCommits, got {:?}", other.map(|_| ())),
    }
}

/// Starts the objective's run and steps it (one phase or look at a time) until `at` holds.
fn stop_before(obj: &std::path::Path, at: impl Fn(&agentic_engine::round::RunState) -> bool) -> std::path::PathBuf {
    let (run, _) = campaign::run(obj, None, &RunOptions { max_phases: Some(1), quiet: true }).unwrap();
    while !at(&Ledger::open_read_only(&run).unwrap().state().unwrap()) {
        campaign::resume(&run, &RunOptions { max_phases: Some(1), quiet: true }).unwrap();
    }
    run
}
