//! `agentic-robotics:skill@0.2.0`: the host's types as 0.2.0's enums and records, one to one.

use super::{Bridge, CallOutcome, CheckedOutput, Envelope, Lifecycle, Quality, Refusal, RefusalReason, ToolKind, ToolStatus, ToolSummary};

wasmtime::component::bindgen!({ path: "../../wit/0.2.0", world: "skill" });

use self::agentic_robotics::skill::types as w;
pub use self::agentic_robotics::skill::types::ErrorCode;

impl From<ToolKind> for w::ToolKind {
    fn from(k: ToolKind) -> Self {
        match k {
            ToolKind::Policy => w::ToolKind::Policy,
            ToolKind::Trainer => w::ToolKind::Trainer,
            ToolKind::Evaluator => w::ToolKind::Evaluator,
            ToolKind::Recorder => w::ToolKind::Recorder,
            ToolKind::DatasetEditor => w::ToolKind::DatasetEditor,
            ToolKind::Calibrator => w::ToolKind::Calibrator,
            ToolKind::Other => w::ToolKind::Other,
        }
    }
}

impl From<ToolStatus> for w::ToolStatus {
    fn from(s: ToolStatus) -> Self {
        match s {
            ToolStatus::Unvalidated => w::ToolStatus::Unvalidated,
            ToolStatus::Effective => w::ToolStatus::Effective,
            ToolStatus::Ineffective => w::ToolStatus::Ineffective,
            ToolStatus::Stale => w::ToolStatus::Stale,
            ToolStatus::Deprecated => w::ToolStatus::Deprecated,
        }
    }
}

impl From<Lifecycle> for w::Lifecycle {
    fn from(l: Lifecycle) -> Self {
        match l {
            Lifecycle::Candidate => w::Lifecycle::Candidate,
            Lifecycle::Validated => w::Lifecycle::Validated,
            Lifecycle::Deprecated => w::Lifecycle::Deprecated,
        }
    }
}

impl From<ToolSummary> for w::ToolSummary {
    fn from(t: ToolSummary) -> Self {
        w::ToolSummary {
            name: t.name,
            kind: t.kind.into(),
            description: t.description,
            when_to_use: t.when_to_use,
            invocable: t.invocable,
            status: t.status.into(),
            benchmark: t.benchmark,
            wilson_lower: t.wilson_lower,
            reliability: t.reliability,
            args_schema: t.args_schema,
            output_schema: t.output_schema,
        }
    }
}

impl From<Quality> for w::Quality {
    fn from(q: Quality) -> Self {
        w::Quality { benchmark: q.benchmark, status: q.status.into(), successes: q.successes, trials: q.trials, wilson_lower: q.wilson_lower, wilson_upper: q.wilson_upper, note: q.note }
    }
}

impl From<CallOutcome> for w::CallOutcome {
    fn from(o: CallOutcome) -> Self {
        match o {
            CallOutcome::Ok => w::CallOutcome::Ok,
            CallOutcome::Failed => w::CallOutcome::Failed,
            CallOutcome::TimedOut => w::CallOutcome::TimedOut,
            CallOutcome::Cancelled => w::CallOutcome::Cancelled,
            CallOutcome::LaunchFailed => w::CallOutcome::LaunchFailed,
            CallOutcome::OutputInvalid => w::CallOutcome::OutputInvalid,
        }
    }
}

impl From<Envelope> for w::Envelope {
    fn from(e: Envelope) -> Self {
        let outcome = e.outcome().into();
        let output = match e.output {
            CheckedOutput::Unchecked => w::CheckedOutput::Unchecked,
            CheckedOutput::Valid(json) => w::CheckedOutput::Valid(json),
            CheckedOutput::Invalid(why) => w::CheckedOutput::Invalid(why),
        };
        w::Envelope {
            call_id: e.call_id,
            tool: e.tool,
            outcome,
            exit_code: e.exit_code,
            signal: e.signal,
            launch_error: e.launch_error,
            error: e.error,
            stdout: e.stdout,
            stdout_bytes: e.stdout_bytes,
            stdout_truncated: e.stdout_truncated,
            stderr: e.stderr,
            output,
            replayed: e.replayed,
            duration_ms: e.duration_ms,
        }
    }
}

impl From<RefusalReason> for w::RefusalReason {
    fn from(r: RefusalReason) -> Self {
        match r {
            RefusalReason::NotAllowed => w::RefusalReason::NotAllowed,
            RefusalReason::BudgetExhausted => w::RefusalReason::BudgetExhausted,
            RefusalReason::UnknownTool => w::RefusalReason::UnknownTool,
            RefusalReason::NotInvocable => w::RefusalReason::NotInvocable,
            RefusalReason::SchemaViolation => w::RefusalReason::SchemaViolation,
            RefusalReason::PathEscape => w::RefusalReason::PathEscape,
            RefusalReason::ExecutableNotAllowed => w::RefusalReason::ExecutableNotAllowed,
            RefusalReason::EpisodeSeeds => w::RefusalReason::EpisodeSeeds,
            RefusalReason::KeyConflict => w::RefusalReason::KeyConflict,
            RefusalReason::KeyStale => w::RefusalReason::KeyStale,
            RefusalReason::KeyCompensated => w::RefusalReason::KeyCompensated,
            RefusalReason::OrphanedPath => w::RefusalReason::OrphanedPath,
            RefusalReason::NotRecorded => w::RefusalReason::NotRecorded,
        }
    }
}

impl From<Refusal> for w::Refusal {
    fn from(r: Refusal) -> Self {
        w::Refusal { reason: r.reason.into(), tool: r.tool, argument: r.argument, message: r.message }
    }
}

impl From<w::SkillInfo> for super::SkillInfo {
    fn from(i: w::SkillInfo) -> Self {
        super::SkillInfo { name: i.name, version: i.version }
    }
}

/// The round input a 0.2.0 skill takes, from the JSON round context the host builds (and a
/// person passes to `skill run --input`): every key known, each of its type, `params` an object.
/// `lifecycle` and `quality_threshold` are the host's (a real run sets them; absent, `candidate`
/// and 0.5). The error names the field (`input.round: invalid type: ...`).
pub fn round_input(input: &serde_json::Value) -> Result<RoundInput, String> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Context {
        #[serde(default)]
        round: u64,
        #[serde(default)]
        benchmark: String,
        #[serde(default)]
        champion: Option<String>,
        #[serde(default)]
        workdir: String,
        #[serde(default)]
        params: Option<serde_json::Map<String, serde_json::Value>>,
        #[serde(default = "candidate")]
        lifecycle: Lifecycle,
        #[serde(default = "half")]
        quality_threshold: f64,
    }
    fn candidate() -> Lifecycle {
        Lifecycle::Candidate
    }
    fn half() -> f64 {
        0.5
    }
    let c: Context = serde_path_to_error::deserialize(input).map_err(|e| {
        let path = e.path().to_string();
        if path == "." { format!("input: {}", e.inner()) } else { format!("input.{path}: {}", e.inner()) }
    })?;
    if !(0.0..=1.0).contains(&c.quality_threshold) {
        return Err(format!("input.quality_threshold: {} is not a success rate in [0, 1]", c.quality_threshold));
    }
    let params = serde_json::Value::Object(c.params.unwrap_or_default()).to_string();
    Ok(RoundInput { round: c.round, benchmark: c.benchmark, champion: c.champion, workdir: c.workdir, params_json: params, lifecycle: c.lifecycle.into(), quality_threshold: c.quality_threshold })
}

/// A 0.2.0 skill's error as one line: `code: message (field F, tool T)`.
pub fn describe_error(e: &SkillError) -> String {
    let code = match e.code {
        ErrorCode::InvalidParams => "invalid-params",
        ErrorCode::NoUsableTool => "no-usable-tool",
        ErrorCode::ToolRefused => "tool-refused",
        ErrorCode::ToolFailed => "tool-failed",
        ErrorCode::BadToolOutput => "bad-tool-output",
        ErrorCode::Other => "other",
    };
    let about: Vec<String> = e.field.iter().map(|f| format!("field {f}")).chain(e.tool.iter().map(|t| format!("tool {t}"))).collect();
    if about.is_empty() { format!("{code}: {}", e.message) } else { format!("{code}: {} ({})", e.message, about.join(", ")) }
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
    fn invoke(&mut self, name: String, args_json: String) -> Result<w::Envelope, w::Refusal> {
        self.0.invoke(name, args_json).map(Into::into).map_err(Into::into)
    }
    fn calls_left(&mut self) -> u32 {
        self.0.calls_left()
    }
    fn allowed_tools(&mut self) -> Vec<String> {
        self.0.allowed().to_vec()
    }
}
