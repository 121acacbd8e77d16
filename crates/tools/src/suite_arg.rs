//! The suite argument: declared by descriptors, filled by the host.
//!
//! A tool that builds environments takes the suite as an argument marked `"x-suite": true`.
//! Under an objective the host sets it to the run's suite over anything the caller gave, so a
//! skill, an agent or a person cannot point one call of a run at other episodes. Outside any
//! run a caller may name a shipped suite or give one inline (it is checked like an objective's);
//! with neither the tool gets the default suite.

use serde_json::{Map, Value};

use agentic_objective::Problem;
use agentic_objective::suite::{self, Suite};

/// The schema keyword that marks the suite argument.
pub const KEYWORD: &str = "x-suite";

/// The names of `schema`'s suite arguments.
fn marked(schema: &Value) -> impl Iterator<Item = &String> {
    schema.get("properties").and_then(Value::as_object).into_iter().flatten().filter(|(_, p)| p.get(KEYWORD) == Some(&Value::Bool(true))).map(|(n, _)| n)
}

/// Whether a tool with argument schema `schema` takes the suite (the host can hand it the run's).
pub fn takes_suite(schema: &Value) -> bool {
    marked(schema).next().is_some()
}

/// `args` with every suite argument holding a whole, checked suite: `run`'s when the call is
/// under an objective, else the caller's (a shipped name or an inline suite), else the default.
pub fn fill(schema: &Value, args: &Value, run: Option<&Suite>) -> Result<Value, Problem> {
    let mut out: Map<String, Value> = match args {
        Value::Object(o) => o.clone(),
        _ => return Ok(args.clone()),
    };
    for name in marked(schema) {
        let field = format!("args.{name}");
        let suite = match (run, out.get(name)) {
            (Some(run), _) => run.clone(),
            (None, None) => suite::shipped(suite::DEFAULT).expect("the default suite ships"),
            (None, Some(Value::String(n))) => suite::shipped(n).ok_or_else(|| Problem::new(&field, format!("{n:?} is not a shipped suite ({})", suite::shipped_names().join(", "))))?,
            (None, Some(given @ Value::Object(_))) => suite::checked(given, &field).map_err(|p| p.into_iter().next().expect("a refusal names a problem"))?,
            (None, Some(other)) => return Err(Problem::new(&field, format!("expected a shipped suite's name or a suite object, got {other}"))),
        };
        out.insert(name.clone(), suite.to_json());
    }
    Ok(Value::Object(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn schema() -> Value {
        json!({ "properties": { "suite": { "type": "object", KEYWORD: true }, "tasks": { "type": "array" } } })
    }

    #[test]
    fn the_run_suite_wins_over_the_callers() {
        let fetch = suite::shipped("fetch").unwrap();
        let out = fill(&schema(), &json!({ "suite": "mw10", "tasks": ["reach"] }), Some(&fetch)).unwrap();
        assert_eq!(out["suite"]["name"], "fetch");
        assert_eq!(out["tasks"], json!(["reach"]), "other arguments are untouched");
    }

    #[test]
    fn outside_a_run_a_name_an_inline_suite_or_the_default() {
        assert_eq!(fill(&schema(), &json!({}), None).unwrap()["suite"]["name"], suite::DEFAULT);
        assert_eq!(fill(&schema(), &json!({ "suite": "quick" }), None).unwrap()["suite"]["tasks"].as_array().unwrap().len(), 3);
        let inline = json!({ "name": "mine", "family": "gymnasium", "horizon": 5, "fps": 5, "tasks": [{ "name": "a", "env": "CartPole-v1", "instruction": "balance" }] });
        assert_eq!(fill(&schema(), &json!({ "suite": inline }), None).unwrap()["suite"]["success"]["key"], "success");
        let unknown = fill(&schema(), &json!({ "suite": "mw50" }), None).unwrap_err();
        assert_eq!(unknown.field, "args.suite");
        let bad = fill(&schema(), &json!({ "suite": { "name": "x" } }), None).unwrap_err();
        assert!(bad.field.starts_with("args.suite"), "{bad:?}");
        assert!(fill(&schema(), &json!({ "suite": 5 }), None).unwrap_err().message.contains("got 5"));
    }

    #[test]
    fn a_tool_without_the_mark_is_left_alone() {
        let args = json!({ "suite": "anything" });
        assert_eq!(fill(&json!({ "properties": { "suite": { "type": "string" } } }), &args, None).unwrap(), args);
    }
}
