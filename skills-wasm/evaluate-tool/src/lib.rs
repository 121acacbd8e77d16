//! evaluate-tool: a tool-lifecycle skill. It picks the tool that most needs a measurement (a
//! named one, or the first unvalidated or stale one) and proposes it as the round's candidate, so
//! the host measures that tool's artifact directly and the registry can label it. The skill never
//! measures anything itself: measurement is the host's.

use agentic_skill_sdk::registry::{self, kind_name, status_name};
use agentic_skill_sdk::{Error, Round, Skill, ToolKind, ToolStatus};
use serde::{Deserialize, Serialize};

#[derive(Deserialize)]
struct Params {
    /// The tool to measure; by default the first unvalidated or stale policy tool.
    tool: Option<String>,
}

#[derive(Serialize)]
struct Proposal {
    measure_tool: String,
    summary: String,
}

struct EvaluateTool;

impl Skill for EvaluateTool {
    const NAME: &'static str = "evaluate-tool";
    const VERSION: &'static str = "0.2.0";
    type Params = Params;
    type Output = Proposal;

    fn run(round: Round<Params>) -> Result<Proposal, Error> {
        let tools = registry::list_tools();
        let pick = match &round.params.tool {
            Some(name) => tools.iter().find(|t| &t.name == name).ok_or_else(|| Error::invalid_params("params.tool", format!("no tool named {name}")))?,
            None => tools
                .iter()
                .filter(|t| t.kind == ToolKind::Policy)
                .find(|t| matches!(t.status, ToolStatus::Unvalidated | ToolStatus::Stale))
                .ok_or_else(|| Error::no_usable_tool("every policy tool is already validated on this benchmark"))?,
        };
        if pick.kind != ToolKind::Policy {
            return Err(Error::invalid_params("params.tool", format!("{} is a {}; only policy tools are measured by episode success", pick.name, kind_name(pick.kind))).tool(&pick.name));
        }
        let benchmark = if pick.benchmark.is_empty() { &round.benchmark } else { &pick.benchmark };
        Ok(Proposal { measure_tool: pick.name.clone(), summary: format!("measure {} ({} on {benchmark})", pick.name, status_name(pick.status)) })
    }
}

agentic_skill_sdk::export_skill!(EvaluateTool);
