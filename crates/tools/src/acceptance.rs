//! The locked acceptance holdout (episodes read once per champion, at exit, and never before)
//! and the exit read that decides `EXIT_TARGET_MET`.
//!
//! A selection measurement is what the gate promotes on; after many rounds of selection its
//! best value is optimistic. The holdout is the check that the number carries over to episodes
//! nobody selected on. Guarantees:
//! - Only the engine's acceptance step evaluates holdout episodes, and only when the champion
//!   has met the target (`Engine::step`). The result is a signed host measurement
//!   (`acceptance_of` names the champion's round) with its Wilson 95% interval.
//! - Any other read is refused before anything runs and logged: a tool call whose declared
//!   episode-seed arguments, normalised by the host (`episode_args`), name a holdout seed on a
//!   holdout task ([`Holdout::reads`]), whoever makes it (a skill, the CLI, an external controller).
//! - Controllers see the objective without its holdout ([`redacted`]).
//! - A failed acceptance (`ACCEPTANCE_FAILED`) does not end the run; the same champion is never
//!   re-tested, so the holdout is read again only for a new champion.

use std::collections::BTreeSet;

use agentic_core::episodes::{EpisodeId, episode_set};
use agentic_gate::{Counts, GateError, wilson};
use agentic_objective::{Acceptance, Comparison, ExitCriterion, Objective};

/// The holdout's (task, seed) episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct Holdout {
    tasks: Vec<String>,
    seeds: BTreeSet<u64>,
}

impl Holdout {
    /// The objective's holdout, if it has one.
    pub fn of(objective: &Objective) -> Option<Holdout> {
        objective.acceptance.as_ref().map(Holdout::new)
    }

    pub fn new(acceptance: &Acceptance) -> Holdout {
        Holdout { tasks: acceptance.tasks.clone(), seeds: acceptance.seeds.to_vec().into_iter().collect() }
    }

    /// The episodes the acceptance evaluation runs, in declared order.
    pub fn episodes(&self) -> Vec<EpisodeId> {
        episode_set(&self.tasks, &self.seeds.iter().copied().collect::<Vec<_>>())
    }

    /// Why a call naming `spans` of seeds on `tasks` (`None`: it names none, so any) would read
    /// the holdout, if it would.
    pub fn reads(&self, tasks: Option<&[String]>, spans: &[(u64, u64)]) -> Option<String> {
        let task = self.tasks.iter().find(|t| tasks.is_none_or(|ts| ts.contains(t)))?;
        let first = spans.iter().find_map(|&(start, count)| self.seeds.range(start..start.saturating_add(count.max(1))).next().copied())?;
        Some(format!("seed {first} of task {task} is in the acceptance holdout, which is read only in the acceptance phase"))
    }
}

/// The objective as a controller may see it: the holdout (tasks, seeds, evaluator) removed.
pub fn redacted(objective: &Objective) -> Objective {
    Objective { acceptance: None, ..objective.clone() }
}

pub use agentic_ledger::schema::AcceptanceResult;

/// Judges an exit read of `k` successes in `n` under `criterion`, spending `alpha` (this read's
/// share): `point` compares `k/n` with the target; `lower-bound` compares the one-sided Wilson
/// bound at level `1 - alpha` in the objective's direction (lower for `>=`/`>`, upper for
/// `<=`/`<`). The reads of a campaign spend `alpha * 6 / (pi^2 j^2)` each, so the chance that
/// any read passes a champion whose true rate misses the target is at most alpha (to the
/// accuracy of Wilson's interval). Identity fields are left for the caller to fill.
pub fn judge(criterion: ExitCriterion, comparison: Comparison, k: u64, n: u64, target: f64, alpha: f64) -> Result<AcceptanceResult, GateError> {
    let counts = Counts::new("exit read", k, n)?;
    let (lower, upper) = wilson(counts, 0.95)?;
    let value = counts.rate();
    let bound = match criterion {
        ExitCriterion::Point => value,
        ExitCriterion::LowerBound => {
            let (lo, hi) = wilson(counts, 1.0 - 2.0 * alpha)?;
            if comparison.sign() > 0.0 { lo } else { hi }
        }
    };
    Ok(AcceptanceResult {
        champion_round: 0,
        candidate_digest: Default::default(),
        measurement: 0,
        source: String::new(),
        read: 0,
        successes: k,
        episodes: n,
        value,
        lower,
        upper,
        target,
        criterion,
        alpha,
        bound,
        passed: comparison.holds(bound, target),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn holdout() -> Holdout {
        Holdout { tasks: vec!["reach".into(), "push".into()], seeds: (1000..1025).collect() }
    }

    #[test]
    fn every_span_that_names_a_holdout_seed_on_a_holdout_task_is_caught() {
        let h = holdout();
        let t = |ts: &[&str]| ts.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert!(h.reads(Some(&t(&["push"])), &[(3, 1), (1004, 1)]).is_some());
        assert!(h.reads(Some(&t(&["reach"])), &[(990, 11)]).is_some());
        assert!(h.reads(None, &[(1020, 2)]).is_some());
        assert!(h.reads(Some(&t(&["pick-place", "reach"])), &[(999, 2)]).is_some());
        assert_eq!(h.reads(Some(&t(&["push"])), &[(1004, 1)]).unwrap(), "seed 1004 of task push is in the acceptance holdout, which is read only in the acceptance phase");
        assert_eq!(h.reads(Some(&t(&["push"])), &[(990, 10)]), None);
        assert_eq!(h.reads(None, &[(1025, 5)]), None);
        assert_eq!(h.reads(Some(&t(&["pick-place"])), &[(1000, 1)]), None);
        assert_eq!(h.reads(None, &[(100_000, 1000)]), None);
    }

    #[test]
    fn exit_reads_are_judged_by_their_criterion() {
        // 90/100 at alpha 0.0304: z = 1.875, Wilson lower bound 0.8283 (by hand: (0.9 + z^2/200
        // - z sqrt(0.0009 + z^2/40000)) / (1 + z^2/100)).
        let z: f64 = 1.8753;
        let by_hand = (0.9 + z * z / 200.0 - z * (0.0009f64 + z * z / 40000.0).sqrt()) / (1.0 + z * z / 100.0);
        let r = judge(ExitCriterion::LowerBound, Comparison::Ge, 90, 100, 0.8, 0.030_396_355_092_702_2).unwrap();
        assert!((r.bound - by_hand).abs() < 2e-4, "{} vs {by_hand}", r.bound);
        assert!(r.passed);
        // 84/100 meets 0.8 as a point but not as a bound.
        assert!(judge(ExitCriterion::Point, Comparison::Ge, 84, 100, 0.8, 0.03).unwrap().passed);
        assert!(!judge(ExitCriterion::LowerBound, Comparison::Ge, 84, 100, 0.8, 0.03).unwrap().passed);
        // Minimising uses the upper bound: 5/100 failures against a ceiling of 0.15.
        let r = judge(ExitCriterion::LowerBound, Comparison::Le, 5, 100, 0.15, 0.03).unwrap();
        assert!(r.bound > 0.05 && r.bound < 0.15 && r.passed, "{r:?}");
        // A later read spends less alpha, so the same figure gives a more cautious bound.
        let later = judge(ExitCriterion::LowerBound, Comparison::Ge, 90, 100, 0.8, agentic_gate::procedure::spending(0.05, 4)).unwrap();
        assert!(later.bound < by_hand);
        assert!(judge(ExitCriterion::Point, Comparison::Ge, 5, 4, 0.8, 0.03).is_err());
    }

    #[test]
    fn episodes_are_tasks_by_seeds_in_order() {
        let e = Holdout { tasks: vec!["a".into(), "b".into()], seeds: [7, 5].into_iter().collect() }.episodes();
        let ids: Vec<(String, u64)> = e.into_iter().map(|e| (e.task, e.seed)).collect();
        assert_eq!(ids, [("a".into(), 5), ("a".into(), 7), ("b".into(), 5), ("b".into(), 7)]);
    }
}
