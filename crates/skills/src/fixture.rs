//! A scripted [`SkillHost`] for testing skills without a robot: a registry snapshot and canned
//! replies per tool, read from one JSON file.
//!
//! ```json
//! { "tools": [ { "name": "trainer", "kind": "trainer", "status": "effective", ... } ],
//!   "replies": { "trainer": [ { "exit_code": 0, "stdout": "..." } ] } }
//! ```
//! Replies for a tool are served in order; a call with no reply left is a launch error, so a
//! test sees a skill that calls more than it should.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::runtime::{Envelope, InvokeError, Quality, SkillHost, ToolSummary};

/// A tool as the fixture's registry snapshot lists it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FixtureTool {
    pub name: String,
    pub kind: String,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub when_to_use: String,
    #[serde(default = "yes")]
    pub invocable: bool,
    #[serde(default = "unvalidated")]
    pub status: String,
    #[serde(default)]
    pub benchmark: String,
    #[serde(default)]
    pub successes: u64,
    #[serde(default)]
    pub trials: u64,
    #[serde(default)]
    pub wilson_lower: f64,
    #[serde(default)]
    pub reliability: Option<f64>,
    #[serde(default = "object_schema")]
    pub args_schema: serde_json::Value,
}

fn yes() -> bool {
    true
}
fn unvalidated() -> String {
    "unvalidated".into()
}
fn object_schema() -> serde_json::Value {
    serde_json::json!({ "type": "object" })
}

/// One canned reply.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Reply {
    #[serde(default)]
    pub exit_code: Option<i32>,
    #[serde(default)]
    pub timed_out: bool,
    #[serde(default)]
    pub launch_error: Option<String>,
    #[serde(default)]
    pub stdout: String,
    #[serde(default)]
    pub stderr: String,
    #[serde(default)]
    pub output: Option<serde_json::Value>,
    /// Refuse the call instead (e.g. `"schema-violation: args.steps: ..."`).
    #[serde(default)]
    pub refuse: Option<String>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Fixture {
    pub tools: Vec<FixtureTool>,
    #[serde(default)]
    pub replies: BTreeMap<String, Vec<Reply>>,
}

/// The fixture as a host: serves the snapshot and the replies, counting calls.
pub struct FixtureHost {
    fixture: Fixture,
    served: BTreeMap<String, usize>,
    calls: u64,
}

impl FixtureHost {
    pub fn new(fixture: Fixture) -> Self {
        FixtureHost { fixture, served: BTreeMap::new(), calls: 0 }
    }

    fn summary(t: &FixtureTool) -> ToolSummary {
        ToolSummary {
            name: t.name.clone(),
            kind: t.kind.clone(),
            description: t.description.clone(),
            when_to_use: t.when_to_use.clone(),
            invocable: t.invocable,
            status: t.status.clone(),
            benchmark: t.benchmark.clone(),
            wilson_lower: t.wilson_lower,
            reliability: t.reliability,
            args_schema: t.args_schema.to_string(),
        }
    }
}

impl SkillHost for FixtureHost {
    fn list_tools(&mut self) -> Vec<ToolSummary> {
        self.fixture.tools.iter().map(Self::summary).collect()
    }

    fn describe_tool(&mut self, name: &str) -> Option<ToolSummary> {
        self.fixture.tools.iter().find(|t| t.name == name).map(Self::summary)
    }

    fn tool_quality(&mut self, name: &str, benchmark: &str) -> Option<Quality> {
        let t = self.fixture.tools.iter().find(|t| t.name == name && (t.benchmark == benchmark || t.benchmark.is_empty()))?;
        Some(Quality { benchmark: benchmark.to_string(), status: t.status.clone(), successes: t.successes, trials: t.trials, wilson_lower: t.wilson_lower, wilson_upper: 1.0, note: "fixture".into() })
    }

    fn invoke(&mut self, name: &str, _args_json: &str) -> Result<Envelope, InvokeError> {
        let Some(tool) = self.fixture.tools.iter().find(|t| t.name == name) else {
            return Err(InvokeError::UnknownTool(name.to_string()));
        };
        if !tool.invocable {
            return Err(InvokeError::NotInvocable(format!("{name} is not invocable by skills")));
        }
        let i = self.served.entry(name.to_string()).or_insert(0);
        let reply = self.fixture.replies.get(name).and_then(|r| r.get(*i)).cloned();
        *i += 1;
        if let Some(r) = reply.as_ref().and_then(|r| r.refuse.clone()) {
            return Err(InvokeError::Refused(r));
        }
        self.calls += 1;
        let r = reply.unwrap_or_else(|| Reply { launch_error: Some(format!("fixture has no reply left for {name}")), ..Reply::default() });
        Ok(Envelope {
            call_id: Some(self.calls),
            tool: name.to_string(),
            exit_code: r.exit_code,
            timed_out: r.timed_out,
            launch_error: r.launch_error,
            stdout_bytes: r.stdout.len() as u64,
            stdout: r.stdout,
            stderr: r.stderr,
            output_json: r.output.map(|o| o.to_string()),
            duration_ms: 1.0,
        })
    }
}
