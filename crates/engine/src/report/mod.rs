//! `agentic-robot report RUN`: a self-contained HTML report (inline SVG, no network) and a
//! Markdown summary, both derived from the ledger alone.
//!
//! The report is a *reading* of the run: every number in it is one the ledger recorded (the
//! host's measurements, the gate's verdicts, the call log, the quality and lifecycle records);
//! nothing is recomputed differently or taken from a tool's own claims.

pub mod chart;
pub mod compare;
pub mod html;
pub mod tracking;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::round::Phase;
use agentic_core::artifacts::ArtifactStore;
use agentic_gate::{Counts, wilson};
use agentic_ledger::{EventKind, Ledger};
use serde_json::Value;

/// One committed (or in-flight) round as the report shows it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RoundRow {
    pub round: u64,
    pub class: String,
    pub rationale: String,
    pub summary: String,
    pub successes: Option<u64>,
    pub episodes: Option<u64>,
    pub verdict: String,
    pub value: Option<f64>,
    /// The champion's value after this round's verdict.
    pub champion: Option<f64>,
    /// The e-value the round ended with, and its path: one value per look (sequential rules).
    pub e_value: Option<f64>,
    pub e_values: Vec<f64>,
    /// Looks MEASURE took (each a fresh block read by both arms), and this comparison's alpha.
    pub looks: u32,
    pub alpha: Option<f64>,
    /// Who chose the round (`autopilot`, `mcp:CLIENT`) and what the choice cost.
    pub controller: String,
    pub controller_ms: f64,
    /// Tokens an LLM controller reported for the round: (input, output).
    pub tokens: Option<(u64, u64)>,
    /// The tool the round led with and the params its skill got (the host's defaults included).
    pub tool: String,
    pub params: Value,
    /// The candidate's artifact digest, and what the backend reported of how it was made (the
    /// dataset it was trained on, per task; the training steps and loss).
    pub candidate: Option<String>,
    pub made: Value,
    /// The candidate's successes and episodes per task, over the round's looks.
    pub per_task: BTreeMap<String, (u64, u64)>,
    /// The candidate's training loss as (step, loss), from its trainer's record (empty when the
    /// backend trains nothing), and its file, run-relative (`checkpoints/<sha256>.npz`).
    pub loss_curve: Vec<(f64, f64)>,
    pub checkpoint: Option<String>,
    /// The gate's reading: the rule, the champion's value, the e-value or the decision, and the
    /// alpha the comparison spent (the promotion line is `1/alpha` for the sequential rules).
    pub gate: Value,
}

impl RoundRow {
    /// `autopilot, 0.02 ms` or `mcp:claude, 1234 + 56 tokens`.
    fn controller_cost(&self) -> String {
        match self.tokens {
            Some((i, o)) => format!("{}, {i} + {o} tokens", self.controller),
            None => format!("{}, {:.2} ms", self.controller, self.controller_ms),
        }
    }
}

/// Everything the report shows, gathered from one ledger.
#[derive(Debug, Clone, Default)]
pub struct Facts {
    pub run_id: String,
    pub objective_digest: String,
    pub suite: String,
    pub metric: String,
    pub target: f64,
    pub rule: String,
    pub alpha: f64,
    /// The run's tasks, in the objective's order.
    pub tasks: Vec<String>,
    /// The objective as the run bound it (JSON), for exports.
    pub objective: Value,
    /// `EXIT_TARGET_MET: ...`, and the reason's name alone.
    pub exit: Option<String>,
    pub exit_reason: Option<String>,
    pub rounds: Vec<RoundRow>,
    /// tool -> (calls, clean calls)
    pub calls: BTreeMap<String, (u64, u64)>,
    /// (tool, benchmark, successes, trials, round)
    pub quality: Vec<(String, String, u64, u64, u64)>,
    /// skill -> (rounds, improving, lifecycle)
    pub skills: BTreeMap<String, (u64, u64, String)>,
    /// phase -> (count, total seconds)
    pub phase_time: BTreeMap<String, (u64, f64)>,
    /// Exit reads (holdout or fresh block): (verdict, figure with its Wilson interval and bound).
    pub acceptance: Vec<(String, String)>,
    /// The champion as the run ended (or stands): its round.
    pub champion_round: Option<u64>,
    /// Every accepted shard of every evaluation: (round, subject, shard, attempt, where it ran,
    /// wall ms), and how many partials the fence refused.
    pub shards: Vec<(u64, String, u32, u32, String, u64)>,
    pub refused_partials: u64,
    /// Comparisons that could promote, and the alpha they spent (of `alpha`).
    pub comparisons: u64,
    pub alpha_spent: f64,
    /// Evaluation episodes (looks and exit reads), and the work asked for between rounds (CLI
    /// and MCP calls): `budget.max_episodes` bounds the two together.
    pub episodes_spent: u64,
    pub outside: agentic_ledger::schema::OutsideWork,
}

impl Facts {
    /// The champion's round as the run ended (or stands), if any.
    pub fn champion(&self) -> Option<&RoundRow> {
        self.champion_round.and_then(|c| self.rounds.iter().find(|r| r.round == c))
    }

    /// `1200 evaluation episodes; between rounds, 3 call(s) of 800 episode(s) in 4.2 s.`
    pub fn episodes_line(&self) -> String {
        let o = &self.outside;
        format!("{} evaluation episode(s); between rounds, {} call(s) of {} episode(s) in {:.1} s.", self.episodes_spent, o.calls, o.episodes, o.wall_ms as f64 / 1e3)
    }
}

/// Reads the facts of the run at `run_dir` (read-only; a controller may be running).
pub fn gather(run_dir: &Path) -> Result<Facts> {
    gather_from(&Ledger::open_read_only(run_dir)?)
}

/// [`gather`] from a ledger already open (the MCP server's, for `round_context`).
pub fn gather_from(ledger: &Ledger) -> Result<Facts> {
    let store = ArtifactStore::open(ledger.run_dir().join("artifacts"))?;
    let header = ledger.header()?;
    let state = ledger.state()?;
    let events = ledger.events()?;
    let mut f = Facts {
        run_id: header.run_id,
        objective_digest: header.objective_digest.to_string(),
        comparisons: state.comparisons,
        alpha_spent: state.alpha_spent,
        episodes_spent: state.episodes_spent,
        outside: ledger.outside()?,
        ..Facts::default()
    };
    let measurements: BTreeMap<u64, agentic_ledger::MeasurementRecord> = ledger.measurements()?.into_iter().map(|m| (m.id, m)).collect();
    let mut rows: BTreeMap<u64, RoundRow> = BTreeMap::new();
    let mut last_at: Option<u64> = None;
    let mut champion: Option<f64> = None;
    for e in &events {
        match &e.kind {
            EventKind::RunCreated { objective, .. } => {
                f.suite = objective["suite"].as_str().unwrap_or_default().into();
                f.metric = objective["metric"].as_str().unwrap_or_default().into();
                f.target = objective["target"].as_f64().unwrap_or(f64::NAN);
                f.rule = objective["gate"]["rule"].as_str().unwrap_or("fixed").into();
                f.alpha = objective["gate"]["alpha"].as_f64().unwrap_or(0.05);
                f.tasks = objective["tasks"].as_array().into_iter().flatten().filter_map(Value::as_str).map(str::to_owned).collect();
                f.objective = objective.clone();
            }
            EventKind::PhaseCompleted { receipt } => {
                if let Some(prev) = last_at {
                    let t = f.phase_time.entry(receipt.phase.as_str().to_string()).or_default();
                    t.0 += 1;
                    t.1 += e.at_us.saturating_sub(prev) as f64 / 1e6;
                }
                let row = rows.entry(receipt.round).or_insert_with(|| RoundRow { round: receipt.round, ..RoundRow::default() });
                let fx = &receipt.effect;
                match receipt.phase {
                    Phase::Analyze => {
                        row.class = fx["action_set"]["strategy_class"].as_str().unwrap_or_default().into();
                        row.rationale = fx["action_set"]["rationale"].as_str().unwrap_or_default().into();
                        row.tool = fx["action_set"]["actions"][0]["tool"].as_str().unwrap_or_default().into();
                        row.params = fx["action_set"]["actions"][0]["params"].clone();
                        row.controller_ms = fx["cost"]["wall_us"].as_f64().unwrap_or(0.0) / 1e3;
                        row.controller = fx["controller"].as_str().unwrap_or_default().into();
                        row.tokens = fx["cost"]["tokens"]["input"].as_u64().zip(fx["cost"]["tokens"]["output"].as_u64());
                    }
                    Phase::Act => {
                        row.summary = fx["candidate"]["summary"].as_str().unwrap_or_default().into();
                        row.candidate = fx["candidate"]["digest"].as_str().map(str::to_owned);
                        row.made = fx["candidate"]["made"].clone();
                        row.checkpoint = row.made["checkpoint"].as_str().map(str::to_owned);
                        row.loss_curve = row.made["training"]["loss_curve"].as_array().into_iter().flatten().filter_map(|p| Some((p.get(0)?.as_f64()?, p.get(1)?.as_f64()?))).collect();
                    }
                    Phase::Score => {
                        let s = &fx["score"];
                        row.verdict = s["verdict"].as_str().unwrap_or_default().into();
                        row.value = s["value"].as_f64();
                        row.e_value = s["detail"]["e_value"].as_f64().filter(|_| !row.e_values.is_empty());
                        row.alpha = s["detail"]["alpha"].as_f64();
                        row.gate = gate_reading(s);
                        if matches!(row.verdict.as_str(), "BASELINE" | "PROGRESS") {
                            champion = row.value;
                        }
                        row.champion = champion;
                    }
                    _ => {}
                }
            }
            EventKind::LookRecorded { candidate, progress, .. } => {
                let row = rows.entry(e.round).or_insert_with(|| RoundRow { round: e.round, ..RoundRow::default() });
                row.looks += 1;
                if let Some(m) = measurements.get(candidate) {
                    row.successes = Some(row.successes.unwrap_or(0) + m.successes);
                    row.episodes = Some(row.episodes.unwrap_or(0) + m.episodes);
                    // The evidence was checked when it was recorded; `verify` re-checks it.
                    for (task, (k, n)) in store.get(&m.evidence_digest).map(|raw| agentic_measure::per_task(&raw)).unwrap_or_default() {
                        let t = row.per_task.entry(task).or_default();
                        t.0 += k;
                        t.1 += n;
                    }
                }
                if let Some(e) = progress.as_ref().and_then(|p| p.better.as_ref().map(|b| b.e_value())) {
                    row.e_values.push(e);
                }
            }
            EventKind::PartialAccepted { partial: p } => f.shards.push((e.round, p.token.subject.clone(), p.token.shard, p.token.attempt, p.ran_on.clone(), p.wall_ms)),
            EventKind::PartialRefused { .. } => f.refused_partials += 1,
            EventKind::AcceptanceMeasured { verdict, detail, champion_round, .. } => {
                f.acceptance.push((verdict.as_str().to_owned(), format!("round-{champion_round} champion: {detail}")));
            }
            EventKind::Exited { reason, detail } => {
                f.exit = Some(format!("{}: {detail}", reason.as_str()));
                f.exit_reason = Some(reason.as_str().to_owned());
            }
            _ => {}
        }
        if matches!(e.kind, EventKind::PhaseCompleted { .. } | EventKind::WaitLaunched { .. } | EventKind::ControllerStarted { .. }) {
            last_at = Some(e.at_us);
        }
    }
    f.rounds = rows.into_values().filter(|r| !r.class.is_empty()).collect();
    f.champion_round = state.champion.as_ref().map(|c| c.round);
    for c in ledger.calls()? {
        let clean = c.exit_code == Some(0) && !c.timed_out && c.launch_error.is_none();
        let e = f.calls.entry(c.tool).or_default();
        e.0 += 1;
        e.1 += clean as u64;
    }
    f.quality = ledger.quality()?.into_iter().map(|q| (q.tool, q.benchmark, q.successes, q.trials, q.round)).collect();
    f.skills = state.skills.iter().map(|(k, v)| (k.clone(), (v.rounds, v.improving, v.lifecycle.as_str().to_string()))).collect();
    Ok(f)
}

/// The gate's reading of one SCORE: what a controller needs to judge the verdict and the next try.
fn gate_reading(score: &Value) -> Value {
    let d = &score["detail"];
    let value = score["value"].as_f64();
    let champion = score["champion_value"].as_f64();
    let mut reading = serde_json::json!({
        "rule": d["rule"],
        "verdict": score["verdict"],
        "value": value,
        "champion_value": champion,
        "improvement": value.zip(champion).map(|(v, c)| v - c),
        "e_value": d["e_value"],
        "alpha": d["alpha"],
        "decision": d["progress"]["decision"],
        "stopped": d["progress"]["stopped"],
        "why": d["why"],
        // An ERROR round's failure: ACT's (`{class, message}`) or the measurement's.
        "error": d["error"],
    });
    // What a rule does not report is left out rather than shown as null.
    if let Value::Object(m) = &mut reading {
        m.retain(|_, v| !v.is_null());
    }
    reading
}

/// A round's pooled read as its 95% Wilson interval.
fn interval(row: &RoundRow) -> Option<(f64, f64)> {
    let (k, n) = (row.successes?, row.episodes?);
    Counts::new("round", k, n).and_then(|c| wilson(c, 0.95)).ok()
}

/// Text made safe inside HTML elements and attributes.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.3}"))
}

/// The Markdown summary (terminals, pull requests).
pub fn markdown(f: &Facts) -> String {
    let mut s = format!("# Run {}\n\n{} on `{}`, target {:.2}, gate `{}`. {}\n\n", f.run_id, f.metric, f.suite, f.target, f.rule, f.exit.as_deref().unwrap_or("Not exited (resumable)."));
    s.push_str("| round | class | metric | 95% interval | looks | verdict | champion | chosen by |\n|---|---|---|---|---|---|---|---|\n");
    for r in &f.rounds {
        let iv = interval(r).map_or("-".into(), |(lo, hi)| format!("[{lo:.3}, {hi:.3}]"));
        let _ = writeln!(s, "| {} | {} | {} | {iv} | {} | {} | {} | {} |", r.round, r.class, fmt_opt(r.value), r.looks, r.verdict, fmt_opt(r.champion), r.controller_cost());
    }
    let _ = writeln!(s, "\n{} comparison(s) spent {:.5} of alpha {}.", f.comparisons, f.alpha_spent, f.alpha);
    let _ = writeln!(s, "\n{}", f.episodes_line());
    for (verdict, reading) in &f.acceptance {
        let _ = writeln!(s, "\nExit read: {verdict}, {reading}.");
    }
    if let Some(c) = f.champion() {
        let per_task: Vec<String> = c.per_task.iter().map(|(t, (k, n))| format!("{t} {k}/{n}")).collect();
        let _ = writeln!(s, "\nChampion: round {} ({}), {}{}.", c.round, c.class, fmt_opt(c.value), if per_task.is_empty() { String::new() } else { format!(" ({})", per_task.join(", ")) });
        if let Some(path) = &c.checkpoint {
            let _ = writeln!(s, "Checkpoint: `RUN/{path}` (measure it with `agentic-robot measure RUN/{path} --run RUN`).");
        }
    }
    let promoted: Vec<&str> = f.skills.iter().filter(|(_, v)| v.2 == "validated").map(|(k, _)| k.as_str()).collect();
    let deprecated: Vec<&str> = f.skills.iter().filter(|(_, v)| v.2 == "deprecated").map(|(k, _)| k.as_str()).collect();
    let _ = writeln!(
        s,
        "\nSkills validated: {}. Deprecated: {}.",
        if promoted.is_empty() { "none".into() } else { promoted.join(", ") },
        if deprecated.is_empty() { "none".into() } else { deprecated.join(", ") }
    );
    s
}

/// Writes `report.html` and `report.md` into `out` (default: the run folder); returns the paths.
pub fn write(run_dir: &Path, out: Option<&Path>) -> Result<(PathBuf, PathBuf)> {
    write_facts(&gather(run_dir)?, out.unwrap_or(run_dir))
}

/// [`write`] of facts already gathered (an export that also reads them), into `dir`.
pub fn write_facts(f: &Facts, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot make the report's folder {}", dir.display()))?;
    let (h, m) = (dir.join("report.html"), dir.join("report.md"));
    agentic_core::artifacts::write_atomic(&h, html::page(f).as_bytes())?;
    agentic_core::artifacts::write_atomic(&m, markdown(f).as_bytes())?;
    Ok((h, m))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts() -> Facts {
        let row = |round, verdict: &str, k, champion| RoundRow {
            round,
            class: "c".into(),
            verdict: verdict.into(),
            successes: Some(k),
            episodes: Some(100),
            value: Some(k as f64 / 100.0),
            champion: Some(champion),
            looks: 1,
            controller: "autopilot".into(),
            ..RoundRow::default()
        };
        Facts {
            run_id: "run-x".into(),
            suite: "quick".into(),
            metric: "success_rate".into(),
            target: 0.8,
            rule: "fixed".into(),
            alpha: 0.05,
            rounds: vec![row(0, "BASELINE", 30, 0.3), row(1, "PROGRESS", 45, 0.45), row(2, "NO_PROGRESS", 44, 0.45)],
            ..Facts::default()
        }
    }

    #[test]
    fn the_markdown_lists_every_round_with_its_wilson_interval() {
        let md = markdown(&facts());
        // Wilson 95% for 45/100: [0.356, 0.548] (hand-checked with z = 1.959964).
        assert!(md.contains("| 1 | c | 0.450 | [0.356, 0.548] | 1 | PROGRESS | 0.450 | autopilot, 0.00 ms |"), "{md}");
        let mut f = facts();
        f.rounds[2].controller = "mcp:claude".into();
        f.rounds[2].tokens = Some((1234, 56));
        assert!(markdown(&f).contains("| 2 | c | 0.440 | [0.347, 0.538] | 1 | NO_PROGRESS | 0.450 | mcp:claude, 1234 + 56 tokens |"), "{}", markdown(&f));
        assert_eq!(md.matches("\n| ").count(), 4, "a header and three rounds: {md}");
        f.episodes_spent = 1200;
        f.outside = agentic_ledger::schema::OutsideWork { calls: 3, episodes: 800, wall_ms: 4200 };
        assert!(markdown(&f).contains("1200 evaluation episode(s); between rounds, 3 call(s) of 800 episode(s) in 4.2 s."), "{}", markdown(&f));
    }

    #[test]
    fn the_html_is_self_contained_and_escapes_what_it_shows() {
        let mut f = facts();
        f.rounds[0].rationale = "<script>alert(1)</script>".into();
        let page = html::page(&f);
        assert!(!page.contains("<script>") && page.contains("&lt;script&gt;"));
        assert!(!page.contains("http://") && !page.contains("https://") && !page.contains("src="), "no network");
        assert!(page.contains("default-src 'none'"), "a policy that forbids every load");
        assert_eq!(page.matches("<circle").count(), 3, "one point per round");
        assert!(page.contains("not anytime-valid"));
        // Round 1's path over three looks, against its own 1/alpha_1 = 32.9.
        f.rounds[1].e_values = vec![2.0, 9.0, 40.0];
        f.rounds[1].alpha = Some(agentic_gate::procedure::spending(0.05, 1));
        let page = html::page(&f);
        assert!(page.contains("1/alpha of its comparison (promotion line) = 32.9") && page.contains("round 1 look 3: e = 40"), "{page}");
        assert!(page.contains(">1.3<") && page.contains(">40<"), "looks labelled round.look, the last e-value printed: {page}");
        assert_eq!(page.matches("<polyline").count(), 2, "the champion line and one e-value path");
    }

    #[test]
    fn the_html_tells_the_story_per_task_with_training_and_the_champion_checkpoint() {
        let mut f = facts();
        f.tasks = vec!["reach".into(), "push".into()];
        f.champion_round = Some(1);
        f.exit = Some("EXIT_BUDGET_SPENT: budget.max_rounds = 3 reached".into());
        f.exit_reason = Some("EXIT_BUDGET_SPENT".into());
        f.rounds[1].per_task = [("reach".to_string(), (4, 20)), ("push".to_string(), (18, 20))].into();
        f.rounds[1].checkpoint = Some("checkpoints/abc.npz".into());
        f.rounds[1].loss_curve = vec![(250.0, 0.5), (500.0, 0.0033393355552107096)];
        f.rounds[1].made = serde_json::json!({"training": {"steps": 500, "loss": 0.0033393355552107096}});
        for r in &mut f.rounds {
            r.rationale = "the same words every round".into();
        }
        let page = html::page(&f);
        // The lead: the baseline, the champion and the exit.
        assert!(page.contains("The baseline read 0.300 [0.219, 0.396]; 1 gated promotion(s) later the champion is round 1"), "{page}");
        assert!(page.contains("+0.150 over the baseline") && page.contains("<b>EXIT_BUDGET_SPENT: budget.max_rounds = 3 reached</b>"));
        assert!(page.contains("What was learned: <code>c</code> promoted 1 of 2."), "{page}");
        assert!(page.contains("Decided by the budget or stagnation rule"));
        // The per-task table (the champion's column starred), each rate with its counts.
        assert!(page.contains("<th>1 ★</th>") && page.contains("0.20<small> 4/20</small>") && page.contains("0.90<small> 18/20</small>"), "{page}");
        assert!(page.contains("per task: push 0.90 (18/20), reach 0.20 (4/20)"));
        // The checkpoint and how to load it; the loss curve, its last value printed.
        assert!(page.contains("agentic-robot measure RUN/checkpoints/abc.npz --run RUN"));
        assert!(page.contains("training loss of each round") && page.contains(">0.003339<"), "{page}");
        assert!(page.contains("500 training steps, loss 0.003339") && !page.contains("0.0033393355552107096"), "rounded numbers only");
        // The rationale shown once, not per row.
        assert_eq!(page.matches("the same words every round").count(), 1);
    }
}
