//! The replay validator: a pure function of the ledger that re-checks every invariant the records
//! can witness.
//!
//! [`check`] walks the events in sequence order with a small state machine of its own and
//! compares what the log implies with the receipts, measurements, counters and the canonical
//! state. It never trusts the engine's code: a ledger written by a buggy or hostile writer fails
//! here. Three of DESIGN.md's eleven invariants (open menu, no runtime self-modification,
//! placement independence) concern code and deployment, not records; they are not checked here.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use serde::Serialize;
use serde_json::Value;

use crate::gate::Verdict;
use crate::ledger::{CallRecord, Counter, Event, EventKind, ExitReason, Header, Ledger, LedgerError, MeasurementRecord, QualityRecord, Receipt};
use crate::objective::Objective;
use crate::round::{CommitKeyMaterial, Phase, RunState, Score, round_key};

/// Everything replay reads, loaded once.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub header: Header,
    pub events: Vec<Event>,
    pub receipts: Vec<Receipt>,
    pub measurements: Vec<MeasurementRecord>,
    pub quality: Vec<QualityRecord>,
    pub calls: Vec<CallRecord>,
    pub high_water: BTreeMap<&'static str, u64>,
    pub state: RunState,
}

impl Snapshot {
    pub fn read(ledger: &Ledger) -> Result<Snapshot, LedgerError> {
        let mut high_water = BTreeMap::new();
        for c in Counter::ALL {
            high_water.insert(c.key(), ledger.high_water(c)?);
        }
        Ok(Snapshot {
            header: ledger.header()?,
            events: ledger.events()?,
            receipts: ledger.receipts()?,
            measurements: ledger.measurements()?,
            quality: ledger.quality()?,
            calls: ledger.calls()?,
            high_water,
            state: ledger.state()?,
        })
    }
}

/// The invariant a violation breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Invariant {
    ObjectiveImmutability,
    ExitOnlyTermination,
    ControllerOwnedMeasurement,
    LogBeforeAdvance,
    GenerationScopedWakeups,
    CommitKeyedEffects,
    VerifiedTransitions,
    MeasuredQuality,
    AppendOnlyLog,
}

impl fmt::Display for Invariant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = serde_json::to_value(self).expect("serializes");
        f.write_str(s.as_str().expect("a string"))
    }
}

/// The first inconsistency found, with where it is.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Violation {
    pub invariant: Invariant,
    /// `event 42 (round 3)`, `receipts table`, ...
    pub at: String,
    pub what: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} at {}: {}", self.invariant, self.at, self.what)
    }
}

/// A consistent ledger's summary.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Report {
    pub rounds: u64,
    pub events: u64,
    pub generations: u64,
    pub measurements: u64,
}

/// Checks a snapshot; returns the first violation in log order.
pub fn check(s: &Snapshot) -> Result<Report, Violation> {
    Replay::new(s).run()
}

struct Replay<'s> {
    s: &'s Snapshot,
    objective: Option<Objective>,
    digest: String,
    generation: u64,
    halted_generation: Option<u64>,
    round: u64,
    completed: Option<Phase>,
    commit_key: Option<String>,
    commit_keys: BTreeSet<String>,
    open_waits: BTreeMap<u64, u64>,
    max_wait: u64,
    max_measurement: u64,
    max_call: u64,
    /// Per skill: (comparison rounds, promoting rounds), recounted from the log.
    skills: BTreeMap<String, (u64, u64)>,
    round_actions: Vec<String>,
    round_measurement: Option<&'s MeasurementRecord>,
    round_score: Option<Score>,
    champion: Option<String>,
    champion_value: Option<f64>,
    stagnation: u32,
    episodes: u64,
    exited: Option<ExitReason>,
    /// The champion digest the last acceptance evaluation tested, and whether it passed.
    accepted: Option<(String, bool)>,
    rounds: u64,
    generations: u64,
    receipts_seen: BTreeSet<(String, Phase)>,
}

fn at(e: &Event) -> String {
    format!("event {} (round {})", e.seq, e.round)
}

impl<'s> Replay<'s> {
    fn new(s: &'s Snapshot) -> Self {
        Replay {
            s,
            objective: None,
            digest: String::new(),
            generation: 0,
            halted_generation: None,
            round: 0,
            completed: None,
            commit_key: None,
            commit_keys: BTreeSet::new(),
            open_waits: BTreeMap::new(),
            max_wait: 0,
            max_measurement: 0,
            max_call: 0,
            skills: BTreeMap::new(),
            round_actions: Vec::new(),
            round_measurement: None,
            round_score: None,
            champion: None,
            champion_value: None,
            stagnation: 0,
            episodes: 0,
            exited: None,
            accepted: None,
            rounds: 0,
            generations: 0,
            receipts_seen: BTreeSet::new(),
        }
    }

    fn run(mut self) -> Result<Report, Violation> {
        for (i, e) in self.s.events.iter().enumerate() {
            if e.seq != i as u64 {
                return Err(v(Invariant::AppendOnlyLog, at(e), format!("sequence number {} where {i} was expected; the log has a gap or a rewrite", e.seq)));
            }
            self.event(e)?;
        }
        self.finish()?;
        Ok(Report { rounds: self.rounds, events: self.s.events.len() as u64, generations: self.generations, measurements: self.s.measurements.len() as u64 })
    }

    fn event(&mut self, e: &'s Event) -> Result<(), Violation> {
        if let Some(reason) = self.exited {
            return Err(v(Invariant::ExitOnlyTermination, at(e), format!("event after the run exited ({reason:?})")));
        }
        if e.seq == 0 {
            let EventKind::RunCreated { objective_digest, objective, .. } = &e.kind else {
                return Err(v(Invariant::AppendOnlyLog, at(e), "the log does not start with RunCreated".into()));
            };
            if *objective_digest != self.s.header.objective_digest {
                return Err(v(Invariant::ObjectiveImmutability, at(e), format!("RunCreated binds {objective_digest}, the header {}", self.s.header.objective_digest)));
            }
            self.digest = objective_digest.clone();
            self.objective = serde_json::from_value(objective.clone()).ok();
            return Ok(());
        }
        if e.round != self.round {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("event for round {} while round {} is in flight", e.round, self.round)));
        }
        match &e.kind {
            EventKind::RunCreated { .. } => Err(v(Invariant::AppendOnlyLog, at(e), "a second RunCreated".into())),
            EventKind::ControllerStarted { .. } => {
                if e.generation <= self.generation {
                    return Err(v(Invariant::GenerationScopedWakeups, at(e), format!("controller generation {} reused or decreased (previous {})", e.generation, self.generation)));
                }
                self.generation = e.generation;
                self.generations += 1;
                Ok(())
            }
            _ if e.generation != self.generation => {
                Err(v(Invariant::GenerationScopedWakeups, at(e), format!("written by generation {} while generation {} is current", e.generation, self.generation)))
            }
            EventKind::WaitLaunched { wait, .. } => {
                if *wait <= self.max_wait {
                    return Err(v(Invariant::GenerationScopedWakeups, at(e), format!("wait id {wait} reused (high-water {})", self.max_wait)));
                }
                self.max_wait = *wait;
                self.open_waits.insert(*wait, e.generation);
                Ok(())
            }
            EventKind::WaitCompleted { wait, wait_generation } => match self.open_waits.remove(wait) {
                Some(g) if g == e.generation && g == *wait_generation => Ok(()),
                Some(g) => Err(v(Invariant::GenerationScopedWakeups, at(e), format!("wait {wait} of generation {g} completed by generation {}", e.generation))),
                None => Err(v(Invariant::GenerationScopedWakeups, at(e), format!("completion of wait {wait}, which is not open"))),
            },
            EventKind::WaitAbandoned { wait, wait_generation } => match self.open_waits.remove(wait) {
                Some(g) if g == *wait_generation && g < e.generation => Ok(()),
                _ => Err(v(Invariant::GenerationScopedWakeups, at(e), format!("wait {wait} abandoned but it was not open under an older generation"))),
            },
            EventKind::StaleCompletionRefused { wait, .. } => {
                if self.open_waits.get(wait) == Some(&e.generation) {
                    return Err(v(Invariant::GenerationScopedWakeups, at(e), format!("completion of wait {wait} refused although its own generation delivered it")));
                }
                Ok(())
            }
            EventKind::MeasurementRecorded { measurement, owner, evidence_digest } => self.measurement(e, *measurement, owner, evidence_digest),
            EventKind::ObjectiveChanged { .. } => {
                self.halted_generation = Some(e.generation);
                Ok(())
            }
            EventKind::PhaseCompleted { receipt } => self.phase(e, receipt),
            EventKind::ToolCalled { call, tool, caller, .. } => {
                if *call <= self.max_call {
                    return Err(v(Invariant::LogBeforeAdvance, at(e), format!("call id {call} reused or decreased (previous {})", self.max_call)));
                }
                self.max_call = *call;
                match self.s.calls.iter().find(|c| c.call_id == *call) {
                    Some(c) if c.tool == *tool && c.caller == *caller && c.generation == e.generation => Ok(()),
                    Some(_) => Err(v(Invariant::LogBeforeAdvance, at(e), format!("call {call} in the calls table differs from its log entry"))),
                    None => Err(v(Invariant::LogBeforeAdvance, at(e), format!("call {call} is logged but not in the calls table"))),
                }
            }
            EventKind::ToolCallRefused { .. } | EventKind::SkillRan { .. } => Ok(()),
            EventKind::SkillLifecycleChanged { skill, from, to, rounds, improving } => {
                let in_registration = self.s.events.iter().any(|x| x.txn == e.txn && matches!(&x.kind, EventKind::PhaseCompleted { receipt } if receipt.phase == Phase::RegistrationCommitted));
                let seen = self.skills.get(skill).copied().unwrap_or((0, 0));
                let rule = crate::skills::library::next_lifecycle(*from, *rounds, *improving);
                if !in_registration || rule != *to || seen != (*rounds, *improving) {
                    return Err(v(
                        Invariant::VerifiedTransitions,
                        at(e),
                        format!("skill {skill} moved {from:?} -> {to:?} on {improving}/{rounds}, but the committed verdicts give {}/{} and the rule gives {rule:?}", seen.1, seen.0),
                    ));
                }
                Ok(())
            }
            EventKind::QualityRecorded { tool, measurement, .. } => {
                let in_registration = self.s.events.iter().any(|x| x.txn == e.txn && matches!(&x.kind, EventKind::PhaseCompleted { receipt } if receipt.phase == Phase::RegistrationCommitted));
                if !in_registration || self.round_measurement.map(|m| m.id) != Some(*measurement) {
                    return Err(v(Invariant::MeasuredQuality, at(e), format!("quality of {tool} set outside REGISTRATION_COMMITTED or from another round's measurement ({measurement})")));
                }
                Ok(())
            }
            EventKind::AcceptanceMeasured { measurement, champion_round, evidence_digest, verdict, .. } => self.acceptance(e, *measurement, *champion_round, evidence_digest, *verdict),
            EventKind::Exited { reason, .. } => self.exit(e, *reason),
        }
    }

    /// An acceptance evaluation happens at a round boundary, of the current champion, once the
    /// champion meets the target, as a host measurement whose verdict follows from its value.
    fn acceptance(&mut self, e: &Event, id: u64, champion_round: u64, evidence: &str, verdict: crate::ledger::AcceptanceVerdict) -> Result<(), Violation> {
        let fail = |why: String| Err(v(Invariant::ControllerOwnedMeasurement, at(e), why));
        if self.completed.is_some() {
            return fail("acceptance evaluation in the middle of a round".into());
        }
        let Some(spec) = self.objective.as_ref().and_then(|o| o.acceptance.as_ref().map(|a| (o, a))) else {
            return fail("acceptance evaluation in a run whose objective has no holdout".into());
        };
        let (o, acc) = spec;
        if !self.champion_value.is_some_and(|val| o.comparison.holds(val, o.target)) {
            return fail("acceptance evaluation before the champion met the target".into());
        }
        if id <= self.max_measurement {
            return fail(format!("measurement id {id} reused or decreased (previous {})", self.max_measurement));
        }
        self.max_measurement = id;
        let Some(m) = self.s.measurements.iter().find(|m| m.id == id) else {
            return fail(format!("acceptance measurement {id} is logged but not in the measurements table"));
        };
        if m.owner != "host" || m.evidence_digest != evidence || m.round != e.round || m.acceptance_of != Some(champion_round) || Some(&m.candidate_digest) != self.champion.as_ref() {
            return fail(format!("acceptance measurement {id} in the table differs from its log entry or is not of the champion"));
        }
        let passed = o.comparison.holds(m.value, acc.target);
        if passed != (verdict == crate::ledger::AcceptanceVerdict::AcceptancePassed) {
            return fail(format!("acceptance measured {} against {} but the verdict says {verdict:?}", m.value, acc.target));
        }
        self.accepted = Some((m.candidate_digest.clone(), passed));
        Ok(())
    }

    fn measurement(&mut self, e: &Event, id: u64, owner: &str, evidence: &str) -> Result<(), Violation> {
        if owner != "host" {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("measurement {id} is owned by {owner:?}, not the host")));
        }
        if id <= self.max_measurement {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("measurement id {id} reused or decreased (previous {})", self.max_measurement)));
        }
        self.max_measurement = id;
        let Some(m) = self.s.measurements.iter().find(|m| m.id == id) else {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("measurement {id} is logged but not in the measurements table")));
        };
        if m.owner != "host" || m.evidence_digest != evidence || m.round != e.round {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("measurement {id} in the table differs from its log entry")));
        }
        self.round_measurement = Some(m);
        Ok(())
    }

    fn phase(&mut self, e: &'s Event, r: &Receipt) -> Result<(), Violation> {
        if self.halted_generation == Some(e.generation) {
            return Err(v(Invariant::ObjectiveImmutability, at(e), "a phase completed after the objective changed in the same generation".into()));
        }
        let expected = match self.completed {
            None => Some(Phase::Bind),
            Some(p) => p.next(),
        };
        if Some(r.phase) != expected {
            let exp = expected.map_or("a new round".to_string(), |p| p.as_str().to_string());
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("{} completed where {exp} was next", r.phase.as_str())));
        }
        if r.round != e.round || r.generation != e.generation {
            return Err(v(Invariant::LogBeforeAdvance, at(e), format!("receipt stamped round {} generation {}, its event round {} generation {}", r.round, r.generation, e.round, e.generation)));
        }
        let stored = self.s.receipts.iter().find(|x| x.key == r.key && x.phase == r.phase);
        if stored != Some(r) {
            let what = if stored.is_some() { "differs from the receipt its event logged (receipts are frozen)" } else { "is missing from the receipts table" };
            return Err(v(Invariant::LogBeforeAdvance, at(e), format!("receipt ({}, {}) {what}", r.key, r.phase.as_str())));
        }
        self.receipts_seen.insert((r.key.clone(), r.phase));
        let expected_key = if r.phase == Phase::ReadyToScore {
            self.ready_to_score(e, r)?
        } else if r.phase.is_commit() {
            self.commit_key.clone().unwrap_or_default()
        } else {
            round_key(self.round)
        };
        if r.key != expected_key {
            return Err(v(Invariant::CommitKeyedEffects, at(e), format!("{} receipt keyed {} but the round's key is {expected_key}", r.phase.as_str(), r.key)));
        }
        if matches!(r.phase, Phase::Act | Phase::Measure) {
            let completed = self.s.events.iter().any(|x| x.txn == e.txn && matches!(x.kind, EventKind::WaitCompleted { .. }));
            if !completed {
                return Err(v(Invariant::GenerationScopedWakeups, at(e), format!("{} committed without its wait's completion in the same transaction", r.phase.as_str())));
            }
        }
        match r.phase {
            Phase::Bind => {
                if r.effect.get("objective_digest").and_then(Value::as_str) != Some(self.digest.as_str()) {
                    return Err(v(Invariant::ObjectiveImmutability, at(e), format!("BIND ran against objective {}, the run is bound to {}", r.effect["objective_digest"], self.digest)));
                }
            }
            Phase::Analyze => {
                let mut names: Vec<String> =
                    r.effect.pointer("/action_set/actions").and_then(Value::as_array).into_iter().flatten().filter_map(|a| a.get("skill").and_then(Value::as_str).map(str::to_owned)).collect();
                names.sort();
                names.dedup();
                self.round_actions = names;
            }
            // A round that measures a tool is evidence about the tool, not about a skill.
            Phase::Act if !r.effect.get("measures_tool").is_none_or(Value::is_null) => self.round_actions.clear(),
            Phase::Measure => self.measured(e, r)?,
            Phase::Score => self.scored(e, r)?,
            Phase::ScoreApplied => self.score_applied(e, r)?,
            Phase::CleanupComplete | Phase::RoundAdvanced => {
                if !self.open_waits.is_empty() || r.effect.get("open_waits").and_then(Value::as_u64) != Some(0) {
                    return Err(v(Invariant::VerifiedTransitions, at(e), format!("{} with open waits {:?}", r.phase.as_str(), self.open_waits.keys().collect::<Vec<_>>())));
                }
                if r.phase == Phase::RoundAdvanced {
                    self.round += 1;
                    self.rounds += 1;
                    self.completed = None;
                    self.commit_key = None;
                    self.round_measurement = None;
                    self.round_score = None;
                    return Ok(());
                }
            }
            _ => {}
        }
        self.completed = Some(r.phase);
        Ok(())
    }

    fn measured(&mut self, e: &Event, r: &Receipt) -> Result<(), Violation> {
        let n = r.effect.get("episodes").and_then(Value::as_u64);
        if r.effect.get("error").is_some() {
            self.episodes += self.objective.as_ref().map_or(0, |o| u64::from(o.episodes));
            return Ok(());
        }
        let logged = self.s.events.iter().any(|x| x.txn == e.txn && matches!(x.kind, EventKind::MeasurementRecorded { .. }));
        match self.round_measurement {
            Some(m) if logged && Some(m.episodes) == n && r.effect.get("measurement").and_then(Value::as_u64) == Some(m.id) => {
                self.episodes += m.episodes;
                Ok(())
            }
            _ => Err(v(Invariant::ControllerOwnedMeasurement, at(e), "MEASURE receipt does not name a host measurement recorded in its transaction".into())),
        }
    }

    fn scored(&mut self, e: &Event, r: &Receipt) -> Result<(), Violation> {
        let score: Score = serde_json::from_value(r.effect.get("score").cloned().unwrap_or(Value::Null))
            .map_err(|err| v(Invariant::VerifiedTransitions, at(e), format!("SCORE receipt has no readable score: {err}")))?;
        let bad = match score.verdict {
            Verdict::Baseline => self.champion.is_some().then_some("BASELINE although a champion exists"),
            Verdict::Error => None,
            _ if self.round_measurement.is_none() => Some("a verdict other than ERROR without a host measurement"),
            _ if self.champion.is_none() => Some("a comparison verdict without a champion"),
            _ => None,
        };
        if let Some(bad) = bad {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("SCORE {}: {bad}", score.verdict.as_str())));
        }
        if let Some(m) = self.round_measurement
            && score.value != Some(m.value)
        {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("SCORE used value {:?}, the host measured {}", score.value, m.value)));
        }
        self.round_score = Some(score);
        Ok(())
    }

    fn ready_to_score(&mut self, e: &Event, r: &Receipt) -> Result<String, Violation> {
        let material: CommitKeyMaterial = serde_json::from_value(r.effect.get("material").cloned().unwrap_or(Value::Null))
            .map_err(|err| v(Invariant::CommitKeyedEffects, at(e), format!("READY_TO_SCORE has no readable key material: {err}")))?;
        let key = material.key();
        if r.effect.get("commit_key").and_then(Value::as_str) != Some(key.as_str()) {
            return Err(v(Invariant::CommitKeyedEffects, at(e), format!("commit key {} does not re-derive from its material ({key})", r.effect["commit_key"])));
        }
        if material.round != self.round || material.objective_digest != self.digest {
            return Err(v(Invariant::CommitKeyedEffects, at(e), "commit key material names another round or objective".into()));
        }
        if let Some(m) = self.round_measurement
            && (material.measurement_generation != m.id || material.evidence_digest != m.evidence_digest || material.candidate_digest != m.candidate_digest)
        {
            return Err(v(Invariant::CommitKeyedEffects, at(e), "commit key material does not match the round's measurement".into()));
        }
        if !self.commit_keys.insert(key.clone()) {
            return Err(v(Invariant::CommitKeyedEffects, at(e), format!("commit key {key} was already used by an earlier round")));
        }
        self.commit_key = Some(key.clone());
        Ok(key)
    }

    fn score_applied(&mut self, e: &Event, r: &Receipt) -> Result<(), Violation> {
        let score = self.round_score.clone().expect("phase order puts SCORE first");
        let str_of = |k: &str| r.effect.get(k).and_then(Value::as_str).map(str::to_owned);
        let after = str_of("champion_after");
        let expected_after = if score.verdict.promotes() { self.round_measurement.map(|m| m.candidate_digest.clone()) } else { self.champion.clone() };
        if str_of("champion_before") != self.champion || after != expected_after {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("champion moved to {after:?} on a {} verdict; expected {expected_after:?}", score.verdict.as_str())));
        }
        let stagnation = score.verdict.next_stagnation(self.stagnation);
        if r.effect.get("stagnation_after").and_then(Value::as_u64) != Some(u64::from(stagnation)) {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("stagnation set to {} where the verdict gives {stagnation}", r.effect["stagnation_after"])));
        }
        self.stagnation = stagnation;
        if !matches!(score.verdict, Verdict::Baseline | Verdict::Error) {
            for skill in &self.round_actions {
                let c = self.skills.entry(skill.clone()).or_default();
                c.0 += 1;
                c.1 += u64::from(score.verdict == Verdict::Progress);
            }
        }
        if score.verdict.promotes() {
            self.champion = after;
            self.champion_value = self.round_measurement.map(|m| m.value);
        }
        Ok(())
    }

    fn exit(&mut self, e: &Event, reason: ExitReason) -> Result<(), Violation> {
        if self.completed.is_some() {
            return Err(v(Invariant::ExitOnlyTermination, at(e), "exit in the middle of a round".into()));
        }
        if let Some(o) = &self.objective {
            let ok = match reason {
                ExitReason::ExitTargetMet => {
                    self.champion_value.is_some_and(|val| o.comparison.holds(val, o.target))
                        && (o.acceptance.is_none() || self.accepted.as_ref().is_some_and(|(c, passed)| *passed && Some(c) == self.champion.as_ref()))
                }
                ExitReason::ExitBudgetSpent => {
                    o.budget.max_rounds.is_some_and(|m| self.rounds >= m) || o.budget.max_episodes.is_some_and(|m| self.episodes + u64::from(o.episodes) > m) || o.budget.max_wall_time_s.is_some()
                }
            };
            if !ok {
                return Err(v(Invariant::ExitOnlyTermination, at(e), format!("{reason:?} but the ledger does not satisfy that exit condition")));
            }
        }
        self.exited = Some(reason);
        Ok(())
    }

    /// Cross-checks that need the whole log: tables against events, counters, final state.
    fn finish(&self) -> Result<(), Violation> {
        for r in &self.s.receipts {
            if !self.receipts_seen.contains(&(r.key.clone(), r.phase)) {
                return Err(v(Invariant::LogBeforeAdvance, "receipts table".into(), format!("receipt ({}, {}) has no PhaseCompleted event", r.key, r.phase.as_str())));
            }
        }
        for m in &self.s.measurements {
            let logged =
                self.s.events.iter().any(|e| matches!(&e.kind, EventKind::MeasurementRecorded { measurement, .. } | EventKind::AcceptanceMeasured { measurement, .. } if *measurement == m.id));
            if !logged || m.owner != "host" {
                return Err(v(Invariant::ControllerOwnedMeasurement, "measurements table".into(), format!("measurement {} was not recorded by the host in the log", m.id)));
            }
        }
        for q in &self.s.quality {
            if !self.s.measurements.iter().any(|m| m.id == q.measurement_id) {
                return Err(v(
                    Invariant::MeasuredQuality,
                    "tool_quality table".into(),
                    format!("quality of {} on {} cites measurement {}, which the host never recorded", q.tool, q.benchmark, q.measurement_id),
                ));
            }
        }
        for c in &self.s.calls {
            if !self.s.events.iter().any(|e| matches!(&e.kind, EventKind::ToolCalled { call, .. } if *call == c.call_id)) {
                return Err(v(Invariant::LogBeforeAdvance, "calls table".into(), format!("call {} has no ToolCalled event", c.call_id)));
            }
        }
        let maxima = [("generation", self.generation), ("measurement", self.max_measurement), ("wait", self.max_wait), ("call", self.max_call)];
        for (name, seen) in maxima {
            let hw = self.s.high_water.get(name).copied().unwrap_or(0);
            if hw < seen {
                return Err(v(Invariant::GenerationScopedWakeups, "high_water table".into(), format!("{name} high-water mark {hw} is below the {seen} the log used")));
            }
        }
        let st = &self.s.state;
        let champion = st.champion.as_ref().map(|c| c.candidate_digest.clone());
        let consistent = st.round.round == self.round
            && st.round.completed == self.completed
            && champion == self.champion
            && st.stagnation == self.stagnation
            && st.exit.as_ref().map(|x| x.reason) == self.exited
            && st.objective_digest == self.digest;
        if !consistent {
            return Err(v(
                Invariant::LogBeforeAdvance,
                "state table".into(),
                format!(
                    "state says round {} after {:?}, the log says round {} after {:?} (or champion/stagnation/exit differ)",
                    st.round.round,
                    st.round.completed.map(Phase::as_str),
                    self.round,
                    self.completed.map(Phase::as_str)
                ),
            ));
        }
        Ok(())
    }
}

fn v(invariant: Invariant, at: String, what: String) -> Violation {
    Violation { invariant, at, what }
}

#[cfg(test)]
mod tests;
