//! The Rust guest SDK for agentic-robotics skills.
//!
//! A skill implements [`Skill`] and calls [`export_skill!`]. Inside `run` it may look tools up in
//! the host's registry and ask the host to invoke them; that is all a skill can do (no files,
//! network, clocks or randomness: the world imports nothing else).
//!
//! ```ignore
//! struct MySkill;
//! impl agentic_skill_sdk::Skill for MySkill {
//!     const NAME: &'static str = "my-skill";
//!     const VERSION: &'static str = "0.1.0";
//!     fn run(input: agentic_skill_sdk::Input) -> Result<serde_json::Value, String> { ... }
//! }
//! agentic_skill_sdk::export_skill!(MySkill);
//! ```

pub mod bindings {
    wit_bindgen::generate!({
        path: "../../wit",
        world: "skill",
        pub_export_macro: true,
        export_macro_name: "export_world",
        default_bindings_module: "agentic_skill_sdk::bindings",
    });
}

use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use bindings::agentic_robotics::skill::types::{Envelope, InvokeError, Quality, SkillInfo, ToolSummary};
use bindings::agentic_robotics::skill::{registry, tools};

/// The round context the controller grants a skill.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
pub struct Input {
    #[serde(default)]
    pub round: u64,
    /// The benchmark (suite) tool quality is read on.
    #[serde(default)]
    pub benchmark: String,
    /// The champion's artifact (a path inside the run directory), if there is one.
    #[serde(default)]
    pub champion: Option<String>,
    /// Where this round's outputs go (inside the run directory).
    #[serde(default)]
    pub workdir: String,
    /// The skill's parameters, as the controller chose them.
    #[serde(default)]
    pub params: Value,
}

/// A skill: a name, a version, and `run`.
pub trait Skill {
    const NAME: &'static str;
    const VERSION: &'static str;
    fn run(input: Input) -> Result<Value, String>;
}

/// Exports a [`Skill`] as the component's `describe` and `run`.
#[macro_export]
macro_rules! export_skill {
    ($t:ty) => {
        struct __AgenticSkillExport;
        impl $crate::bindings::Guest for __AgenticSkillExport {
            fn describe() -> $crate::SkillInfo {
                $crate::SkillInfo { name: <$t as $crate::Skill>::NAME.into(), version: <$t as $crate::Skill>::VERSION.into() }
            }
            fn run(input_json: String) -> Result<String, String> {
                $crate::run_json::<$t>(&input_json)
            }
        }
        $crate::bindings::export_world!(__AgenticSkillExport);
    };
}

#[doc(hidden)]
pub fn run_json<S: Skill>(input_json: &str) -> Result<String, String> {
    let input: Input = serde_json::from_str(input_json).map_err(|e| format!("input is not a round context: {e}"))?;
    let out = S::run(input)?;
    Ok(out.to_string())
}

/// Every tool in the registry, as the host derived it.
pub fn list_tools() -> Vec<ToolSummary> {
    registry::list_tools()
}

pub fn describe_tool(name: &str) -> Option<ToolSummary> {
    registry::describe_tool(name)
}

pub fn tool_quality(name: &str, benchmark: &str) -> Option<Quality> {
    registry::tool_quality(name, benchmark)
}

/// The invocable tool of `kind` that an unattended round may use (measured, not stale,
/// not deprecated) with the highest Wilson lower bound.
pub fn best_tool(kind: &str) -> Option<ToolSummary> {
    list_tools()
        .into_iter()
        .filter(|t| t.kind == kind && t.invocable && matches!(t.status.as_str(), "effective" | "ineffective"))
        .max_by(|a, b| a.wilson_lower.total_cmp(&b.wilson_lower))
}

/// The named tool if it exists, is invocable, and is of `kind`.
pub fn tool_of_kind(name: &str, kind: &str) -> Result<ToolSummary, String> {
    match describe_tool(name) {
        Some(t) if t.kind == kind && t.invocable => Ok(t),
        Some(t) => Err(format!("tool {name} is a {} (invocable: {}), not an invocable {kind}", t.kind, t.invocable)),
        None => Err(format!("no tool named {name}")),
    }
}

/// Invokes a tool with serializable arguments.
pub fn invoke<A: Serialize>(name: &str, args: &A) -> Result<Envelope, InvokeError> {
    let json = serde_json::to_string(args).map_err(|e| InvokeError::SchemaViolation(e.to_string()))?;
    tools::invoke(name, &json)
}

/// Invokes a tool and insists it ran cleanly (exit 0, no timeout); the error says why not.
pub fn invoke_ok<A: Serialize>(name: &str, args: &A) -> Result<Envelope, String> {
    let e = invoke(name, args).map_err(|e| format!("{name}: {}", refusal(&e)))?;
    if e.timed_out {
        return Err(format!("{name} timed out after {:.0} ms", e.duration_ms));
    }
    if let Some(l) = &e.launch_error {
        return Err(format!("{name} did not start: {l}"));
    }
    if e.exit_code != Some(0) {
        return Err(format!("{name} exited with {:?}: {}", e.exit_code, e.stderr.lines().last().unwrap_or("")));
    }
    Ok(e)
}

/// Invokes a tool, insists it ran cleanly, and returns its output (the JSON the host checked
/// against the tool's output schema, or its stdout as JSON).
pub fn invoke_output<A: Serialize>(name: &str, args: &A) -> Result<Value, String> {
    let e = invoke_ok(name, args)?;
    let text = e.output_json.as_deref().unwrap_or(&e.stdout);
    serde_json::from_str(text).map_err(|err| format!("{name} returned no JSON output ({err}): {}", text.chars().take(200).collect::<String>()))
}

/// A string field of a tool's output, or an error naming the tool and the field.
pub fn output_str<'a>(tool: &str, output: &'a Value, field: &str) -> Result<&'a str, String> {
    output.get(field).and_then(Value::as_str).ok_or_else(|| format!("{tool} output has no string {field:?}: {output}"))
}

/// One line for a refusal.
pub fn refusal(e: &InvokeError) -> String {
    match e {
        InvokeError::NotAllowed(m) => format!("not allowed: {m}"),
        InvokeError::SchemaViolation(m) => format!("schema violation: {m}"),
        InvokeError::NotInvocable(m) => format!("not invocable: {m}"),
        InvokeError::BudgetExhausted(m) => format!("budget exhausted: {m}"),
        InvokeError::UnknownTool(m) => format!("unknown tool: {m}"),
        InvokeError::Refused(m) => format!("refused: {m}"),
    }
}
