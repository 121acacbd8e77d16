//! The procedure a round runs: one challenger against the champion, look by look, until the
//! rule decides or the challenger's cap is reached.
//!
//! Every look is a fresh block of paired episodes (the engine allocates it and re-reads the
//! champion on it), folded in the look's committed order. The engine (`round.rs`), replay (which
//! re-derives every verdict from the recorded pairs) and the campaign study (`study/mod.rs`) all call
//! [`Procedure::look`], so the study measures the code that decides.
//!
//! - `fixed`: look 1 is the margin screen (`compare`): REGRESSION or NO_PROGRESS end it; a
//!   candidate inside the band or beyond the margin goes to look 2, a confirmation on fresh
//!   episodes, where McNemar on look 2's pairs alone must reject at this comparison's alpha.
//!   The paper promotes outright beyond the margin; that path's Type-I (about 0.002 per round at
//!   100 episodes) is not bounded by a campaign's shrinking alpha, so here it is confirmed too.
//! - `e-process` / `msprt`: the same [`State`] continues across looks (read back, never
//!   rebuilt); PROGRESS when its e-value reaches `1/alpha`, REGRESSION when the mirror process
//!   for "worse" reaches `1/regression_alpha`, NO_PROGRESS at the cap.
//!
//! Campaign-level control: the `i`-th comparison of a campaign may spend
//! `alpha_i = alpha * 6 / (pi^2 i^2)` ([`spending`]); the shares sum to `alpha`, so by a union
//! bound the probability of any false promotion over the whole campaign is at most `alpha`.

use serde::{Deserialize, Serialize};

use super::sequential::{Rule, State};
use super::{Counts, GateError, MarginDecision, McNemar, Verdict, check_alpha, compare, confirm};
use crate::config::{Comparison, GateConfig, GateRule};

/// Default cap on looks for the sequential rules: 12 looks of 100 is the study's 1,200 episodes.
pub const DEFAULT_MAX_LOOKS: u32 = 12;

/// Looks `fixed` takes at most: the screen and one confirmation.
pub const FIXED_LOOKS: u32 = 2;

/// The share of a campaign's `alpha` its `index`-th comparison (1-based) may spend:
/// `alpha * 6 / (pi^2 index^2)`. Summed over every index this is exactly `alpha`.
pub fn spending(alpha: f64, index: u64) -> f64 {
    let i = index.max(1) as f64;
    alpha * 6.0 / (std::f64::consts::PI * std::f64::consts::PI * i * i)
}

/// One challenger's comparison, configured from the objective's gate and its place in the campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct Procedure {
    pub rule: GateRule,
    pub comparison: Comparison,
    /// What this comparison may spend on a false promotion.
    pub alpha: f64,
    /// The level of the mirror process that stops a worse challenger early (the objective's
    /// alpha: a regression promotes nothing, so it spends none of the campaign's).
    pub regression_alpha: f64,
    pub margin: f64,
    pub min_delta: Option<f64>,
    pub max_looks: u32,
    pub max_episodes: Option<u64>,
}

/// Where a comparison stands after its looks so far; persisted with each look so a resumed
/// round continues it, and recorded in the ledger so replay can re-derive it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub looks: u32,
    /// Paired episodes folded in.
    pub episodes: u64,
    /// Sequential rules: the e-process for "better", and its mirror for "worse".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub better: Option<State>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worse: Option<State>,
    /// `fixed`: the margin screen (look 1) and the confirmation test (look 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub screen: Option<MarginDecision>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirmation: Option<McNemar>,
    /// The e-value for "better" after each look (sequential rules).
    #[serde(default)]
    pub e_values: Vec<f64>,
    pub decision: Option<Verdict>,
    /// Why the comparison stopped without the rule deciding (the cap, the budget, the pool).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<String>,
}

impl Progress {
    /// The current e-value for "better" (1 before any look, and for `fixed`).
    pub fn e_value(&self) -> f64 {
        self.better.as_ref().map_or(1.0, State::e_value)
    }
}

impl Procedure {
    /// The procedure for the `index`-th comparison of a campaign under `gate`.
    pub fn new(gate: &GateConfig, comparison: Comparison, index: u64) -> Result<Procedure, GateError> {
        check_alpha(gate.alpha)?;
        let max_looks = match gate.rule {
            GateRule::Fixed => FIXED_LOOKS,
            _ => gate.max_looks.unwrap_or(DEFAULT_MAX_LOOKS).max(1),
        };
        Ok(Procedure {
            rule: gate.rule,
            comparison,
            alpha: spending(gate.alpha, index),
            regression_alpha: gate.alpha,
            margin: gate.margin,
            min_delta: gate.min_delta,
            max_looks,
            max_episodes: gate.max_episodes,
        })
    }

    fn sequential(&self) -> Option<Rule> {
        match self.rule {
            GateRule::Fixed => None,
            GateRule::EProcess => Some(Rule::E_PROCESS),
            GateRule::Msprt => Some(Rule::MSPRT),
        }
    }

    /// The comparison before its first look.
    pub fn start(&self) -> Progress {
        let fresh = self.sequential().map(State::new);
        Progress { looks: 0, episodes: 0, better: fresh.clone(), worse: fresh, screen: None, confirmation: None, e_values: Vec::new(), decision: None, stopped: None }
    }

    /// Folds one look of paired outcomes, in committed order, into `progress`. Errors on a
    /// decided comparison, an empty look or unpaired outcomes; never mutates its input.
    pub fn look(&self, progress: &Progress, champion: &[bool], challenger: &[bool]) -> Result<Progress, GateError> {
        if progress.decision.is_some() {
            return Err(GateError::Decided);
        }
        if champion.len() != challenger.len() {
            return Err(GateError::Unpaired { champion: champion.len(), challenger: challenger.len() });
        }
        if champion.is_empty() {
            return Err(GateError::EmptyLook);
        }
        let mut next = progress.clone();
        next.looks += 1;
        next.episodes += champion.len() as u64;
        let sign = self.comparison.sign();
        next.decision = match self.sequential() {
            None if progress.looks == 0 => {
                let count = |v: &[bool]| v.iter().filter(|&&x| x).count() as u64;
                let n = champion.len() as u64;
                let screen = compare(Counts::new("champion", count(champion), n)?, Counts::new("challenger", count(challenger), n)?, self.comparison, self.margin, self.min_delta)?;
                let decided = match screen.verdict {
                    Verdict::Regression | Verdict::NoProgress => Some(screen.verdict),
                    _ => None,
                };
                next.screen = Some(screen);
                decided
            }
            None => {
                let (verdict, test) = confirm(Some(champion), Some(challenger), self.comparison, self.alpha)?;
                next.confirmation = test;
                Some(verdict)
            }
            Some(_) => {
                let better = next.better.as_mut().expect("a sequential rule starts with a state");
                better.push_look(champion, challenger, sign)?;
                let worse = next.worse.as_mut().expect("a sequential rule starts with a mirror state");
                worse.push_look(champion, challenger, -sign)?;
                next.e_values.push(better.e_value());
                if better.rejects(self.alpha)? {
                    Some(Verdict::Progress)
                } else if worse.rejects(self.regression_alpha)? {
                    Some(Verdict::Regression)
                } else {
                    None
                }
            }
        };
        if next.decision.is_none() {
            let next_look = champion.len() as u64;
            if next.looks >= self.max_looks {
                return Ok(self.stop(&next, format!("{} look(s), the cap (gate.max_looks)", next.looks)));
            }
            if let Some(max) = self.max_episodes
                && next.episodes + next_look > max
            {
                return Ok(self.stop(&next, format!("{} paired episodes; another look would pass gate.max_episodes = {max}", next.episodes)));
            }
        }
        Ok(next)
    }

    /// Ends an undecided comparison as NO_PROGRESS, saying why (a cap, the budget, the pool).
    pub fn stop(&self, progress: &Progress, why: String) -> Progress {
        Progress { decision: Some(Verdict::NoProgress), stopped: Some(why), ..progress.clone() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate(rule: GateRule) -> GateConfig {
        GateConfig { rule, ..GateConfig::default() }
    }

    /// `n` pairs with `b` champion-only and `c` challenger-only successes and `both` concordant
    /// successes; the rest fail on both arms.
    fn pairs(n: usize, b: usize, c: usize, both: usize) -> (Vec<bool>, Vec<bool>) {
        let champ = (0..n).map(|i| i < b || (b + c..b + c + both).contains(&i)).collect();
        let chall = (0..n).map(|i| (b..b + c).contains(&i) || (b + c..b + c + both).contains(&i)).collect();
        (champ, chall)
    }

    #[test]
    fn spending_sums_to_alpha_and_matches_hand_values() {
        assert!((spending(0.05, 1) - 0.030_396_355_092_702_2).abs() < 1e-15);
        assert!((spending(0.05, 2) - 0.030_396_355_092_702_2 / 4.0).abs() < 1e-15);
        let total: f64 = (1..2_000_000u64).map(|i| spending(0.05, i)).sum();
        assert!(total < 0.05 && total > 0.05 - 1e-7, "{total}");
    }

    #[test]
    fn fixed_screens_then_confirms_on_the_fresh_look_only() {
        let p = Procedure::new(&gate(GateRule::Fixed), Comparison::Ge, 1).unwrap();
        // Look 1: 55 vs 63 of 100 is inside the band: not decided.
        let (a, b) = pairs(100, 10, 18, 45);
        let one = p.look(&p.start(), &a, &b).unwrap();
        assert_eq!(one.screen.as_ref().unwrap().verdict, Verdict::Confirm);
        assert_eq!(one.decision, None);
        // Look 2: b = 0, c = 15 on the fresh pairs: exact p = 2 * 2^-15, far below alpha_1.
        let (a2, b2) = pairs(40, 0, 15, 10);
        let two = p.look(&one, &a2, &b2).unwrap();
        assert_eq!(two.decision, Some(Verdict::Progress));
        assert_eq!((two.looks, two.episodes), (2, 140));
        // The same look 2 with b = 5, c = 15: exact two-sided p = 0.0414 > alpha_1 = 0.0304.
        let (a3, b3) = pairs(40, 5, 15, 10);
        assert_eq!(p.look(&one, &a3, &b3).unwrap().decision, Some(Verdict::NoProgress));
        // ...which the objective's full alpha (first comparison of a campaign with alpha 0.1) passes.
        let lenient = Procedure::new(&GateConfig { alpha: 0.1, ..gate(GateRule::Fixed) }, Comparison::Ge, 1).unwrap();
        assert!(lenient.alpha > 0.0414);
        assert_eq!(lenient.look(&one, &a3, &b3).unwrap().decision, Some(Verdict::Progress));
        // A regression or no improvement ends at the screen.
        let (worse_a, worse_b) = pairs(100, 30, 5, 40);
        assert_eq!(p.look(&p.start(), &worse_a, &worse_b).unwrap().decision, Some(Verdict::Regression));
        assert_eq!(p.look(&p.start(), &a, &a).unwrap().decision, Some(Verdict::NoProgress));
        // Even a candidate far beyond the margin is confirmed before it is promoted.
        let (far_a, far_b) = pairs(100, 0, 40, 30);
        let screened = p.look(&p.start(), &far_a, &far_b).unwrap();
        assert_eq!((screened.screen.as_ref().unwrap().verdict, screened.decision), (Verdict::Progress, None));
        assert_eq!(p.look(&two, &a, &b), Err(GateError::Decided));
    }

    #[test]
    fn sequential_rules_continue_one_state_across_looks() {
        let p = Procedure::new(&gate(GateRule::EProcess), Comparison::Ge, 1).unwrap();
        let (a, b) = pairs(100, 10, 20, 40);
        let one = p.look(&p.start(), &a, &b).unwrap();
        let two = p.look(&one, &a, &b).unwrap();
        // The second look continues the first: the same as one state fed both looks.
        let mut straight = State::new(Rule::E_PROCESS);
        straight.push_look(&a, &b, 1.0).unwrap();
        straight.push_look(&a, &b, 1.0).unwrap();
        assert_eq!(two.better.as_ref().unwrap(), &straight);
        assert_eq!(two.e_values, vec![one.e_value(), straight.e_value()]);
        assert_eq!((two.looks, two.episodes), (2, 200));
        // It rejects once the e-value reaches 1/alpha_1 = 32.9.
        let mut progress = p.start();
        while progress.decision.is_none() {
            progress = p.look(&progress, &a, &b).unwrap();
        }
        assert_eq!(progress.decision, Some(Verdict::Progress));
        assert!(progress.e_value() >= 1.0 / p.alpha && progress.e_values[progress.e_values.len() - 2] < 1.0 / p.alpha);
    }

    #[test]
    fn caps_end_an_undecided_comparison_as_no_progress() {
        let p = Procedure::new(&GateConfig { max_looks: Some(3), ..gate(GateRule::Msprt) }, Comparison::Ge, 1).unwrap();
        let (a, b) = pairs(100, 10, 10, 40);
        let mut progress = p.start();
        for _ in 0..3 {
            progress = p.look(&progress, &a, &b).unwrap();
        }
        assert_eq!((progress.decision, progress.looks), (Some(Verdict::NoProgress), 3));
        assert!(progress.stopped.as_deref().unwrap().contains("gate.max_looks"));
        let p = Procedure::new(&GateConfig { max_episodes: Some(250), ..gate(GateRule::EProcess) }, Comparison::Ge, 1).unwrap();
        let two = p.look(&p.look(&p.start(), &a, &b).unwrap(), &a, &b).unwrap();
        assert!(two.stopped.as_deref().unwrap().contains("gate.max_episodes = 250"), "{two:?}");
        assert_eq!(p.look(&p.start(), &[], &[]), Err(GateError::EmptyLook));
        assert_eq!(p.look(&p.start(), &a, &b[..3]), Err(GateError::Unpaired { champion: 100, challenger: 3 }));
    }

    #[test]
    fn a_clearly_worse_challenger_is_stopped_as_a_regression() {
        let p = Procedure::new(&gate(GateRule::EProcess), Comparison::Ge, 7).unwrap();
        let (a, b) = pairs(100, 30, 5, 40);
        let one = p.look(&p.start(), &a, &b).unwrap();
        assert_eq!(one.decision, Some(Verdict::Regression));
        // Minimising flips the direction: the same pairs are an improvement.
        let min = Procedure::new(&gate(GateRule::EProcess), Comparison::Le, 1).unwrap();
        assert_ne!(min.look(&min.start(), &a, &b).unwrap().decision, Some(Verdict::Regression));
    }

    #[test]
    fn progress_round_trips_through_json_exactly() {
        let p = Procedure::new(&gate(GateRule::EProcess), Comparison::Ge, 2).unwrap();
        let (a, b) = pairs(100, 13, 21, 40);
        let one = p.look(&p.start(), &a, &b).unwrap();
        let back: Progress = serde_json::from_str(&serde_json::to_string(&one).unwrap()).unwrap();
        assert_eq!(back, one);
        assert_eq!(p.look(&back, &a, &b).unwrap(), p.look(&one, &a, &b).unwrap());
    }
}
