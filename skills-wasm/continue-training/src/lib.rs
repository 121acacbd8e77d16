//! continue-training: train the champion for more steps on the current dataset.

use agentic_skill_sdk::{Input, Skill, invoke_ok, tool_of_kind};
use serde_json::{Value, json};

struct ContinueTraining;

impl Skill for ContinueTraining {
    const NAME: &'static str = "continue-training";
    const VERSION: &'static str = "0.1.0";

    fn run(input: Input) -> Result<Value, String> {
        let champion = input.champion.clone().ok_or("continue-training needs a champion checkpoint to resume from")?;
        let dataset = input.params.get("dataset").and_then(Value::as_str).ok_or("params.dataset: expected the dataset folder the champion was trained on")?;
        let steps = input.params.get("steps").and_then(Value::as_u64).unwrap_or(3000);
        let trainer = input.params.get("trainer").and_then(Value::as_str).unwrap_or("trainer");
        tool_of_kind(trainer, "trainer")?;
        let out = format!("{}/checkpoint", input.workdir.trim_end_matches('/'));
        let e = invoke_ok(trainer, &json!({ "dataset": dataset, "resume": champion, "steps": steps, "out": out }))?;
        Ok(json!({
            "candidate": out,
            "summary": format!("continued training of {champion} for {steps} steps with {trainer}"),
            "calls": [e.call_id],
        }))
    }
}

agentic_skill_sdk::export_skill!(ContinueTraining);
