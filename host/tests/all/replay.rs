//! Replay: each test breaks one thing in an honest ledger's snapshot and asserts the exact
//! violation. (An integration test because the honest ledger comes from a real campaign.)

use agentic_engine::replay::{Invariant, Snapshot, Violation, check};
use agentic_engine::round::{Phase, RunState};
use agentic_gate::Verdict;
use agentic_ledger::{Event, EventKind, ExitReason, Ledger, QualityRecord, Receipt};
use agentic_robotics::campaign::{self, Outcome, RunOptions};

/// An honest run: interrupted once (two generations), resumed to its exit.
fn honest() -> (tempfile::TempDir, Snapshot) {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("objective.yaml");
    std::fs::write(&obj, agentic_objective::EXAMPLE.replace("max_rounds: 12", "max_rounds: 4")).unwrap();
    let quiet = RunOptions { max_phases: Some(17), quiet: true };
    let (run, outcome) = campaign::run(&obj, None, &quiet).unwrap();
    assert_eq!(outcome, Outcome::Paused);
    let outcome = campaign::resume(&run, &RunOptions { max_phases: None, quiet: true }).unwrap();
    assert!(matches!(outcome, Outcome::Exited(_)));
    let snap = Snapshot::read(&Ledger::open_read_only(&run).unwrap()).unwrap();
    (dir, snap)
}

fn violation(s: &Snapshot) -> Violation {
    check(s).expect_err("the tampered ledger must not replay")
}

fn seq_of(s: &Snapshot, pred: impl Fn(&Event) -> bool) -> usize {
    s.events.iter().position(pred).expect("event present")
}

fn phase_seq(s: &Snapshot, round: u64, phase: Phase) -> usize {
    seq_of(s, |e| e.round == round && matches!(&e.kind, EventKind::PhaseCompleted { receipt } if receipt.phase == phase))
}

/// Edits a receipt in its event and in the receipts table alike (a consistent forgery).
fn edit_receipt(s: &mut Snapshot, seq: usize, f: impl Fn(&mut Receipt)) {
    let EventKind::PhaseCompleted { receipt } = &mut s.events[seq].kind else { panic!("not a phase event") };
    let old = receipt.clone();
    f(receipt);
    let new = receipt.clone();
    let stored = s.receipts.iter_mut().find(|r| **r == old).expect("stored receipt");
    *stored = new;
}

/// Removes an event and renumbers the rest so only the intended invariant breaks.
pub(crate) fn remove_event(s: &mut Snapshot, seq: usize) {
    s.events.remove(seq);
    for (i, e) in s.events.iter_mut().enumerate() {
        e.seq = i as u64;
    }
}

#[test]
fn an_honest_interrupted_run_replays() {
    let (_d, s) = honest();
    let r = check(&s).unwrap();
    assert_eq!(r.rounds, 4);
    assert_eq!(r.generations, 2);
    // Every look after the baseline reads both arms on a fresh block.
    let looks = s.events.iter().filter(|e| matches!(e.kind, EventKind::LookRecorded { .. })).count() as u64;
    assert_eq!(r.measurements, s.measurements.len() as u64);
    assert_eq!(r.measurements, 2 * looks - 1);
    assert!(looks > r.rounds, "some comparison took more than one look: {looks} looks in {} rounds", r.rounds);
}

#[test]
fn objective_digest_must_stay_constant() {
    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 2, Phase::Bind);
    edit_receipt(&mut s, seq, |r| r.effect["objective_digest"] = "sha256:other".into());
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::ObjectiveImmutability);
    assert_eq!(v.at, format!("event {seq} (round 2)"));
    assert!(v.what.starts_with("BIND ran against objective \"sha256:other\""), "{}", v.what);
}

#[test]
fn phases_must_come_in_order() {
    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 1, Phase::Analyze);
    edit_receipt(&mut s, seq, |r| r.phase = Phase::Act);
    let v = violation(&s);
    assert_eq!((v.invariant, v.what.as_str()), (Invariant::VerifiedTransitions, "ACT completed where ANALYZE was next"));
}

#[test]
fn receipts_are_frozen_and_never_without_their_event() {
    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 1, Phase::ScoreApplied);
    let EventKind::PhaseCompleted { receipt } = &s.events[seq].kind else { unreachable!() };
    let key = receipt.key.clone();
    s.receipts.iter_mut().find(|r| r.key == key && r.phase == Phase::ScoreApplied).unwrap().effect["stagnation_after"] = 9.into();
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::LogBeforeAdvance);
    assert_eq!(v.what, format!("receipt ({key}, SCORE_APPLIED) differs from the receipt its event logged (receipts are frozen)"));

    let (_d, mut s) = honest();
    let mut extra = s.receipts[0].clone();
    extra.key = "round-99".into();
    s.receipts.push(extra.clone());
    let v = violation(&s);
    assert_eq!(v.at, "receipts table");
    assert_eq!(v.what, format!("receipt (round-99, {}) has no PhaseCompleted event", extra.phase.as_str()));
}

#[test]
fn commit_keys_rederive_and_key_every_commit_phase() {
    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 2, Phase::ReadyToScore);
    edit_receipt(&mut s, seq, |r| r.effect["material"]["target"] = 0.5.into());
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::CommitKeyedEffects);
    assert!(v.what.contains("does not re-derive from its material"), "{}", v.what);

    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 1, Phase::CleanupComplete);
    edit_receipt(&mut s, seq, |r| r.key = "sha256:forged".into());
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::CommitKeyedEffects);
    assert!(v.what.starts_with("CLEANUP_COMPLETE receipt keyed sha256:forged"), "{}", v.what);
}

#[test]
fn generations_never_repeat_and_stale_writers_are_caught() {
    let (_d, mut s) = honest();
    let second = s.events.iter().enumerate().filter(|(_, e)| matches!(e.kind, EventKind::ControllerStarted { .. })).nth(1).unwrap().0;
    s.events[second].generation = 1;
    let v = violation(&s);
    assert_eq!((v.invariant, v.what.as_str()), (Invariant::GenerationScopedWakeups, "controller generation 1 reused or decreased (previous 1)"));

    let (_d, mut s) = honest();
    let late = s.events.len() - 3;
    s.events[late].generation = 1;
    let v = violation(&s);
    assert_eq!(v.what, "written by generation 1 while generation 2 is current");
}

#[test]
fn high_water_marks_cover_what_the_log_used() {
    let (_d, mut s) = honest();
    s.high_water.insert("measurement", 1);
    let v = violation(&s);
    assert_eq!(v.at, "high_water table");
    assert_eq!(v.what, format!("measurement high-water mark 1 is below the {} the log used", s.measurements.len()));
}

#[test]
fn a_wait_completes_in_its_phase_transaction() {
    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 1, Phase::Act);
    let completion = seq_of(&s, |e| e.round == 1 && matches!(e.kind, EventKind::WaitCompleted { .. }));
    s.events[completion].txn = 0;
    let v = violation(&s);
    assert_eq!(v.at, format!("event {seq} (round 1)"));
    assert_eq!(v.what, "ACT committed without its wait's completion in the same transaction");
}

#[test]
fn a_round_starts_only_after_round_advanced_with_clean_maps() {
    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 1, Phase::RoundAdvanced);
    edit_receipt(&mut s, seq, |r| r.effect["open_waits"] = 1.into());
    assert!(violation(&s).what.starts_with("ROUND_ADVANCED with open waits"));

    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 1, Phase::RoundAdvanced);
    s.receipts.retain(|r| !(r.round == 1 && r.phase == Phase::RoundAdvanced));
    remove_event(&mut s, seq);
    let v = violation(&s);
    assert_eq!((v.invariant, v.what.as_str()), (Invariant::VerifiedTransitions, "event for round 2 while round 1 is in flight"));
}

#[test]
fn measurement_is_the_hosts() {
    let (_d, mut s) = honest();
    let seq = seq_of(&s, |e| e.round == 2 && matches!(e.kind, EventKind::MeasurementRecorded { .. }));
    if let EventKind::MeasurementRecorded { owner, .. } = &mut s.events[seq].kind {
        *owner = "skill:continue-training".into();
    }
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::ControllerOwnedMeasurement);
    assert!(v.what.contains("owned by \"skill:continue-training\""));

    let (_d, mut s) = honest();
    let seq = phase_seq(&s, 2, Phase::Score);
    edit_receipt(&mut s, seq, |r| r.effect["score"]["value"] = 0.99.into());
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::ControllerOwnedMeasurement);
    assert!(v.what.starts_with("SCORE used value Some(0.99)"), "{}", v.what);
}

#[test]
fn the_champion_moves_only_on_a_promoting_verdict() {
    let (_d, mut s) = honest();
    // Find a round whose verdict did not promote and claim the champion moved.
    let round = (1..4)
        .find(|&r| {
            let seq = phase_seq(&s, r, Phase::ScoreApplied);
            let EventKind::PhaseCompleted { receipt } = &s.events[seq].kind else { unreachable!() };
            receipt.effect["champion_before"] == receipt.effect["champion_after"]
        })
        .expect("the scripted run has a non-promoting round");
    let seq = phase_seq(&s, round, Phase::ScoreApplied);
    edit_receipt(&mut s, seq, |r| r.effect["champion_after"] = "sha256:usurper".into());
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::VerifiedTransitions);
    assert!(v.what.starts_with("champion moved to sha256:usurper"), "{}", v.what);
}

#[test]
fn exits_are_justified_and_final() {
    let (_d, mut s) = honest();
    let last = s.events.len() - 1;
    let EventKind::Exited { reason, .. } = &mut s.events[last].kind else { panic!("run ends with its exit") };
    *reason = ExitReason::ExitTargetMet;
    s.state.exit.as_mut().unwrap().reason = ExitReason::ExitTargetMet;
    let v = violation(&s);
    assert_eq!((v.invariant, v.what.as_str()), (Invariant::ExitOnlyTermination, "EXIT_TARGET_MET but the ledger does not satisfy that exit condition"));

    let (_d, mut s) = honest();
    let mut after = s.events[s.events.len() - 2].clone();
    after.seq = s.events.len() as u64;
    s.events.push(after);
    assert_eq!(violation(&s).what, "event after the run exited (EXIT_BUDGET_SPENT)");
}

#[test]
fn the_state_table_never_runs_ahead_of_the_log() {
    let (_d, mut s) = honest();
    s.state.round.round = 99;
    let v = violation(&s);
    assert_eq!((v.invariant, v.at.as_str()), (Invariant::LogBeforeAdvance, "state table"));
}

#[test]
fn quality_must_cite_a_host_measurement() {
    let (_d, mut s) = honest();
    s.quality.push(QualityRecord { tool: "trainer".into(), benchmark: "quick".into(), successes: 9, trials: 10, artifact_digest: "sha256:x".into(), measurement_id: 77, round: 1 });
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::MeasuredQuality);
    assert_eq!(v.what, "quality of trainer on quick cites measurement 77, which the host never recorded");
}

#[test]
fn the_log_is_dense() {
    let (_d, mut s) = honest();
    s.events.remove(5);
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::AppendOnlyLog);
    assert_eq!(v.what, "sequence number 6 where 5 was expected; the log has a gap or a rewrite");
}

#[test]
fn skill_lifecycles_move_only_on_committed_evidence() {
    let (_d, s) = honest();
    let seq = seq_of(&s, |e| matches!(e.kind, EventKind::SkillLifecycleChanged { .. }));
    check(&s).unwrap();
    let mut forged = s.clone();
    if let EventKind::SkillLifecycleChanged { improving, .. } = &mut forged.events[seq].kind {
        *improving = 3;
    }
    let v = violation(&forged);
    assert_eq!(v.invariant, Invariant::VerifiedTransitions);
    assert!(v.what.contains("but the committed verdicts give 2/3"), "{}", v.what);
    let mut early = s.clone();
    if let EventKind::SkillLifecycleChanged { to, .. } = &mut early.events[seq].kind {
        *to = agentic_library::Lifecycle::Deprecated;
    }
    assert!(violation(&early).what.contains("the rule gives validated"));
}

/// The last look event of the first round that compared, as (seq, its progress).
fn last_look(s: &Snapshot) -> usize {
    let round = s.events.iter().find_map(|e| matches!(&e.kind, EventKind::LookRecorded { champion: Some(_), .. }).then_some(e.round)).expect("a compared look");
    s.events.iter().rposition(|e| e.round == round && matches!(e.kind, EventKind::LookRecorded { .. })).unwrap()
}

#[test]
fn every_verdict_is_rederived_from_the_recorded_pairs() {
    let (_d, s) = honest();
    // A forged decision in a look: the rule re-run on the pairs disagrees.
    let mut forged = s.clone();
    let seq = last_look(&forged);
    if let EventKind::LookRecorded { progress: Some(p), .. } = &mut forged.events[seq].kind {
        p.decision = Some(match p.decision {
            Some(Verdict::Progress) => Verdict::Regression,
            _ => Verdict::Progress,
        });
    }
    let v = violation(&forged);
    assert_eq!(v.invariant, Invariant::VerifiedTransitions);
    assert!(v.what.contains("the rule re-run on the recorded pairs gives"), "{}", v.what);
    // Swapping two pairs' arms keeps the count of episodes but not the readings' successes.
    let mut swapped = s.clone();
    if let EventKind::LookRecorded { pairs, .. } = &mut swapped.events[seq].kind {
        let flipped: String = pairs
            .chars()
            .map(|c| match c {
                '1' => '2',
                '2' => '1',
                c => c,
            })
            .collect();
        *pairs = flipped;
    }
    let v = violation(&swapped);
    assert!(v.what.contains("the pairs give") || v.what.contains("the rule re-run"), "{}", v.what);
    // A SCORE that spends more alpha than its place in the campaign allows.
    let mut greedy = s.clone();
    let score = phase_seq(&greedy, greedy.events[seq].round, Phase::Score);
    edit_receipt(&mut greedy, score, |r| r.effect["score"]["detail"]["alpha"] = 0.05.into());
    let v = violation(&greedy);
    assert!(v.what.contains("SCORE spent alpha 0.05"), "{}", v.what);
}

#[test]
fn a_look_takes_the_next_fresh_block_and_names_the_readings_of_its_transaction() {
    let (_d, s) = honest();
    let seq = last_look(&s);
    let mut reused = s.clone();
    if let EventKind::LookRecorded { block, .. } = &mut reused.events[seq].kind {
        *block -= 1;
    }
    assert!(violation(&reused).what.contains("expected look"), "{}", violation(&reused).what);
    let mut other = s.clone();
    if let EventKind::LookRecorded { candidate, .. } = &mut other.events[seq].kind {
        *candidate += 100;
    }
    assert!(violation(&other).what.contains("its transaction logged"), "{}", violation(&other).what);
}

#[test]
fn an_error_verdict_needs_a_measurement_that_failed() {
    // Recording a comparison as ERROR would skip its alpha and hand the next one a larger share.
    let (_d, mut s) = honest();
    let seq = last_look(&s);
    let score = phase_seq(&s, s.events[seq].round, Phase::Score);
    edit_receipt(&mut s, score, |r| r.effect["score"]["verdict"] = "ERROR".into());
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::VerifiedTransitions);
    assert!(v.what.starts_with("SCORE ERROR where the recorded looks decide"), "{}", v.what);
}

#[test]
fn a_skipped_measure_needs_a_failed_act() {
    // Claiming ACT failed would let a round skip its looks (and its alpha) while its candidate
    // exists; a MEASURE that skips without a failed ACT is caught the same way.
    let (_d, mut s) = honest();
    let round = s.events[last_look(&s)].round;
    let measure = phase_seq(&s, round, Phase::Measure);
    edit_receipt(&mut s, measure, |r| r.effect = serde_json::json!({ "looks": 0, "skipped": "ACT produced no candidate", "act_error": { "class": "backend", "message": "x" }, "owner": "host" }));
    let v = violation(&s);
    assert!(v.what.contains("MEASURE skipped although ACT produced a candidate") || v.what.contains("without its wait"), "{}", v.what);
}

#[test]
fn the_gate_counters_in_the_state_follow_the_log() {
    for edit in [|st: &mut RunState| st.episodes_spent -= 100, |st: &mut RunState| st.alpha_spent = 0.0, |st: &mut RunState| st.blocks_used -= 1] {
        let (_d, mut s) = honest();
        edit(&mut s.state);
        let v = violation(&s);
        assert_eq!((v.invariant, v.at.as_str()), (Invariant::LogBeforeAdvance, "state table"), "{}", v.what);
    }
}

#[test]
fn the_recorded_objective_is_the_one_the_run_bound() {
    // Raising alpha in RunCreated would let every verdict be re-derived at a laxer level.
    let (_d, mut s) = honest();
    let EventKind::RunCreated { objective, .. } = &mut s.events[0].kind else { panic!("the log starts with RunCreated") };
    objective["gate"]["alpha"] = 0.5.into();
    let v = violation(&s);
    assert_eq!((v.invariant, v.what.as_str()), (Invariant::ObjectiveImmutability, "RunCreated's objective differs from the objective bytes the run bound"));
    let (_d, mut s) = honest();
    s.bound_objective = None;
    assert!(violation(&s).what.contains("bound objective bytes are missing"));
}

/// Fan-out: every counted partial carried the open wait's token and filled an empty shard, every
/// refusal was right, and a reading holds exactly the episodes and successes of its shards.
#[test]
fn counted_partials_carried_the_open_waits_token() {
    let (_d, honest) = honest();
    let first = seq_of(&honest, |e| matches!(e.kind, EventKind::PartialAccepted { .. }));
    let partial = |s: &mut Snapshot| match &mut s.events[first].kind {
        EventKind::PartialAccepted { partial } => partial.clone(),
        _ => unreachable!(),
    };

    let mut s = honest.clone();
    if let EventKind::PartialAccepted { partial } = &mut s.events[first].kind {
        partial.token.generation += 7;
    }
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::GenerationScopedWakeups, "{v}");
    assert!(v.what.starts_with("a partial was counted that the fence refuses: wait"), "{v}");

    // The same shard counted twice.
    let mut s = honest.clone();
    let dup = s.events[first].clone();
    s.events.insert(first + 1, dup);
    for (i, e) in s.events.iter_mut().enumerate() {
        e.seq = i as u64;
    }
    let v = violation(&s);
    assert!(v.what.ends_with("was already filled"), "{v}");

    // A shard's count that the reading does not hold.
    let mut s = honest.clone();
    if let EventKind::PartialAccepted { partial } = &mut s.events[first].kind {
        partial.successes += 1;
    }
    let v = violation(&s);
    assert_eq!(v.invariant, Invariant::ControllerOwnedMeasurement, "{v}");
    assert!(v.what.contains("counted shards hold"), "{v}");

    // A partial with the open wait's token, refused.
    let mut s = honest.clone();
    let p = partial(&mut s);
    s.events[first].kind = EventKind::PartialRefused { token: p.token, plan: p.plan, reason: "forged".into() };
    let v = violation(&s);
    assert!(v.what.contains("was refused although it carried that wait's token"), "{v}");
}
