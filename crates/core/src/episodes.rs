//! The episode vocabulary shared by every part that names or reads episodes: an episode is one
//! (task, seed) pair, and an evaluation's outcome is one line per episode. It depends on nothing
//! else of the host, so the holdout, the guard and measurement can all name episodes.

use serde::{Deserialize, Serialize};

/// One episode of an evaluation, identified by (task, seed).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct EpisodeId {
    pub task: String,
    pub seed: u64,
}

/// One parsed episode outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeOutcome {
    pub task: String,
    pub seed: u64,
    pub success: bool,
    #[serde(default)]
    pub steps: Option<u64>,
    #[serde(default, rename = "return")]
    pub episode_return: Option<f64>,
}

impl EpisodeOutcome {
    pub fn id(&self) -> EpisodeId {
        EpisodeId { task: self.task.clone(), seed: self.seed }
    }
}

/// The episodes an evaluation must contain: every (task, seed) pair, tasks outer.
pub fn episode_set(tasks: &[String], seeds: &[u64]) -> Vec<EpisodeId> {
    tasks.iter().flat_map(|t| seeds.iter().map(move |&s| EpisodeId { task: t.clone(), seed: s })).collect()
}
