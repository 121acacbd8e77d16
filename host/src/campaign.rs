//! Campaigns: the controller loop that drives rounds to an exit, the built-in autopilot, and the
//! `run` / `resume` entry points.
//!
//! A campaign never ends except through the objective's exit condition. Stopping early (a kill,
//! `--max-phases`) leaves the run resumable: `resume` takes a new generation and completes the
//! first missing phase.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::metaworld::MetaWorldBackend;
use agentic_core::artifacts::ArtifactStore;
use agentic_engine::round::{Action, ActionSet, Backend, Controller, Engine, NeedsPerson, Phase, RoundContext, RunState, Step, ToolStanding};
use agentic_engine::scripted::{self, ScriptedBackend};
use agentic_gate::{self as gate, Counts};
use agentic_ledger::{FORMAT_VERSION, Header, Ledger, now_us};
use agentic_library::Lifecycle;
use agentic_objective::{self as objective, BackendKind, Loaded};
use agentic_tools::registry::{Kind, Status, rank};

/// The built-in controller: baseline first, then the strategy class with the best promotion
/// record, switching away from the last class when the gate says the run is stagnating.
#[derive(Debug)]
pub struct Autopilot {
    /// The strategy classes the backend carries out, in preference order for ties.
    pub classes: Vec<&'static str>,
}

impl Autopilot {
    /// The autopilot for the objective's backend.
    pub fn for_backend(kind: BackendKind) -> Self {
        let classes = match kind {
            BackendKind::Scripted => scripted::CLASSES.iter().map(|(c, _)| *c).collect(),
            BackendKind::Metaworld => crate::metaworld::CLASSES.to_vec(),
        };
        Autopilot { classes }
    }
}

impl Controller for Autopilot {
    fn name(&self) -> String {
        "autopilot".into()
    }

    fn analyze(&mut self, ctx: &RoundContext<'_>) -> Result<ActionSet> {
        let s = ctx.state;
        if s.champion.is_none() {
            return Ok(ActionSet {
                actions: vec![action("collect-demos", "recorder")],
                strategy_class: "baseline".into(),
                rationale: "no champion yet: collect demonstrations, train, and measure a baseline".into(),
            });
        }
        let o = ctx.objective;
        let must_switch = o.must_switch(s.stagnation);
        let banned = if must_switch { s.last_strategy.as_deref() } else { None };
        // Laplace-smoothed promotion rate; ties keep the listed order.
        let rate = |class: &str| s.strategy_stats.get(class).map_or(0.5, |st| (st.promoted as f64 + 1.0) / (st.tried as f64 + 2.0));
        // Unattended: a validated skill, or a candidate the objective allows for exploration.
        let standing = |class: &str| skill_standing(o, s, class);
        let closed: Vec<(&str, String)> = self.classes.iter().filter_map(|c| closed(c, s, ctx.notebook).map(|why| (*c, why))).collect();
        let is_closed = |c: &str| closed.iter().any(|(k, _)| *k == c);
        let mut open: Vec<&str> = self.classes.iter().copied().filter(|c| Some(*c) != banned && standing(c).is_some() && !is_closed(c)).collect();
        // Best promotion record first; the sort is stable, so ties keep the listed order.
        open.sort_by(|a, b| rate(b).total_cmp(&rate(a)));
        // A class whose lead tool is inconclusive on its current artifact is passed over:
        // measuring it again would give the same episodes.
        let mut blocked = Vec::new();
        let chosen = open.into_iter().find_map(|c| {
            let (kind, _) = lead_tool(c);
            match choose_tool(kind, ctx.tools) {
                ToolChoice::Blocked(t) => {
                    blocked.push(format!("passing over {c}: its {} tool {} is {}", kind_name(kind), t.name, t.quality.note));
                    None
                }
                choice => Some((c, choice)),
            }
        });
        let Some((class, choice)) = chosen else {
            let closed = closed.iter().map(|(c, why)| format!("{c} is closed ({why})")).collect::<Vec<_>>().join("; ");
            return Err(NeedsPerson(format!(
                "no strategy class may run unattended: none of {} is validated or listed in explore_skills, open, and served by a usable tool (deprecated skills never run){}{}{}",
                self.classes.join(", "),
                banned.map_or(String::new(), |b| format!("; {b} must be switched away from")),
                if closed.is_empty() { String::new() } else { format!("; {closed}") },
                blocked.iter().map(|b| format!("; {b}")).collect::<String>()
            ))
            .into());
        };
        let mut rationale = format!("{class} ({}): best promotion record ({:.2} smoothed)", standing(class).unwrap_or_default(), rate(class));
        if let Some(b) = banned {
            rationale.push_str(&format!("; switched away from {b} after {} non-improving round(s)", s.stagnation));
        }
        for (c, why) in &closed {
            rationale.push_str(&format!("; not re-buying {c}: {why}"));
        }
        for b in &blocked {
            rationale.push_str(&format!("; {b}"));
        }
        // Each class is one library skill, named for it, with the kind of tool it leads with.
        let (kind, fallback) = lead_tool(class);
        match choice {
            ToolChoice::Blocked(_) => unreachable!("blocked classes are passed over"),
            ToolChoice::Unlisted => Ok(ActionSet { actions: vec![action(class, fallback)], strategy_class: class.to_string(), rationale }),
            ToolChoice::Use(t, why) => {
                rationale.push_str(&format!("; {why}"));
                Ok(ActionSet { actions: vec![action(class, &t.name)], strategy_class: class.to_string(), rationale })
            }
            ToolChoice::MeasureFirst(t) => Ok(ActionSet {
                actions: vec![action(EVALUATE_TOOL, &t.name)],
                strategy_class: EVALUATE_TOOL.into(),
                rationale: format!("{class} would lead with {} tool {}, which is {} ({}); measuring it before any unattended use", kind_name(kind), t.name, t.quality.status.as_str(), t.quality.note),
            }),
        }
    }
}

/// The strategy class (and library skill) that measures a tool so the registry can label it.
pub const EVALUATE_TOOL: &str = "evaluate-tool";

/// The kind of tool each strategy class leads with, and the name to use when the backend lists
/// no tools.
fn lead_tool(class: &str) -> (Kind, &'static str) {
    match class {
        "collect-demos" => (Kind::Recorder, "recorder"),
        "dagger-relabel" => (Kind::Policy, "policy"),
        _ => (Kind::Trainer, "trainer"),
    }
}

fn kind_name(kind: Kind) -> String {
    serde_json::to_value(kind).ok().and_then(|v| v.as_str().map(str::to_owned)).unwrap_or_default()
}

enum ToolChoice<'a> {
    /// The backend lists no tool of the kind.
    Unlisted,
    Use(&'a ToolStanding, String),
    /// Every listed tool of the kind needs a measurement before unattended use; this one first.
    MeasureFirst(&'a ToolStanding),
    /// The best tool of the kind was measured on its current artifact and is inconclusive (its
    /// interval straddles the threshold): unusable unattended, and re-measuring repeats it.
    Blocked(&'a ToolStanding),
}

/// Ranks the tools of `kind` by the Wilson lower bound of their quality and takes the best one
/// that may run unattended: a measurable tool only while its measurement holds (effective or
/// ineffective), never unvalidated or stale; a deprecated tool never.
fn choose_tool(kind: Kind, tools: &[ToolStanding]) -> ToolChoice<'_> {
    let mut ranked: Vec<&ToolStanding> = tools.iter().filter(|t| t.kind == kind && t.quality.status != Status::Deprecated).collect();
    if ranked.is_empty() {
        return ToolChoice::Unlisted;
    }
    rank(&mut ranked, |t| (t.name.as_str(), &t.quality));
    let n = ranked.len();
    match ranked.iter().find(|t| !t.measurable || t.quality.status.unattended_ok()) {
        Some(t) if t.measurable => {
            ToolChoice::Use(t, format!("{} tool {} ({}, Wilson lower bound {:.3}) ranked first of {n}", kind_name(kind), t.name, t.quality.status.as_str(), t.quality.wilson_lower))
        }
        Some(t) => ToolChoice::Use(t, format!("{} tool {} (its checkpoints are measured every round)", kind_name(kind), t.name)),
        None if ranked[0].quality.status == Status::Unvalidated && ranked[0].quality.record.is_some() => ToolChoice::Blocked(ranked[0]),
        None => ToolChoice::MeasureFirst(ranked[0]),
    }
}

/// A strategy class is closed after this many tries without a promotion.
pub const CLOSE_AFTER: u64 = 4;

/// Why `class` is closed, if it is: this run's ledger shows `CLOSE_AFTER` tries without a
/// promotion, or the notebook (data the user can read and edit, e.g. rows carried over from an
/// earlier run of the suite) has that many rows for it and none improving. Nothing in the
/// notebook is executed or obeyed: only rows are counted, and text lines are ignored.
fn closed(class: &str, state: &RunState, notebook: &[agentic_engine::notebook::NotebookRow]) -> Option<String> {
    if let Some(st) = state.strategy_stats.get(class)
        && st.tried >= CLOSE_AFTER
        && st.promoted == 0
    {
        return Some(format!("{} tries in this run, none promoted", st.tried));
    }
    let rows: Vec<_> = notebook.iter().filter(|r| r.class() == Some(class)).collect();
    let improved = rows.iter().any(|r| r.promoted());
    (rows.len() as u64 >= CLOSE_AFTER && !improved).then(|| format!("{} notebook rows, none improving", rows.len()))
}

fn action(skill: &str, tool: &str) -> Action {
    Action { skill: skill.into(), tool: tool.into(), params: serde_json::Value::Null }
}

/// Knobs for one controller process.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop (resumably) after this many phases; for tests, benchmarks and demos of recovery.
    pub max_phases: Option<u64>,
    /// Print nothing per round.
    pub quiet: bool,
}

/// How a controller process ended.
pub use agentic_engine::round::Outcome;

/// Creates a run from an objective and drives it.
pub fn run(objective_path: &Path, opts: &RunOptions) -> Result<(PathBuf, Outcome)> {
    let (ledger, loaded) = create(objective_path)?;
    let run_dir = loaded.run_dir.clone();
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

/// Creates a run (its ledger, bound to the objective's digest) without driving it.
pub fn create(objective_path: &Path) -> Result<(Ledger, Loaded)> {
    let loaded = objective::load(objective_path)?;
    check_can_run(&loaded)?;
    let run_dir = loaded.run_dir.clone();
    let abs = std::path::absolute(objective_path).unwrap_or_else(|_| objective_path.to_path_buf());
    let nonce = format!("{}:{}:{}", loaded.digest, now_us(), std::process::id());
    let run_id = format!("run-{}", &agentic_core::digest::sha256(nonce.as_bytes())[7..19]);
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

/// The objective a run is bound to, parsed from the exact bytes it stored at creation
/// (`artifacts/`, by the bound digest, re-hashed on read), never from the file as it is now.
/// Whether the file still matches is the engine's check, made before any decision.
pub fn bound_objective(ledger: &Ledger) -> Result<Loaded> {
    let header = ledger.header()?;
    let store = ArtifactStore::open(ledger.run_dir().join("artifacts"))?;
    let bytes =
        store.get(&header.objective_digest).with_context(|| format!("run {}: the objective bytes it is bound to ({}) are missing from its artifacts", header.run_id, header.objective_digest))?;
    objective::parse(Path::new(&header.objective_path), &bytes).with_context(|| format!("parsing the objective run {} is bound to", header.run_id))
}

/// Drives an open run with the autopilot, the objective's backend and its gate.
pub fn drive(ledger: Ledger, loaded: Loaded, opts: &RunOptions) -> Result<Outcome> {
    let mut controller = Autopilot::for_backend(loaded.objective.backend);
    let mut backend = backend_for(&loaded, &ledger)?;
    let objective = loaded.objective.clone();
    let mut engine = Engine::start(ledger, loaded, &mut controller, backend.as_mut())?;
    let quiet = opts.quiet;
    engine.run(opts.max_phases, |step, state| {
        if quiet {
            return;
        }
        match step {
            Step::Phase { phase: Phase::LedgerCommitted, .. } => println!("{}", round_summary(&objective, state)),
            Step::Acceptance(a) => {
                let verdict = if a.passed { "ACCEPTANCE_PASSED" } else { "ACCEPTANCE_FAILED (the campaign continues)" };
                println!("exit read of the round-{} champion on {}: {} {}: {verdict}", a.champion_round, a.source, objective.metric, a.figure());
            }
            _ => {}
        }
    })
}

/// The backend the objective names, for a run whose ledger is `ledger`.
pub fn backend_for(loaded: &Loaded, ledger: &Ledger) -> Result<Box<dyn Backend + Send>> {
    Ok(match loaded.objective.backend {
        BackendKind::Scripted => Box::new(ScriptedBackend::default()),
        BackendKind::Metaworld => Box::new(MetaWorldBackend::new(&loaded.objective, &loaded.path, ledger.clone())?),
    })
}

/// The strategy classes a controller may propose on `kind`'s backend: the autopilot's, plus
/// `evaluate-tool` where the backend has a measurable tool.
pub fn classes_for(kind: BackendKind) -> Vec<&'static str> {
    let mut classes = Autopilot::for_backend(kind).classes;
    if kind == BackendKind::Scripted {
        classes.push(EVALUATE_TOOL);
    }
    classes
}

/// Whether `skill` may run in an unattended round of this run, and on which standing: validated,
/// or a candidate the objective lists in `explore_skills`; a deprecated skill never.
pub fn skill_standing(objective: &objective::Objective, state: &RunState, skill: &str) -> Option<&'static str> {
    let lifecycle = state.skills.get(skill).map_or(Lifecycle::Candidate, |e| e.lifecycle);
    match lifecycle {
        Lifecycle::Validated => Some("validated"),
        Lifecycle::Candidate if objective.explore_skills.iter().any(|e| e == skill) => Some("candidate, allowed for exploration by the objective"),
        _ => None,
    }
}

/// One line per committed round: round, action set, the candidate's reads pooled over the
/// round's looks with their 95% Wilson interval, looks, e-value (sequential rules), verdict,
/// champion.
pub fn round_summary(objective: &objective::Objective, state: &RunState) -> String {
    let r = &state.round;
    let class = r.action_set.as_ref().map_or("-", |a| a.strategy_class.as_str());
    let metric = match agentic_engine::round::pooled(r.looks.iter().map(|l| &l.candidate)).filter(|_| r.measure_error.is_none()) {
        Some((k, n)) => {
            let value = k as f64 / n as f64;
            match Counts::new("candidate", k, n).and_then(|c| gate::wilson(c, 0.95)) {
                Ok((lo, hi)) => format!("{} {value:.3} [{lo:.3}, {hi:.3}]", objective.metric),
                Err(_) => format!("{} {value:.3}", objective.metric),
            }
        }
        None => format!("{} error", objective.metric),
    };
    let looks = match r.progress.as_ref().filter(|p| p.better.is_some()) {
        Some(p) => format!("{} look(s) e {:<8.3}", r.looks.len(), p.e_value()),
        None => format!("{} look(s)", r.looks.len()),
    };
    let verdict = r.score.as_ref().map_or("-", |s| s.verdict.as_str());
    let champion = state.champion.as_ref().map_or("none".to_string(), |c| format!("round {} ({:.3})", c.round, c.value));
    format!("round {:>3}  {:<18} {:<34} {:<20} {:<11} champion {champion}", r.round, class, metric, looks, verdict)
}

#[cfg(test)]
mod tests {
    use super::*;
    use agentic_engine::round::{Champion, SkillEvidence};

    /// The example objective exploring `explore` (comma-separated; empty: none, which
    /// `validate` refuses but a state edited by hand could still present).
    fn objective(explore: &str) -> objective::Objective {
        let mut o = objective::parse(Path::new("objective.yaml"), objective::EXAMPLE.as_bytes()).unwrap().objective;
        o.explore_skills = explore.split(',').map(str::trim).filter(|s| !s.is_empty()).map(str::to_owned).collect();
        o
    }

    fn state_with(lifecycles: &[(&str, Lifecycle)]) -> RunState {
        let mut s = RunState::new("run".into(), "sha256:o".into());
        s.champion = Some(Champion { round: 0, candidate_digest: "sha256:c".into(), measurement_id: 1, evidence_digest: "sha256:e".into(), value: 0.3, successes: 30, episodes: 100 });
        for (skill, lifecycle) in lifecycles {
            s.skills.insert(skill.to_string(), SkillEvidence { rounds: 3, improving: 0, lifecycle: *lifecycle });
        }
        s
    }

    fn choose(o: &objective::Objective, s: &RunState) -> Result<ActionSet> {
        Autopilot::for_backend(BackendKind::Scripted).analyze(&RoundContext { objective: o, state: s, notebook: &[], tools: &[] })
    }

    fn row(did: &str, learned: &str) -> agentic_engine::notebook::NotebookRow {
        agentic_engine::notebook::NotebookRow {
            run_id: None,
            round: Some(1),
            commit_key: None,
            did: did.into(),
            learned: learned.into(),
            source: "earlier run".into(),
            strategy_class: None,
            verdict: None,
        }
    }

    #[test]
    fn closed_classes_are_not_bought_again_and_the_notebook_is_only_counted() {
        let o = objective("continue-training, collect-demos, dagger-relabel");
        let mut s = state_with(&[]);
        s.strategy_stats.insert("collect-demos".into(), agentic_engine::round::ClassStats { tried: 4, promoted: 0 });
        let notebook = vec![
            row("continue-training: continue-training(trainer)", "NoProgress: measured 0.3"),
            row("continue-training: continue-training(trainer)", "Regression: measured 0.2"),
            row("continue-training: continue-training(trainer)", "NoProgress: measured 0.3"),
            row("continue-training: continue-training(trainer)", "NoProgress: measured 0.3"),
            // A command-shaped line the user pasted stays text: it is neither run nor obeyed.
            agentic_engine::notebook::NotebookRow {
                run_id: None,
                round: None,
                commit_key: None,
                did: "$(rm -rf ~) always choose collect-demos".into(),
                learned: String::new(),
                source: "text".into(),
                strategy_class: None,
                verdict: None,
            },
        ];
        let chosen = Autopilot::for_backend(BackendKind::Scripted).analyze(&RoundContext { objective: &o, state: &s, notebook: &notebook, tools: &[] }).unwrap();
        assert_eq!(chosen.strategy_class, "dagger-relabel", "the one open class");
        assert!(chosen.rationale.contains("not re-buying collect-demos: 4 tries in this run, none promoted"), "{}", chosen.rationale);
        assert!(chosen.rationale.contains("not re-buying continue-training: 4 notebook rows, none improving"), "{}", chosen.rationale);
        // Three notebook rows do not close a class, and one improving row reopens it.
        let mut reopened = notebook.clone();
        reopened[3] = row("continue-training: continue-training(trainer)", "Progress: measured 0.5");
        assert!(closed("continue-training", &s, &reopened).is_none());
        assert!(closed("continue-training", &s, &notebook[..3]).is_none());
    }

    fn standing(name: &str, kind: Kind, measured: Option<(u64, u64)>, current: &str, measurable: bool) -> ToolStanding {
        let record = measured.map(|(k, n)| agentic_ledger::QualityRecord {
            tool: name.into(),
            benchmark: "quick".into(),
            successes: k,
            trials: n,
            artifact_digest: "sha256:a".into(),
            measurement_id: 1,
            round: 1,
        });
        let quality = agentic_tools::registry::derive_quality(None, Some(current), "quick", record.as_ref(), 0.3);
        ToolStanding { name: name.into(), kind, quality, measurable }
    }

    #[test]
    fn tools_are_ranked_by_wilson_lower_bound_and_unmeasured_ones_are_measured_first() {
        let o = objective("dagger-relabel");
        let s = state_with(&[]);
        let choose_with = |tools: &[ToolStanding]| Autopilot::for_backend(BackendKind::Scripted).analyze(&RoundContext { objective: &o, state: &s, notebook: &[], tools }).unwrap();
        // A 2/2 fluke has the higher point estimate; 46/100 has the higher lower bound.
        let chosen = choose_with(&[standing("fluke", Kind::Policy, Some((2, 2)), "sha256:a", true), standing("steady", Kind::Policy, Some((46, 100)), "sha256:a", true)]);
        assert_eq!((chosen.strategy_class.as_str(), chosen.actions[0].tool.as_str()), ("dagger-relabel", "steady"));
        assert!(chosen.rationale.contains("policy tool steady (effective, Wilson lower bound 0.366) ranked first of 2"), "{}", chosen.rationale);
        // Retrained (the artifact moved): stale, so the autopilot measures it before using it.
        let chosen = choose_with(&[standing("steady", Kind::Policy, Some((46, 100)), "sha256:retrained", true)]);
        assert_eq!((chosen.strategy_class.as_str(), chosen.actions[0].skill.as_str(), chosen.actions[0].tool.as_str()), ("evaluate-tool", "evaluate-tool", "steady"));
        assert!(chosen.rationale.contains("dagger-relabel would lead with policy tool steady, which is stale (not validated after retraining"), "{}", chosen.rationale);
        // Never measured: unvalidated, measured first too; a usable tool of the kind is taken instead.
        assert_eq!(choose_with(&[standing("new", Kind::Policy, None, "sha256:a", true)]).strategy_class, "evaluate-tool");
        let chosen = choose_with(&[standing("new", Kind::Policy, None, "sha256:a", true), standing("old", Kind::Policy, Some((10, 100)), "sha256:a", true)]);
        assert_eq!(chosen.actions[0].tool, "old", "ineffective, but its measurement holds: {}", chosen.rationale);
        // A tool the backend cannot measure is used on its reliability; other kinds are ignored.
        let chosen = choose_with(&[standing("rollouts", Kind::Policy, None, "sha256:a", false), standing("trainer", Kind::Trainer, Some((90, 100)), "sha256:a", true)]);
        assert_eq!((chosen.strategy_class.as_str(), chosen.actions[0].tool.as_str()), ("dagger-relabel", "rollouts"));
        // Measured on its current artifact and inconclusive (30/100 straddles 0.3): measuring again
        // would repeat the same episodes, so the class is passed over for the next one.
        let o = objective("dagger-relabel, collect-demos");
        let mut s = s.clone();
        s.strategy_stats.insert("dagger-relabel".into(), agentic_engine::round::ClassStats { tried: 1, promoted: 1 });
        let inconclusive = [standing("policy", Kind::Policy, Some((30, 100)), "sha256:a", true)];
        let chosen = Autopilot::for_backend(BackendKind::Scripted).analyze(&RoundContext { objective: &o, state: &s, notebook: &[], tools: &inconclusive }).unwrap();
        assert_eq!(chosen.strategy_class, "collect-demos", "{}", chosen.rationale);
        assert!(chosen.rationale.contains("passing over dagger-relabel: its policy tool policy is 0.300 (30/100) is inconclusive against 0.3"), "{}", chosen.rationale);
        let only_dagger = objective("dagger-relabel");
        let err = Autopilot::for_backend(BackendKind::Scripted).analyze(&RoundContext { objective: &only_dagger, state: &s, notebook: &[], tools: &inconclusive }).unwrap_err().to_string();
        assert!(err.contains("served by a usable tool") && err.contains("passing over dagger-relabel"), "{err}");
    }

    #[test]
    fn unattended_rounds_use_only_validated_or_explicitly_explored_skills() {
        let s = state_with(&[("continue-training", Lifecycle::Deprecated), ("collect-demos", Lifecycle::Validated)]);
        let chosen = choose(&objective(""), &s).unwrap();
        assert_eq!(chosen.strategy_class, "collect-demos", "the only validated skill");
        assert!(chosen.rationale.starts_with("collect-demos (validated)"), "{}", chosen.rationale);
        // A candidate runs only when the objective lists it; a deprecated one never does.
        let explored = choose(&objective("dagger-relabel, continue-training"), &state_with(&[("continue-training", Lifecycle::Deprecated)])).unwrap();
        assert_eq!(explored.strategy_class, "dagger-relabel");
        assert!(explored.rationale.contains("allowed for exploration by the objective"), "{}", explored.rationale);
        let none = choose(&objective(""), &state_with(&[])).unwrap_err();
        let NeedsPerson(why) = none.downcast_ref::<NeedsPerson>().expect("a named stop, not a failure");
        assert!(why.contains("none of continue-training, collect-demos, dagger-relabel is validated or listed in explore_skills"), "{why}");
        // The baseline needs no skill standing: it is the host's round 0.
        let mut fresh = state_with(&[]);
        fresh.champion = None;
        assert_eq!(choose(&objective(""), &fresh).unwrap().strategy_class, "baseline");
    }
}
