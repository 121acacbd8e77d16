//! The locked acceptance holdout: episodes that are read once per champion, at exit, and never
//! before.
//!
//! A selection measurement is what the gate promotes on; after many rounds of selection its
//! best value is optimistic. The holdout is the check that the number carries over to episodes
//! nobody selected on. Guarantees:
//! - Only the engine's acceptance step evaluates holdout episodes, and only when the champion
//!   has met the target (`Engine::step`). The result is a signed host measurement
//!   (`acceptance_of` names the champion's round) with its Wilson 95% interval.
//! - Any other read is refused before anything runs and logged: a tool call whose episode
//!   arguments (`seeds`, or `seed_start` with `episodes`) name a holdout seed on a holdout task
//!   ([`Holdout::read_by`]), whoever makes it (a skill, the CLI, an external controller).
//! - Controllers see the objective without its holdout ([`redacted`]).
//! - A failed acceptance (`ACCEPTANCE_FAILED`) does not end the run; the same champion is never
//!   re-tested, so the holdout is read again only for a new champion.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::digest::Sha256Hex;
use crate::measure::EpisodeId;
use crate::objective::{Acceptance, Objective};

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
        crate::measure::episode_set(&self.tasks, &self.seeds.iter().copied().collect::<Vec<_>>())
    }

    /// Why a tool call with `args` would read the holdout, if it would: its episode seeds
    /// (`seeds` as a list or `{start, count}`, or `seed_start` with `episodes` per task) include
    /// a holdout seed, on a holdout task (`tasks` / `task`; a call naming no task may touch any).
    pub fn read_by(&self, args: &Value) -> Option<String> {
        let named: Option<Vec<&str>> = match (args.get("tasks"), args.get("task")) {
            (Some(Value::Array(ts)), _) => Some(ts.iter().filter_map(Value::as_str).collect()),
            (_, Some(Value::String(t))) => Some(vec![t.as_str()]),
            _ => None,
        };
        let tasks: Vec<&str> = match &named {
            Some(ts) => self.tasks.iter().map(String::as_str).filter(|t| ts.contains(t)).collect(),
            None => self.tasks.iter().map(String::as_str).collect(),
        };
        if tasks.is_empty() {
            return None;
        }
        let hit = |seed: u64| self.seeds.contains(&seed);
        let range = |start: u64, count: u64| self.seeds.range(start..start.saturating_add(count)).next().copied();
        let first = match (args.get("seeds"), args.get("seed_start")) {
            (Some(Value::Array(list)), _) => list.iter().filter_map(Value::as_u64).find(|s| hit(*s)),
            (Some(Value::Object(r)), _) => r.get("start").and_then(Value::as_u64).and_then(|s| range(s, r.get("count").and_then(Value::as_u64).unwrap_or(1))),
            (Some(v), _) => v.as_u64().filter(|s| hit(*s)),
            (None, Some(start)) => start.as_u64().and_then(|s| range(s, args.get("episodes").and_then(Value::as_u64).unwrap_or(1))),
            (None, None) => None,
        }?;
        Some(format!("seed {first} of task {} is in the acceptance holdout, which is read only in the acceptance phase", tasks[0]))
    }
}

/// The objective as a controller may see it: the holdout (tasks, seeds, evaluator) removed.
pub fn redacted(objective: &Objective) -> Objective {
    Objective { acceptance: None, ..objective.clone() }
}

/// The outcome of one acceptance evaluation, kept in the run state.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct AcceptanceResult {
    /// The champion it tested: its round and candidate digest.
    pub champion_round: u64,
    pub candidate_digest: Sha256Hex,
    /// The signed host measurement on the holdout episodes.
    pub measurement: u64,
    pub successes: u64,
    pub episodes: u64,
    pub value: f64,
    /// Wilson 95% interval of `value`.
    pub lower: f64,
    pub upper: f64,
    pub target: f64,
    /// `value <comparison> target`.
    pub passed: bool,
}

impl AcceptanceResult {
    /// `0.540 (27/50) [0.404, 0.670] against 0.75`.
    pub fn figure(&self) -> String {
        format!("{:.3} ({}/{}) [{:.3}, {:.3}] against {}", self.value, self.successes, self.episodes, self.lower, self.upper, self.target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn holdout() -> Holdout {
        Holdout { tasks: vec!["reach".into(), "push".into()], seeds: (1000..1025).collect() }
    }

    #[test]
    fn every_episode_argument_shape_that_names_a_holdout_seed_is_caught() {
        let h = holdout();
        let caught = [
            json!({ "tasks": ["push"], "seeds": [3, 1004] }),
            json!({ "tasks": ["reach"], "seeds": { "start": 990, "count": 11 } }),
            json!({ "task": "push", "seeds": 1024 }),
            json!({ "seed_start": 1020, "episodes": 2 }),
            json!({ "tasks": ["pick-place", "reach"], "seed_start": 999, "episodes": 2 }),
        ];
        for args in caught {
            assert!(h.read_by(&args).is_some(), "{args}");
        }
        assert_eq!(h.read_by(&json!({ "tasks": ["push"], "seeds": [1004] })).unwrap(), "seed 1004 of task push is in the acceptance holdout, which is read only in the acceptance phase");
        let allowed = [
            json!({ "tasks": ["push"], "seeds": { "start": 990, "count": 10 } }),
            json!({ "seed_start": 1025, "episodes": 5 }),
            json!({ "tasks": ["pick-place"], "seeds": [1000] }),
            // A training seed is not an episode seed.
            json!({ "dataset": "d", "seed": 1000 }),
            json!({ "seed_start": 100000, "episodes": 1000 }),
        ];
        for args in allowed {
            assert_eq!(h.read_by(&args), None, "{args}");
        }
    }

    #[test]
    fn episodes_are_tasks_by_seeds_in_order() {
        let e = Holdout { tasks: vec!["a".into(), "b".into()], seeds: [7, 5].into_iter().collect() }.episodes();
        let ids: Vec<(String, u64)> = e.into_iter().map(|e| (e.task, e.seed)).collect();
        assert_eq!(ids, [("a".into(), 5), ("a".into(), 7), ("b".into(), 5), ("b".into(), 7)]);
    }
}
