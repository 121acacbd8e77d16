//! evaluate-tool: a tool-lifecycle skill. It picks the tool that most needs a measurement (a
//! named one, or the first unvalidated or stale one) and proposes it as the round's candidate, so
//! the host measures that tool's artifact directly and the registry can label it. The skill never
//! measures anything itself: measurement is the host's.

use agentic_skill_sdk::{Input, Skill, list_tools};
use serde_json::{Value, json};

struct EvaluateTool;

impl Skill for EvaluateTool {
    const NAME: &'static str = "evaluate-tool";
    const VERSION: &'static str = "0.1.0";

    fn run(input: Input) -> Result<Value, String> {
        let tools = list_tools();
        let wanted = input.params.get("tool").and_then(Value::as_str);
        let pick = match wanted {
            Some(name) => tools.iter().find(|t| t.name == name).ok_or_else(|| format!("params.tool: no tool named {name}"))?,
            None => tools
                .iter()
                .filter(|t| t.kind == "policy")
                .find(|t| matches!(t.status.as_str(), "unvalidated" | "stale"))
                .ok_or("every policy tool is already validated on this benchmark")?,
        };
        if pick.kind != "policy" {
            return Err(format!("{} is a {}; only policy tools are measured by episode success", pick.name, pick.kind));
        }
        Ok(json!({
            "measure_tool": pick.name,
            "summary": format!("measure {} ({} on {})", pick.name, pick.status, if pick.benchmark.is_empty() { &input.benchmark } else { &pick.benchmark }),
        }))
    }
}

agentic_skill_sdk::export_skill!(EvaluateTool);
