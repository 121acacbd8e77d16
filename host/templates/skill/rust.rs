//! {{name}}: resume the champion on a dataset for more steps with the trainer.
//!
//! Written by `agentic-robot skill new`: a working skill to start from. Build it with
//! `agentic-robot skill build`, test it with `agentic-robot skill test {{name}}`, and bump
//! `VERSION` (and `metadata.version` in SKILL.md) whenever you change it after it is locked.

use agentic_skill_sdk::{Error, Round, Skill, ToolKind, registry, tools};
use serde::{Deserialize, Serialize};
use serde_json::json;

/// The parameters a controller passes (decoded for you; an error names the field).
#[derive(Deserialize)]
struct Params {
    dataset: String,
    #[serde(default = "default_steps")]
    steps: u64,
}

fn default_steps() -> u64 {
    1000
}

/// The part of the trainer's output this skill reads.
#[derive(Deserialize)]
struct Trained {
    checkpoint: String,
}

/// The proposal: `candidate` is the artifact the host measures.
#[derive(Serialize)]
struct Proposal {
    candidate: String,
    summary: String,
}

struct ThisSkill;

impl Skill for ThisSkill {
    const NAME: &'static str = "{{name}}";
    const VERSION: &'static str = "0.1.0";
    type Params = Params;
    type Output = Proposal;

    fn run(round: Round<Params>) -> Result<Proposal, Error> {
        let champion = round.champion.ok_or_else(|| Error::other("{{name}} needs a champion to resume"))?;
        registry::tool_of_kind("trainer", ToolKind::Trainer)?;
        let args = json!({ "dataset": round.params.dataset, "resume": champion, "steps": round.params.steps, "seed": round.round });
        let trained: Trained = tools::output("trainer", &args)?;
        Ok(Proposal { candidate: trained.checkpoint, summary: format!("{{name}}: +{} steps", round.params.steps) })
    }
}

agentic_skill_sdk::export_skill!(ThisSkill);
