//! collect-demos: record more expert demonstrations, merge them into the dataset, retrain.

use agentic_skill_sdk::{Input, Skill, invoke_ok, tool_of_kind};
use serde_json::{Value, json};

struct CollectDemos;

impl Skill for CollectDemos {
    const NAME: &'static str = "collect-demos";
    const VERSION: &'static str = "0.1.0";

    fn run(input: Input) -> Result<Value, String> {
        let p = &input.params;
        let suite = p.get("suite").and_then(Value::as_str).unwrap_or(&input.benchmark);
        if suite.is_empty() {
            return Err("params.suite: expected the suite to record (or a benchmark in the round context)".into());
        }
        let episodes = p.get("episodes").and_then(Value::as_u64).unwrap_or(10);
        let seed = p.get("seed").and_then(Value::as_u64).unwrap_or(input.round * 1000);
        let steps = p.get("steps").and_then(Value::as_u64).unwrap_or(3000);
        let work = input.workdir.trim_end_matches('/');
        tool_of_kind("recorder", "recorder")?;
        tool_of_kind("trainer", "trainer")?;
        let demos = format!("{work}/demos");
        let mut calls = vec![invoke_ok("recorder", &json!({ "suite": suite, "episodes": episodes, "seed": seed, "out": demos }))?.call_id];
        // Merge with the existing dataset when there is one, so the new policy sees all demos.
        let dataset = match p.get("dataset").and_then(Value::as_str) {
            Some(existing) => {
                tool_of_kind("dataset-editor", "dataset-editor")?;
                let merged = format!("{work}/dataset");
                calls.push(invoke_ok("dataset-editor", &json!({ "op": "merge", "inputs": format!("{existing},{demos}"), "out": merged }))?.call_id);
                merged
            }
            None => demos,
        };
        let out = format!("{work}/checkpoint");
        calls.push(invoke_ok("trainer", &json!({ "dataset": dataset, "steps": steps, "seed": seed, "out": out }))?.call_id);
        Ok(json!({
            "candidate": out,
            "dataset": dataset,
            "summary": format!("recorded {episodes} expert episodes per task on {suite}, trained {steps} steps"),
            "calls": calls,
        }))
    }
}

agentic_skill_sdk::export_skill!(CollectDemos);
