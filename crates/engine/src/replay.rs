//! The replay validator: a pure function of the ledger that re-checks every invariant the records
//! can witness.
//!
//! [`check`] walks the events in sequence order with a small state machine of its own and
//! compares what the log implies with the receipts, measurements, counters and the canonical
//! state. It never trusts the engine's code: a ledger written by a buggy or hostile writer fails
//! here. Three of the eleven invariants ARCHITECTURE.md lists (open menu, no runtime self-modification,
//! placement independence) concern code and deployment, not records; they are not checked here.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use serde::Serialize;
use serde_json::Value;

use crate::round::{CommitKeyMaterial, Look, Phase, Reading, RunState, Score, decode_pairs, look_cost, looks_evidence, pooled_rate, round_key};
use agentic_core::digest::Digest;
use agentic_gate::Verdict;
use agentic_gate::procedure::{Procedure, Progress, spending};
use agentic_ledger::schema::{EffectRecord, Fanout, Partial};
use agentic_ledger::{CallRecord, Counter, Event, EventKind, ExitReason, Header, Ledger, LedgerError, MeasurementRecord, QualityRecord, Receipt};
use agentic_objective::Objective;

/// Everything replay reads, loaded once.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub header: Header,
    pub events: Vec<Event>,
    pub receipts: Vec<Receipt>,
    pub measurements: Vec<MeasurementRecord>,
    pub quality: Vec<QualityRecord>,
    pub calls: Vec<CallRecord>,
    pub effects: Vec<EffectRecord>,
    pub high_water: BTreeMap<&'static str, u64>,
    pub state: RunState,
    /// The objective parsed from the exact bytes the run bound (its artifact by the bound
    /// digest), as JSON; `None` when they are missing or no longer parse.
    pub bound_objective: Option<Value>,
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
            effects: ledger.effects()?,
            high_water,
            state: ledger.state()?,
            bound_objective: bound_objective(ledger),
        })
    }
}

/// The run's bound objective bytes, re-hashed and parsed (see [`Snapshot::bound_objective`]).
fn bound_objective(ledger: &Ledger) -> Option<Value> {
    let header = ledger.header().ok()?;
    let bytes = agentic_core::artifacts::ArtifactStore::open(ledger.run_dir().join("artifacts")).ok()?.get(&header.objective_digest).ok()?;
    let recorded = ledger.first_event().ok()?.and_then(|e| match e.kind {
        EventKind::RunCreated { objective, .. } => Some(objective),
        _ => None,
    });
    let loaded = agentic_objective::parse_bound(std::path::Path::new(&header.objective_path), &bytes, recorded.as_ref()).ok()?;
    serde_json::to_value(loaded.objective).ok()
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
    digest: Digest,
    generation: u64,
    halted_generation: Option<u64>,
    round: u64,
    completed: Option<Phase>,
    commit_key: Option<Digest>,
    commit_keys: BTreeSet<Digest>,
    open_waits: BTreeMap<u64, u64>,
    /// The fan-out of each open evaluation wait, the partials accepted per plan (by shard), and
    /// the partials the last completed evaluation wait counted, for its measurements to match.
    fanouts: BTreeMap<u64, Fanout>,
    partials: BTreeMap<Digest, BTreeMap<u32, &'s Partial>>,
    counted: Option<Vec<&'s Partial>>,
    max_wait: u64,
    max_measurement: u64,
    max_call: u64,
    /// Per skill: (comparison rounds, promoting rounds), recounted from the log.
    skills: BTreeMap<String, (u64, u64)>,
    round_actions: Vec<String>,
    round_measurement: Option<&'s MeasurementRecord>,
    /// The round's ACT candidate, its looks so far and the comparison after them.
    round_candidate: Option<Digest>,
    round_looks: Vec<Look>,
    round_progress: Option<Progress>,
    /// Measurements logged since the last look (a look's transaction writes them first).
    pending: Vec<&'s MeasurementRecord>,
    round_score: Option<Score>,
    /// Evaluation blocks handed out, comparisons that could promote, exit reads taken.
    blocks: u64,
    comparisons: u64,
    alpha_spent: f64,
    /// Champions (artifact digests) that have had their one exit read.
    exit_read: BTreeSet<Digest>,
    /// The round's MEASURE ended in an error (so its SCORE must be ERROR, and only then).
    round_measure_error: bool,
    /// ACT of the current round failed: MEASURE must skip, and SCORE must say ERROR.
    round_act_error: bool,
    champion: Option<Digest>,
    champion_value: Option<f64>,
    stagnation: u32,
    episodes: u64,
    exited: Option<ExitReason>,
    /// The champion digest the last acceptance evaluation tested, and whether it passed.
    accepted: Option<(Digest, bool)>,
    rounds: u64,
    generations: u64,
    receipts_seen: BTreeSet<(String, Phase)>,
    /// Idempotency keys whose intent the log holds.
    intents: BTreeSet<&'s str>,
    /// Indexes built once, so replay is linear in the log: event indices by transaction,
    /// table rows by id, receipts by (key, phase), and the ids the log says it recorded.
    by_txn: std::collections::HashMap<u64, Vec<usize>>,
    measurement_rows: std::collections::HashMap<u64, &'s MeasurementRecord>,
    call_rows: std::collections::HashMap<u64, &'s CallRecord>,
    receipt_rows: std::collections::HashMap<(&'s str, Phase), &'s Receipt>,
}

fn at(e: &Event) -> String {
    format!("event {} (round {})", e.seq, e.round)
}

impl<'s> Replay<'s> {
    fn new(s: &'s Snapshot) -> Self {
        Replay {
            s,
            objective: None,
            digest: Digest::default(),
            generation: 0,
            halted_generation: None,
            round: 0,
            completed: None,
            commit_key: None,
            commit_keys: BTreeSet::new(),
            open_waits: BTreeMap::new(),
            fanouts: BTreeMap::new(),
            partials: BTreeMap::new(),
            counted: None,
            max_wait: 0,
            max_measurement: 0,
            max_call: 0,
            skills: BTreeMap::new(),
            round_actions: Vec::new(),
            round_measurement: None,
            round_candidate: None,
            round_looks: Vec::new(),
            round_progress: None,
            pending: Vec::new(),
            round_score: None,
            blocks: 0,
            comparisons: 0,
            alpha_spent: 0.0,
            exit_read: BTreeSet::new(),
            round_measure_error: false,
            round_act_error: false,
            champion: None,
            champion_value: None,
            stagnation: 0,
            episodes: 0,
            exited: None,
            accepted: None,
            rounds: 0,
            generations: 0,
            receipts_seen: BTreeSet::new(),
            intents: BTreeSet::new(),
            by_txn: s.events.iter().enumerate().fold(std::collections::HashMap::new(), |mut m, (i, e)| {
                m.entry(e.txn).or_insert_with(Vec::new).push(i);
                m
            }),
            measurement_rows: s.measurements.iter().map(|m| (m.id, m)).collect(),
            call_rows: s.calls.iter().map(|c| (c.call_id, c)).collect(),
            receipt_rows: s.receipts.iter().map(|r| ((r.key.as_str(), r.phase), r)).collect(),
        }
    }

    /// Whether an event of `e`'s transaction satisfies `pred`.
    fn in_txn(&self, e: &Event, pred: impl Fn(&EventKind) -> bool) -> bool {
        self.by_txn.get(&e.txn).is_some_and(|ix| ix.iter().any(|&i| pred(&self.s.events[i].kind)))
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
            return Err(v(Invariant::ExitOnlyTermination, at(e), format!("event after the run exited ({})", reason.as_str())));
        }
        if e.seq == 0 {
            let EventKind::RunCreated { objective_digest, objective, .. } = &e.kind else {
                return Err(v(Invariant::AppendOnlyLog, at(e), "the log does not start with RunCreated".into()));
            };
            if *objective_digest != self.s.header.objective_digest {
                return Err(v(Invariant::ObjectiveImmutability, at(e), format!("RunCreated binds {objective_digest}, the header {}", self.s.header.objective_digest)));
            }
            self.digest = objective_digest.clone();
            // The objective every check re-derives with is the one the run bound: the recorded
            // copy must equal the bytes behind the bound digest, so it cannot be edited alone.
            if self.s.bound_objective.as_ref() != Some(objective) {
                let why = if self.s.bound_objective.is_some() {
                    "differs from the objective bytes the run bound"
                } else {
                    "cannot be checked: the bound objective bytes are missing from the run's artifacts or no longer parse"
                };
                return Err(v(Invariant::ObjectiveImmutability, at(e), format!("RunCreated's objective {why}")));
            }
            // Every check that needs the objective depends on it: a log whose recorded objective
            // no longer reads is rejected, not replayed with those checks skipped.
            let parsed = serde_json::from_value(objective.clone()).map_err(|err| v(Invariant::ObjectiveImmutability, at(e), format!("RunCreated's objective does not read: {err}")))?;
            self.objective = Some(parsed);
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
            EventKind::WaitLaunched { wait, fanout, .. } => {
                if *wait <= self.max_wait {
                    return Err(v(Invariant::GenerationScopedWakeups, at(e), format!("wait id {wait} reused (high-water {})", self.max_wait)));
                }
                self.max_wait = *wait;
                self.open_waits.insert(*wait, e.generation);
                if let Some(f) = fanout {
                    // Partials of another plan no longer count; this plan's (from before a kill) do.
                    self.partials.retain(|plan, _| *plan == f.plan);
                    self.fanouts.insert(*wait, f.clone());
                }
                Ok(())
            }
            EventKind::PartialAccepted { partial } => match self.fence(e, partial) {
                Some(why) => Err(v(Invariant::GenerationScopedWakeups, at(e), format!("a partial was counted that the fence refuses: {why}"))),
                None => {
                    self.partials.entry(partial.plan.clone()).or_default().insert(partial.token.shard, partial);
                    Ok(())
                }
            },
            EventKind::PartialRefused { token, plan, .. } => {
                let open = self.open_waits.get(&token.wait) == Some(&e.generation) && token.generation == e.generation;
                let fits = self.fanouts.get(&token.wait).is_some_and(|f| {
                    f.subject == token.subject
                        && f.plan == *plan
                        && token.shard < f.shards
                        && token.round == e.round
                        && token.run_id == self.s.header.run_id
                        && !self.partials.get(&f.plan).is_some_and(|p| p.contains_key(&token.shard))
                });
                if open && fits {
                    return Err(v(
                        Invariant::GenerationScopedWakeups,
                        at(e),
                        format!("a partial for open shard {} of wait {} was refused although it carried that wait's token", token.shard, token.wait),
                    ));
                }
                Ok(())
            }
            EventKind::WaitCompleted { wait, wait_generation } => match self.open_waits.remove(wait) {
                Some(g) if g == e.generation && g == *wait_generation => self.complete_fanout(e, *wait),
                Some(g) => Err(v(Invariant::GenerationScopedWakeups, at(e), format!("wait {wait} of generation {g} completed by generation {}", e.generation))),
                None => Err(v(Invariant::GenerationScopedWakeups, at(e), format!("completion of wait {wait}, which is not open"))),
            },
            EventKind::WaitAbandoned { wait, wait_generation } => match self.open_waits.remove(wait) {
                Some(g) if g == *wait_generation && g < e.generation => {
                    self.fanouts.remove(wait);
                    Ok(())
                }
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
            EventKind::ToolCalled { call, tool, caller, clean } => {
                if *call <= self.max_call {
                    return Err(v(Invariant::LogBeforeAdvance, at(e), format!("call id {call} reused or decreased (previous {})", self.max_call)));
                }
                self.max_call = *call;
                // A keyed call's intent is durable before it runs.
                if let Some(stamp) = self.call_rows.get(call).and_then(|c| c.effect.as_ref())
                    && !self.intents.contains(stamp.key.as_str())
                {
                    return Err(v(Invariant::CommitKeyedEffects, at(e), format!("call {call} carried key {} with no intent logged before it", stamp.key)));
                }
                match self.call_rows.get(call) {
                    // The record's `clean` repeats the event's (reliability reads the record).
                    Some(c) if c.tool == *tool && c.caller == *caller && c.generation == e.generation && c.clean.is_none_or(|k| k == *clean) => Ok(()),
                    Some(_) => Err(v(Invariant::LogBeforeAdvance, at(e), format!("call {call} in the calls table differs from its log entry"))),
                    None => Err(v(Invariant::LogBeforeAdvance, at(e), format!("call {call} is logged but not in the calls table"))),
                }
            }
            EventKind::ToolCallRefused { .. } | EventKind::SkillRan { .. } | EventKind::NeedsPerson { .. } => Ok(()),
            EventKind::EffectIntended { key, .. } => {
                self.intents.insert(key);
                Ok(())
            }
            EventKind::EffectCompensated { key, .. } if !self.intents.contains(key.as_str()) => Err(v(Invariant::CommitKeyedEffects, at(e), format!("effect {key} compensated but never intended"))),
            EventKind::EffectCompensated { .. } => Ok(()),
            EventKind::SkillLifecycleChanged { skill, from, to, rounds, improving } => {
                let in_registration = self.in_txn(e, |k| matches!(k, EventKind::PhaseCompleted { receipt } if receipt.phase == Phase::RegistrationCommitted));
                let seen = self.skills.get(skill).copied().unwrap_or((0, 0));
                let rule = agentic_library::next_lifecycle(*from, *rounds, *improving);
                if !in_registration || rule != *to || seen != (*rounds, *improving) {
                    return Err(v(
                        Invariant::VerifiedTransitions,
                        at(e),
                        format!(
                            "skill {skill} moved {} -> {} on {improving}/{rounds}, but the committed verdicts give {}/{} and the rule gives {}",
                            from.as_str(),
                            to.as_str(),
                            seen.1,
                            seen.0,
                            rule.as_str()
                        ),
                    ));
                }
                Ok(())
            }
            EventKind::QualityRecorded { tool, measurement, .. } => {
                let in_registration = self.in_txn(e, |k| matches!(k, EventKind::PhaseCompleted { receipt } if receipt.phase == Phase::RegistrationCommitted));
                if !in_registration || self.round_measurement.map(|m| m.id) != Some(*measurement) {
                    return Err(v(Invariant::MeasuredQuality, at(e), format!("quality of {tool} set outside REGISTRATION_COMMITTED or from another round's measurement ({measurement})")));
                }
                Ok(())
            }
            EventKind::AcceptanceMeasured { measurement, champion_round, evidence_digest, verdict, .. } => self.acceptance(e, *measurement, *champion_round, evidence_digest, *verdict),
            EventKind::LookRecorded { look, block, candidate, champion, pairs, progress } => self.look(e, *look, *block, *candidate, *champion, pairs, progress.as_deref()),
            EventKind::Exited { reason, .. } => self.exit(e, *reason),
        }
    }

    /// Why the fence must have refused `partial` when it was accepted, or `None`: its token names
    /// an open wait of the writing generation, that wait's subject and plan, and a shard the plan
    /// has that nobody had filled.
    fn fence(&self, e: &Event, partial: &Partial) -> Option<String> {
        let t = &partial.token;
        let filled = |f: &Fanout| self.partials.get(&f.plan).is_some_and(|p| p.contains_key(&t.shard));
        match self.fanouts.get(&t.wait) {
            _ if self.open_waits.get(&t.wait) != Some(&t.generation) || t.generation != e.generation => {
                Some(format!("wait {} of generation {} is not open under generation {}", t.wait, t.generation, e.generation))
            }
            _ if t.round != e.round || t.run_id != self.s.header.run_id => Some(format!("the token is for run {} round {}", t.run_id, t.round)),
            None => Some(format!("wait {} evaluates no shards", t.wait)),
            Some(f) if f.subject != t.subject || f.plan != partial.plan || t.shard >= f.shards => {
                Some(format!("the token (subject {}, shard {}) is not of wait {}'s plan", t.subject, t.shard, t.wait))
            }
            Some(f) if filled(f) => Some(format!("shard {} was already filled", t.shard)),
            Some(_) => None,
        }
    }

    /// An evaluation wait completes with every shard of its plan in, unless its MEASURE records
    /// an error instead of a look (a shard's lines failed the host's check); the partials it
    /// counted are kept for the measurements of the same transaction to match.
    fn complete_fanout(&mut self, e: &Event, wait: u64) -> Result<(), Violation> {
        let Some(f) = self.fanouts.remove(&wait) else {
            return Ok(());
        };
        let counted: Vec<&Partial> = self.partials.remove(&f.plan).map(|p| p.into_values().collect()).unwrap_or_default();
        let records = self.in_txn(e, |k| matches!(k, EventKind::LookRecorded { .. } | EventKind::AcceptanceMeasured { .. }));
        if records && counted.len() as u32 != f.shards {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("wait {wait} ({}) recorded a measurement from {} of its {} shards", f.subject, counted.len(), f.shards)));
        }
        self.partials.clear();
        self.counted = records.then_some(counted);
        Ok(())
    }

    /// The readings a fanned-out evaluation recorded hold exactly the episodes and successes
    /// of the partials it counted (reading `r` is the `r`-th equal share of the shards).
    fn check_counted(counted: Option<Vec<&Partial>>, e: &Event, readings: &[&MeasurementRecord]) -> Result<(), Violation> {
        let Some(counted) = counted else {
            return Ok(());
        };
        let per = counted.len() / readings.len().max(1);
        for (r, m) in readings.iter().enumerate() {
            let (k, n) = counted.iter().skip(r * per).take(per).fold((0, 0), |(k, n), p| (k + p.successes, n + p.episodes));
            if (k, n) != (m.successes, m.episodes) {
                return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("measurement {} says {}/{}, its {per} counted shards hold {k}/{n}", m.id, m.successes, m.episodes)));
            }
        }
        Ok(())
    }

    /// An exit read happens at a round boundary, of the current champion, once its selection
    /// reads meet the target: on the holdout, or on the next fresh block; its verdict is the exit
    /// criterion re-applied at this read's share of alpha.
    fn acceptance(&mut self, e: &Event, id: u64, champion_round: u64, evidence: &str, verdict: agentic_ledger::AcceptanceVerdict) -> Result<(), Violation> {
        let fail = |why: String| Err(v(Invariant::ControllerOwnedMeasurement, at(e), why));
        if self.completed.is_some() {
            return fail("exit read in the middle of a round".into());
        }
        let Some(o) = self.objective.as_ref() else {
            return Ok(());
        };
        if !self.champion_value.is_some_and(|val| o.comparison.holds(val, o.target)) {
            return fail("exit read before the champion's selection reads met the target".into());
        }
        if id <= self.max_measurement {
            return fail(format!("measurement id {id} reused or decreased (previous {})", self.max_measurement));
        }
        self.max_measurement = id;
        let Some(&m) = self.measurement_rows.get(&id) else {
            return fail(format!("exit-read measurement {id} is logged but not in the measurements table"));
        };
        if m.owner != "host" || m.evidence_digest != evidence || m.round != e.round || m.acceptance_of != Some(champion_round) || Some(&m.candidate_digest) != self.champion.as_ref() {
            return fail(format!("exit-read measurement {id} in the table differs from its log entry or is not of the champion"));
        }
        let (block, target) = match &o.acceptance {
            Some(a) => (None, a.target),
            None => (Some(self.blocks), o.target),
        };
        if m.block != block {
            return fail(format!("exit read {id} used block {:?}; the next fresh block was {block:?}", m.block));
        }
        if !self.exit_read.insert(m.candidate_digest.clone()) {
            return fail(format!("a second exit read of champion {}; each champion is read once", m.candidate_digest));
        }
        if !self.in_txn(e, |k| matches!(k, EventKind::WaitCompleted { .. })) {
            return fail("an exit read committed without its wait's completion in the same transaction".into());
        }
        Self::check_counted(self.counted.take(), e, &[m])?;
        if o.budget.max_episodes.is_some_and(|max| self.episodes + m.episodes > max) {
            return fail(format!("an exit read of {} episodes past budget.max_episodes", m.episodes));
        }
        let read = self.exit_read.len() as u64;
        let judged = agentic_tools::acceptance::judge(o.exit_criterion, o.comparison, m.successes, m.episodes, target, spending(o.gate.alpha, read))
            .map_err(|err| v(Invariant::ControllerOwnedMeasurement, at(e), err.to_string()))?;
        if judged.passed != (verdict == agentic_ledger::AcceptanceVerdict::AcceptancePassed) {
            return fail(format!("exit read {} of {}/{} against {target} gives passed = {}, the verdict says {}", read, m.successes, m.episodes, judged.passed, verdict.as_str()));
        }
        if block.is_some() {
            self.blocks += 1;
        }
        self.episodes += m.episodes;
        self.accepted = Some((m.candidate_digest.clone(), judged.passed));
        Ok(())
    }

    /// A look: its measurements were logged in its own transaction, on the next fresh block, of
    /// the round's candidate and (when compared) the champion; its pairs agree with their counts;
    /// and its comparison is what the rule gives when re-run on the recorded pairs.
    #[allow(clippy::too_many_arguments)]
    fn look(&mut self, e: &Event, look: u32, block: u64, candidate: u64, champion: Option<u64>, pairs: &str, progress: Option<&Progress>) -> Result<(), Violation> {
        let fail = |why: String| Err(v(Invariant::VerifiedTransitions, at(e), why));
        if self.completed != Some(Phase::Act) {
            return fail("a look outside MEASURE".into());
        }
        if look as usize != self.round_looks.len() + 1 || block != self.blocks {
            return fail(format!("look {look} on block {block}; expected look {} on the next fresh block {}", self.round_looks.len() + 1, self.blocks));
        }
        let pending = std::mem::take(&mut self.pending);
        let ids: Vec<u64> = pending.iter().map(|m| m.id).collect();
        if ids != [Some(candidate), champion].into_iter().flatten().collect::<Vec<_>>() {
            return fail(format!("look {look} names measurements {candidate}/{champion:?}; its transaction logged {ids:?}"));
        }
        let cand = pending[0];
        let rival = self.champion.clone().filter(|c| Some(c) != self.round_candidate.as_ref());
        if Some(&cand.candidate_digest) != self.round_candidate.as_ref() || pending.iter().any(|m| m.block != Some(block)) {
            return fail(format!("look {look}: the candidate reading is not of this round's candidate on block {block}"));
        }
        let champ = pending.get(1).copied();
        Self::check_counted(self.counted.take(), e, &pending)?;
        if champ.map(|m| &m.candidate_digest) != rival.as_ref() {
            return fail(format!("look {look}: the champion reading is {:?}, the champion to compare with is {rival:?}", champ.map(|m| &m.candidate_digest)));
        }
        let Some((champ_bits, cand_bits)) = decode_pairs(pairs) else {
            return fail(format!("look {look}: pairs {pairs:?} are not digits 0-3"));
        };
        let count = |bits: &[bool]| bits.iter().filter(|&&b| b).count() as u64;
        let champ_k = champ.map_or(0, |m| m.successes);
        if cand_bits.len() as u64 != cand.episodes || count(&cand_bits) != cand.successes || count(&champ_bits) != champ_k || champ.is_some_and(|m| m.episodes != cand.episodes) {
            return fail(format!(
                "look {look}: the pairs give {}/{} and {}/{}, the readings say {}/{} and {champ_k}",
                count(&cand_bits),
                cand_bits.len(),
                count(&champ_bits),
                champ_bits.len(),
                cand.successes,
                cand.episodes
            ));
        }
        let o = self.objective.as_ref();
        let derived = match (champ, o) {
            (Some(_), Some(o)) => {
                let procedure = Procedure::new(&o.gate, o.comparison, self.comparisons + 1).map_err(|err| v(Invariant::VerifiedTransitions, at(e), err.to_string()))?;
                let before = self.round_progress.clone().unwrap_or_else(|| procedure.start());
                Some(procedure.look(&before, &champ_bits, &cand_bits).map_err(|err| v(Invariant::VerifiedTransitions, at(e), format!("look {look}: {err}")))?)
            }
            (None, _) => None,
            (Some(_), None) => progress.cloned(),
        };
        if derived.as_ref() != progress {
            return fail(format!("look {look}: the rule re-run on the recorded pairs gives {}, the ledger says {}", json_of(&derived), json_of(&progress)));
        }
        let cost = cand.episodes + champ.map_or(0, |m| m.episodes);
        if o.and_then(|o| o.budget.max_episodes).is_some_and(|max| self.episodes + cost > max) {
            return fail(format!("look {look} of {cost} episodes past budget.max_episodes ({} spent)", self.episodes));
        }
        self.blocks += 1;
        self.episodes += cost;
        self.round_looks.push(Look { block, candidate: Reading::of(cand), champion: champ.map(Reading::of), pairs: pairs.to_string(), shards: Vec::new() });
        self.round_progress = derived;
        self.round_measurement = Some(cand);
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
        let Some(&m) = self.measurement_rows.get(&id) else {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("measurement {id} is logged but not in the measurements table")));
        };
        if m.owner != "host" || m.evidence_digest != evidence || m.round != e.round {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("measurement {id} in the table differs from its log entry")));
        }
        self.pending.push(m);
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
        let stored = self.receipt_rows.get(&(r.key.as_str(), r.phase)).copied();
        if stored != Some(r) {
            let what = if stored.is_some() { "differs from the receipt its event logged (receipts are frozen)" } else { "is missing from the receipts table" };
            return Err(v(Invariant::LogBeforeAdvance, at(e), format!("receipt ({}, {}) {what}", r.key, r.phase.as_str())));
        }
        self.receipts_seen.insert((r.key.clone(), r.phase));
        let expected_key = if r.phase == Phase::ReadyToScore {
            self.ready_to_score(e, r)?
        } else if r.phase.is_commit() {
            self.commit_key.clone().map(String::from).unwrap_or_default()
        } else {
            round_key(self.round)
        };
        if r.key != expected_key {
            return Err(v(Invariant::CommitKeyedEffects, at(e), format!("{} receipt keyed {} but the round's key is {expected_key}", r.phase.as_str(), r.key)));
        }
        // A MEASURE that stops an undecided comparison for the budget or the pool takes no look.
        let stop = r.phase == Phase::Measure && r.effect.pointer("/progress/stopped").is_some_and(Value::is_string) && !self.in_txn(e, |k| matches!(k, EventKind::LookRecorded { .. }));
        // A MEASURE after a failed ACT has nothing to read: no wait, no look.
        let skipped = r.phase == Phase::Measure && self.round_act_error;
        if matches!(r.phase, Phase::Act | Phase::Measure) && !stop && !skipped {
            let completed = self.in_txn(e, |k| matches!(k, EventKind::WaitCompleted { .. }));
            if !completed {
                return Err(v(Invariant::GenerationScopedWakeups, at(e), format!("{} committed without its wait's completion in the same transaction", r.phase.as_str())));
            }
        }
        match r.phase {
            Phase::Bind if r.effect.get("objective_digest").and_then(Value::as_str) != Some(self.digest.as_str()) => {
                return Err(v(Invariant::ObjectiveImmutability, at(e), format!("BIND ran against objective {}, the run is bound to {}", r.effect["objective_digest"], self.digest)));
            }
            Phase::Analyze => {
                let mut names: Vec<String> =
                    r.effect.pointer("/action_set/actions").and_then(Value::as_array).into_iter().flatten().filter_map(|a| a.get("skill").and_then(Value::as_str).map(str::to_owned)).collect();
                names.sort();
                names.dedup();
                self.round_actions = names;
            }
            // A round that measures a tool is evidence about the tool, not about a skill.
            Phase::Act => {
                self.round_candidate = r.effect.pointer("/candidate/digest").and_then(Value::as_str).map(Digest::from);
                self.round_act_error = r.effect.get("error").is_some();
                // A round that measures a tool is evidence about the tool, not about a skill.
                if !r.effect.get("measures_tool").is_none_or(Value::is_null) {
                    self.round_actions.clear();
                }
            }
            Phase::Measure => self.measured(e, r, stop)?,
            Phase::Score => self.scored(e, r)?,
            Phase::ScoreApplied => self.score_applied(e, r)?,
            Phase::CleanupComplete | Phase::RoundAdvanced => {
                if !self.open_waits.is_empty() || r.effect.get("open_waits").and_then(Value::as_u64) != Some(0) {
                    return Err(v(Invariant::VerifiedTransitions, at(e), format!("{} with open waits {:?}", r.phase.as_str(), self.open_waits.keys().collect::<Vec<_>>())));
                }
                // Saga compensation: every ACT effect of a failed round was set aside by its
                // CLEANUP (named in the receipt, with its event in the same transaction).
                if r.phase == Phase::CleanupComplete && self.round_score.as_ref().is_some_and(|sc| sc.verdict == Verdict::Error) {
                    let round = self.round;
                    let named: BTreeSet<&str> = r.effect.get("compensated").and_then(Value::as_array).into_iter().flatten().filter_map(Value::as_str).collect();
                    let logged = |key: &str| self.in_txn(e, |k| matches!(k, EventKind::EffectCompensated { key: c, .. } if c == key));
                    if let Some(left) = self.s.effects.iter().find(|f| f.round == round && f.in_act && !(named.contains(f.key.as_str()) && logged(&f.key))) {
                        return Err(v(Invariant::CommitKeyedEffects, at(e), format!("round {round} failed but its effect {} ({}) was not compensated", left.key, left.tool)));
                    }
                }
                if r.phase == Phase::RoundAdvanced {
                    self.round += 1;
                    self.rounds += 1;
                    self.completed = None;
                    self.commit_key = None;
                    self.round_measurement = None;
                    self.round_candidate = None;
                    self.round_looks.clear();
                    self.partials.clear();
                    self.round_progress = None;
                    self.round_measure_error = false;
                    self.round_act_error = false;
                    self.round_score = None;
                    return Ok(());
                }
            }
            _ => {}
        }
        self.completed = Some(r.phase);
        Ok(())
    }

    /// MEASURE completes in the transaction of the look that decided (or with the error, or with
    /// a stop for the budget or the pool that the ledger justifies).
    fn measured(&mut self, e: &Event, r: &Receipt, stop: bool) -> Result<(), Violation> {
        let fail = |why: String| Err(v(Invariant::ControllerOwnedMeasurement, at(e), why));
        if !self.pending.is_empty() {
            return fail(format!("measurements {:?} were logged outside a look", self.pending.iter().map(|m| m.id).collect::<Vec<_>>()));
        }
        // A failed ACT leaves nothing to measure: MEASURE skips, reading and spending nothing.
        if self.round_act_error != r.effect.get("act_error").is_some() {
            return fail(format!("MEASURE {} although ACT {}", if self.round_act_error { "measured" } else { "skipped" }, if self.round_act_error { "failed" } else { "produced a candidate" }));
        }
        if self.round_act_error {
            self.round_measure_error = true;
            return Ok(());
        }
        let compared = self.champion.is_some() && self.champion != self.round_candidate;
        if r.effect.get("error").is_some() {
            if let Some(o) = &self.objective {
                self.episodes += look_cost(o, compared);
            }
            self.blocks += 1;
            self.round_measure_error = true;
            return Ok(());
        }
        let recorded: Option<Progress> = r.effect.get("progress").cloned().and_then(|p| serde_json::from_value(p).ok());
        if stop {
            let (Some(o), Some(before)) = (&self.objective, &self.round_progress) else {
                return fail("MEASURE stopped a comparison that had no look".into());
            };
            let over_budget = o.budget.max_episodes.is_some_and(|max| self.episodes + look_cost(o, compared) > max);
            let pool_spent = o.block_seeds(self.blocks).is_none();
            let why = recorded.as_ref().and_then(|p| p.stopped.clone()).unwrap_or_default();
            let expected = Procedure::new(&o.gate, o.comparison, self.comparisons + 1).map(|p| p.stop(before, why)).ok();
            if !(over_budget || pool_spent) || recorded != expected || before.decision.is_some() {
                return fail("MEASURE stopped the comparison although the budget and the pool allowed another look".into());
            }
            self.round_progress = recorded;
            return Ok(());
        }
        let logged = self.in_txn(e, |k| matches!(k, EventKind::LookRecorded { .. }));
        let decided = self.round_progress.as_ref().is_none_or(|p| p.decision.is_some());
        match self.round_measurement {
            Some(m) if logged && decided && recorded == self.round_progress && r.effect.get("measurement").and_then(Value::as_u64) == Some(m.id) => Ok(()),
            _ => fail("MEASURE receipt does not close a decided comparison with a look recorded in its transaction".into()),
        }
    }

    /// SCORE's verdict is the one the looks decided (or ERROR, BASELINE, or NO_PROGRESS for the
    /// champion measured as itself), its value the candidate's pooled reads, and its alpha this
    /// comparison's share of the campaign's.
    fn scored(&mut self, e: &Event, r: &Receipt) -> Result<(), Violation> {
        let score: Score = serde_json::from_value(r.effect.get("score").cloned().unwrap_or(Value::Null))
            .map_err(|err| v(Invariant::VerifiedTransitions, at(e), format!("SCORE receipt has no readable score: {err}")))?;
        let expected = if self.round_measure_error {
            Verdict::Error
        } else if self.round_looks.is_empty() {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("SCORE {} without a host measurement", score.verdict.as_str())));
        } else {
            match (&self.champion, &self.round_progress) {
                (None, _) => Verdict::Baseline,
                (Some(_), Some(p)) => p.decision.unwrap_or(Verdict::Error),
                (Some(_), None) => Verdict::NoProgress,
            }
        };
        if score.verdict != expected {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("SCORE {} where the recorded looks decide {}", score.verdict.as_str(), expected.as_str())));
        }
        let value = pooled_rate(self.round_looks.iter().map(|l| &l.candidate));
        if score.verdict != Verdict::Error && score.value != value {
            return Err(v(Invariant::ControllerOwnedMeasurement, at(e), format!("SCORE used value {:?}, the host measured {value:?}", score.value)));
        }
        if let (Some(o), Some(_), true) = (&self.objective, &self.round_progress, score.verdict != Verdict::Error) {
            let alpha = spending(o.gate.alpha, self.comparisons + 1);
            if score.detail.get("alpha").and_then(Value::as_f64) != Some(alpha) {
                return Err(v(Invariant::VerifiedTransitions, at(e), format!("SCORE spent alpha {}, comparison {} of the campaign may spend {alpha}", score.detail["alpha"], self.comparisons + 1)));
            }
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
        if let Some(o) = &self.objective
            && (material.metric != o.metric || material.comparison != o.comparison.as_str() || material.target != o.target)
        {
            return Err(v(
                Invariant::CommitKeyedEffects,
                at(e),
                format!("commit key material ({} {} {}) is not the bound objective's ({} {} {})", material.metric, material.comparison, material.target, o.metric, o.comparison, o.target),
            ));
        }
        if let Some(m) = self.round_measurement
            && self.round_score.as_ref().is_some_and(|s| s.verdict != Verdict::Error)
            && (material.measurement_generation != m.id || material.evidence_digest != looks_evidence(&self.round_looks) || material.candidate_digest != m.candidate_digest)
        {
            return Err(v(Invariant::CommitKeyedEffects, at(e), "commit key material does not match the round's measurement".into()));
        }
        if !self.commit_keys.insert(key.clone()) {
            return Err(v(Invariant::CommitKeyedEffects, at(e), format!("commit key {key} was already used by an earlier round")));
        }
        self.commit_key = Some(key.clone());
        Ok(key.into())
    }

    fn score_applied(&mut self, e: &Event, r: &Receipt) -> Result<(), Violation> {
        let score = self.round_score.clone().expect("phase order puts SCORE first");
        let str_of = |k: &str| r.effect.get(k).and_then(Value::as_str).map(Digest::from);
        let after = str_of("champion_after");
        let expected_after = if score.verdict.promotes() { self.round_measurement.map(|m| m.candidate_digest.clone()) } else { self.champion.clone() };
        if str_of("champion_before") != self.champion || after != expected_after {
            return Err(v(
                Invariant::VerifiedTransitions,
                at(e),
                format!(
                    "champion moved to {} on a {} verdict; expected {}",
                    after.as_ref().map_or("none", |d| d.as_str()),
                    score.verdict.as_str(),
                    expected_after.as_ref().map_or("none", |d| d.as_str())
                ),
            ));
        }
        let stagnation = score.verdict.next_stagnation(self.stagnation);
        if r.effect.get("stagnation_after").and_then(Value::as_u64) != Some(u64::from(stagnation)) {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("stagnation set to {} where the verdict gives {stagnation}", r.effect["stagnation_after"])));
        }
        self.stagnation = stagnation;
        if self.round_progress.is_some() && score.verdict != Verdict::Error {
            self.comparisons += 1;
            self.alpha_spent += self.objective.as_ref().map_or(0.0, |o| spending(o.gate.alpha, self.comparisons));
        }
        if r.effect.get("alpha_spent_after").and_then(Value::as_f64) != Some(self.alpha_spent) {
            return Err(v(Invariant::VerifiedTransitions, at(e), format!("alpha spent set to {} where the comparisons give {}", r.effect["alpha_spent_after"], self.alpha_spent)));
        }
        if !matches!(score.verdict, Verdict::Baseline | Verdict::Error) {
            for skill in &self.round_actions {
                let c = self.skills.entry(skill.clone()).or_default();
                c.0 += 1;
                c.1 += u64::from(score.verdict == Verdict::Progress);
            }
        }
        if score.verdict.promotes() {
            self.champion = after;
            self.champion_value = pooled_rate(self.round_looks.iter().map(|l| &l.candidate));
        }
        Ok(())
    }

    fn exit(&mut self, e: &Event, reason: ExitReason) -> Result<(), Violation> {
        if self.completed.is_some() {
            return Err(v(Invariant::ExitOnlyTermination, at(e), "exit in the middle of a round".into()));
        }
        if let Some(o) = &self.objective {
            let ok = match reason {
                ExitReason::ExitTargetMet => self.accepted.as_ref().is_some_and(|(c, passed)| *passed && Some(c) == self.champion.as_ref()),
                ExitReason::ExitBudgetSpent => {
                    o.budget.max_rounds.is_some_and(|m| self.rounds >= m)
                        || o.budget.max_episodes.is_some_and(|m| self.episodes + look_cost(o, self.champion.is_some()) > m)
                        || o.block_seeds(self.blocks).is_none()
                        || o.budget.max_wall_time_s.is_some()
                }
            };
            if !ok {
                return Err(v(Invariant::ExitOnlyTermination, at(e), format!("{} but the ledger does not satisfy that exit condition", reason.as_str())));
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
        let logged_measurements: BTreeSet<u64> = self
            .s
            .events
            .iter()
            .filter_map(|e| match &e.kind {
                EventKind::MeasurementRecorded { measurement, .. } | EventKind::AcceptanceMeasured { measurement, .. } => Some(*measurement),
                _ => None,
            })
            .collect();
        let logged_calls: BTreeSet<u64> = self.s.events.iter().filter_map(|e| if let EventKind::ToolCalled { call, .. } = &e.kind { Some(*call) } else { None }).collect();
        for m in &self.s.measurements {
            let logged = logged_measurements.contains(&m.id);
            if !logged || m.owner != "host" {
                return Err(v(Invariant::ControllerOwnedMeasurement, "measurements table".into(), format!("measurement {} was not recorded by the host in the log", m.id)));
            }
        }
        for q in &self.s.quality {
            if !self.measurement_rows.contains_key(&q.measurement_id) {
                return Err(v(
                    Invariant::MeasuredQuality,
                    "tool_quality table".into(),
                    format!("quality of {} on {} cites measurement {}, which the host never recorded", q.tool, q.benchmark, q.measurement_id),
                ));
            }
        }
        for c in &self.s.calls {
            if !logged_calls.contains(&c.call_id) {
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
            && st.blocks_used == self.blocks
            && st.comparisons == self.comparisons
            && st.alpha_spent == self.alpha_spent
            && st.exit_read == self.exit_read
            && st.episodes_spent == self.episodes
            && st.exit.as_ref().map(|x| x.reason) == self.exited
            && st.objective_digest == self.digest;
        if !consistent {
            return Err(v(
                Invariant::LogBeforeAdvance,
                "state table".into(),
                format!(
                    "state says round {} after {}, the log says round {} after {} (or champion/stagnation/exit differ)",
                    st.round.round,
                    st.round.completed.map_or("none", Phase::as_str),
                    self.round,
                    self.completed.map_or("none", Phase::as_str)
                ),
            ));
        }
        Ok(())
    }
}

fn json_of<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

fn v(invariant: Invariant, at: String, what: String) -> Violation {
    Violation { invariant, at, what }
}
