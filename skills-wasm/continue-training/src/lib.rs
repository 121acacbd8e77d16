//! continue-training: train the champion for more steps on the dataset it was trained on.

use agentic_skill_sdk::{Error, Round, Skill, ToolKind, registry, tools};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

#[derive(Deserialize)]
struct Params {
    /// The dataset folder the champion was trained on.
    dataset: String,
    #[serde(default = "default_steps")]
    steps: u64,
    #[serde(default = "default_trainer")]
    trainer: String,
}

fn default_steps() -> u64 {
    2000
}

fn default_trainer() -> String {
    "trainer".into()
}

/// The fields of the trainer's output this skill reads.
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

struct ContinueTraining;

impl Skill for ContinueTraining {
    const NAME: &'static str = "continue-training";
    const VERSION: &'static str = "0.3.0";
    type Params = Params;
    type Output = Proposal;

    fn run(round: Round<Params>) -> Result<Proposal, Error> {
        let champion = round.champion.clone().ok_or_else(|| Error::other("continue-training needs a champion checkpoint to resume from"))?;
        let Params { dataset, steps, trainer } = round.params;
        registry::tool_of_kind(&trainer, ToolKind::Trainer)?;
        let trained: Trained = tools::output(&trainer, &json!({ "dataset": dataset, "resume": champion, "steps": steps, "seed": round.round }))?;
        Ok(Proposal { candidate: trained.checkpoint, dataset, summary: format!("continue-training: +{steps} steps with {trainer} (loss {})", trained.loss) })
    }
}

agentic_skill_sdk::export_skill!(ContinueTraining);
