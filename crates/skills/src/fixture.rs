//! A scripted [`SkillHost`] for testing skills without a robot: a registry snapshot and canned
//! replies per tool, read from one JSON file.
//!
//! ```json
//! { "tools": [ { "name": "trainer", "kind": "trainer", "status": "effective", ... } ],
//!   "replies": { "trainer": [ { "exit_code": 0, "stdout": "..." } ] } }
//! ```
//! Replies for a tool are served in order; a call with no reply left is a launch error, so a
//! test sees a skill that calls more than it should. A reply can script every way a call ends
//! (exit, timeout, cancellation, launch error, exception, an output that fails its schema) and
//! every refusal (`"refuse": "key-stale: ..."`), so each reaches the skill as the real host
//! would send it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::abi::{CheckedOutput, Envelope, Quality, Refusal, RefusalReason, SkillHost, ToolKind, ToolStatus, ToolSummary};

/// A tool as the fixture's registry snapshot lists it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FixtureTool {
    pub name: String,
    pub kind: ToolKind,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub when_to_use: String,
    #[serde(default = "yes")]
    pub invocable: bool,
    #[serde(default = "unvalidated")]
    pub status: ToolStatus,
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
    #[serde(default)]
    pub output_schema: Option<serde_json::Value>,
}

fn yes() -> bool {
    true
}
fn unvalidated() -> ToolStatus {
    ToolStatus::Unvalidated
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
    pub signal: Option<i32>,
    #[serde(default)]
    pub timed_out: bool,
    #[serde(default)]
    pub cancelled: bool,
    #[serde(default)]
    pub launch_error: Option<String>,
    /// A Python tool's exception (`Kind: message`).
    #[serde(default)]
    pub error: Option<String>,
    #[serde(default)]
    pub stdout: String,
    #[serde(default)]
    pub stderr: String,
    /// The output, as the host checked it against the tool's output schema.
    #[serde(default)]
    pub output: Option<serde_json::Value>,
    /// Why the output fails the tool's output schema (instead of `output`).
    #[serde(default)]
    pub output_error: Option<String>,
    #[serde(default)]
    pub replayed: bool,
    /// Refuse the call instead: `"REASON: message"`, REASON one of the host's refusal reasons
    /// (`schema-violation`, `key-stale`, ...).
    #[serde(default, deserialize_with = "refusal")]
    pub refuse: Option<(RefusalReason, String)>,
}

fn refusal<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<(RefusalReason, String)>, D::Error> {
    let Some(text) = Option::<String>::deserialize(d)? else { return Ok(None) };
    let (reason, message) = text.split_once(':').map_or((text.as_str(), ""), |(r, m)| (r.trim(), m.trim()));
    match RefusalReason::parse(reason) {
        Some(r) => Ok(Some((r, message.to_string()))),
        None => {
            let known: Vec<&str> = RefusalReason::ALL.iter().map(|r| r.as_str()).collect();
            Err(serde::de::Error::custom(format!("refuse: {reason:?} is not a refusal reason (expected one of {}, then `: message`)", known.join(", "))))
        }
    }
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
            kind: t.kind,
            description: t.description.clone(),
            when_to_use: t.when_to_use.clone(),
            invocable: t.invocable,
            status: t.status,
            benchmark: t.benchmark.clone(),
            wilson_lower: t.wilson_lower,
            reliability: t.reliability,
            args_schema: t.args_schema.to_string(),
            output_schema: t.output_schema.as_ref().map(ToString::to_string),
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
        Some(Quality { benchmark: benchmark.to_string(), status: t.status, successes: t.successes, trials: t.trials, wilson_lower: t.wilson_lower, wilson_upper: 1.0, note: "fixture".into() })
    }

    fn invoke(&mut self, name: &str, _args_json: &str) -> Result<Envelope, Refusal> {
        let Some(tool) = self.fixture.tools.iter().find(|t| t.name == name) else {
            return Err(Refusal::new(RefusalReason::UnknownTool, name, format!("no tool named {name:?} in the registry")));
        };
        if !tool.invocable {
            return Err(Refusal::new(RefusalReason::NotInvocable, name, format!("{name} is not invocable by skills")));
        }
        let i = self.served.entry(name.to_string()).or_insert(0);
        let reply = self.fixture.replies.get(name).and_then(|r| r.get(*i)).cloned();
        *i += 1;
        if let Some((reason, message)) = reply.as_ref().and_then(|r| r.refuse.clone()) {
            return Err(Refusal::new(reason, name, message));
        }
        self.calls += 1;
        let r = reply.unwrap_or_else(|| Reply { launch_error: Some(format!("fixture has no reply left for {name}")), ..Reply::default() });
        let output = CheckedOutput::of(r.output.as_ref(), r.output_error.clone());
        Ok(Envelope {
            call_id: Some(self.calls),
            tool: name.to_string(),
            exit_code: r.exit_code,
            signal: r.signal,
            timed_out: r.timed_out,
            cancelled: r.cancelled,
            launch_error: r.launch_error,
            error: r.error,
            stdout_bytes: r.stdout.len() as u64,
            stdout_truncated: false,
            stdout: r.stdout,
            stderr: r.stderr,
            output,
            replayed: r.replayed,
            duration_ms: 1.0,
        })
    }
}
