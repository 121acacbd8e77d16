//! collect-demos: record more expert demonstrations, merge them into the dataset, (re)train.

use agentic_skill_sdk::{Error, Round, Skill, ToolKind, registry, tools};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

#[derive(Deserialize)]
struct Params {
    /// The tasks to record demonstrations for (at least one).
    tasks: Vec<Value>,
    #[serde(default = "default_episodes")]
    episodes: u64,
    /// The first episode seed; by default fresh seeds each round, so demonstrations never repeat.
    seed_start: Option<u64>,
    #[serde(default = "default_steps")]
    steps: u64,
    /// The champion's dataset, merged with the new demonstrations when there is one.
    dataset: Option<String>,
}

fn default_episodes() -> u64 {
    5
}

fn default_steps() -> u64 {
    3000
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

struct CollectDemos;

impl Skill for CollectDemos {
    const NAME: &'static str = "collect-demos";
    const VERSION: &'static str = "0.3.0";
    type Params = Params;
    type Output = Proposal;

    fn run(round: Round<Params>) -> Result<Proposal, Error> {
        let p = round.params;
        if p.tasks.is_empty() {
            return Err(Error::invalid_params("params.tasks", "expected the tasks to record demonstrations for"));
        }
        let seed_start = p.seed_start.unwrap_or(100_000 + 1_000 * round.round);
        registry::tool_of_kind("recorder", ToolKind::Recorder)?;
        registry::tool_of_kind("trainer", ToolKind::Trainer)?;
        let demos: Dataset = tools::output("recorder", &json!({ "tasks": p.tasks, "episodes": p.episodes, "seed_start": seed_start }))?;
        let mut dataset = demos.dataset;
        // Merge with the champion's dataset when there is one, so the new policy sees all demos.
        if let Some(existing) = p.dataset {
            registry::tool_of_kind("dataset-editor", ToolKind::DatasetEditor)?;
            let merged: Dataset = tools::output("dataset-editor", &json!({ "op": "merge", "inputs": [existing, dataset] }))?;
            dataset = merged.dataset;
        }
        let resume = round.champion.unwrap_or_default();
        let trained: Trained = tools::output("trainer", &json!({ "dataset": dataset, "resume": resume, "steps": p.steps, "seed": round.round }))?;
        let how = if resume.is_empty() { "trained" } else { "resumed the champion for" };
        let summary = format!("collect-demos: +{} expert demos/task, {how} {} steps (loss {})", p.episodes, p.steps, trained.loss);
        Ok(Proposal { candidate: trained.checkpoint, dataset, summary })
    }
}

agentic_skill_sdk::export_skill!(CollectDemos);
