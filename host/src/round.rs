//! The round transaction: `Bind -> Analyze -> Act -> Measure -> Score -> Commit`, durable at
//! every step, and the recovery that completes the first missing phase.
//!
//! Invariants this module maintains (and `replay.rs` re-checks from the ledger):
//! - A phase runs only when every earlier phase of its round has a receipt; its receipt, its
//!   `PhaseCompleted` event and the new [`RunState`] are written in one ledger transaction, so a
//!   kill leaves either the old state or the new one.
//! - Work that leaves the transaction (a backend action, an evaluation) is a *wait* launched under
//!   the controller's generation; its completion is accepted only from that generation, in the
//!   same transaction as the phase receipt. Waits an older generation left open are abandoned at
//!   controller start, and their phase runs again.
//! - The commit key is fixed at `READY_TO_SCORE` and every later receipt of the round is keyed by
//!   it; an effect outside the ledger (the notebook row) is applied idempotently under that key.
//! - Measurement is the host's: the backend returns raw per-episode lines; the host parses them
//!   (`measure.rs`) and records the measurement itself.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::acceptance::{AcceptanceResult, Holdout};
use crate::artifacts::ArtifactStore;
use crate::crash;
use crate::digest::{self, Sha256Hex};
use crate::gate::Verdict;
use crate::ledger::{AcceptanceVerdict, Counter, EventKind, ExitReason, Ledger, MeasurementRecord, Receipt, Result as LedgerResult, Writer, now_us};
use crate::measure::signing::{self, EvaluatorProvenance};
use crate::measure::{self, EpisodeId, EpisodeOutcome};
use crate::notebook::{self, NotebookRow};
use crate::objective::{self, Objective};

/// The phases of a round, in order. The last six are the commit sub-phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Phase {
    Bind,
    Analyze,
    Act,
    Measure,
    Score,
    ReadyToScore,
    ScoreApplied,
    RegistrationCommitted,
    CleanupComplete,
    LedgerCommitted,
    RoundAdvanced,
}

impl Phase {
    pub const ALL: [Phase; 11] = [
        Phase::Bind,
        Phase::Analyze,
        Phase::Act,
        Phase::Measure,
        Phase::Score,
        Phase::ReadyToScore,
        Phase::ScoreApplied,
        Phase::RegistrationCommitted,
        Phase::CleanupComplete,
        Phase::LedgerCommitted,
        Phase::RoundAdvanced,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Bind => "BIND",
            Phase::Analyze => "ANALYZE",
            Phase::Act => "ACT",
            Phase::Measure => "MEASURE",
            Phase::Score => "SCORE",
            Phase::ReadyToScore => "READY_TO_SCORE",
            Phase::ScoreApplied => "SCORE_APPLIED",
            Phase::RegistrationCommitted => "REGISTRATION_COMMITTED",
            Phase::CleanupComplete => "CLEANUP_COMPLETE",
            Phase::LedgerCommitted => "LEDGER_COMMITTED",
            Phase::RoundAdvanced => "ROUND_ADVANCED",
        }
    }

    /// The phase after this one within a round (`None` after `ROUND_ADVANCED`).
    pub fn next(self) -> Option<Phase> {
        Phase::ALL.iter().position(|&p| p == self).and_then(|i| Phase::ALL.get(i + 1).copied())
    }

    /// Whether receipts of this phase are keyed by the commit key.
    pub fn is_commit(self) -> bool {
        self >= Phase::ReadyToScore
    }
}

/// The receipt key of a round's phases before its commit key exists.
pub fn round_key(round: u64) -> String {
    format!("round-{round}")
}

/// The canonical run state, rewritten by every transition.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunState {
    pub run_id: String,
    pub objective_digest: Sha256Hex,
    pub created_at_us: u64,
    /// The in-flight round record.
    pub round: RoundRecord,
    pub champion: Option<Champion>,
    pub stagnation: u32,
    pub episodes_spent: u64,
    /// Per strategy class: rounds tried and rounds that promoted (bounded by the number of classes).
    pub strategy_stats: BTreeMap<String, ClassStats>,
    /// Per skill: the recorded evidence and the lifecycle it supports (updated only at
    /// REGISTRATION_COMMITTED, from committed verdicts).
    #[serde(default)]
    pub skills: BTreeMap<String, SkillEvidence>,
    pub last_strategy: Option<String>,
    /// The last acceptance evaluation (of the champion of its time), when the objective has a
    /// holdout.
    #[serde(default)]
    pub acceptance: Option<AcceptanceResult>,
    pub exit: Option<ExitRecord>,
}

impl RunState {
    pub fn new(run_id: String, objective_digest: Sha256Hex) -> Self {
        RunState {
            run_id,
            objective_digest,
            created_at_us: now_us(),
            round: RoundRecord::new(0),
            champion: None,
            stagnation: 0,
            episodes_spent: 0,
            strategy_stats: BTreeMap::new(),
            skills: BTreeMap::new(),
            last_strategy: None,
            acceptance: None,
            exit: None,
        }
    }

    /// The phase recovery runs next (`None` once the run has exited).
    pub fn next_phase(&self) -> Option<Phase> {
        if self.exit.is_some() {
            return None;
        }
        match self.round.completed {
            None => Some(Phase::Bind),
            Some(p) => p.next(),
        }
    }
}

/// A skill's evidence in this run: comparison rounds that used it, and how many promoted.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SkillEvidence {
    pub rounds: u64,
    pub improving: u64,
    pub lifecycle: crate::skills::library::Lifecycle,
}

impl Default for SkillEvidence {
    fn default() -> Self {
        SkillEvidence { rounds: 0, improving: 0, lifecycle: crate::skills::library::Lifecycle::Candidate }
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct ClassStats {
    pub tried: u64,
    pub promoted: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ExitRecord {
    pub reason: ExitReason,
    pub detail: String,
}

/// The canonical in-flight round record.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RoundRecord {
    pub round: u64,
    /// The last phase of this round with a receipt.
    pub completed: Option<Phase>,
    pub action_set: Option<ActionSet>,
    pub candidate: Option<Candidate>,
    pub measurement: Option<MeasurementRecord>,
    pub measure_error: Option<String>,
    pub score: Option<Score>,
    pub commit_key: Option<Sha256Hex>,
    /// The registry tool this round's candidate is, when the round measures a tool directly.
    #[serde(default)]
    pub tool_under_test: Option<String>,
    /// Open waits (launched, not completed) by id.
    pub waits: BTreeMap<u64, Wait>,
}

impl RoundRecord {
    pub fn new(round: u64) -> Self {
        RoundRecord { round, completed: None, action_set: None, candidate: None, measurement: None, measure_error: None, score: None, commit_key: None, tool_under_test: None, waits: BTreeMap::new() }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Wait {
    pub id: u64,
    pub generation: u64,
    pub purpose: String,
}

/// What the controller chose for a round, with its reasons; logged before anything acts.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ActionSet {
    pub actions: Vec<Action>,
    pub strategy_class: String,
    pub rationale: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Action {
    pub skill: String,
    pub tool: String,
    #[serde(default)]
    pub params: Value,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Candidate {
    pub digest: Sha256Hex,
    pub summary: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Champion {
    pub round: u64,
    pub candidate_digest: Sha256Hex,
    pub measurement_id: u64,
    pub evidence_digest: Sha256Hex,
    pub value: f64,
    pub successes: u64,
    pub episodes: u64,
}

/// The gate's verdict on a round's candidate.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Score {
    pub verdict: Verdict,
    pub value: Option<f64>,
    pub champion_value: Option<f64>,
    /// Rule-specific evidence (half-width, threshold, McNemar, ...).
    pub detail: Value,
    /// The stagnation counter reached the objective's limit: the next action set must come from
    /// a different strategy class.
    pub must_switch_strategy: bool,
}

/// The material the commit key is derived from, in canonical JSON (see `docs/ledger-format.md`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CommitKeyMaterial {
    pub objective_digest: Sha256Hex,
    pub round: u64,
    pub measurement_generation: u64,
    pub candidate_digest: Sha256Hex,
    pub evidence_digest: Sha256Hex,
    pub metric: String,
    pub comparison: String,
    pub target: f64,
}

impl CommitKeyMaterial {
    /// `sha256:` + hex sha256 of the material's canonical JSON.
    pub fn key(&self) -> Sha256Hex {
        digest::canonical_sha256(self)
    }
}

/// What the controller sees when it chooses an action set.
pub struct RoundContext<'a> {
    pub objective: &'a Objective,
    pub state: &'a RunState,
    /// The notebook rows read at bind time: data, never instructions.
    pub notebook: &'a [NotebookRow],
    /// The backend's tools with their quality on this suite, derived now.
    pub tools: &'a [ToolStanding],
}

/// One tool as a controller sees it when it chooses: its measured quality on the objective's
/// suite, derived at ANALYZE from the ledger's record and the tool's current artifact.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ToolStanding {
    pub name: String,
    pub kind: crate::registry::Kind,
    pub quality: crate::registry::Quality,
    /// The backend can measure this tool's artifact directly (an `evaluate-tool` round), so its
    /// quality governs unattended use: only effective or ineffective (a measurement that still
    /// holds) may be used; unvalidated or stale must be measured first. A tool the backend
    /// cannot measure is trusted on its reliability, and its product is measured every round.
    pub measurable: bool,
}

/// Decides *what* to try each round.
pub trait Controller {
    fn name(&self) -> String;
    fn analyze(&mut self, ctx: &RoundContext<'_>) -> Result<ActionSet>;
    /// What the last `analyze` cost beyond the host's wall time (an LLM controller's tokens),
    /// as a JSON object merged into ANALYZE's `cost`; `null` when there is nothing to add.
    fn cost(&self) -> Value {
        Value::Null
    }
}

/// What an action produced: the candidate artifact's bytes and a one-line summary.
pub struct ActOutput {
    pub artifact: Vec<u8>,
    pub summary: String,
    /// Set when the candidate *is* a registry tool's current artifact (an `evaluate-tool` action):
    /// the round's measurement is then a direct measurement of that tool and sets its quality
    /// at REGISTRATION_COMMITTED.
    pub measures_tool: Option<String>,
}

/// An evaluator's raw per-episode lines and which evaluator (and argv) produced them.
pub struct Evaluation {
    pub raw: Vec<u8>,
    pub evaluator: EvaluatorProvenance,
}

/// Executes actions and evaluations. Implementations must not decide anything the host owns:
/// `evaluate` returns raw per-episode lines; the host parses, signs and scores them.
pub trait Backend {
    fn act(&mut self, round: u64, champion: Option<&[u8]>, actions: &ActionSet, scratch: &std::path::Path) -> Result<ActOutput>;
    /// The tools a controller may put in an action set, with their quality on `suite` (`ledger`
    /// holds the quality records; `champion` is the current one). None by default.
    fn tool_standings(&self, _ledger: &Ledger, _suite: &str, _threshold: f64, _champion: Option<&Champion>) -> Result<Vec<ToolStanding>> {
        Ok(Vec::new())
    }
    /// Runs `evaluator` (the objective's, or its acceptance holdout's) on `episodes`.
    fn evaluate(&mut self, round: u64, candidate: &[u8], episodes: &[EpisodeId], evaluator: &objective::Evaluator) -> Result<Evaluation>;
}

/// Evidence of one arm handed to the scorer.
pub struct Arm<'a> {
    pub successes: u64,
    pub episodes: u64,
    pub outcomes: &'a [EpisodeOutcome],
}

/// Turns measurements into a verdict.
pub trait Scorer {
    fn score(&self, objective: &Objective, champion: Option<Arm<'_>>, candidate: Arm<'_>) -> Result<(Verdict, Value)>;
}

/// How a `step` ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    Phase {
        round: u64,
        phase: Phase,
    },
    /// The champion met the target and was evaluated on the acceptance holdout.
    Acceptance(AcceptanceResult),
    Exited(ExitRecord),
}

/// The round engine: drives one run's ledger through phases on behalf of one controller generation.
pub struct Engine<'a> {
    ledger: Ledger,
    store: ArtifactStore,
    objective: objective::Loaded,
    generation: u64,
    controller: &'a mut dyn Controller,
    backend: &'a mut dyn Backend,
    scorer: &'a dyn Scorer,
    notebook: Vec<NotebookRow>,
    /// Signs every measurement this engine records.
    key: signing::Key,
}

/// Why the engine stopped without an exit.
#[derive(Debug, thiserror::Error)]
pub enum Halt {
    #[error("objective {path} changed since the run bound it: expected {expected}, found {found}; the run is halted (restore the file to resume)")]
    ObjectiveChanged { path: PathBuf, expected: Sha256Hex, found: String },
}

impl<'a> Engine<'a> {
    /// Starts a controller generation on an open ledger: takes the next generation from the
    /// durable high-water mark and abandons waits older generations left open, in one transaction.
    pub fn start(ledger: Ledger, objective: objective::Loaded, controller: &'a mut dyn Controller, backend: &'a mut dyn Backend, scorer: &'a dyn Scorer) -> Result<Self> {
        let store = ArtifactStore::open(ledger.run_dir().join("artifacts"))?;
        let name = controller.name();
        let generation = ledger.write(0, |w| {
            let generation = w.next(Counter::Generation)?;
            w.set_generation(generation);
            let mut state = w.state()?;
            let round = state.round.round;
            let stale: Vec<Wait> = std::mem::take(&mut state.round.waits).into_values().collect();
            w.append(round, EventKind::ControllerStarted { controller: name.clone() })?;
            for wait in stale {
                w.append(round, EventKind::WaitAbandoned { wait: wait.id, wait_generation: wait.generation })?;
            }
            w.put_state(&state)?;
            Ok(generation)
        })?;
        let key = signing::Key::for_run(ledger.run_dir())?;
        Ok(Engine { ledger, store, objective, generation, controller, backend, scorer, notebook: Vec::new(), key })
    }

    /// The suite's notebook, shared with the objective's other runs.
    pub fn notebook_path(&self) -> PathBuf {
        self.objective.objective.notebook_path(&self.objective.path)
    }

    pub fn generation(&self) -> u64 {
        self.generation
    }

    pub fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    pub fn into_ledger(self) -> Ledger {
        self.ledger
    }

    /// Runs phases until the run exits (or `max_phases` phases have run).
    pub fn run(&mut self, max_phases: Option<u64>, mut on_step: impl FnMut(&Step, &RunState)) -> Result<Option<ExitRecord>> {
        let mut done = 0u64;
        loop {
            if max_phases.is_some_and(|m| done >= m) {
                return Ok(None);
            }
            let step = self.step()?;
            let state = self.ledger.state()?;
            on_step(&step, &state);
            if let Step::Exited(exit) = step {
                return Ok(Some(exit));
            }
            done += 1;
        }
    }

    /// Completes the first missing phase (or records the exit, if the exit condition holds at a
    /// round boundary).
    pub fn step(&mut self) -> Result<Step> {
        let state = self.ledger.state()?;
        if let Some(exit) = &state.exit {
            return Ok(Step::Exited(exit.clone()));
        }
        let phase = state.next_phase().expect("a run that has not exited has a next phase");
        if phase == Phase::Bind
            && let Some(champion) = self.untested_champion(&state)
        {
            return Ok(Step::Acceptance(self.accept_champion(champion)?));
        }
        if phase == Phase::Bind
            && let Some(exit) = self.exit_condition(&state)
        {
            let round = state.round.round;
            self.ledger.write(self.generation, |w| {
                let mut s = w.state()?;
                s.exit = Some(exit.clone());
                w.append(round, EventKind::Exited { reason: exit.reason, detail: exit.detail.clone() })?;
                w.put_state(&s)
            })?;
            return Ok(Step::Exited(exit));
        }
        crash::boundary("round.before_phase");
        let round = state.round.round;
        match phase {
            Phase::Bind => self.bind(state)?,
            Phase::Analyze => self.analyze(state)?,
            Phase::Act => self.act(state)?,
            Phase::Measure => self.measure(state)?,
            Phase::Score => self.score(state)?,
            Phase::ReadyToScore => self.ready_to_score(state)?,
            Phase::ScoreApplied => self.score_applied(state)?,
            Phase::RegistrationCommitted => self.registration_committed(state)?,
            Phase::CleanupComplete => self.cleanup_complete(state)?,
            Phase::LedgerCommitted => self.ledger_committed(state)?,
            Phase::RoundAdvanced => self.round_advanced(state)?,
        }
        Ok(Step::Phase { round, phase })
    }

    /// Exit is checked only at a round boundary: target met by the champion (and, with a
    /// holdout, its acceptance passed), or a budget spent.
    fn exit_condition(&self, state: &RunState) -> Option<ExitRecord> {
        let o = &self.objective.objective;
        if let Some(ch) = &state.champion
            && o.comparison.holds(ch.value, o.target)
        {
            let mut detail = format!("champion from round {} measured {} {} {} {}", ch.round, o.metric, fmt_rate(ch.value), o.comparison, o.target);
            let accepted = match (&o.acceptance, &state.acceptance) {
                (None, _) => true,
                (Some(_), Some(a)) if a.candidate_digest == ch.candidate_digest && a.passed => {
                    detail.push_str(&format!("; acceptance holdout {}", a.figure()));
                    true
                }
                _ => false,
            };
            if accepted {
                return Some(ExitRecord { reason: ExitReason::ExitTargetMet, detail });
            }
        }
        let spent = |detail: String| Some(ExitRecord { reason: ExitReason::ExitBudgetSpent, detail });
        if let Some(max) = o.budget.max_rounds
            && state.round.round >= max
        {
            return spent(format!("{max} round(s) committed (budget.max_rounds)"));
        }
        if let Some(max) = o.budget.max_episodes
            && state.episodes_spent + u64::from(o.episodes) > max
        {
            return spent(format!("{} episode(s) spent; another evaluation of {} would exceed budget.max_episodes = {max}", state.episodes_spent, o.episodes));
        }
        if let Some(max) = o.budget.max_wall_time_s {
            let elapsed = now_us().saturating_sub(state.created_at_us) as f64 / 1e6;
            if elapsed >= max {
                return spent(format!("{elapsed:.0} s since the run started (budget.max_wall_time_s = {max})"));
            }
        }
        None
    }

    /// The champion, when it meets the target, the objective has a holdout, and this champion
    /// has not been through acceptance yet.
    fn untested_champion(&self, state: &RunState) -> Option<Champion> {
        let o = &self.objective.objective;
        let ch = state.champion.as_ref()?;
        let tested = state.acceptance.as_ref().is_some_and(|a| a.candidate_digest == ch.candidate_digest);
        (o.acceptance.is_some() && !tested && o.comparison.holds(ch.value, o.target)).then(|| ch.clone())
    }

    /// The acceptance phase: evaluates the champion on the holdout (the only read of it), and
    /// records the signed measurement, its verdict and the new state in one transaction with the
    /// wait's completion. A kill before that leaves the wait open; the next start abandons it and
    /// the phase runs again.
    fn accept_champion(&mut self, champion: Champion) -> Result<AcceptanceResult> {
        let o = self.objective.objective.clone();
        let spec = o.acceptance.as_ref().context("acceptance without a holdout")?;
        let wait = self.launch("acceptance")?;
        let state = self.ledger.state()?;
        let round = state.round.round;
        let episodes = Holdout::new(spec).episodes();
        let bytes = self.store.get(&champion.candidate_digest)?;
        let Evaluation { raw, evaluator } = self.backend.evaluate(round, &bytes, &episodes, &spec.evaluator).context("acceptance evaluator failed")?;
        let evidence_digest = self.store.put(&raw)?;
        let outcomes = measure::parse_episodes(&raw, &episodes).context("the acceptance evaluator's episode lines")?;
        let (k, n) = (measure::successes(&outcomes), outcomes.len() as u64);
        let (lower, upper) = crate::gate::wilson(crate::gate::Counts::new("acceptance", k, n)?, 0.95)?;
        self.accept(&state, wait)?;
        let (generation, key) = (self.generation, &self.key);
        let (run_id, objective_digest) = (state.run_id.clone(), state.objective_digest.clone());
        let result = self.ledger.write(generation, |w| {
            let reading =
                Reading { round, generation, candidate_digest: &champion.candidate_digest, evidence_digest: &evidence_digest, outcomes: &outcomes, evaluator, acceptance_of: Some(champion.round) };
            let record = reading.put_signed(w, key, &o, &run_id, &objective_digest)?;
            let id = record.id;
            let result = AcceptanceResult {
                champion_round: champion.round,
                candidate_digest: champion.candidate_digest.clone(),
                measurement: id,
                successes: k,
                episodes: n,
                value: record.value,
                lower,
                upper,
                target: spec.target,
                passed: o.comparison.holds(record.value, spec.target),
            };
            let verdict = if result.passed { AcceptanceVerdict::AcceptancePassed } else { AcceptanceVerdict::AcceptanceFailed };
            let mut s = w.state()?;
            s.round.waits.remove(&wait);
            w.append(round, EventKind::WaitCompleted { wait, wait_generation: generation })?;
            w.append(round, EventKind::AcceptanceMeasured { measurement: id, champion_round: champion.round, evidence_digest: evidence_digest.clone(), verdict, detail: result.figure() })?;
            s.acceptance = Some(result.clone());
            w.put_state(&s)?;
            Ok(result)
        })?;
        crash::boundary("round.after_effect");
        Ok(result)
    }

    /// Writes a phase receipt, its event and the new state in one transaction. `extra` runs in
    /// the same transaction and may add fields to the effect.
    fn commit(&self, mut state: RunState, phase: Phase, mut effect: Value, extra: impl FnOnce(&mut Writer, &mut RunState) -> LedgerResult<Value>) -> Result<()> {
        let round = state.round.round;
        let key = if phase.is_commit() { state.round.commit_key.clone().ok_or_else(|| anyhow!("round {round}: {} has no commit key", phase.as_str()))? } else { round_key(round) };
        state.round.completed = Some(phase);
        let generation = self.generation;
        self.ledger.write(generation, |w| {
            if let (Value::Object(e), Value::Object(more)) = (&mut effect, extra(w, &mut state)?) {
                e.extend(more);
            }
            w.complete_phase(Receipt { key, round, phase, generation, effect })?;
            w.put_state(&state)
        })?;
        Ok(())
    }

    /// Records a wait for work that leaves the transaction (a backend action, an evaluation, a
    /// timer), under this generation; only this generation may complete it.
    pub fn launch(&self, purpose: &str) -> Result<u64> {
        let round = self.ledger.state()?.round.round;
        let id = self.ledger.write(self.generation, |w| {
            let id = w.next(Counter::Wait)?;
            let mut s = w.state()?;
            s.round.waits.insert(id, Wait { id, generation: self.generation, purpose: purpose.to_string() });
            w.append(round, EventKind::WaitLaunched { wait: id, purpose: purpose.to_string() })?;
            w.put_state(&s)?;
            Ok(id)
        })?;
        crash::boundary("round.after_launch");
        Ok(id)
    }

    fn bind(&mut self, state: RunState) -> Result<()> {
        let path = self.objective.path.clone();
        let found = match std::fs::read(&path) {
            Ok(bytes) => digest::sha256(&bytes),
            Err(e) => format!("unreadable ({e})"),
        };
        if found != state.objective_digest {
            let round = state.round.round;
            let expected = state.objective_digest.clone();
            self.ledger.write(self.generation, |w| w.append(round, EventKind::ObjectiveChanged { expected: expected.clone(), found: found.clone() }))?;
            return Err(Halt::ObjectiveChanged { path, expected, found }.into());
        }
        self.notebook = notebook::read(&self.notebook_path())?;
        let effect = json!({ "objective_digest": found, "notebook_rows": self.notebook.len() });
        self.commit(state, Phase::Bind, effect, |_, _| Ok(Value::Null))
    }

    fn analyze(&mut self, mut state: RunState) -> Result<()> {
        if self.notebook.is_empty() {
            self.notebook = notebook::read(&self.notebook_path())?;
        }
        let started = Instant::now();
        // The controller never sees the holdout.
        let view = crate::acceptance::redacted(&self.objective.objective);
        let tools = self.backend.tool_standings(&self.ledger, &view.suite, view.quality_threshold(), state.champion.as_ref()).context("reading the tools' quality")?;
        let ctx = RoundContext { objective: &view, state: &state, notebook: &self.notebook, tools: &tools };
        let action_set = self.controller.analyze(&ctx).context("controller failed to choose an action set")?;
        let mut cost = json!({ "wall_us": started.elapsed().as_micros() as u64 });
        if let (Value::Object(c), Value::Object(more)) = (&mut cost, self.controller.cost()) {
            c.extend(more);
        }
        let effect = json!({ "controller": self.controller.name(), "action_set": action_set, "cost": cost });
        state.round.action_set = Some(action_set);
        self.commit(state, Phase::Analyze, effect, |_, _| Ok(Value::Null))
    }

    fn act(&mut self, _state: RunState) -> Result<()> {
        let wait = self.launch("act")?;
        let state = self.ledger.state()?;
        let round = state.round.round;
        let actions = state.round.action_set.clone().context("ACT without an action set")?;
        let champion = state.champion.as_ref().map(|c| self.store.get(&c.candidate_digest)).transpose()?;
        let scratch = scratch_dir(self.ledger.run_dir(), round);
        std::fs::create_dir_all(&scratch)?;
        let out = self.backend.act(round, champion.as_deref(), &actions, &scratch).context("backend action failed")?;
        let digest = self.store.put(&out.artifact)?;
        let candidate = Candidate { digest: digest.clone(), summary: out.summary };
        let effect = json!({ "candidate": candidate, "measures_tool": out.measures_tool });
        self.complete(state, wait, Phase::Act, effect, |s| {
            s.round.candidate = Some(candidate);
            s.round.tool_under_test = out.measures_tool;
        })
    }

    fn measure(&mut self, _state: RunState) -> Result<()> {
        let wait = self.launch("measure")?;
        let state = self.ledger.state()?;
        let round = state.round.round;
        let o = &self.objective.objective;
        let candidate = state.round.candidate.clone().context("MEASURE without a candidate")?;
        let bytes = self.store.get(&candidate.digest)?;
        let episodes = measure::episode_set(&o.tasks, &o.seeds.to_vec());
        let Evaluation { raw, evaluator } = self.backend.evaluate(round, &bytes, &episodes, &o.evaluator).context("evaluator failed")?;
        let evidence_digest = self.store.put(&raw)?;
        let parsed = measure::parse_episodes(&raw, &episodes);
        let n = episodes.len() as u64;
        let generation = self.generation;
        match parsed {
            Ok(outcomes) => {
                let k = measure::successes(&outcomes);
                let effect_base = json!({ "evidence_digest": evidence_digest, "successes": k, "episodes": n, "owner": "host" });
                let (run_id, objective_digest) = (state.run_id.clone(), state.objective_digest.clone());
                let key = &self.key;
                let o = o.clone();
                self.complete_with(state, wait, Phase::Measure, effect_base, move |w, s| {
                    let reading = Reading { round, generation, candidate_digest: &candidate.digest, evidence_digest: &evidence_digest, outcomes: &outcomes, evaluator, acceptance_of: None };
                    let record = reading.put_signed(w, key, &o, &run_id, &objective_digest)?;
                    let id = record.id;
                    w.append(round, EventKind::MeasurementRecorded { measurement: id, owner: "host".into(), evidence_digest: evidence_digest.clone() })?;
                    s.episodes_spent += n;
                    s.round.measurement = Some(record);
                    Ok(json!({ "measurement": id }))
                })
            }
            Err(e) => {
                let effect = json!({ "evidence_digest": evidence_digest, "error": e.to_string(), "owner": "host" });
                self.complete(state, wait, Phase::Measure, effect, |s| {
                    s.episodes_spent += n;
                    s.round.measure_error = Some(e.to_string());
                })
            }
        }
    }

    fn complete(&self, state: RunState, wait: u64, phase: Phase, effect: Value, apply: impl FnOnce(&mut RunState)) -> Result<()> {
        self.complete_with(state, wait, phase, effect, |_, s| {
            apply(s);
            Ok(Value::Null)
        })
    }

    /// Accepts a wait's completion and commits its phase in the same transaction. A completion
    /// for a wait this generation did not launch is refused and logged instead.
    fn complete_with(&self, state: RunState, wait: u64, phase: Phase, effect: Value, apply: impl FnOnce(&mut Writer, &mut RunState) -> LedgerResult<Value>) -> Result<()> {
        self.accept(&state, wait)?;
        let generation = self.generation;
        self.commit(state, phase, effect, |w, s| {
            s.round.waits.remove(&wait);
            w.append(s.round.round, EventKind::WaitCompleted { wait, wait_generation: generation })?;
            apply(w, s)
        })?;
        crash::boundary("round.after_effect");
        Ok(())
    }

    /// Fencing: a completion is accepted only for an open wait launched by this generation.
    /// Anything else is refused with a durable event. (This process holds the ledger lock, so
    /// the check cannot race the commit that follows it.)
    pub fn accept(&self, state: &RunState, wait: u64) -> Result<()> {
        let generation = self.generation;
        let (wait_generation, reason) = match state.round.waits.get(&wait) {
            Some(w) if w.generation == generation => return Ok(()),
            Some(w) => (w.generation, format!("wait {wait} was launched by generation {}, the current generation is {generation}", w.generation)),
            None => (0, format!("wait {wait} is not open in round {}", state.round.round)),
        };
        let round = state.round.round;
        self.ledger.write(generation, |w| w.append(round, EventKind::StaleCompletionRefused { wait, wait_generation, reason: reason.clone() }))?;
        bail!("completion refused: {reason}")
    }

    fn score(&mut self, mut state: RunState) -> Result<()> {
        let o = &self.objective.objective;
        let (verdict, detail, value) = match (&state.round.measurement, &state.round.measure_error) {
            (Some(m), _) => {
                let cand_outcomes = self.outcomes(&m.evidence_digest)?;
                let champ_outcomes = state.champion.as_ref().map(|c| self.outcomes(&c.evidence_digest)).transpose()?;
                let champion = state.champion.as_ref().zip(champ_outcomes.as_deref()).map(|(c, out)| Arm { successes: c.successes, episodes: c.episodes, outcomes: out });
                let candidate = Arm { successes: m.successes, episodes: m.episodes, outcomes: &cand_outcomes };
                match self.scorer.score(o, champion, candidate) {
                    Ok((v, d)) => (v, d, Some(m.value)),
                    Err(e) => (Verdict::Error, json!({ "error": e.to_string() }), Some(m.value)),
                }
            }
            (None, Some(err)) => (Verdict::Error, json!({ "error": err }), None),
            (None, None) => bail!("SCORE without a measurement"),
        };
        let after = verdict.next_stagnation(state.stagnation);
        let must_switch = o.stagnation_rounds > 0 && after >= o.stagnation_rounds;
        let score = Score { verdict, value, champion_value: state.champion.as_ref().map(|c| c.value), detail, must_switch_strategy: must_switch };
        let effect = json!({ "score": score });
        state.round.score = Some(score);
        self.commit(state, Phase::Score, effect, |_, _| Ok(Value::Null))
    }

    fn outcomes(&self, evidence: &str) -> Result<Vec<EpisodeOutcome>> {
        let o = &self.objective.objective;
        let episodes = measure::episode_set(&o.tasks, &o.seeds.to_vec());
        Ok(measure::parse_episodes(&self.store.get(evidence)?, &episodes)?)
    }

    fn ready_to_score(&mut self, mut state: RunState) -> Result<()> {
        let material = self.commit_material(&state)?;
        let key = material.key();
        state.round.commit_key = Some(key.clone());
        self.commit(state, Phase::ReadyToScore, json!({ "commit_key": key, "material": material }), |_, _| Ok(Value::Null))
    }

    /// The commit key material of the in-flight round.
    pub fn commit_material(&self, state: &RunState) -> Result<CommitKeyMaterial> {
        let o = &self.objective.objective;
        let r = &state.round;
        let candidate = r.candidate.as_ref().context("commit without a candidate")?;
        let (generation, evidence) = match (&r.measurement, &r.measure_error) {
            (Some(m), _) => (m.id, m.evidence_digest.clone()),
            (None, Some(e)) => (0, digest::sha256(e.as_bytes())),
            (None, None) => bail!("commit without a measurement"),
        };
        Ok(CommitKeyMaterial {
            objective_digest: state.objective_digest.clone(),
            round: r.round,
            measurement_generation: generation,
            candidate_digest: candidate.digest.clone(),
            evidence_digest: evidence,
            metric: o.metric.clone(),
            comparison: o.comparison.as_str().to_string(),
            target: o.target,
        })
    }

    fn score_applied(&mut self, mut state: RunState) -> Result<()> {
        let score = state.round.score.clone().context("SCORE_APPLIED without a score")?;
        let before = state.champion.clone();
        let stagnation_before = state.stagnation;
        if score.verdict.promotes() {
            let m = state.round.measurement.clone().context("promotion without a measurement")?;
            state.champion = Some(Champion {
                round: state.round.round,
                candidate_digest: m.candidate_digest,
                measurement_id: m.id,
                evidence_digest: m.evidence_digest,
                value: m.value,
                successes: m.successes,
                episodes: m.episodes,
            });
        }
        state.stagnation = score.verdict.next_stagnation(state.stagnation);
        if let Some(actions) = &state.round.action_set {
            let stats = state.strategy_stats.entry(actions.strategy_class.clone()).or_default();
            stats.tried += 1;
            stats.promoted += u64::from(score.verdict == Verdict::Progress);
            state.last_strategy = Some(actions.strategy_class.clone());
        }
        let effect = json!({
            "verdict": score.verdict,
            "champion_before": before.map(|c| c.candidate_digest),
            "champion_after": state.champion.as_ref().map(|c| c.candidate_digest.clone()),
            "stagnation_before": stagnation_before,
            "stagnation_after": state.stagnation,
        });
        self.commit(state, Phase::ScoreApplied, effect, |_, _| Ok(Value::Null))
    }

    /// Tool-quality and skill-lifecycle updates ride this phase (the registry and skills land
    /// them); a round with none still records the empty update under its commit key.
    fn registration_committed(&mut self, state: RunState) -> Result<()> {
        let update = match (&state.round.tool_under_test, &state.round.measurement, &state.round.candidate) {
            (Some(tool), Some(m), Some(c)) => Some(crate::registry::quality_from_measurement(tool, &c.digest, m).map_err(|e| anyhow!(e))?),
            _ => None,
        };
        let skills = skill_updates(&state);
        let effect = json!({ "tool_quality": update.iter().collect::<Vec<_>>(), "skills": skills });
        self.commit(state, Phase::RegistrationCommitted, effect, |w, s| {
            if let Some(q) = &update {
                w.put_quality(q)?;
                w.append(s.round.round, EventKind::QualityRecorded { tool: q.tool.clone(), benchmark: q.benchmark.clone(), measurement: q.measurement_id })?;
            }
            for u in &skills {
                if u.from != u.to {
                    w.append(s.round.round, EventKind::SkillLifecycleChanged { skill: u.skill.clone(), from: u.from, to: u.to, rounds: u.evidence.rounds, improving: u.evidence.improving })?;
                }
                s.skills.insert(u.skill.clone(), u.evidence.clone());
            }
            Ok(Value::Null)
        })
    }

    fn cleanup_complete(&mut self, state: RunState) -> Result<()> {
        let scratch = scratch_dir(self.ledger.run_dir(), state.round.round);
        let existed = scratch.exists();
        if existed {
            std::fs::remove_dir_all(&scratch).with_context(|| format!("removing {}", scratch.display()))?;
        }
        if !state.round.waits.is_empty() {
            bail!("round {} has open waits at cleanup: {:?}", state.round.round, state.round.waits.keys().collect::<Vec<_>>());
        }
        self.commit(state, Phase::CleanupComplete, json!({ "scratch_removed": existed, "open_waits": 0 }), |_, _| Ok(Value::Null))
    }

    fn ledger_committed(&mut self, state: RunState) -> Result<()> {
        let key = state.round.commit_key.clone().context("LEDGER_COMMITTED without a commit key")?;
        let row = NotebookRow::for_round(&state);
        let path = self.notebook_path();
        let appended = notebook::append_once(&path, &row)?;
        crash::boundary("notebook.after_append");
        let effect = json!({ "notebook_row": digest::canonical_sha256(&row), "appended": appended, "commit_key": key });
        self.commit(state, Phase::LedgerCommitted, effect, |_, _| Ok(Value::Null))
    }

    fn round_advanced(&mut self, mut state: RunState) -> Result<()> {
        let next = state.round.round + 1;
        let key = state.round.commit_key.clone();
        let round = state.round.round;
        // Commit with the finishing round's key, then install the clean record for the next round.
        state.round.completed = Some(Phase::RoundAdvanced);
        let finished = state.round.clone();
        let mut fresh = state.clone();
        fresh.round = RoundRecord::new(next);
        let generation = self.generation;
        self.ledger.write(generation, |w| {
            w.complete_phase(Receipt {
                key: key.clone().unwrap_or_default(),
                round,
                phase: Phase::RoundAdvanced,
                generation,
                effect: json!({ "next_round": next, "open_waits": finished.waits.len() }),
            })?;
            w.put_state(&fresh)
        })?;
        Ok(())
    }
}

/// What the host measured, before the ledger numbers and signs it.
struct Reading<'a> {
    round: u64,
    generation: u64,
    candidate_digest: &'a str,
    evidence_digest: &'a str,
    outcomes: &'a [EpisodeOutcome],
    evaluator: EvaluatorProvenance,
    acceptance_of: Option<u64>,
}

impl Reading<'_> {
    /// Numbers the measurement, signs it under this run's identity and stores it, in `w`'s
    /// transaction. The metric is recomputed here from the outcomes.
    fn put_signed(self, w: &mut Writer, key: &signing::Key, o: &Objective, run_id: &str, objective_digest: &str) -> LedgerResult<MeasurementRecord> {
        let (k, n) = (measure::successes(self.outcomes), self.outcomes.len() as u64);
        let mut record = MeasurementRecord {
            id: w.next(Counter::Measurement)?,
            round: self.round,
            generation: self.generation,
            owner: "host".into(),
            suite: o.suite.clone(),
            metric: o.metric.clone(),
            candidate_digest: self.candidate_digest.to_string(),
            evidence_digest: self.evidence_digest.to_string(),
            value: k as f64 / n as f64,
            successes: k,
            episodes: n,
            outcomes_digest: measure::outcomes_digest(self.outcomes),
            evaluator: self.evaluator,
            signature: String::new(),
            acceptance_of: self.acceptance_of,
        };
        record.signature = key.sign(&record.signed(run_id, objective_digest));
        w.put_measurement(&record)?;
        Ok(record)
    }
}

/// One skill's evidence update at REGISTRATION_COMMITTED.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SkillUpdate {
    pub skill: String,
    pub from: crate::skills::library::Lifecycle,
    pub to: crate::skills::library::Lifecycle,
    pub evidence: SkillEvidence,
}

/// The lifecycle evidence a committed round adds: every distinct skill of its action set gains a
/// round, and an improving one if the verdict was PROGRESS. The baseline (no comparison), failed
/// measurements (ERROR) and rounds that measure a tool are not evidence about a skill.
pub fn skill_updates(state: &RunState) -> Vec<SkillUpdate> {
    let (Some(actions), Some(score)) = (&state.round.action_set, &state.round.score) else { return Vec::new() };
    if matches!(score.verdict, Verdict::Baseline | Verdict::Error) || state.round.tool_under_test.is_some() {
        return Vec::new();
    }
    let mut names: Vec<&str> = actions.actions.iter().map(|a| a.skill.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    names
        .into_iter()
        .map(|name| {
            let before = state.skills.get(name).cloned().unwrap_or_default();
            let rounds = before.rounds + 1;
            let improving = before.improving + u64::from(score.verdict == Verdict::Progress);
            let to = crate::skills::library::next_lifecycle(before.lifecycle, rounds, improving);
            SkillUpdate { skill: name.to_string(), from: before.lifecycle, to, evidence: SkillEvidence { rounds, improving, lifecycle: to } }
        })
        .collect()
}

/// The round's scratch folder; removed at CLEANUP_COMPLETE.
pub fn scratch_dir(run_dir: &std::path::Path, round: u64) -> PathBuf {
    run_dir.join("scratch").join(format!("round-{round}"))
}

fn fmt_rate(v: f64) -> String {
    format!("{v:.3}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The byte form documented in docs/ledger-format.md; changing it breaks every stored key.
    #[test]
    fn commit_key_byte_form_is_pinned() {
        let m = CommitKeyMaterial {
            objective_digest: digest::sha256(b"objective"),
            round: 3,
            measurement_generation: 7,
            candidate_digest: digest::sha256(b"candidate"),
            evidence_digest: digest::sha256(b"evidence"),
            metric: "success_rate".into(),
            comparison: ">=".into(),
            target: 0.7,
        };
        let bytes = String::from_utf8(digest::canonical_json(&m)).unwrap();
        assert_eq!(
            bytes,
            format!(
                r#"{{"candidate_digest":"{}","comparison":">=","evidence_digest":"{}","measurement_generation":7,"metric":"success_rate","objective_digest":"{}","round":3,"target":0.7}}"#,
                digest::sha256(b"candidate"),
                digest::sha256(b"evidence"),
                digest::sha256(b"objective")
            )
        );
        assert_eq!(m.key(), digest::sha256(bytes.as_bytes()));
        assert_eq!(m.key(), "sha256:246957b05c0e8bd094c09e8309f55410a3a1cbbb5f269befafa9e3c962416a20");
    }

    #[test]
    fn phases_are_totally_ordered_and_commit_phases_follow_score() {
        let order: Vec<Phase> = std::iter::successors(Some(Phase::Bind), |p| p.next()).collect();
        assert_eq!(order, Phase::ALL);
        assert!(Phase::ALL.iter().filter(|p| p.is_commit()).eq(Phase::ALL[5..].iter()));
        assert_eq!(serde_json::to_value(Phase::ReadyToScore).unwrap(), "READY_TO_SCORE");
        assert_eq!(Phase::RegistrationCommitted.as_str(), serde_json::to_value(Phase::RegistrationCommitted).unwrap());
    }
}
