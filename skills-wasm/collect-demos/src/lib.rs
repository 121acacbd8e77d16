//! collect-demos: record more expert demonstrations, merge them into the dataset, (re)train.

use agentic_skill_sdk::{Input, Skill, invoke_output, output_str, tool_of_kind};
use serde_json::{Value, json};

struct CollectDemos;

impl Skill for CollectDemos {
    const NAME: &'static str = "collect-demos";
    const VERSION: &'static str = "0.2.0";

    fn run(input: Input) -> Result<Value, String> {
        let p = &input.params;
        let tasks = p.get("tasks").filter(|t| t.as_array().is_some_and(|a| !a.is_empty())).ok_or("params.tasks: expected the tasks to record demonstrations for")?;
        let episodes = p.get("episodes").and_then(Value::as_u64).unwrap_or(5);
        // Fresh seeds each round: demonstrations never repeat and never meet evaluation's.
        let seed_start = p.get("seed_start").and_then(Value::as_u64).unwrap_or(100_000 + 1_000 * input.round);
        let steps = p.get("steps").and_then(Value::as_u64).unwrap_or(3000);
        for (tool, kind) in [("recorder", "recorder"), ("trainer", "trainer")] {
            tool_of_kind(tool, kind)?;
        }
        let demos = invoke_output("recorder", &json!({ "tasks": tasks, "episodes": episodes, "seed_start": seed_start }))?;
        let mut dataset = output_str("recorder", &demos, "dataset")?.to_string();
        // Merge with the champion's dataset when there is one, so the new policy sees all demos.
        if let Some(existing) = p.get("dataset").and_then(Value::as_str) {
            tool_of_kind("dataset-editor", "dataset-editor")?;
            let merged = invoke_output("dataset-editor", &json!({ "op": "merge", "inputs": [existing, dataset] }))?;
            dataset = output_str("dataset-editor", &merged, "dataset")?.to_string();
        }
        let resume = input.champion.clone().unwrap_or_default();
        let trained = invoke_output("trainer", &json!({ "dataset": dataset, "resume": resume, "steps": steps, "seed": input.round }))?;
        let how = if resume.is_empty() { "trained" } else { "resumed the champion for" };
        Ok(json!({
            "candidate": output_str("trainer", &trained, "checkpoint")?,
            "dataset": dataset,
            "summary": format!("collect-demos: +{episodes} expert demos/task, {how} {steps} steps (loss {})", trained["loss"]),
        }))
    }
}

agentic_skill_sdk::export_skill!(CollectDemos);
