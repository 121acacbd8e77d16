//! dagger-relabel: roll out the champion, relabel its states with the expert, merge, retrain.

use agentic_skill_sdk::{Input, Skill, invoke_output, output_str, tool_of_kind};
use serde_json::{Value, json};

struct DaggerRelabel;

impl Skill for DaggerRelabel {
    const NAME: &'static str = "dagger-relabel";
    const VERSION: &'static str = "0.2.0";

    fn run(input: Input) -> Result<Value, String> {
        let p = &input.params;
        let champion = input.champion.clone().ok_or("dagger-relabel needs a champion to roll out")?;
        let dataset = p.get("dataset").and_then(Value::as_str).ok_or("params.dataset: expected the dataset to add the relabelled episodes to")?;
        let tasks = p.get("tasks").filter(|t| t.as_array().is_some_and(|a| !a.is_empty())).ok_or("params.tasks: expected the tasks to roll out")?;
        let rollouts = p.get("rollouts").and_then(Value::as_u64).unwrap_or(3);
        let steps = p.get("steps").and_then(Value::as_u64).unwrap_or(2000);
        let seed_start = p.get("seed_start").and_then(Value::as_u64).unwrap_or(200_000 + 1_000 * input.round);
        for (tool, kind) in [("policy", "policy"), ("dataset-editor", "dataset-editor"), ("trainer", "trainer")] {
            tool_of_kind(tool, kind)?;
        }
        let seeds = json!({ "start": seed_start, "count": rollouts });
        let relabelled = invoke_output("policy", &json!({ "op": "rollout", "checkpoint": champion, "tasks": tasks, "seeds": seeds, "relabel": true }))?;
        let merged = invoke_output("dataset-editor", &json!({ "op": "add", "inputs": [dataset, output_str("policy", &relabelled, "dataset")?] }))?;
        let merged = output_str("dataset-editor", &merged, "dataset")?;
        let trained = invoke_output("trainer", &json!({ "dataset": merged, "resume": champion, "steps": steps, "seed": input.round }))?;
        Ok(json!({
            "candidate": output_str("trainer", &trained, "checkpoint")?,
            "dataset": merged,
            "summary": format!("dagger-relabel: {rollouts} relabelled rollouts/task (rollout success {}), +{steps} steps (loss {})", relabelled["rollout_success"], trained["loss"]),
        }))
    }
}

agentic_skill_sdk::export_skill!(DaggerRelabel);
