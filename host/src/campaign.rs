//! Campaigns: the controller loop that drives rounds to an exit (with the [`Autopilot`] unless a
//! caller brings its own controller), and the `run` / `resume` entry points.
//!
//! A campaign never ends except through the objective's exit condition. Stopping early (a kill,
//! `--max-phases`) leaves the run resumable: `resume` takes a new generation and completes the
//! first missing phase.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::autopilot::Autopilot;
use crate::metaworld::MetaWorldBackend;
use agentic_core::artifacts::ArtifactStore;
use agentic_engine::round::{Backend, Engine, Phase, RunState};
use agentic_engine::scripted::ScriptedBackend;
use agentic_ledger::{FORMAT_VERSION, Header, Ledger, now_us};
use agentic_objective::{self as objective, BackendKind, Loaded};

/// Knobs for one controller process.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop (resumably) after this many phases; for tests, benchmarks and demos of recovery.
    /// `Some(0)` starts no controller at all: the run is created for another one (MCP).
    pub max_phases: Option<u64>,
    /// Print nothing per round.
    pub quiet: bool,
}

/// How a controller process ended.
pub use agentic_engine::round::Outcome;

/// Creates a run from an objective (in `run_dir`, or where [`new_run_dir`] puts it) and drives it.
pub fn run(objective_path: &Path, run_dir: Option<&Path>, opts: &RunOptions) -> Result<(PathBuf, Outcome)> {
    let (ledger, loaded) = create(objective_path, run_dir)?;
    let run_dir = loaded.run_dir.clone();
    // No phase to run: no controller starts, so the run's first controller is the one that drives it.
    if opts.max_phases == Some(0) {
        return Ok((run_dir, Outcome::Paused));
    }
    let outcome = drive(ledger, loaded, opts)?;
    Ok((run_dir, outcome))
}

/// Whether a run of `loaded` could start: the folders it names exist and what its backend
/// reads before the first round loads. Checked by `validate` and before a run is created, so a
/// run folder is never made for a run that cannot run.
pub fn check_can_run(loaded: &Loaded) -> Result<()> {
    let o = &loaded.objective;
    for (field, named, dir) in [("tools", &o.tools, o.tools_dir(&loaded.path)), ("skills", &o.skills, o.skills_dir(&loaded.path))] {
        if named.is_some() && !dir.is_dir() {
            anyhow::bail!("{field}: the folder {} does not exist", dir.display());
        }
    }
    if o.backend == BackendKind::Metaworld {
        MetaWorldBackend::preflight(o, &loaded.path)?;
    }
    Ok(())
}

/// Where a new run of `loaded` goes: `chosen` when given (refused if a run is there), else the
/// objective's `run_dir`, or once the run there has exited, the first free `RUN_DIR-2`,
/// `RUN_DIR-3`, ... beside it. A run that has not exited is never replaced or passed over: it
/// is the one to resume.
pub fn new_run_dir(loaded: &Loaded, chosen: Option<&Path>) -> Result<PathBuf> {
    let has_run = |dir: &Path| dir.join(agentic_ledger::LEDGER_FILE).exists();
    if let Some(dir) = chosen {
        if has_run(dir) {
            return Err(agentic_ledger::LedgerError::Exists(dir.to_path_buf()).into());
        }
        if dir.exists() && !dir.is_dir() {
            anyhow::bail!("--run {}: not a folder; name a folder for the new run", dir.display());
        }
        return Ok(dir.to_path_buf());
    }
    let ours = |path: &str| same_file(Path::new(path), &loaded.path);
    for dir in run_dirs_of(&loaded.run_dir).take(10_000) {
        // A file in the way, or another objective's run (objectives may share a run_dir): not
        // this objective's to resume or replace; the next name is tried.
        if dir.exists() && !dir.is_dir() {
            continue;
        }
        if !has_run(&dir) {
            return Ok(dir);
        }
        let ledger = Ledger::open_read_only(&dir).with_context(|| format!("reading the run at {}", dir.display()))?;
        if !ours(&ledger.header()?.objective_path) {
            continue;
        }
        let state = ledger.state().with_context(|| format!("reading the run at {}", dir.display()))?;
        if state.exit.is_none() {
            anyhow::bail!("a run already exists at {} and has not exited: continue it with `agentic-robot resume {}`, or start another with `--run DIR`", dir.display(), dir.display());
        }
    }
    anyhow::bail!("{}: ten thousand runs beside it; give `--run DIR`", loaded.run_dir.display())
}

/// The objective's `run_dir`, then `RUN_DIR-2`, `RUN_DIR-3`, ...: where its runs go in turn.
pub fn run_dirs_of(base: &Path) -> impl Iterator<Item = PathBuf> + '_ {
    let name = base.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    std::iter::once(base.to_path_buf()).chain((2u64..).map(move |n| base.with_file_name(format!("{name}-{n}"))))
}

/// Whether two paths name the same file (resolved where both exist, else made absolute).
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => std::path::absolute(a).ok() == std::path::absolute(b).ok(),
    }
}

/// One run of an objective, as `runs` lists it.
#[derive(Debug, serde::Serialize)]
pub struct RunListing {
    pub dir: PathBuf,
    pub run_id: String,
    /// `EXITED: EXIT_TARGET_MET` or `round 3, next MEASURE`.
    pub status: String,
    pub exited: bool,
    pub champion: Option<serde_json::Value>,
    pub rounds: u64,
    /// Whether the run is bound to the objective file's current bytes.
    pub objective_unchanged: bool,
    pub created_us: u64,
}

/// Every run created from the objective file at `objective_path`: each run folder beside its
/// `run_dir` (the folder's siblings, `--run` folders among them) whose ledger names that file,
/// oldest first.
pub fn runs_of(objective_path: &Path) -> Result<Vec<RunListing>> {
    let loaded = objective::load(objective_path)?;
    let parent = loaded.run_dir.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(&parent) else { return Ok(out) };
    for dir in entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|d| d.join(agentic_ledger::LEDGER_FILE).exists()) {
        let Ok(ledger) = Ledger::open_read_only(&dir) else { continue };
        let (header, state) = (ledger.header()?, ledger.state()?);
        if !same_file(Path::new(&header.objective_path), objective_path) {
            continue;
        }
        let status = match (&state.exit, state.next_phase()) {
            (Some(x), _) => format!("EXITED: {}", x.reason.as_str()),
            (None, Some(p)) => format!("round {}, next {}", state.round.round, p.as_str()),
            (None, None) => "EXITED".into(),
        };
        let created_us = ledger.first_event()?.map_or(0, |e| e.at_us);
        out.push(RunListing {
            dir,
            run_id: header.run_id,
            status,
            exited: state.exit.is_some(),
            champion: state.champion.as_ref().map(|c| serde_json::json!({ "round": c.round, "value": c.value, "successes": c.successes, "episodes": c.episodes })),
            rounds: state.round.round,
            objective_unchanged: header.objective_digest == loaded.digest,
            created_us,
        });
    }
    out.sort_by_key(|r| r.created_us);
    Ok(out)
}

/// Creates a run (its ledger, bound to the objective's digest) without driving it, in
/// `run_dir` or where [`new_run_dir`] puts it.
pub fn create(objective_path: &Path, run_dir: Option<&Path>) -> Result<(Ledger, Loaded)> {
    let mut loaded = objective::load(objective_path)?;
    check_can_run(&loaded)?;
    let run_dir = new_run_dir(&loaded, run_dir)?;
    loaded.run_dir = run_dir.clone();
    let abs = std::path::absolute(objective_path).unwrap_or_else(|_| objective_path.to_path_buf());
    let nonce = format!("{}:{}:{}", loaded.digest, now_us(), std::process::id());
    let run_id = format!("run-{}", agentic_core::digest::sha256(nonce.as_bytes()).short(12));
    if run_dir.join(agentic_ledger::LEDGER_FILE).exists() {
        return Err(agentic_ledger::LedgerError::Exists(run_dir).into());
    }
    // The installation's first run creates its measurement key; the run records which key.
    let key = agentic_measure::signing::Key::for_new_run(&run_dir)?;
    let header = Header {
        run_id: run_id.clone(),
        objective_digest: loaded.digest.clone(),
        objective_path: abs.to_string_lossy().into_owned(),
        format_version: FORMAT_VERSION,
        key_fingerprint: Some(key.fingerprint()),
    };
    // Keep the exact objective bytes with the run, named by the digest the run is bound to
    // (before the ledger exists, so a crash here leaves no run to resume, only a file to reuse).
    ArtifactStore::open(run_dir.join("artifacts"))?.put(&std::fs::read(objective_path)?)?;
    let objective_json = serde_json::to_value(&loaded.objective)?;
    let ledger = Ledger::create(&run_dir, &header, &objective_json, &RunState::new(run_id, loaded.digest.clone()))?;
    Ok((ledger, loaded))
}

/// Continues an interrupted run: takes the next generation and completes the first missing phase.
pub fn resume(run_dir: &Path, opts: &RunOptions) -> Result<Outcome> {
    let ledger = Ledger::open(run_dir)?;
    if let Some(exit) = ledger.state()?.exit {
        return Ok(Outcome::Exited(exit));
    }
    let loaded = bound_objective(&ledger)?;
    refuse_unsound(&ledger, &loaded)?;
    drive(ledger, loaded, opts)
}

/// A ledger is driven forward only if replay accepts it and it is not behind its own history:
/// every notebook row this run committed (the notebook lives outside the run directory) must
/// name a round the ledger committed, under the same commit key. That bounds a rollback (a
/// run folder restored from an older copy, `ledger.tip` deleted with it) to the round in
/// flight: losing a whole committed round, or re-running one differently, is refused.
pub fn refuse_unsound(ledger: &Ledger, loaded: &Loaded) -> Result<()> {
    let run = ledger.run_dir().display().to_string();
    let inspect = format!("inspect it with `agentic-robot replay {run}` and `agentic-robot export {run}`; it is not driven forward");
    let snapshot = agentic_engine::replay::Snapshot::read(ledger).with_context(|| format!("run {run}: its ledger does not read whole; {inspect}"))?;
    if let Err(v) = agentic_engine::replay::check(&snapshot) {
        anyhow::bail!("run {run}: its ledger fails replay ({v}); {inspect}");
    }
    let keys: std::collections::BTreeMap<u64, &str> = snapshot.receipts.iter().filter(|r| r.phase == Phase::ReadyToScore).map(|r| (r.round, r.key.as_str())).collect();
    let notebook = loaded.objective.notebook_path(&loaded.path);
    for row in agentic_engine::notebook::read(&notebook)?.iter().filter(|r| r.run_id.as_deref() == Some(snapshot.header.run_id.as_str())) {
        let (Some(round), Some(key)) = (row.round, row.commit_key.as_deref()) else { continue };
        match keys.get(&round) {
            Some(k) if *k == key => {}
            Some(k) => anyhow::bail!(
                "run {run}: the notebook {} records round {round} under commit key {key}, the ledger under {k}: the ledger is not the history that wrote the notebook; {inspect}",
                notebook.display()
            ),
            None => {
                anyhow::bail!("run {run}: the notebook {} records round {round} of this run committed, but the ledger has no such round (restored from an older copy?); {inspect}", notebook.display())
            }
        }
    }
    Ok(())
}

/// The descriptor folder a command uses when it names none and no run names one.
pub const DEFAULT_TOOLS: &str = "tools";

/// A run opened for tool or skill calls on it (`tools ... --run`, `skill run --run`).
pub struct CallScope {
    pub ledger: Ledger,
    /// The objective the run bound (its stored bytes), never the file as edited since, so the
    /// guard protects the holdout and the pool the run was created with.
    pub loaded: Loaded,
    /// The tool descriptors calls on the run use ([`tools_for_run`]).
    pub tools: PathBuf,
}

/// Opens `run_dir` for calls. With `write` (a call adds records to the ledger) the ledger is
/// opened for writing and refused when the run has exited or is unsound ([`refuse_unsound`]),
/// as `resume` does.
pub fn open_for_calls(run_dir: &Path, tools: Option<&Path>, write: bool) -> Result<CallScope> {
    let ledger = if write { Ledger::open(run_dir)? } else { Ledger::open_read_only(run_dir)? };
    let loaded = bound_objective(&ledger)?;
    if write {
        // An exited run's ledger is sealed: nothing more is recorded in it (replay checks so).
        if let Some(exit) = ledger.state()?.exit {
            anyhow::bail!("run {} has exited ({}); its ledger is sealed", run_dir.display(), exit.reason.as_str());
        }
        refuse_unsound(&ledger, &loaded)?;
    }
    let tools = tools_for_run(&loaded, tools)?;
    Ok(CallScope { ledger, loaded, tools })
}

/// The tool descriptors a call on a run uses: the folder its bound objective names (`tools`,
/// default `tools` beside it). `--tools` may name that folder again, never another: a copied
/// descriptor without its `x-episode-seeds` marks would slip past the guard on the holdout and
/// the evaluation pool. A run whose objective names no existing folder (the scripted quick
/// campaign has none) takes `given`, or [`DEFAULT_TOOLS`].
pub fn tools_for_run(loaded: &Loaded, given: Option<&Path>) -> Result<PathBuf> {
    let bound = loaded.objective.tools_dir(&loaded.path);
    if !bound.is_dir() {
        return Ok(given.unwrap_or(Path::new(DEFAULT_TOOLS)).to_path_buf());
    }
    let same = |a: &Path, b: &Path| matches!((std::fs::canonicalize(a), std::fs::canonicalize(b)), (Ok(x), Ok(y)) if x == y);
    match given {
        Some(g) if !same(g, &bound) => {
            anyhow::bail!("--tools {}: a call on this run uses the run's own tool descriptors ({}); leave --tools out or name that folder", g.display(), bound.display())
        }
        _ => Ok(bound),
    }
}

/// The objective a run is bound to, parsed from the exact bytes it stored at creation
/// (`artifacts/`, by the bound digest, re-hashed on read), never from the file as it is now.
/// Whether the file still matches is the engine's check, made before any decision.
pub fn bound_objective(ledger: &Ledger) -> Result<Loaded> {
    let header = ledger.header()?;
    let store = ArtifactStore::open(ledger.run_dir().join("artifacts"))?;
    let bytes =
        store.get(&header.objective_digest).with_context(|| format!("run {}: the objective bytes it is bound to ({}) are missing from its artifacts", header.run_id, header.objective_digest))?;
    let recorded = ledger.first_event()?.and_then(|e| match e.kind {
        agentic_ledger::EventKind::RunCreated { objective, .. } => Some(objective),
        _ => None,
    });
    objective::parse_bound(Path::new(&header.objective_path), &bytes, recorded.as_ref()).with_context(|| format!("parsing the objective run {} is bound to", header.run_id))
}

/// Drives an open run with the autopilot, the objective's backend and its gate; unless quiet,
/// a [`Watch`](crate::watch::Watch) tells the person watching what happens.
pub fn drive(ledger: Ledger, loaded: Loaded, opts: &RunOptions) -> Result<Outcome> {
    let mut controller = Autopilot::for_backend(loaded.objective.backend);
    let mut backend = backend_for(&loaded, &ledger)?;
    let watch = (!opts.quiet).then(|| crate::watch::Watch::new(&loaded.objective));
    let mut engine = Engine::start(ledger, loaded, &mut controller, backend.as_mut())?;
    let outcome = engine.run(opts.max_phases, |step, state| {
        if let Some(w) = &watch {
            w.step(step, state);
        }
    });
    if let Some(w) = &watch {
        w.finish();
    }
    outcome
}

/// The backend the objective names, for a run whose ledger is `ledger`.
pub fn backend_for(loaded: &Loaded, ledger: &Ledger) -> Result<Box<dyn Backend + Send>> {
    Ok(match loaded.objective.backend {
        BackendKind::Scripted => Box::new(ScriptedBackend::default()),
        BackendKind::Metaworld => Box::new(MetaWorldBackend::new(&loaded.objective, &loaded.path, ledger.clone())?),
    })
}
