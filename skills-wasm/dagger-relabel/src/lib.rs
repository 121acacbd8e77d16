//! dagger-relabel: roll out the champion, relabel its states with the expert, merge, retrain.

use agentic_skill_sdk::{Input, Skill, invoke_ok, tool_of_kind};
use serde_json::{Value, json};

struct DaggerRelabel;

impl Skill for DaggerRelabel {
    const NAME: &'static str = "dagger-relabel";
    const VERSION: &'static str = "0.1.0";

    fn run(input: Input) -> Result<Value, String> {
        let p = &input.params;
        let champion = input.champion.clone().ok_or("dagger-relabel needs a champion to roll out")?;
        let dataset = p.get("dataset").and_then(Value::as_str).ok_or("params.dataset: expected the dataset to add the relabelled episodes to")?;
        let episodes = p.get("episodes").and_then(Value::as_u64).unwrap_or(20);
        let steps = p.get("steps").and_then(Value::as_u64).unwrap_or(3000);
        let seed = p.get("seed").and_then(Value::as_u64).unwrap_or(input.round * 1000 + 500);
        let work = input.workdir.trim_end_matches('/');
        for (tool, kind) in [("policy", "policy"), ("dataset-editor", "dataset-editor"), ("trainer", "trainer")] {
            tool_of_kind(tool, kind)?;
        }
        let rollouts = format!("{work}/rollouts");
        let merged = format!("{work}/dataset");
        let out = format!("{work}/checkpoint");
        let calls = vec![
            invoke_ok("policy", &json!({ "checkpoint": champion, "episodes": episodes, "seed": seed, "out": rollouts }))?.call_id,
            invoke_ok("dataset-editor", &json!({ "op": "add-relabelled", "inputs": format!("{dataset},{rollouts}"), "out": merged }))?.call_id,
            invoke_ok("trainer", &json!({ "dataset": merged, "resume": champion, "steps": steps, "seed": seed, "out": out }))?.call_id,
        ];
        Ok(json!({
            "candidate": out,
            "dataset": merged,
            "summary": format!("rolled out {champion} for {episodes} episodes, relabelled with the expert, retrained {steps} steps"),
            "calls": calls,
        }))
    }
}

agentic_skill_sdk::export_skill!(DaggerRelabel);
