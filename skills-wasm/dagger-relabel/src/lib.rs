//! dagger-relabel: roll out the champion, relabel its states with the expert, merge, retrain.

use agentic_skill_sdk::{Error, Round, Skill, ToolKind, registry, tools};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

#[derive(Deserialize)]
struct Params {
    /// The dataset to add the relabelled episodes to.
    dataset: String,
    /// The tasks to roll out (at least one).
    tasks: Vec<Value>,
    #[serde(default = "default_rollouts")]
    rollouts: u64,
    #[serde(default = "default_steps")]
    steps: u64,
    seed_start: Option<u64>,
}

fn default_rollouts() -> u64 {
    3
}

fn default_steps() -> u64 {
    2000
}

#[derive(Deserialize)]
struct Rollout {
    dataset: String,
    #[serde(default)]
    rollout_success: Value,
}

#[derive(Deserialize)]
struct Dataset {
    dataset: String,
}

#[derive(Deserialize)]
struct Trained {
    checkpoint: String,
    #[serde(default)]
    loss: Value,
}

#[derive(Serialize)]
struct Proposal {
    candidate: String,
    dataset: String,
    summary: String,
}

struct DaggerRelabel;

impl Skill for DaggerRelabel {
    const NAME: &'static str = "dagger-relabel";
    const VERSION: &'static str = "0.3.0";
    type Params = Params;
    type Output = Proposal;

    fn run(round: Round<Params>) -> Result<Proposal, Error> {
        let champion = round.champion.clone().ok_or_else(|| Error::other("dagger-relabel needs a champion to roll out"))?;
        let p = round.params;
        if p.tasks.is_empty() {
            return Err(Error::invalid_params("params.tasks", "expected the tasks to roll out"));
        }
        let seed_start = p.seed_start.unwrap_or(200_000 + 1_000 * round.round);
        for (tool, kind) in [("policy", ToolKind::Policy), ("dataset-editor", ToolKind::DatasetEditor), ("trainer", ToolKind::Trainer)] {
            registry::tool_of_kind(tool, kind)?;
        }
        let seeds = json!({ "start": seed_start, "count": p.rollouts });
        let relabelled: Rollout = tools::output("policy", &json!({ "op": "rollout", "checkpoint": champion, "tasks": p.tasks, "seeds": seeds, "relabel": true }))?;
        let merged: Dataset = tools::output("dataset-editor", &json!({ "op": "add", "inputs": [p.dataset, relabelled.dataset] }))?;
        let trained: Trained = tools::output("trainer", &json!({ "dataset": merged.dataset, "resume": champion, "steps": p.steps, "seed": round.round }))?;
        let summary = format!("dagger-relabel: {} relabelled rollouts/task (rollout success {}), +{} steps (loss {})", p.rollouts, relabelled.rollout_success, p.steps, trained.loss);
        Ok(Proposal { candidate: trained.checkpoint, dataset: merged.dataset, summary })
    }
}

agentic_skill_sdk::export_skill!(DaggerRelabel);
