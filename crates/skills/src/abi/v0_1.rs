//! `agentic-robotics:skill@0.1.0`, served unchanged for the components built against it: the
//! host's types translated into 0.1.0's strings, its JSON input and its six refusal cases.

use super::{Bridge, CheckedOutput, Envelope, Quality, Refusal, RefusalReason, ToolSummary};

wasmtime::component::bindgen!({ path: "../../wit/0.1.0", world: "skill" });

use self::agentic_robotics::skill::types as w;

impl From<ToolSummary> for w::ToolSummary {
    fn from(t: ToolSummary) -> Self {
        w::ToolSummary {
            name: t.name,
            kind: t.kind.as_str().into(),
            description: t.description,
            when_to_use: t.when_to_use,
            invocable: t.invocable,
            status: t.status.as_str().into(),
            benchmark: t.benchmark,
            wilson_lower: t.wilson_lower,
            reliability: t.reliability,
            args_schema: t.args_schema,
        }
    }
}

impl From<Quality> for w::Quality {
    fn from(q: Quality) -> Self {
        w::Quality { benchmark: q.benchmark, status: q.status.as_str().into(), successes: q.successes, trials: q.trials, wilson_lower: q.wilson_lower, wilson_upper: q.wilson_upper, note: q.note }
    }
}

impl From<Envelope> for w::Envelope {
    /// 0.1.0 has no field for an invalid output: `output-json` is absent then, as it always was.
    fn from(e: Envelope) -> Self {
        let output_json = match e.output {
            CheckedOutput::Valid(json) => Some(json),
            CheckedOutput::Unchecked | CheckedOutput::Invalid(_) => None,
        };
        w::Envelope {
            call_id: e.call_id,
            tool: e.tool,
            exit_code: e.exit_code,
            timed_out: e.timed_out,
            launch_error: e.launch_error,
            stdout: e.stdout,
            stdout_bytes: e.stdout_bytes,
            stderr: e.stderr,
            output_json,
            duration_ms: e.duration_ms,
        }
    }
}

impl From<Refusal> for w::InvokeError {
    /// The five reasons 0.1.0 names keep their case; the rest are `refused`, with the message.
    fn from(r: Refusal) -> Self {
        match r.reason {
            RefusalReason::NotAllowed => w::InvokeError::NotAllowed(r.message),
            RefusalReason::SchemaViolation => w::InvokeError::SchemaViolation(r.message),
            RefusalReason::NotInvocable => w::InvokeError::NotInvocable(r.message),
            RefusalReason::BudgetExhausted => w::InvokeError::BudgetExhausted(r.message),
            RefusalReason::UnknownTool => w::InvokeError::UnknownTool(r.tool),
            _ => w::InvokeError::Refused(r.message),
        }
    }
}

impl From<w::SkillInfo> for super::SkillInfo {
    fn from(i: w::SkillInfo) -> Self {
        super::SkillInfo { name: i.name, version: i.version }
    }
}

impl w::Host for Bridge<'_> {}

impl agentic_robotics::skill::registry::Host for Bridge<'_> {
    fn list_tools(&mut self) -> Vec<w::ToolSummary> {
        self.0.host().list_tools().into_iter().map(Into::into).collect()
    }
    fn describe_tool(&mut self, name: String) -> Option<w::ToolSummary> {
        self.0.host().describe_tool(&name).map(Into::into)
    }
    fn tool_quality(&mut self, name: String, benchmark: String) -> Option<w::Quality> {
        self.0.host().tool_quality(&name, &benchmark).map(Into::into)
    }
}

impl agentic_robotics::skill::tools::Host for Bridge<'_> {
    fn invoke(&mut self, name: String, args_json: String) -> Result<w::Envelope, w::InvokeError> {
        self.0.invoke(name, args_json).map(Into::into).map_err(Into::into)
    }
}
