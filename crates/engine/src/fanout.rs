//! Fenced fan-out: every evaluation the host runs, split into shards that run at once, and the
//! aggregator that counts a shard's result only under the open wait's fence.
//!
//! Invariants this module maintains (replay re-checks the fence, the adoption of partials across
//! generations and the counted totals from the log; it does not re-derive the plan's digest):
//! - A [`Plan`] splits each reading (an artifact read on a set of episodes) into rectangles:
//!   every task x a contiguous share of the seeds. Its digest binds the subject, the readings,
//!   the evaluator and every shard's episodes, and is fixed in the wait when it is launched.
//! - A shard's result ([`Partial`]) counts only if [`fence`] admits it inside the ledger
//!   transaction that stores it: the token names this run, the open round, an open wait of the
//!   current generation with this plan and subject, and a shard nobody has filled. Anything else
//!   is refused with a `partial_refused` event and counts toward nothing.
//! - Accepted partials are durable as they arrive; a later generation relaunching the same plan
//!   keeps them, so a kill during MEASURE re-evaluates only the missing shards.
//! - A reading is assembled only when every shard is in, its lines in declared episode order, and
//!   parsed against the whole episode set, so the evidence, the outcomes and the signed metric
//!   are the same however the shards were scheduled, retried or split.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{RecvTimeoutError, channel};
use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde_json::json;

use agentic_core::artifacts::ArtifactStore;
use agentic_core::crash;
use agentic_core::digest::{self, Sha256Hex};
use agentic_ledger::schema::{Fanout, Partial, RunState, Token, Wait};
use agentic_ledger::{Counter, EventKind, Ledger};
use agentic_measure::{self as measure, EpisodeId, Evaluation, MeasureError, episode_set};
use agentic_objective::Evaluator;
use agentic_tools::invoke::Cancel;

/// Attempts at one shard before the evaluation fails (a crashed worker or a lost node is retried).
pub const MAX_ATTEMPTS: u32 = 3;

/// How often the aggregator looks for stragglers while it waits for partials.
const POLL: Duration = Duration::from_millis(50);

/// One shard as a backend evaluates it.
pub struct ShardJob<'a> {
    pub round: u64,
    /// The artifact read.
    pub candidate: &'a [u8],
    pub episodes: &'a [EpisodeId],
    pub evaluator: &'a Evaluator,
    /// Unique within the run (`look2-s3-a1`): names the shard's scratch folder.
    pub label: String,
    /// Raised when the shard's result is no longer wanted (the evaluation is complete).
    pub cancel: Cancel,
}

impl<'a> ShardJob<'a> {
    /// One job for a whole reading (a backend's own tests, and callers that do not fan out).
    pub fn whole(round: u64, candidate: &'a [u8], episodes: &'a [EpisodeId], evaluator: &'a Evaluator) -> Self {
        ShardJob { round, candidate, episodes, evaluator, label: "whole".into(), cancel: Cancel::default() }
    }
}

/// The readings of one evaluation and how they are split.
#[derive(Debug, Clone)]
pub struct Plan {
    pub subject: String,
    /// Artifact digests, one per reading (the candidate, then the champion).
    pub readings: Vec<Sha256Hex>,
    /// The episodes every reading is read on, in declared order.
    pub episodes: Vec<EpisodeId>,
    /// Each shard's episodes; the same split for every reading.
    pub split: Vec<Vec<EpisodeId>>,
    pub digest: Sha256Hex,
}

impl Plan {
    /// Splits `episodes` (a rectangle: every task x the same seeds) into `shards` rectangles of
    /// near-equal seed counts (never more shards than seeds). Episodes that are not a rectangle
    /// are one shard. The digest also binds `evaluator`, so partials of another evaluator never
    /// count.
    pub fn new(subject: &str, readings: Vec<Sha256Hex>, episodes: &[EpisodeId], shards: usize, evaluator: &Evaluator) -> Plan {
        let (tasks, seeds) = axes(episodes);
        let split = if episode_set(&tasks, &seeds) == episodes && shards > 1 {
            let n = shards.min(seeds.len()).max(1);
            (0..n).map(|i| episode_set(&tasks, &seeds[i * seeds.len() / n..(i + 1) * seeds.len() / n])).collect()
        } else {
            vec![episodes.to_vec()]
        };
        let digest = digest::canonical_sha256(&json!({ "v": 1, "subject": subject, "readings": readings, "split": split, "evaluator": evaluator }));
        Plan { subject: subject.to_string(), readings, episodes: episodes.to_vec(), split, digest }
    }

    /// Shards over every reading: reading `r`'s shard `s` is index `r * split.len() + s`.
    pub fn len(&self) -> usize {
        self.readings.len() * self.split.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The reading and the episodes of shard `index`.
    pub fn shard(&self, index: u32) -> (usize, &[EpisodeId]) {
        let i = index as usize;
        (i / self.split.len(), &self.split[i % self.split.len()])
    }

    /// What the wait records of this plan.
    pub fn fanout(&self) -> Fanout {
        Fanout { subject: self.subject.clone(), plan: self.digest.clone(), shards: self.len() as u32 }
    }
}

/// Tasks and seeds of an episode list, each in first-appearance order.
fn axes(episodes: &[EpisodeId]) -> (Vec<String>, Vec<u64>) {
    let (mut tasks, mut seeds): (Vec<String>, Vec<u64>) = (Vec::new(), Vec::new());
    for e in episodes {
        if !tasks.contains(&e.task) {
            tasks.push(e.task.clone());
        }
        if !seeds.contains(&e.seed) {
            seeds.push(e.seed);
        }
    }
    (tasks, seeds)
}

/// The fence: why `partial` may not count in `state` under the current `generation`, or `None`
/// when it may. Checked inside the transaction that would store it.
pub fn fence(state: &RunState, generation: u64, partial: &Partial) -> Option<String> {
    let t = &partial.token;
    let Some(wait) = state.round.waits.get(&t.wait) else {
        return Some(format!("wait {} is not open in round {}", t.wait, state.round.round));
    };
    let fanout = wait.fanout.as_ref();
    let filled = state.round.partials.iter().find(|p| p.plan == partial.plan && p.token.shard == t.shard);
    match () {
        _ if t.run_id != state.run_id => Some(format!("the partial is for run {}, this run is {}", t.run_id, state.run_id)),
        _ if t.round != state.round.round => Some(format!("the partial is for round {}, the open round is {}", t.round, state.round.round)),
        _ if t.generation != wait.generation || t.generation != generation => {
            Some(format!("the partial carries generation {}; wait {} was launched by generation {} and generation {generation} is current", t.generation, t.wait, wait.generation))
        }
        _ if fanout.is_none() => Some(format!("wait {} ({}) evaluates no shards", t.wait, wait.purpose)),
        _ if fanout.is_some_and(|f| f.subject != t.subject) => Some(format!("the partial is for {}, wait {} is for {}", t.subject, t.wait, fanout.map_or("", |f| &f.subject))),
        _ if fanout.is_some_and(|f| f.plan != partial.plan) => {
            Some(format!("the partial was evaluated for plan {}, wait {} has plan {}", digest::short_of(&partial.plan, 12), t.wait, fanout.map_or("", |f| digest::short_of(&f.plan, 12))))
        }
        _ if fanout.is_some_and(|f| t.shard >= f.shards) => Some(format!("shard {} is not in the plan ({} shards)", t.shard, fanout.map_or(0, |f| f.shards))),
        _ => filled.map(|p| format!("shard {} is already filled (attempt {})", t.shard, p.token.attempt)),
    }
}

/// Records a wait under `generation` for work that leaves the transaction; with a `plan`, the
/// wait is that evaluation's fan-out: partials of any other plan are dropped in the same
/// transaction, and those of this plan (accepted before a kill) are kept and count.
pub fn launch(ledger: &Ledger, generation: u64, purpose: &str, plan: Option<&Plan>) -> Result<u64> {
    let fanout = plan.map(Plan::fanout);
    Ok(ledger.write(generation, |w| {
        let id = w.next(Counter::Wait)?;
        let mut s = w.state()?;
        if let Some(f) = &fanout {
            s.round.partials.retain(|p| p.plan == f.plan);
        }
        s.round.waits.insert(id, Wait { id, generation, purpose: purpose.to_string(), fanout: fanout.clone() });
        w.append(s.round.round, EventKind::WaitLaunched { wait: id, purpose: purpose.to_string(), fanout })?;
        w.put_state(&s)?;
        Ok(id)
    })?)
}

/// What the aggregator did with a partial.
#[derive(Debug, Clone, PartialEq)]
pub enum Offer {
    /// Counted; `filled` shards of the plan are now in.
    Accepted { filled: usize },
    /// Refused (and logged) for the reason given.
    Refused(String),
}

/// Counts partials under the fence, one ledger transaction each.
pub struct Aggregator<'l> {
    ledger: &'l Ledger,
    generation: u64,
    fenced: bool,
}

impl<'l> Aggregator<'l> {
    pub fn new(ledger: &'l Ledger, generation: u64) -> Self {
        Aggregator { ledger, generation, fenced: true }
    }

    /// An aggregator without the fence, as a naive one is written: it files every partial under
    /// the open evaluation by shard index and counts arrivals. The fencing harness runs it to
    /// show that the harness can fail.
    #[cfg(test)]
    pub fn unfenced(ledger: &'l Ledger, generation: u64) -> Self {
        Aggregator { ledger, generation, fenced: false }
    }

    /// Offers `partial`: stored and logged as accepted if the fence admits it, logged as refused
    /// otherwise, in one transaction.
    pub fn offer(&self, mut partial: Partial) -> Result<Offer> {
        let generation = self.generation;
        let offer = self.ledger.write(generation, |w| {
            let mut s = w.state()?;
            let round = s.round.round;
            if self.fenced {
                if let Some(reason) = fence(&s, generation, &partial) {
                    w.append(round, EventKind::PartialRefused { token: partial.token.clone(), plan: partial.plan.clone(), reason: reason.clone() })?;
                    return Ok(Offer::Refused(reason));
                }
            } else if let Some(f) = s.round.waits.values().find_map(|w| w.fanout.as_ref()) {
                partial.plan = f.plan.clone();
            }
            let plan = partial.plan.clone();
            w.append(round, EventKind::PartialAccepted { partial: partial.clone() })?;
            s.round.partials.push(partial);
            let filled = s.round.partials.iter().filter(|p| p.plan == plan).count();
            w.put_state(&s)?;
            Ok(Offer::Accepted { filled })
        })?;
        Ok(offer)
    }
}

/// The partials of `plan` in `state`, one per shard index (the last stored, should an
/// unfenced aggregator have stored several).
pub fn filled(state: &RunState, plan: &Sha256Hex) -> BTreeMap<u32, Partial> {
    state.round.partials.iter().filter(|p| &p.plan == plan).map(|p| (p.token.shard, p.clone())).collect()
}

/// One reading assembled from its shards, with its outcomes as the host parsed them (in
/// declared episode order).
pub struct Assembled {
    pub evaluation: Evaluation,
    pub evidence: Sha256Hex,
    pub outcomes: Vec<measure::EpisodeOutcome>,
}

/// How a fanned-out evaluation ended.
pub enum Fanned {
    /// Every shard is in: each reading assembled, and the partials they came from.
    Done { readings: Vec<Assembled>, shards: Vec<Partial> },
    /// A shard's lines failed the host's check: the evaluation is an error, never a number.
    Invalid { evidence: Sha256Hex, error: MeasureError },
}

/// Where a fan-out records and what it runs with.
pub struct Run<'a> {
    pub ledger: &'a Ledger,
    pub store: &'a ArtifactStore,
    pub generation: u64,
    pub round: u64,
    pub wait: u64,
    pub evaluator: &'a Evaluator,
    pub workers: usize,
}

/// A shard attempt's result as the aggregator receives it.
struct Arrival {
    shard: u32,
    attempt: u32,
    result: Result<Evaluation>,
    wall: Duration,
}

/// Work the fan-out's threads take, front first.
struct Queue {
    jobs: Mutex<(VecDeque<(u32, u32)>, bool)>,
    ready: Condvar,
}

impl Queue {
    fn push_front(&self, job: (u32, u32)) {
        self.jobs.lock().expect("queue lock").0.push_front(job);
        self.ready.notify_one();
    }

    /// The next job, or `None` once the queue is closed.
    fn take(&self) -> Option<(u32, u32)> {
        let mut jobs = self.jobs.lock().expect("queue lock");
        loop {
            if jobs.1 {
                return None;
            }
            if let Some(job) = jobs.0.pop_front() {
                return Some(job);
            }
            jobs = self.ready.wait(jobs).expect("queue lock");
        }
    }

    fn close(&self) {
        self.jobs.lock().expect("queue lock").1 = true;
        self.ready.notify_all();
    }
}

/// The deadline after which a running shard counts as a straggler and is started again: twice
/// the median wall time of its finished siblings plus a second, once half the plan is in.
pub fn straggler_deadline(walls: &[Duration], shards: usize) -> Option<Duration> {
    if walls.is_empty() || walls.len() * 2 < shards {
        return None;
    }
    let mut sorted = walls.to_vec();
    sorted.sort();
    Some(sorted[sorted.len() / 2] * 2 + Duration::from_secs(1))
}

/// Evaluates every missing shard of `plan` (the artifacts' bytes in `bytes`, one per reading)
/// on up to `run.workers` threads, offering each result to the fenced aggregator as it arrives,
/// restarting stragglers and retrying failed attempts, and assembles the readings once every
/// shard is in. Shards already accepted under this plan (before a kill) are not run again.
pub fn evaluate(run: &Run<'_>, plan: &Plan, bytes: &[Vec<u8>], evaluate: &(dyn Fn(&ShardJob<'_>) -> Result<Evaluation> + Sync)) -> Result<Fanned> {
    let state = run.ledger.state()?;
    let mut have: BTreeSet<u32> = filled(&state, &plan.digest).into_keys().collect();
    let total = plan.len() as u32;
    let missing: VecDeque<(u32, u32)> = (0..total).filter(|s| !have.contains(s)).map(|s| (s, 1)).collect();
    let aggregator = Aggregator::new(run.ledger, run.generation);
    let queue = Queue { jobs: Mutex::new((missing.clone(), false)), ready: Condvar::new() };
    let running: Mutex<BTreeMap<(u32, u32), (Instant, Cancel)>> = Mutex::new(BTreeMap::new());
    let done = AtomicBool::new(false);
    let (tx, rx) = channel::<Arrival>();
    let token = |shard: u32, attempt: u32| Token { run_id: state.run_id.clone(), round: run.round, subject: plan.subject.clone(), wait: run.wait, generation: run.generation, shard, attempt };
    let outcome = std::thread::scope(|scope| -> Result<Option<Fanned>> {
        for _ in 0..run.workers.min(missing.len()) {
            let tx = tx.clone();
            let (queue, running, done) = (&queue, &running, &done);
            scope.spawn(move || {
                while let Some((shard, attempt)) = queue.take() {
                    let cancel = Cancel::default();
                    let started = Instant::now();
                    running.lock().expect("running lock").insert((shard, attempt), (started, cancel.clone()));
                    let (reading, episodes) = plan.shard(shard);
                    let job =
                        ShardJob { round: run.round, candidate: &bytes[reading], episodes, evaluator: run.evaluator, label: format!("{}-s{shard}-a{attempt}", plan.subject.replace(' ', "")), cancel };
                    // A backend that panics fails this attempt, not the fan-out (no arrival would
                    // come and the aggregator would wait for it).
                    let result = if done.load(Ordering::SeqCst) {
                        Err(anyhow::anyhow!("cancelled"))
                    } else {
                        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| evaluate(&job))).unwrap_or_else(|_| Err(anyhow::anyhow!("the backend panicked evaluating {}", job.label)))
                    };
                    running.lock().expect("running lock").remove(&(shard, attempt));
                    if tx.send(Arrival { shard, attempt, result, wall: started.elapsed() }).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        // The newest attempt launched per shard, and how many of its attempts are still queued or
        // running: an attempt's failure is final only when none other is outstanding.
        let mut attempts: BTreeMap<u32, u32> = (0..total).map(|s| (s, u32::from(!have.contains(&s)))).collect();
        let mut live: BTreeMap<u32, u32> = attempts.clone();
        let mut walls: Vec<Duration> = Vec::new();
        let to_run = missing.len();
        // Every way out of the loop (done, an invalid shard, an error, a full disk) passes the
        // teardown below, so no thread is left waiting on the queue.
        let mut aggregate = || -> Result<Option<Fanned>> {
            while (have.len() as u32) < total {
                let arrival = match rx.recv_timeout(POLL) {
                    Ok(a) => a,
                    Err(RecvTimeoutError::Timeout) => {
                        if let Some(deadline) = straggler_deadline(&walls, to_run) {
                            let late: Vec<u32> = running.lock().expect("running lock").iter().filter(|(_, (t, _))| t.elapsed() > deadline).map(|((s, _), _)| *s).collect();
                            for shard in late {
                                if !have.contains(&shard) && attempts[&shard] == 1 {
                                    attempts.insert(shard, 2);
                                    *live.entry(shard).or_default() += 1;
                                    queue.push_front((shard, 2));
                                }
                            }
                        }
                        continue;
                    }
                    Err(RecvTimeoutError::Disconnected) => return Err(anyhow::anyhow!("every fan-out thread ended with shards missing")),
                };
                let (_, episodes) = plan.shard(arrival.shard);
                let shard = arrival.shard;
                if let Some(n) = live.get_mut(&shard) {
                    *n = n.saturating_sub(1);
                }
                let evaluation = match arrival.result {
                    Ok(e) => e,
                    Err(_) if have.contains(&shard) || live[&shard] > 0 => continue,
                    Err(e) if attempts[&shard] >= MAX_ATTEMPTS => {
                        return Err(e.context(format!("{} shard {shard} failed {MAX_ATTEMPTS} times", plan.subject)));
                    }
                    Err(_) => {
                        let next = attempts[&shard] + 1;
                        attempts.insert(shard, next);
                        *live.entry(shard).or_default() += 1;
                        queue.push_front((shard, next));
                        continue;
                    }
                };
                let evidence = run.store.put(&evaluation.raw)?;
                let outcomes = match measure::parse_episodes(&evaluation.raw, episodes) {
                    Ok(o) => o,
                    // A late attempt at a filled shard counts toward nothing, whatever it says.
                    Err(_) if have.contains(&shard) => continue,
                    Err(error) => return Ok(Some(Fanned::Invalid { evidence, error })),
                };
                let partial = Partial {
                    plan: plan.digest.clone(),
                    token: token(arrival.shard, arrival.attempt),
                    evidence_digest: evidence,
                    successes: measure::successes(&outcomes),
                    episodes: outcomes.len() as u64,
                    ran_on: evaluation.ran_on.clone(),
                    evaluator: evaluation.evaluator.clone(),
                    wall_ms: arrival.wall.as_millis() as u64,
                };
                crash::boundary("fanout.before_offer");
                match aggregator.offer(partial)? {
                    Offer::Accepted { .. } => {
                        have.insert(shard);
                        walls.push(arrival.wall);
                    }
                    Offer::Refused(_) if have.contains(&shard) => {}
                    // This evaluation's own token refused for a missing shard: the state changed
                    // under it (another writer), and waiting would never end.
                    Offer::Refused(why) => bail!("{} shard {shard}: the fence refused this evaluation's own result: {why}", plan.subject),
                }
            }
            Ok(None)
        };
        let outcome = aggregate();
        done.store(true, Ordering::SeqCst);
        queue.close();
        for (_, cancel) in running.lock().expect("running lock").values() {
            cancel.cancel();
        }
        outcome
    })?;
    if let Some(invalid) = outcome {
        return Ok(invalid);
    }
    assemble(run, plan)
}

/// Assembles every reading of `plan` from the partials in the ledger: each reading's lines are
/// its shards' lines in declared episode order (anything else a shard wrote is kept after them,
/// so the host's check still sees it), parsed against the whole episode set; its provenance is
/// the evaluator the shards agree on with the whole reading's episodes (where the shards ran is
/// in the partials, not in what is signed).
pub fn assemble(run: &Run<'_>, plan: &Plan) -> Result<Fanned> {
    let state = run.ledger.state()?;
    let shards: Vec<Partial> = filled(&state, &plan.digest).into_values().collect();
    if shards.len() != plan.len() {
        bail!("{}: {} of {} shards are in", plan.subject, shards.len(), plan.len());
    }
    let (tasks, seeds) = axes(&plan.episodes);
    let episodes = String::from_utf8(digest::canonical_json(&json!({ "tasks": tasks, "seeds": seeds }))).expect("JSON is UTF-8");
    let mut readings = Vec::new();
    for chunk in shards.chunks(plan.split.len()) {
        let first = &chunk[0].evaluator;
        if let Some(other) = chunk.iter().find(|p| p.evaluator != *first) {
            bail!("{}: shard {} ran evaluator {:?}, shard {} ran {:?}", plan.subject, chunk[0].token.shard, first, other.token.shard, other.evaluator);
        }
        // Each episode's line as its shard wrote it, emitted in declared order: the evidence is
        // the same bytes however the reading was split.
        let mut line_of: BTreeMap<EpisodeId, Vec<u8>> = BTreeMap::new();
        let mut extra = Vec::new();
        for p in chunk {
            let lines = run.store.get(&p.evidence_digest).with_context(|| format!("{} shard {}: its evidence", plan.subject, p.token.shard))?;
            for line in lines.split(|&b| b == b'\n').filter(|l| !l.iter().all(u8::is_ascii_whitespace)) {
                match serde_json::from_slice::<measure::EpisodeOutcome>(line) {
                    Ok(o) if !line_of.contains_key(&o.id()) => {
                        line_of.insert(o.id(), line.to_vec());
                    }
                    _ => extra.push(line.to_vec()),
                }
            }
        }
        let mut raw = Vec::new();
        let declared: Vec<Vec<u8>> = plan.episodes.iter().filter_map(|e| line_of.remove(e)).collect();
        for line in declared.into_iter().chain(line_of.into_values()).chain(extra) {
            raw.extend_from_slice(&line);
            raw.push(b'\n');
        }
        let evidence = run.store.put(&raw)?;
        let outcomes = match measure::parse_episodes(&raw, &plan.episodes) {
            Ok(o) => o,
            Err(error) => return Ok(Fanned::Invalid { evidence, error }),
        };
        let mut evaluator = first.clone();
        evaluator.argv.push(episodes.clone());
        readings.push(Assembled { evaluation: Evaluation { raw, evaluator, ran_on: format!("{} shards", chunk.len()) }, evidence, outcomes });
    }
    Ok(Fanned::Done { readings, shards })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::round::begin_generation;
    use agentic_ledger::Header;
    use agentic_ledger::schema::RunState;
    use agentic_measure::signing::EvaluatorProvenance;
    use std::path::Path;

    fn ev() -> Evaluator {
        Evaluator::Tool { tool: "harness".into(), args: Default::default() }
    }

    /// splitmix64: the harness's schedules are reproducible from their seed.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n.max(1)
        }
        fn chance(&mut self, percent: u64) -> bool {
            self.below(100) < percent
        }
    }

    /// The true outcome of `episode` read on `reading` (what any honest evaluation returns).
    fn truth(reading: &str, e: &EpisodeId) -> bool {
        digest::sha256(format!("{reading}/{}/{}", e.task, e.seed).as_bytes()).as_bytes()[0].is_multiple_of(3)
    }

    fn lines(episodes: &[EpisodeId], outcome: impl Fn(&EpisodeId) -> bool) -> Vec<u8> {
        episodes.iter().map(|e| format!("{{\"task\":\"{}\",\"seed\":{},\"success\":{}}}\n", e.task, e.seed, outcome(e))).collect::<String>().into_bytes()
    }

    fn run_dir(root: &Path) -> (Ledger, ArtifactStore) {
        let header = Header { run_id: "harness".into(), objective_digest: Sha256Hex::default(), objective_path: "o.yaml".into(), format_version: 1, key_fingerprint: None };
        let ledger = Ledger::create(root, &header, &serde_json::Value::Null, &RunState::new("harness".into(), Sha256Hex::default())).unwrap();
        (ledger, ArtifactStore::open(root.join("artifacts")).unwrap())
    }

    /// A partial as a shard of `plan` would return it: honest lines, or `wrong` ones (evaluated
    /// for another artifact: what a zombie of a dead generation may still deliver).
    fn partial(store: &ArtifactStore, plan: &Plan, token: Token, wrong: bool) -> Partial {
        let (reading, episodes) = plan.shard(token.shard);
        let digest = &plan.readings[reading];
        let raw = lines(episodes, |e| truth(digest, e) != wrong);
        let outcomes = measure::parse_episodes(&raw, episodes).unwrap();
        Partial {
            plan: plan.digest.clone(),
            token,
            evidence_digest: store.put(&raw).unwrap(),
            successes: measure::successes(&outcomes),
            episodes: outcomes.len() as u64,
            ran_on: "harness".into(),
            wall_ms: 1,
            evaluator: EvaluatorProvenance { descriptor_digest: Sha256Hex::default(), argv: vec!["harness".into()] },
        }
    }

    /// What one schedule ended with: whether the recorded readings equal the ground truth, and
    /// how many partials were counted that carried a token the open wait did not issue.
    struct Verdict {
        correct: bool,
        stale_counted: usize,
        /// A late, duplicate or foreign partial was delivered at least once.
        adversarial: bool,
    }

    /// One randomized schedule: a plan of 1-2 readings x 1-6 shards, delivered in random order
    /// with duplicates (straggler re-runs), late partials of dead generations (some carrying
    /// wrong lines), partials for another look, and host crashes between a partial's arrival and
    /// its transaction (the partial is lost and a new generation relaunches the plan).
    fn schedule(seed: u64, fenced: bool, root: &Path) -> Verdict {
        let mut rng = Rng(seed);
        let (ledger, store) = run_dir(root);
        let readings: Vec<Sha256Hex> = (0..1 + rng.below(2)).map(|r| digest::sha256(format!("artifact {seed} {r}").as_bytes())).collect();
        let tasks: Vec<String> = (0..1 + rng.below(3)).map(|t| format!("task{t}")).collect();
        let seeds: Vec<u64> = (0..1 + rng.below(8)).map(|s| 1000 + s).collect();
        let episodes = episode_set(&tasks, &seeds);
        let plan = Plan::new("look 1", readings.clone(), &episodes, 1 + rng.below(6) as usize, &ev());
        let other = Plan::new("look 2", readings, &episodes, plan.split.len(), &ev());
        let total = plan.len() as u32;
        let mut generation = begin_generation(&ledger, "harness").unwrap();
        let mut wait = launch(&ledger, generation, "measure look 1", Some(&plan)).unwrap();
        let token = |generation: u64, wait: u64, subject: &str, shard: u32, attempt: u32| Token { run_id: "harness".into(), round: 0, subject: subject.into(), wait, generation, shard, attempt };
        // Tokens of every generation so far, for late deliveries.
        let mut dead: Vec<(u64, u64)> = Vec::new();
        let mut filled_by: BTreeMap<u32, u64> = BTreeMap::new();
        let mut stale_counted = 0;
        let mut adversarial = false;
        let mut steps = 0;
        loop {
            steps += 1;
            let state = ledger.state().unwrap();
            let filled = super::filled(&state, &plan.digest);
            let arrivals = state.round.partials.iter().filter(|p| p.plan == plan.digest).count() as u32;
            let complete = if fenced { filled.len() as u32 == total } else { arrivals >= total };
            if complete || steps > 400 {
                break;
            }
            let missing: Vec<u32> = (0..total).filter(|s| !filled.contains_key(s)).collect();
            let roll = rng.below(100);
            adversarial |= (roll < 12 && !dead.is_empty()) || (12..20).contains(&roll) || (roll < 35 && !filled.is_empty());
            let (p, crash) = if roll < 12 && !dead.is_empty() {
                // A zombie of a dead generation delivers late, honest or not.
                let (g, w) = dead[rng.below(dead.len() as u64) as usize];
                (partial(&store, &plan, token(g, w, "look 1", rng.below(u64::from(total)) as u32, 1), rng.chance(50)), false)
            } else if roll < 20 {
                // A partial for another look of the round, evaluated on its own plan.
                (partial(&store, &other, token(generation, wait, "look 2", rng.below(u64::from(total)) as u32, 1), true), false)
            } else if roll < 35 && !filled.is_empty() {
                // A straggler's re-run (or the straggler itself) for a shard already filled.
                let shards: Vec<u32> = filled.keys().copied().collect();
                (partial(&store, &plan, token(generation, wait, "look 1", shards[rng.below(shards.len() as u64) as usize], 2), false), false)
            } else if missing.is_empty() {
                continue;
            } else {
                let shard = missing[rng.below(missing.len() as u64) as usize];
                (partial(&store, &plan, token(generation, wait, "look 1", shard, 1 + rng.below(2) as u32), false), rng.chance(8))
            };
            if crash {
                // The host dies after the partial arrived and before its transaction: the
                // partial is lost; the next generation abandons the wait and relaunches the plan.
                dead.push((generation, wait));
                generation = begin_generation(&ledger, "harness").unwrap();
                wait = launch(&ledger, generation, "measure look 1", Some(&plan)).unwrap();
                continue;
            }
            let t = p.token.clone();
            let aggregator = if fenced { Aggregator::new(&ledger, generation) } else { Aggregator::unfenced(&ledger, generation) };
            if let Offer::Accepted { .. } = aggregator.offer(p).unwrap() {
                let live = t.generation == generation && t.wait == wait && t.subject == "look 1";
                if !live || filled_by.contains_key(&t.shard) {
                    stale_counted += 1;
                }
                filled_by.insert(t.shard, t.generation);
            }
        }
        let run = Run { ledger: &ledger, store: &store, generation, round: 0, wait, evaluator: &ev(), workers: 1 };
        let correct = match assemble(&run, &plan) {
            Ok(Fanned::Done { readings, .. }) => readings.iter().zip(&plan.readings).all(|(a, digest)| a.outcomes.iter().zip(&plan.episodes).all(|(o, e)| o.success == truth(digest, e))),
            _ => false,
        };
        Verdict { correct, stale_counted, adversarial }
    }

    #[test]
    fn plans_split_rectangles_evenly_and_bind_their_split() {
        let episodes = episode_set(&["a".into(), "b".into()], &[10, 11, 12, 13, 14]);
        let plan = Plan::new("look 1", vec![digest::sha256(b"x")], &episodes, 2, &ev());
        assert_eq!(plan.split.len(), 2);
        assert_eq!(plan.split[0], episode_set(&["a".into(), "b".into()], &[10, 11]));
        assert_eq!(plan.split[1], episode_set(&["a".into(), "b".into()], &[12, 13, 14]));
        // Never more shards than seeds; a list that is no rectangle is one shard.
        assert_eq!(Plan::new("look 1", vec![], &episodes, 64, &ev()).split.len(), 5);
        assert_eq!(Plan::new("look 1", vec![], &episodes[1..], 3, &ev()).split.len(), 1);
        // The digest binds the subject and the split, so a partial counts only toward its plan.
        assert_ne!(plan.digest, Plan::new("look 2", plan.readings.clone(), &episodes, 2, &ev()).digest);
        assert_ne!(plan.digest, Plan::new("look 1", plan.readings.clone(), &episodes, 3, &ev()).digest);
        assert_eq!(plan.digest, Plan::new("look 1", plan.readings.clone(), &episodes, 2, &ev()).digest);
    }

    #[test]
    fn straggler_deadline_waits_for_half_the_siblings() {
        let s = Duration::from_secs;
        assert_eq!(straggler_deadline(&[s(2)], 4), None);
        assert_eq!(straggler_deadline(&[s(2), s(4)], 4), Some(s(9)));
        assert_eq!(straggler_deadline(&[s(3), s(1), s(2)], 4), Some(s(5)));
    }

    /// The fencing harness: 2,000 seeded schedules against the fenced aggregator, each ending
    /// with the ground truth recorded and no stale partial counted; the same schedules against
    /// the unfenced aggregator corrupt a share of them (printed), so the harness can fail.
    #[test]
    fn fencing_harness_two_thousand_schedules() {
        let tmp = if Path::new("/dev/shm").is_dir() { tempfile::tempdir_in("/dev/shm") } else { tempfile::tempdir() }.unwrap();
        let (mut corrupted, mut adversarial, mut corrupted_adversarial) = (0, 0, 0);
        const SCHEDULES: u64 = 2_000;
        for seed in 0..SCHEDULES {
            let fenced = schedule(seed, true, &tmp.path().join(format!("f{seed}")));
            assert!(fenced.correct, "schedule {seed}: the fenced aggregator recorded something other than the ground truth");
            assert_eq!(fenced.stale_counted, 0, "schedule {seed}: a stale or duplicate partial was counted");
            let naive = schedule(seed, false, &tmp.path().join(format!("u{seed}")));
            let bad = !naive.correct || naive.stale_counted > 0;
            corrupted += u64::from(bad);
            adversarial += u64::from(naive.adversarial);
            corrupted_adversarial += u64::from(bad && naive.adversarial);
            let _ = std::fs::remove_dir_all(tmp.path().join(format!("f{seed}")));
            let _ = std::fs::remove_dir_all(tmp.path().join(format!("u{seed}")));
        }
        println!(
            "fencing harness: fenced 0/{SCHEDULES} corrupted; unfenced {corrupted}/{SCHEDULES} corrupted ({:.1}%), {corrupted_adversarial}/{adversarial} of the schedules with a late, duplicate or foreign partial ({:.1}%)",
            100.0 * corrupted as f64 / SCHEDULES as f64,
            100.0 * corrupted_adversarial as f64 / adversarial.max(1) as f64
        );
        assert!(corrupted > SCHEDULES / 2, "the unfenced aggregator should be corrupted by most schedules, was by {corrupted}");
    }

    #[test]
    fn the_fence_names_why_it_refuses() {
        let tmp = tempfile::tempdir().unwrap();
        let (ledger, store) = run_dir(tmp.path());
        let episodes = episode_set(&["a".into()], &[1, 2]);
        let plan = Plan::new("look 1", vec![digest::sha256(b"c")], &episodes, 2, &ev());
        let g1 = begin_generation(&ledger, "t").unwrap();
        let w1 = launch(&ledger, g1, "measure look 1", Some(&plan)).unwrap();
        let tok = |g, w, subject: &str, shard, attempt| Token { run_id: "harness".into(), round: 0, subject: subject.into(), wait: w, generation: g, shard, attempt };
        let agg = Aggregator::new(&ledger, g1);
        assert_eq!(agg.offer(partial(&store, &plan, tok(g1, w1, "look 1", 0, 1), false)).unwrap(), Offer::Accepted { filled: 1 });
        let Offer::Refused(why) = agg.offer(partial(&store, &plan, tok(g1, w1, "look 1", 0, 2), false)).unwrap() else { panic!("a filled shard was accepted twice") };
        assert_eq!(why, "shard 0 is already filled (attempt 1)");
        let Offer::Refused(why) = agg.offer(partial(&store, &plan, tok(g1, w1, "look 2", 1, 1), false)).unwrap() else { panic!() };
        assert_eq!(why, format!("the partial is for look 2, wait {w1} is for look 1"));
        let mut beyond = partial(&store, &plan, tok(g1, w1, "look 1", 1, 1), false);
        beyond.token.shard = 7;
        let Offer::Refused(why) = agg.offer(beyond).unwrap() else { panic!() };
        assert_eq!(why, "shard 7 is not in the plan (2 shards)");
        // A new generation abandons the wait; the old token is refused, the accepted shard kept.
        let g2 = begin_generation(&ledger, "t").unwrap();
        let w2 = launch(&ledger, g2, "measure look 1", Some(&plan)).unwrap();
        let agg = Aggregator::new(&ledger, g2);
        let Offer::Refused(why) = agg.offer(partial(&store, &plan, tok(g1, w1, "look 1", 1, 1), false)).unwrap() else { panic!() };
        assert_eq!(why, format!("wait {w1} is not open in round 0"));
        assert_eq!(agg.offer(partial(&store, &plan, tok(g2, w2, "look 1", 1, 1), false)).unwrap(), Offer::Accepted { filled: 2 });
        let events = ledger.events().unwrap();
        assert_eq!(events.iter().filter(|e| matches!(e.kind, EventKind::PartialRefused { .. })).count(), 4);
        assert_eq!(events.iter().filter(|e| matches!(e.kind, EventKind::PartialAccepted { .. })).count(), 2);
        // A different plan's launch drops the partials; the same plan's keeps them.
        let other = Plan::new("look 1", vec![digest::sha256(b"c")], &episodes, 1, &ev());
        launch(&ledger, g2, "measure look 1", Some(&other)).unwrap();
        assert!(ledger.state().unwrap().round.partials.is_empty());
    }
}
