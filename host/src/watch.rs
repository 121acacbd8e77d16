//! What a person watching a campaign sees: a header as each round starts, a line per look and
//! per committed round on stdout, and, on a terminal, a live progress line on stderr (round,
//! phase, elapsed time, episodes against the budget) that ticks while a phase runs, so a long
//! ACT or MEASURE never looks hung.

use std::time::Duration;

use agentic_engine::round::{Phase, RunState, Step};
use agentic_gate::{self as gate, Counts};
use agentic_objective::Objective;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The watcher of one drive.
pub struct Watch {
    objective: Objective,
    /// The live line; hidden when stderr is not a terminal (logs, CI, pipes).
    bar: ProgressBar,
}

impl Watch {
    pub fn new(objective: &Objective) -> Watch {
        let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
        bar.set_style(ProgressStyle::with_template("{spinner} {msg} · this drive {elapsed}").unwrap_or_else(|_| ProgressStyle::default_spinner()));
        bar.enable_steady_tick(Duration::from_millis(250));
        Watch { objective: objective.clone(), bar }
    }

    /// A line on stdout that the live line does not tear.
    fn say(&self, line: &str) {
        self.bar.suspend(|| say(line));
    }

    /// Says what `step` changed, and what the campaign is doing next.
    pub fn step(&self, step: &Step, state: &RunState) {
        match step {
            Step::Phase { phase: Phase::Analyze, round } => {
                if let Some(a) = &state.round.action_set {
                    let did = a.actions.first().map_or_else(|| a.strategy_class.clone(), agentic_engine::notebook::did_action);
                    self.say(&format!("round {round:>3}  {} starts: {did}", a.strategy_class));
                }
            }
            Step::Look { round, look } => {
                if let Some(l) = state.round.looks.last() {
                    let champion = l.champion.as_ref().map_or(String::new(), |c| format!(" vs champion {}", rate(c.successes, c.episodes)));
                    let e = state.round.progress.as_ref().filter(|p| p.better.is_some()).map_or(String::new(), |p| format!(", e-value {:.3}", p.e_value()));
                    self.say(&format!("           look {look}: candidate {}{champion}{e}; undecided, looking again (round {round})", rate(l.candidate.successes, l.candidate.episodes)));
                }
            }
            Step::Phase { phase: Phase::LedgerCommitted, .. } => self.say(&round_summary(&self.objective, state)),
            Step::Acceptance(a) => {
                let verdict = if a.passed { "ACCEPTANCE_PASSED" } else { "ACCEPTANCE_FAILED (the campaign continues)" };
                self.say(&format!("exit read of the round-{} champion on {}: {} {}: {verdict}", a.champion_round, a.source, self.objective.metric, a.figure()));
            }
            _ => {}
        }
        self.bar.set_message(self.progress(state));
    }

    /// `round 2 of 4 · MEASURE · 480 of 4000 episodes`.
    fn progress(&self, state: &RunState) -> String {
        let b = &self.objective.budget;
        let rounds = b.max_rounds.map_or(String::new(), |m| format!(" of {m}"));
        let episodes = b.max_episodes.map_or(format!("{} episodes", state.episodes_spent), |m| format!("{} of {m} episodes", state.episodes_spent));
        let phase = state.next_phase().map_or("EXITED", |p| p.as_str());
        // The run's wall time (a resumed run's clock started when the run was created).
        let ran = agentic_ledger::now_us().saturating_sub(state.created_at_us) as f64 / 1e6;
        let wall = b.max_wall_time_s.map_or(String::new(), |m| format!(" · wall {ran:.0} of {m:.0} s"));
        format!("campaign: round {}{rounds} · {phase} · {episodes}{wall}", state.round.round)
    }

    /// Clears the live line (the drive ended).
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// A line on stdout for the person watching. A closed stdout (`run | head`) ends the lines, never
/// the campaign: an unattended run does not stop because nobody reads it any more.
pub fn say(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{line}");
}

fn rate(k: u64, n: u64) -> String {
    if n == 0 { "-".into() } else { format!("{:.3} ({k}/{n})", k as f64 / n as f64) }
}

/// One line per committed round: round, action set, the candidate's reads pooled over the
/// round's looks with their 95% Wilson interval, looks, e-value (sequential rules), verdict,
/// champion.
pub fn round_summary(objective: &Objective, state: &RunState) -> String {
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
