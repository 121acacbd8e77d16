//! The run ledger: one redb file per run (`RUN/ledger.redb`).
//!
//! The ledger is the run's only source of truth. Its guarantees:
//! - **Append-only events.** The events table (`seq -> Event`) is written only through
//!   [`Writer::append`]; this API has no update and no delete, and sequence numbers are dense.
//! - **One transaction per transition.** [`Ledger::write`] hands a [`Writer`] to a closure and
//!   commits everything it did (event, receipt, new state, measurement, ...) in ONE redb write
//!   transaction with immediate durability, or nothing.
//! - **Frozen receipts.** A receipt, once written for `(key, phase)`, cannot be written again.
//! - **Monotone high-water marks.** Generation, measurement and wait counters never decrease.
//! - **No silent loss.** After a transaction that commits a round boundary, a tip witness
//!   (`RUN/ledger.tip`) records the last event; opening a ledger that ends before its tip fails.
//! - **One writer.** A second process that opens the ledger for writing gets [`LedgerError::Locked`].
//!
//! The on-disk tables and their value encodings are specified in `docs/ledger-format.md`.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use redb::{ReadableDatabase, ReadableTable, ReadableTableMetadata, TableDefinition};
use serde::{Deserialize, Serialize, de::DeserializeOwned};
use serde_json::Value;

use agentic_core::artifacts::write_atomic;
use agentic_core::crash;
use agentic_core::digest::{self, Sha256Hex};

pub mod schema;

pub use schema::{AcceptanceVerdict, ExitReason};
use schema::{EvaluatorProvenance, Metric, Phase, RunState, Signed};

/// Version of the table layout below; stored in `meta` and checked on open.
pub const FORMAT_VERSION: u64 = 1;

pub(crate) const META: TableDefinition<&str, &str> = TableDefinition::new("meta");
pub(crate) const EVENTS: TableDefinition<u64, &[u8]> = TableDefinition::new("events");
pub(crate) const STATE: TableDefinition<&str, &[u8]> = TableDefinition::new("state");
pub(crate) const RECEIPTS: TableDefinition<(&str, &str), &[u8]> = TableDefinition::new("receipts");
pub(crate) const HIGH_WATER: TableDefinition<&str, u64> = TableDefinition::new("high_water");
pub(crate) const CALLS: TableDefinition<u64, &[u8]> = TableDefinition::new("calls");
pub(crate) const MEASUREMENTS: TableDefinition<u64, &[u8]> = TableDefinition::new("measurements");
pub(crate) const TOOL_QUALITY: TableDefinition<(&str, &str), &[u8]> = TableDefinition::new("tool_quality");
/// Effect records by idempotency key (`EffectRecord`); absent in ledgers written before keys
/// existed, which read as empty.
pub(crate) const EFFECTS: TableDefinition<&str, &[u8]> = TableDefinition::new("effects");

const STATE_KEY: &str = "run";
/// The STATE table's record of work done between rounds ([`schema::OutsideWork`]).
const OUTSIDE_KEY: &str = "outside";

/// The file names inside a run directory.
pub const LEDGER_FILE: &str = "ledger.redb";
pub const TIP_FILE: &str = "ledger.tip";

/// Durable counters whose values never decrease.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Counter {
    /// Controller generations (one per controller start).
    Generation,
    /// Measurement ids (one per host measurement).
    Measurement,
    /// Wait ids (one per launched wait/worker/timer).
    Wait,
    /// Tool-call ids (one per recorded call).
    Call,
}

impl Counter {
    pub const ALL: [Counter; 4] = [Counter::Generation, Counter::Measurement, Counter::Wait, Counter::Call];

    pub fn key(self) -> &'static str {
        match self {
            Counter::Generation => "generation",
            Counter::Measurement => "measurement",
            Counter::Wait => "wait",
            Counter::Call => "call",
        }
    }
}

/// One entry of the append-only log.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Event {
    pub seq: u64,
    /// The sequence number of the first event of the transaction that wrote this one: events
    /// with equal `txn` were committed atomically.
    pub txn: u64,
    /// Wall-clock microseconds since the Unix epoch (informational; order is `seq`).
    pub at_us: u64,
    /// The controller generation that wrote it (0 for run creation).
    pub generation: u64,
    pub round: u64,
    #[serde(flatten)]
    pub kind: EventKind,
}

/// What happened. Every variant is a fact the replay validator can check.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    /// The run exists; `objective` is the parsed objective the digest was taken over, so replay
    /// can check exit conditions without the file.
    RunCreated {
        run_id: String,
        objective_digest: Sha256Hex,
        objective_path: String,
        objective: Value,
    },
    ControllerStarted {
        controller: String,
    },
    /// A phase finished; its receipt is stored under the same `(key, phase)` in the same transaction.
    PhaseCompleted {
        receipt: Receipt,
    },
    WaitLaunched {
        wait: u64,
        purpose: String,
        /// The shards an evaluation wait is split into (absent for other waits).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fanout: Option<schema::Fanout>,
    },
    WaitCompleted {
        wait: u64,
        wait_generation: u64,
    },
    /// A wait left open by an older generation, closed by a newer one at its start.
    WaitAbandoned {
        wait: u64,
        wait_generation: u64,
    },
    /// A completion arrived for a wait of another generation (or an unknown wait) and was refused.
    StaleCompletionRefused {
        wait: u64,
        wait_generation: u64,
        reason: String,
    },
    /// A shard's result passed the open wait's fence and counts toward its evaluation.
    PartialAccepted {
        partial: schema::Partial,
    },
    /// A shard's result was refused by the fence (stale generation, filled shard, another
    /// evaluation) and counts toward nothing.
    PartialRefused {
        token: schema::Token,
        /// The plan the refused result was evaluated for.
        plan: Sha256Hex,
        reason: String,
    },
    MeasurementRecorded {
        measurement: u64,
        owner: String,
        evidence_digest: Sha256Hex,
    },
    /// The objective file no longer matches the bound digest; the controller halted.
    ObjectiveChanged {
        expected: Sha256Hex,
        found: String,
    },
    Exited {
        reason: ExitReason,
        detail: String,
    },
    /// A tool call ran (its record is in the `calls` table under the same id).
    ToolCalled {
        call: u64,
        tool: String,
        caller: String,
        clean: bool,
    },
    /// A host measurement of a tool's artifact set its quality on a benchmark (REGISTRATION_COMMITTED).
    QualityRecorded {
        tool: String,
        benchmark: String,
        measurement: u64,
    },
    /// A skill's lifecycle moved on the evidence of committed rounds (REGISTRATION_COMMITTED).
    SkillLifecycleChanged {
        skill: String,
        from: schema::Lifecycle,
        to: schema::Lifecycle,
        rounds: u64,
        improving: u64,
    },
    /// A skill ran (outside a round's phases, e.g. `skill run --run`): its caller name with digest,
    /// the outcome (`ok` or the failure class), the fuel it used, and how many calls it attempted.
    SkillRan {
        caller: String,
        outcome: String,
        message: String,
        fuel: u64,
        attempts: u64,
    },
    /// The champion (which met the target) was evaluated on the locked holdout, at a round
    /// boundary; the signed record is measurement `measurement` (with `acceptance_of` set).
    AcceptanceMeasured {
        measurement: u64,
        champion_round: u64,
        evidence_digest: Sha256Hex,
        verdict: AcceptanceVerdict,
        detail: String,
    },
    /// One look of MEASURE: the block, the host's readings of the candidate and the champion on
    /// it (written in the same transaction), the pairs folded in committed order (one digit per
    /// episode, `2 * champion + challenger`), and the comparison after them.
    LookRecorded {
        look: u32,
        block: u64,
        candidate: u64,
        champion: Option<u64>,
        pairs: String,
        progress: Option<Box<agentic_gate::procedure::Progress>>,
    },
    /// The durable intent of an effectful call, written before the call runs (`effects[key]`
    /// holds the record it opened or updated).
    EffectIntended {
        key: String,
        tool: String,
        caller: String,
        position: u64,
        fingerprint: Sha256Hex,
    },
    /// CLEANUP_COMPLETE compensated an effect of a round that failed, or of an attempt the round
    /// abandoned: its products were moved under `orphaned/` (`moved`) and are never reused.
    EffectCompensated {
        key: String,
        tool: String,
        moved: Vec<String>,
        reason: String,
    },
    /// A tool call was refused before anything ran.
    ToolCallRefused {
        tool: String,
        caller: String,
        reason: String,
    },
    /// The controller could not choose a round (every class closed, or none may run
    /// unattended); the run stopped before ANALYZE and resumes there.
    NeedsPerson {
        reason: String,
    },
}

/// Proof that a phase's effect was applied, keyed by the round's commit key (or, before the commit
/// key exists, by the round key `round-N`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Receipt {
    pub key: String,
    pub round: u64,
    pub phase: Phase,
    pub generation: u64,
    /// The phase's effect: what it decided or produced.
    pub effect: Value,
}

/// Episodes a running call between rounds holds against the budget ([`Ledger::reserve_outside`]).
#[derive(Debug)]
pub struct Reserved {
    episodes: u64,
    of: std::sync::Arc<std::sync::Mutex<u64>>,
}

impl Drop for Reserved {
    fn drop(&mut self) {
        let mut r = self.of.lock().expect("reservation lock");
        *r = r.saturating_sub(self.episodes);
    }
}

/// A host-owned measurement (the `measurements` table).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MeasurementRecord {
    pub id: u64,
    pub round: u64,
    pub generation: u64,
    /// Always `host`: measurement is never delegated.
    pub owner: String,
    pub suite: String,
    pub metric: String,
    pub candidate_digest: Sha256Hex,
    /// Digest of the per-episode outcomes artifact the value was recomputed from.
    pub evidence_digest: Sha256Hex,
    pub value: f64,
    pub successes: u64,
    pub episodes: u64,
    /// Canonical sha256 of the parsed per-episode outcomes, in declared order.
    #[serde(default)]
    pub outcomes_digest: Sha256Hex,
    #[serde(default)]
    pub evaluator: EvaluatorProvenance,
    /// `hmac-sha256:...` of [`MeasurementRecord::signed`] under the installation's key.
    #[serde(default)]
    pub signature: String,
    /// Set on an acceptance measurement (holdout episodes): the champion round it tested.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acceptance_of: Option<u64>,
    /// The evaluation block its episodes are (`Objective::block_seeds`), in the block's
    /// committed order; absent for a holdout read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub block: Option<u64>,
}

impl MeasurementRecord {
    /// The fields the signature covers, with the run's identity (which the record itself does
    /// not carry, so a record copied into another run cannot verify there).
    pub fn signed<'a>(&'a self, run_id: &'a str, objective_digest: &'a str) -> Signed<'a> {
        Signed {
            objective_digest,
            run_id,
            round: self.round,
            generation: self.generation,
            checkpoint_digest: &self.candidate_digest,
            evaluator: &self.evaluator,
            outcomes_digest: &self.outcomes_digest,
            metric: Metric { name: &self.metric, successes: self.successes, episodes: self.episodes, value: self.value },
            acceptance_of: self.acceptance_of,
            block: self.block,
        }
    }
}

/// One tool invocation (the `calls` table); filled by the invocation pipeline.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CallRecord {
    pub call_id: u64,
    pub tool: String,
    pub caller: String,
    pub generation: u64,
    pub round: u64,
    pub args_digest: Sha256Hex,
    pub argv: Vec<String>,
    pub started_us: u64,
    pub ended_us: u64,
    pub exit_code: Option<i32>,
    pub timed_out: bool,
    /// The caller cancelled the call and what ran was killed.
    #[serde(default)]
    pub cancelled: bool,
    pub launch_error: Option<String>,
    pub stdout_digest: Sha256Hex,
    pub stderr_digest: Sha256Hex,
    /// Whether the call was clean as its envelope judged it (`invoke::Envelope::clean`: an
    /// output-schema failure or a worker error is not clean); absent in records written before
    /// it was stored, which `CallRecord::clean` then judges from the fields above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clean: Option<bool>,
    /// The idempotency key the call carried, and whether its result was a replay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effect: Option<schema::EffectStamp>,
}

impl CallRecord {
    /// The one definition of a clean call, as the envelope recorded it.
    pub fn clean(&self) -> bool {
        self.clean.unwrap_or(self.exit_code == Some(0) && !self.timed_out && !self.cancelled && self.launch_error.is_none())
    }
}

/// A tool's measured quality on one benchmark (the `tool_quality` table, keyed `(tool, benchmark)`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct QualityRecord {
    pub tool: String,
    pub benchmark: String,
    pub successes: u64,
    pub trials: u64,
    /// The artifact digest the measurement was taken on; staleness is derived from it.
    pub artifact_digest: Sha256Hex,
    pub measurement_id: u64,
    pub round: u64,
}

/// The run's identity, written once at creation.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Header {
    pub run_id: String,
    pub objective_digest: Sha256Hex,
    pub objective_path: String,
    pub format_version: u64,
    /// The fingerprint of the measurement key the run signs with (`key:` + 16 hex digits);
    /// absent in runs created before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key_fingerprint: Option<String>,
}

/// The tip witness written beside the ledger after each round boundary.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct Tip {
    seq: u64,
    event_digest: Sha256Hex,
}

#[derive(Debug, thiserror::Error)]
pub enum LedgerError {
    #[error("run {0} is already being driven by another controller (its ledger is locked); wait for it to stop, or stop it first")]
    Locked(PathBuf),
    #[error("no run at {0} (missing {LEDGER_FILE})")]
    Missing(PathBuf),
    #[error("a run already exists at {0}; resume it with `agentic-robot resume {0}` or choose another run_dir")]
    Exists(PathBuf),
    #[error("ledger {path} cannot be opened, the file is damaged (truncated or overwritten?): {reason}")]
    Damaged { path: PathBuf, reason: String },
    #[error("ledger {0} was not closed cleanly (its writer was killed or ran out of disk); `resume` recovers it")]
    NotClosedCleanly(PathBuf),
    #[error("ledger {path} lost committed transactions: its tip witness records event {tip_seq}, but {found}")]
    LostCommits { path: PathBuf, tip_seq: u64, found: String },
    #[error("ledger format {found} is not the supported format {FORMAT_VERSION}")]
    Format { found: String },
    #[error("receipt for ({key}, {}) already exists; receipts are frozen", phase.as_str())]
    ReceiptExists { key: String, phase: Phase },
    #[error(
        "ledger {path} ran out of space ({reason}): the disk is full, or a quota or file-size limit was hit; that transaction was not committed and the run is at its last committed state: free space, then `agentic-robot resume` it"
    )]
    NoSpace { path: PathBuf, reason: String },
    #[error("no space to create the run's ledger {path} ({reason}): the disk is full, or a quota or file-size limit was hit; nothing was created: free space and run it again")]
    NoSpaceAtCreation { path: PathBuf, reason: String },
    #[error("ledger storage error: {0}")]
    Storage(String),
}

impl LedgerError {
    /// A storage failure, or [`LedgerError::NoSpace`] when the disk is full. (redb's errors
    /// expose no `source`, so the OS error is recognised by the code `std::io::Error` prints.)
    pub fn storage(e: impl std::fmt::Display) -> Self {
        let reason = e.to_string();
        if out_of_space(&reason) { LedgerError::NoSpace { path: PathBuf::new(), reason } } else { LedgerError::Storage(reason) }
    }

    /// The same error, naming the ledger file when it is about space.
    fn at(self, run_dir: &Path) -> Self {
        match self {
            LedgerError::NoSpace { reason, .. } => LedgerError::NoSpace { path: run_dir.join(LEDGER_FILE), reason },
            other => other,
        }
    }

    /// Whether the disk (or a quota or file-size limit) is what failed.
    pub fn is_out_of_space(&self) -> bool {
        matches!(self, LedgerError::NoSpace { .. } | LedgerError::NoSpaceAtCreation { .. })
    }
}

/// ENOSPC, EFBIG and EDQUOT on Linux: no space on the device, a file over the size limit, the
/// quota spent. Each means "free space and go on", never "the file is damaged".
const OUT_OF_SPACE: [i32; 3] = [28, 27, 122];

fn out_of_space(reason: &str) -> bool {
    OUT_OF_SPACE.iter().any(|code| reason.contains(&format!("(os error {code})")))
}

pub type Result<T, E = LedgerError> = std::result::Result<T, E>;

/// Microseconds since the Unix epoch.
pub fn now_us() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64)
}

/// An open ledger (writer or read-only).
#[derive(Clone)]
pub struct Ledger {
    /// Shared by clones: the engine and the skills it runs in ACT record into one open file
    /// (redb serialises write transactions; the single-writer lock is the file's, held once).
    db: std::sync::Arc<Db>,
    run_dir: PathBuf,
    /// Episodes reserved by calls between rounds that are running (admitted, not yet recorded),
    /// shared by clones, so concurrent calls in this process cannot pass the budget together.
    /// (Another process cannot write this ledger while this one holds it.)
    reserved: std::sync::Arc<std::sync::Mutex<u64>>,
}

enum Db {
    Write(redb::Database),
    Read(redb::ReadOnlyDatabase),
    /// A private copy of a ledger that was not closed cleanly (a kill, ENOSPC), recovered to
    /// its last committed transaction; read-only commands read it and never touch the run.
    Recovered(redb::Database, #[allow(dead_code)] tempfile::TempPath),
}

impl Ledger {
    /// Creates a new run's ledger with its header, the `RunCreated` event and the initial state.
    ///
    /// Creation is atomic: the ledger is built under a temporary name and renamed into place
    /// only once its first transaction is durable, so a crash leaves either no run or a whole one.
    pub fn create(run_dir: &Path, header: &Header, objective: &Value, initial: &RunState) -> Result<Ledger> {
        let path = run_dir.join(LEDGER_FILE);
        if path.exists() {
            return Err(LedgerError::Exists(run_dir.to_path_buf()));
        }
        std::fs::create_dir_all(run_dir).map_err(LedgerError::storage)?;
        let staging = run_dir.join(format!("{LEDGER_FILE}.creating"));
        let _ = std::fs::remove_file(&staging); // a leftover of a crashed creation
        let built = Self::build(run_dir, &staging, header, objective, initial);
        if let Err(e) = built {
            // A creation that failed leaves nothing behind, so the disk it filled is freed.
            let _ = std::fs::remove_file(&staging);
            return Err(match e {
                LedgerError::NoSpace { reason, .. } => LedgerError::NoSpaceAtCreation { path, reason },
                LedgerError::Damaged { reason, .. } if out_of_space(&reason) => LedgerError::NoSpaceAtCreation { path, reason },
                other => other,
            });
        }
        std::fs::rename(&staging, &path).map_err(LedgerError::storage)?;
        agentic_core::artifacts::sync_dir(run_dir).map_err(LedgerError::storage)?;
        Ledger::open(run_dir)
    }

    /// The staged ledger of [`Ledger::create`]: header, tables, the creation event and state,
    /// in one durable transaction.
    fn build(run_dir: &Path, staging: &Path, header: &Header, objective: &Value, initial: &RunState) -> Result<()> {
        {
            let db = builder().create(staging).map_err(|e| open_error(run_dir, e))?;
            let ledger = Ledger { db: std::sync::Arc::new(Db::Write(db)), run_dir: absolute(run_dir), reserved: Default::default() };
            ledger.write(0, |w| {
                let mut meta = w.txn.open_table(META).map_err(LedgerError::storage)?;
                meta.insert("header", serde_json::to_string(header).expect("header serializes").as_str()).map_err(LedgerError::storage)?;
                drop(meta);
                for t in [CALLS, MEASUREMENTS] {
                    w.txn.open_table(t).map_err(LedgerError::storage)?;
                }
                // Every table exists from creation, so a run that never completed a phase reads
                // as empty tables, not as "table does not exist".
                w.txn.open_table(TOOL_QUALITY).map_err(LedgerError::storage)?;
                w.txn.open_table(RECEIPTS).map_err(LedgerError::storage)?;
                w.txn.open_table(HIGH_WATER).map_err(LedgerError::storage)?;
                w.txn.open_table(EFFECTS).map_err(LedgerError::storage)?;
                w.append(
                    0,
                    EventKind::RunCreated {
                        run_id: header.run_id.clone(),
                        objective_digest: header.objective_digest.clone(),
                        objective_path: header.objective_path.clone(),
                        objective: objective.clone(),
                    },
                )?;
                w.witness();
                w.put_state(initial)
            })?;
        }
        Ok(())
    }

    /// Opens an existing run for writing; fails with [`LedgerError::Locked`] if another process has it.
    pub fn open(run_dir: &Path) -> Result<Ledger> {
        let path = existing(run_dir)?;
        let db = guarded(run_dir, || builder().open(&path))?;
        let ledger = Ledger { db: std::sync::Arc::new(Db::Write(db)), run_dir: absolute(run_dir), reserved: Default::default() };
        ledger.check()?;
        Ok(ledger)
    }

    /// Opens an existing run for reading only (status, export, replay, verify, report). A ledger
    /// whose writer died without closing it is read as of its last committed transaction, from
    /// a recovered private copy: a crash is not damage, and reading never writes to the run.
    pub fn open_read_only(run_dir: &Path) -> Result<Ledger> {
        let path = existing(run_dir)?;
        let db = match guarded(run_dir, || builder().open_read_only(&path)) {
            Ok(db) => Db::Read(db),
            Err(LedgerError::NotClosedCleanly(_)) => recovered_copy(run_dir, &path)?,
            Err(e) => return Err(e),
        };
        let ledger = Ledger { db: std::sync::Arc::new(db), run_dir: absolute(run_dir), reserved: Default::default() };
        ledger.check()?;
        Ok(ledger)
    }

    /// Whether this handle reads a recovered copy (the writer stopped without closing the file).
    pub fn is_recovered_copy(&self) -> bool {
        matches!(&*self.db, Db::Recovered(..))
    }

    /// The run folder, absolute (resolved at open against the working directory of that moment),
    /// so every path derived from it means the same to a backend worker with another cwd.
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// Runs `f` in one write transaction on behalf of `generation` and commits it. A full disk
    /// fails it with [`LedgerError::NoSpace`]: nothing of the transaction is committed.
    pub fn write<T>(&self, generation: u64, f: impl FnOnce(&mut Writer) -> Result<T>) -> Result<T> {
        self.write_txn(generation, f).map_err(|e| e.at(&self.run_dir))
    }

    fn write_txn<T>(&self, generation: u64, f: impl FnOnce(&mut Writer) -> Result<T>) -> Result<T> {
        let Db::Write(db) = &*self.db else {
            return Err(LedgerError::Storage("ledger is open read-only".into()));
        };
        let txn = db.begin_write().map_err(LedgerError::storage)?;
        let next_seq = {
            let events = txn.open_table(EVENTS).map_err(LedgerError::storage)?;
            events.last().map_err(LedgerError::storage)?.map_or(0, |(k, _)| k.value() + 1)
        };
        let mut writer = Writer { txn, first_seq: next_seq, next_seq, generation, last: None, tip: None };
        let out = f(&mut writer)?;
        let Writer { txn, tip, .. } = writer;
        crash::boundary("ledger.before_commit");
        txn.commit().map_err(LedgerError::storage)?;
        crash::boundary("ledger.after_commit");
        if let Some(tip) = tip {
            crash::boundary("tip.before_write");
            let bytes = serde_json::to_vec(&tip).expect("tip serializes");
            write_atomic(&self.run_dir.join(TIP_FILE), &bytes).map_err(LedgerError::storage)?;
        }
        Ok(out)
    }

    pub fn header(&self) -> Result<Header> {
        let raw = self.read(|r| Ok(r.open_table(META).map_err(LedgerError::storage)?.get("header").map_err(LedgerError::storage)?.map(|v| v.value().to_string())))?;
        let raw = raw.ok_or_else(|| LedgerError::Storage("ledger has no header".into()))?;
        serde_json::from_str(&raw).map_err(LedgerError::storage)
    }

    /// The canonical run state (champion, counters, in-flight round record).
    pub fn state(&self) -> Result<RunState> {
        self.read(|r| {
            let t = r.open_table(STATE).map_err(LedgerError::storage)?;
            let v = t.get(STATE_KEY).map_err(LedgerError::storage)?.ok_or_else(|| LedgerError::Storage("ledger has no state".into()))?;
            decode(v.value())
        })
    }

    /// The work done between rounds so far ([`schema::OutsideWork`]).
    pub fn outside(&self) -> Result<schema::OutsideWork> {
        self.read(|r| {
            let t = r.open_table(STATE).map_err(LedgerError::storage)?;
            t.get(OUTSIDE_KEY).map_err(LedgerError::storage)?.map_or(Ok(schema::OutsideWork::default()), |v| decode(v.value()))
        })
    }

    /// What `budget.max_episodes` counts of `state`'s run: every evaluation episode, and the
    /// episodes of the work recorded between rounds.
    pub fn episodes_used(&self, state: &RunState) -> Result<u64> {
        Ok(state.episodes_spent.saturating_add(self.outside()?.episodes))
    }

    /// Reserves `episodes` of work between rounds when `admit` (given the episodes used so far:
    /// evaluations, recorded work between rounds, and what running calls reserved; and the run
    /// state) says they fit; the reservation ends when the returned guard drops (the call recorded or abandoned).
    pub fn reserve_outside(&self, episodes: u64, admit: impl FnOnce(u64, &RunState) -> Option<String>) -> Result<Result<Reserved, String>> {
        let mut reserved = self.reserved.lock().expect("reservation lock");
        let state = self.state()?;
        let used = self.episodes_used(&state)?.saturating_add(*reserved);
        if let Some(why) = admit(used, &state) {
            return Ok(Err(why));
        }
        *reserved += episodes;
        Ok(Ok(Reserved { episodes, of: self.reserved.clone() }))
    }

    /// All events in sequence order.
    pub fn events(&self) -> Result<Vec<Event>> {
        self.all(EVENTS)
    }

    /// The first event: a run's `run_created`, with the objective it bound.
    pub fn first_event(&self) -> Result<Option<Event>> {
        self.read(|r| {
            let t = r.open_table(EVENTS).map_err(LedgerError::storage)?;
            t.first().map_err(LedgerError::storage)?.map(|(_, v)| decode(v.value())).transpose()
        })
    }

    /// Number of events.
    pub fn event_count(&self) -> Result<u64> {
        self.read(|r| r.open_table(EVENTS).map_err(LedgerError::storage)?.len().map_err(LedgerError::storage))
    }

    pub fn receipt(&self, key: &str, phase: Phase) -> Result<Option<Receipt>> {
        self.read(|r| {
            let t = r.open_table(RECEIPTS).map_err(LedgerError::storage)?;
            t.get((key, phase.as_str())).map_err(LedgerError::storage)?.map(|v| decode(v.value())).transpose()
        })
    }

    /// All receipts, in key order.
    pub fn receipts(&self) -> Result<Vec<Receipt>> {
        self.all(RECEIPTS)
    }

    pub fn measurements(&self) -> Result<Vec<MeasurementRecord>> {
        self.all(MEASUREMENTS)
    }

    /// All call records, in id order.
    pub fn calls(&self) -> Result<Vec<CallRecord>> {
        self.all(CALLS)
    }

    /// The effect record under an idempotency key.
    pub fn effect(&self, key: &str) -> Result<Option<schema::EffectRecord>> {
        self.read(|r| match r.open_table(EFFECTS) {
            Ok(t) => t.get(key).map_err(LedgerError::storage)?.map(|v| decode(v.value())).transpose(),
            Err(redb::TableError::TableDoesNotExist(_)) => Ok(None),
            Err(e) => Err(LedgerError::storage(e)),
        })
    }

    /// Every effect record, in key order (none in a ledger written before keys existed).
    pub fn effects(&self) -> Result<Vec<schema::EffectRecord>> {
        self.read(|r| match r.open_table(EFFECTS) {
            Ok(t) => t.iter().map_err(LedgerError::storage)?.map(|e| decode(e.map_err(LedgerError::storage)?.1.value())).collect(),
            Err(redb::TableError::TableDoesNotExist(_)) => Ok(Vec::new()),
            Err(e) => Err(LedgerError::storage(e)),
        })
    }

    /// The quality record of one tool on one benchmark.
    pub fn quality_of(&self, tool: &str, benchmark: &str) -> Result<Option<QualityRecord>> {
        self.read(|r| {
            let t = r.open_table(TOOL_QUALITY).map_err(LedgerError::storage)?;
            t.get((tool, benchmark)).map_err(LedgerError::storage)?.map(|v| decode(v.value())).transpose()
        })
    }

    /// All tool-quality records.
    pub fn quality(&self) -> Result<Vec<QualityRecord>> {
        self.all(TOOL_QUALITY)
    }

    pub fn high_water(&self, counter: Counter) -> Result<u64> {
        self.read(|r| high_water_in(&r.open_table(HIGH_WATER).map_err(LedgerError::storage)?, counter))
    }

    /// Every value of a JSON-valued table, in key order.
    fn all<K: redb::Key + 'static, T: DeserializeOwned>(&self, table: TableDefinition<'static, K, &'static [u8]>) -> Result<Vec<T>> {
        self.read(|r| {
            let t = r.open_table(table).map_err(LedgerError::storage)?;
            t.iter().map_err(LedgerError::storage)?.map(|e| decode(e.map_err(LedgerError::storage)?.1.value())).collect()
        })
    }

    /// Runs `f` in one read transaction. A damaged page can make the storage engine panic
    /// while reading (a fuzzed file did: an index past its page); that is reported as damage.
    fn read<T>(&self, f: impl FnOnce(&redb::ReadTransaction) -> Result<T>) -> Result<T> {
        let read = std::panic::AssertUnwindSafe(|| {
            let txn = match &*self.db {
                Db::Write(db) => db.begin_read(),
                Db::Read(db) => db.begin_read(),
                Db::Recovered(db, _) => db.begin_read(),
            }
            .map_err(LedgerError::storage)?;
            f(&txn)
        });
        std::panic::catch_unwind(read).unwrap_or_else(|panic| Err(LedgerError::Damaged { path: self.run_dir.join(LEDGER_FILE), reason: panic_reason(panic.as_ref()) }))
    }

    /// Format version and tip witness checks, run at every open.
    fn check(&self) -> Result<()> {
        let header = self.header()?;
        if header.format_version != FORMAT_VERSION {
            return Err(LedgerError::Format { found: header.format_version.to_string() });
        }
        let path = self.run_dir.join(LEDGER_FILE);
        let Ok(bytes) = std::fs::read(self.run_dir.join(TIP_FILE)) else {
            return Ok(());
        };
        let tip: Tip = serde_json::from_slice(&bytes).map_err(|e| LedgerError::Damaged { path: path.clone(), reason: format!("unreadable tip witness: {e}") })?;
        let event = self.read(|r| {
            let t = r.open_table(EVENTS).map_err(LedgerError::storage)?;
            Ok(t.get(tip.seq).map_err(LedgerError::storage)?.map(|v| v.value().to_vec()))
        })?;
        match event {
            None => Err(LedgerError::LostCommits { path, tip_seq: tip.seq, found: format!("the ledger holds only {} event(s)", self.event_count()?) }),
            Some(bytes) if digest::sha256(&bytes) != tip.event_digest => Err(LedgerError::LostCommits { path, tip_seq: tip.seq, found: "that event's bytes differ from the witnessed digest".into() }),
            Some(_) => Ok(()),
        }
    }
}

/// The operations allowed inside one write transaction. There is deliberately no way to update
/// or delete an event, or to overwrite a receipt.
pub struct Writer {
    txn: redb::WriteTransaction,
    first_seq: u64,
    next_seq: u64,
    generation: u64,
    /// The last event appended in this transaction, and the one [`Writer::witness`] chose.
    last: Option<Tip>,
    tip: Option<Tip>,
}

impl Writer {
    /// Appends an event and returns its sequence number.
    pub fn append(&mut self, round: u64, kind: EventKind) -> Result<u64> {
        let seq = self.next_seq;
        let event = Event { seq, txn: self.first_seq, at_us: now_us(), generation: self.generation, round, kind };
        let bytes = serde_json::to_vec(&event).expect("events serialize");
        self.txn.open_table(EVENTS).map_err(LedgerError::storage)?.insert(seq, bytes.as_slice()).map_err(LedgerError::storage)?;
        self.last = Some(Tip { seq, event_digest: digest::sha256(&bytes) });
        self.next_seq += 1;
        Ok(seq)
    }

    /// Makes the last event appended so far the tip witness, written beside the ledger once
    /// this transaction commits. The caller says which transactions are boundaries worth
    /// witnessing (the run's creation, each round's end, the exit); the ledger does not
    /// interpret events.
    pub fn witness(&mut self) {
        self.tip = self.last.clone();
    }

    /// Writes a phase receipt and its `PhaseCompleted` event; refuses an existing receipt.
    pub fn complete_phase(&mut self, receipt: Receipt) -> Result<u64> {
        {
            let mut t = self.txn.open_table(RECEIPTS).map_err(LedgerError::storage)?;
            let k = (receipt.key.as_str(), receipt.phase.as_str());
            if t.get(k).map_err(LedgerError::storage)?.is_some() {
                return Err(LedgerError::ReceiptExists { key: receipt.key.clone(), phase: receipt.phase });
            }
            t.insert(k, serde_json::to_vec(&receipt).expect("receipts serialize").as_slice()).map_err(LedgerError::storage)?;
        }
        let round = receipt.round;
        self.append(round, EventKind::PhaseCompleted { receipt })
    }

    pub fn put_state(&mut self, state: &RunState) -> Result<()> {
        let bytes = serde_json::to_vec(state).expect("state serializes");
        self.txn.open_table(STATE).map_err(LedgerError::storage)?.insert(STATE_KEY, bytes.as_slice()).map_err(LedgerError::storage)?;
        Ok(())
    }

    /// Adds one call made between rounds to [`schema::OutsideWork`].
    pub fn add_outside(&mut self, episodes: u64, wall_ms: u64) -> Result<()> {
        let mut o = self.outside()?;
        o.calls += 1;
        o.episodes = o.episodes.saturating_add(episodes);
        o.wall_ms = o.wall_ms.saturating_add(wall_ms);
        let bytes = serde_json::to_vec(&o).expect("outside work serializes");
        self.txn.open_table(STATE).map_err(LedgerError::storage)?.insert(OUTSIDE_KEY, bytes.as_slice()).map_err(LedgerError::storage)?;
        Ok(())
    }

    /// The work done between rounds so far (none in a ledger that never recorded any).
    pub fn outside(&self) -> Result<schema::OutsideWork> {
        let t = self.txn.open_table(STATE).map_err(LedgerError::storage)?;
        t.get(OUTSIDE_KEY).map_err(LedgerError::storage)?.map_or(Ok(schema::OutsideWork::default()), |v| decode(v.value()))
    }

    pub fn state(&self) -> Result<RunState> {
        let t = self.txn.open_table(STATE).map_err(LedgerError::storage)?;
        let v = t.get(STATE_KEY).map_err(LedgerError::storage)?.ok_or_else(|| LedgerError::Storage("ledger has no state".into()))?;
        decode(v.value())
    }

    /// Takes the next value of a counter (high-water + 1) and records it.
    pub fn next(&mut self, counter: Counter) -> Result<u64> {
        let mut t = self.txn.open_table(HIGH_WATER).map_err(LedgerError::storage)?;
        let next = high_water_in(&t, counter)? + 1;
        t.insert(counter.key(), next).map_err(LedgerError::storage)?;
        Ok(next)
    }

    pub fn put_measurement(&mut self, m: &MeasurementRecord) -> Result<()> {
        let bytes = serde_json::to_vec(m).expect("measurements serialize");
        self.txn.open_table(MEASUREMENTS).map_err(LedgerError::storage)?.insert(m.id, bytes.as_slice()).map_err(LedgerError::storage)?;
        Ok(())
    }

    pub fn put_call(&mut self, c: &CallRecord) -> Result<()> {
        let bytes = serde_json::to_vec(c).expect("calls serialize");
        self.txn.open_table(CALLS).map_err(LedgerError::storage)?.insert(c.call_id, bytes.as_slice()).map_err(LedgerError::storage)?;
        Ok(())
    }

    /// The effect record under `key`, as this transaction sees it.
    pub fn effect(&self, key: &str) -> Result<Option<schema::EffectRecord>> {
        let t = self.txn.open_table(EFFECTS).map_err(LedgerError::storage)?;
        t.get(key).map_err(LedgerError::storage)?.map(|v| decode(v.value())).transpose()
    }

    /// Every effect record, as this transaction sees them.
    pub fn effects(&self) -> Result<Vec<schema::EffectRecord>> {
        let t = self.txn.open_table(EFFECTS).map_err(LedgerError::storage)?;
        t.iter().map_err(LedgerError::storage)?.map(|e| decode(e.map_err(LedgerError::storage)?.1.value())).collect()
    }

    pub fn put_effect(&mut self, e: &schema::EffectRecord) -> Result<()> {
        let bytes = serde_json::to_vec(e).expect("effects serialize");
        self.txn.open_table(EFFECTS).map_err(LedgerError::storage)?.insert(e.key.as_str(), bytes.as_slice()).map_err(LedgerError::storage)?;
        Ok(())
    }

    pub fn put_quality(&mut self, q: &QualityRecord) -> Result<()> {
        let bytes = serde_json::to_vec(q).expect("quality serializes");
        let mut t = self.txn.open_table(TOOL_QUALITY).map_err(LedgerError::storage)?;
        t.insert((q.tool.as_str(), q.benchmark.as_str()), bytes.as_slice()).map_err(LedgerError::storage)?;
        Ok(())
    }

    /// Stamps the events appended from here on with `generation` (the controller-start
    /// transaction learns its generation only from the counter it takes).
    pub fn set_generation(&mut self, generation: u64) {
        self.generation = generation;
    }

    /// The generation this transaction writes for.
    pub fn generation(&self) -> u64 {
        self.generation
    }
}

fn high_water_in(t: &impl ReadableTable<&'static str, u64>, counter: Counter) -> Result<u64> {
    Ok(t.get(counter.key()).map_err(LedgerError::storage)?.map_or(0, |v| v.value()))
}

fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T> {
    serde_json::from_slice(bytes).map_err(|e| LedgerError::Storage(format!("undecodable record: {e}")))
}

fn builder() -> redb::Builder {
    let mut b = redb::Builder::new();
    // One writer; `status`/`export` may read beside it.
    b.set_concurrency_mode(redb::ConcurrencyMode::SingleWriter);
    b
}

fn existing(run_dir: &Path) -> Result<PathBuf> {
    let path = run_dir.join(LEDGER_FILE);
    if path.exists() { Ok(path) } else { Err(LedgerError::Missing(run_dir.to_path_buf())) }
}

/// Copies the ledger file to a private temporary file and opens that copy for writing, which
/// lets the storage engine roll it back to its last committed transaction.
fn recovered_copy(run_dir: &Path, path: &Path) -> Result<Db> {
    let copy = tempfile::Builder::new().prefix("agentic-robotics-ledger-").tempfile().map_err(|e| LedgerError::storage(e).at(run_dir))?.into_temp_path();
    std::fs::copy(path, &copy).map_err(|e| LedgerError::storage(e).at(run_dir))?;
    let db = guarded(run_dir, || builder().open(&copy))?;
    Ok(Db::Recovered(db, copy))
}

fn open_error(run_dir: &Path, e: redb::DatabaseError) -> LedgerError {
    match e {
        redb::DatabaseError::DatabaseAlreadyOpen => LedgerError::Locked(run_dir.to_path_buf()),
        // A read-only open of a file whose writer died: it needs the recovery a writer does.
        redb::DatabaseError::RepairAborted => LedgerError::NotClosedCleanly(run_dir.join(LEDGER_FILE)),
        // Opening for writing can need space too (redb recovers a file a writer left open).
        other if out_of_space(&other.to_string()) => LedgerError::NoSpace { path: run_dir.join(LEDGER_FILE), reason: other.to_string() },
        other => LedgerError::Damaged { path: run_dir.join(LEDGER_FILE), reason: other.to_string() },
    }
}

/// Opens the database, turning a panic inside redb (possible on a damaged file) into an error.
fn guarded<D>(run_dir: &Path, open: impl FnOnce() -> Result<D, redb::DatabaseError> + std::panic::UnwindSafe) -> Result<D> {
    match std::panic::catch_unwind(open) {
        Ok(r) => r.map_err(|e| open_error(run_dir, e)),
        Err(panic) => Err(LedgerError::Damaged { path: run_dir.join(LEDGER_FILE), reason: panic_reason(panic.as_ref()) }),
    }
}

/// What a contained panic of the storage engine said.
fn panic_reason(panic: &(dyn std::any::Any + Send)) -> String {
    let said = panic.downcast_ref::<String>().cloned().or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()));
    format!("the storage engine failed reading it: {}", said.unwrap_or_else(|| "panicked".into()))
}

/// `path` made absolute against the current directory (unchanged if that cannot be read).
fn absolute(path: &Path) -> std::path::PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_disk_is_told_apart_from_damage() {
        for code in [28, 27, 122] {
            let e = LedgerError::storage(redb::StorageError::Io(std::io::Error::from_raw_os_error(code))).at(Path::new("/runs/r"));
            assert!(e.is_out_of_space(), "os error {code}: {e}");
            assert!(e.to_string().starts_with("ledger /runs/r/ledger.redb ran out of space (I/O error: "), "{e}");
        }
        let io = LedgerError::storage(redb::StorageError::Io(std::io::Error::from_raw_os_error(5)));
        assert!(!io.is_out_of_space() && matches!(io, LedgerError::Storage(_)), "{io}");
    }

    #[test]
    fn names_are_the_stored_forms() {
        for r in [ExitReason::ExitTargetMet, ExitReason::ExitBudgetSpent] {
            assert_eq!(serde_json::to_value(r).unwrap(), r.as_str());
        }
        for v in [AcceptanceVerdict::AcceptancePassed, AcceptanceVerdict::AcceptanceFailed] {
            assert_eq!(serde_json::to_value(v).unwrap(), v.as_str());
        }
    }
}
