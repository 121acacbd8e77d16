//! continue-training: train the champion for more steps on the dataset it was trained on.

use agentic_skill_sdk::{Input, Skill, invoke_output, output_str, tool_of_kind};
use serde_json::{Value, json};

struct ContinueTraining;

impl Skill for ContinueTraining {
    const NAME: &'static str = "continue-training";
    const VERSION: &'static str = "0.2.0";

    fn run(input: Input) -> Result<Value, String> {
        let champion = input.champion.clone().ok_or("continue-training needs a champion checkpoint to resume from")?;
        let dataset = input.params.get("dataset").and_then(Value::as_str).ok_or("params.dataset: expected the dataset folder the champion was trained on")?;
        let steps = input.params.get("steps").and_then(Value::as_u64).unwrap_or(2000);
        let trainer = input.params.get("trainer").and_then(Value::as_str).unwrap_or("trainer");
        tool_of_kind(trainer, "trainer")?;
        let trained = invoke_output(trainer, &json!({ "dataset": dataset, "resume": champion, "steps": steps, "seed": input.round }))?;
        Ok(json!({
            "candidate": output_str(trainer, &trained, "checkpoint")?,
            "dataset": dataset,
            "summary": format!("continue-training: +{steps} steps with {trainer} (loss {})", trained["loss"]),
        }))
    }
}

agentic_skill_sdk::export_skill!(ContinueTraining);
