//! `agentic-robot verify RUN`: re-derive every measurement from the artifacts, check every
//! signature.
//!
//! Replay checks that the log is a legal history; verify checks that each number in it is the
//! one the evidence gives. For every record in the measurements table it (1) finds the
//! `measurement_recorded` event that wrote it, whose round is the one the signature must
//! cover; (2) checks the HMAC under this installation's key with this run's id and objective;
//! (3) re-reads the evidence artifact, re-parses it against the episodes of the block it names
//! (or the holdout's) and recomputes the outcomes digest, success count and metric; (4) checks
//! that the checkpoint artifact exists, hashes to the recorded digest and is an ACT candidate of
//! that round or an earlier one (a look re-reads the champion); (5) where the objective names a
//! registry evaluator, checks that its descriptor still hashes to the digest the measurement was
//! taken with. Then, for every `look_recorded` event, it re-derives the look's pairs from the two
//! readings' evidence in the block's committed order (`measure::look_order`), so the pairs replay
//! re-ran the gate on are the ones the signed evidence gives.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::{block_episodes, look_order, outcomes_digest, parse_episodes, signing::Key, successes};
use agentic_core::artifacts::ArtifactStore;
use agentic_ledger::schema::Phase;
use agentic_ledger::{EventKind, Ledger, MeasurementRecord};
use agentic_objective::{Evaluator, Objective};

/// One measurement that failed a check, and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Failure {
    pub measurement: u64,
    pub round: u64,
    pub check: &'static str,
    pub detail: String,
}

/// What `verify` found: how many measurements were checked, and every failure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub run_id: String,
    pub measurements: usize,
    pub failures: Vec<Failure>,
}

impl Report {
    pub fn ok(&self) -> bool {
        self.failures.is_empty()
    }
}

/// Verifies every measurement of the run at `run_dir` with this installation's key, which must be the one the run recorded. `tools_dir` is where a
/// registry evaluator's descriptor is looked up (the objective's own folder by default).
pub fn verify(run_dir: &Path, tools_dir: Option<&Path>) -> anyhow::Result<Report> {
    let ledger = Ledger::open_read_only(run_dir)?;
    let header = ledger.header()?;
    // The installation's key, which must be the one the run recorded (never created here).
    let key = Key::for_run(run_dir, header.key_fingerprint.as_deref())?;
    let store = ArtifactStore::open(run_dir.join("artifacts"))?;
    let events = ledger.events()?;
    let objective: Objective = events
        .iter()
        .find_map(|e| match &e.kind {
            EventKind::RunCreated { objective, .. } => serde_json::from_value(objective.clone()).ok(),
            _ => None,
        })
        .ok_or_else(|| anyhow::anyhow!("{}: the log has no readable run_created event", run_dir.display()))?;
    let recorded: BTreeMap<u64, u64> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::MeasurementRecorded { measurement, .. } | EventKind::AcceptanceMeasured { measurement, .. } => Some((*measurement, e.round)),
            _ => None,
        })
        .collect();
    let acted: BTreeMap<u64, String> = events
        .iter()
        .filter_map(|e| match &e.kind {
            EventKind::PhaseCompleted { receipt } if receipt.phase == Phase::Act => receipt.effect.pointer("/candidate/digest").and_then(|d| d.as_str()).map(|d| (receipt.round, d.to_string())),
            _ => None,
        })
        .collect();
    let dir = tools_dir.map(Path::to_path_buf).unwrap_or_else(|| objective.tools_dir(Path::new(&header.objective_path)));
    let selection_evaluator = registry_evaluator_digest(&objective.evaluator, &dir);
    // Acceptance records are re-derived against the holdout's episodes and evaluator.
    let holdout = objective.acceptance.as_ref().map(|a| (agentic_tools::acceptance::Holdout::new(a).episodes(), registry_evaluator_digest(&a.evaluator, &dir)));
    let measurements = ledger.measurements()?;
    let mut failures = Vec::new();
    for m in &measurements {
        let mut fail = |check: &'static str, detail: String| failures.push(Failure { measurement: m.id, round: m.round, check, detail });
        let Some(&round) = recorded.get(&m.id) else {
            fail("recorded", format!("no measurement_recorded event wrote measurement {} in this run (replayed from elsewhere?)", m.id));
            continue;
        };
        if m.round != round {
            fail("round", format!("the record says round {}, the event that wrote it is in round {round}", m.round));
        }
        let signed_round = MeasurementRecord { round, ..m.clone() };
        if !key.verify(&signed_round.signed(&header.run_id, &header.objective_digest), &m.signature) {
            fail("signature", "the HMAC does not match the record under this run and round (edited, or replayed from another round or run)".into());
        }
        let block_episodes = m.block.map(|b| block_episodes(&objective, b));
        let (episodes, evaluator_digest) = match (&block_episodes, &holdout) {
            (Some(Some(episodes)), _) => (episodes, &selection_evaluator),
            (Some(None), _) => {
                fail("evidence", format!("block {:?} lies outside the objective's evaluation pool", m.block));
                continue;
            }
            (None, Some(h)) if m.acceptance_of.is_some() => (&h.0, &h.1),
            (None, _) => {
                fail("recorded", "a measurement that names neither an evaluation block nor the holdout".into());
                continue;
            }
        };
        check_evidence(m, &store, episodes, &mut fail);
        check_checkpoint(m, &store, round, &acted, &mut fail);
        if let Some(Ok(current)) = &evaluator_digest
            && *current != m.evaluator.descriptor_digest
        {
            fail("evaluator", format!("the evaluator descriptor now hashes to {current}; the measurement was taken with {}", m.evaluator.descriptor_digest));
        }
        if let Some(Err(e)) = &evaluator_digest {
            fail("evaluator", e.clone());
        }
    }
    for e in &events {
        let EventKind::LookRecorded { block, candidate, champion, pairs, .. } = &e.kind else {
            continue;
        };
        let mut fail = |check: &'static str, detail: String| failures.push(Failure { measurement: *candidate, round: e.round, check, detail });
        match look_pairs(&objective, &header.run_id, &store, &measurements, *block, *candidate, *champion) {
            Ok(derived) if derived == *pairs => {}
            Ok(derived) => fail("pairs", format!("look on block {block}: the evidence in committed order gives pairs {derived}, the ledger says {pairs}")),
            Err(why) => fail("pairs", format!("look on block {block}: {why}")),
        }
    }
    Ok(Report { run_id: header.run_id, measurements: measurements.len(), failures })
}

/// A look's pairs as the signed evidence of its two readings gives them, in committed order.
fn look_pairs(objective: &Objective, run_id: &str, store: &ArtifactStore, measurements: &[MeasurementRecord], block: u64, candidate: u64, champion: Option<u64>) -> Result<String, String> {
    let episodes = block_episodes(objective, block).ok_or("the block lies outside the evaluation pool")?;
    let outcomes = |id: u64| -> Result<Vec<bool>, String> {
        let m = measurements.iter().find(|m| m.id == id).ok_or(format!("measurement {id} is not in the table"))?;
        let raw = store.get(&m.evidence_digest).map_err(|e| e.to_string())?;
        Ok(parse_episodes(&raw, &episodes).map_err(|e| e.to_string())?.iter().map(|o| o.success).collect())
    };
    let cand = outcomes(candidate)?;
    let champ = champion.map(outcomes).transpose()?.unwrap_or_else(|| vec![false; cand.len()]);
    let order = look_order(run_id, block, episodes.len());
    let pick = |v: &[bool]| order.iter().map(|&i| v[i]).collect::<Vec<bool>>();
    Ok(agentic_ledger::schema::encode_pairs(&pick(&champ), &pick(&cand)))
}

fn check_evidence(m: &MeasurementRecord, store: &ArtifactStore, episodes: &[super::EpisodeId], fail: &mut impl FnMut(&'static str, String)) {
    let raw = match store.get(&m.evidence_digest) {
        Ok(raw) => raw,
        Err(e) => return fail("evidence", format!("evidence {}: {e}", m.evidence_digest)),
    };
    let outcomes = match parse_episodes(&raw, episodes) {
        Ok(o) => o,
        Err(e) => {
            return fail("evidence", format!("evidence {} no longer parses against the objective's episodes: {e}", m.evidence_digest));
        }
    };
    let digest = outcomes_digest(&outcomes);
    if digest != m.outcomes_digest {
        fail("outcomes", format!("the evidence's outcomes hash to {digest}, the record says {}", m.outcomes_digest));
    }
    let k = successes(&outcomes);
    let n = outcomes.len() as u64;
    if (k, n) != (m.successes, m.episodes) || k as f64 / n as f64 != m.value {
        fail("metric", format!("the evidence gives {k}/{n} = {}, the record says {}/{} = {}", k as f64 / n as f64, m.successes, m.episodes, m.value));
    }
}

/// The measured checkpoint exists and is the ACT candidate of `round` or an earlier round: a
/// look reads the round's candidate and re-reads the champion, an exit read reads the champion.
/// (Replay checks which one each reading had to be.)
fn check_checkpoint(m: &MeasurementRecord, store: &ArtifactStore, round: u64, acted: &BTreeMap<u64, String>, fail: &mut impl FnMut(&'static str, String)) {
    if let Err(e) = store.get(&m.candidate_digest) {
        fail("checkpoint", format!("checkpoint {}: {e}", m.candidate_digest));
    }
    if !acted.range(..=round).any(|(_, d)| *d == m.candidate_digest) {
        fail("checkpoint", format!("no ACT of round {round} or earlier produced {}, the checkpoint the measurement is of", m.candidate_digest));
    }
}

/// The current digest of a registry evaluator's descriptor in `dir`, when the evaluator is one
/// that lives in a descriptor file (`None` for the built-in scripted evaluator or a command).
fn registry_evaluator_digest(evaluator: &Evaluator, dir: &Path) -> Option<Result<agentic_core::digest::Digest, String>> {
    let Evaluator::Tool { tool, .. } = evaluator else {
        return None;
    };
    if tool == agentic_objective::SCRIPTED_EVALUATOR {
        return None;
    }
    let found = match agentic_tools::registry::Registry::load(dir, None) {
        Ok(r) => r.get(tool).map(|t| t.descriptor_digest.clone()).ok_or_else(|| format!("evaluator {tool}: no such descriptor in {}", dir.display())),
        Err(e) => Err(format!("evaluator {tool}: cannot read {}: {e}", dir.display())),
    };
    Some(found)
}
