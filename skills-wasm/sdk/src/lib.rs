//! The Rust guest SDK for agentic-robotics skills, on the host ABI `agentic-robotics:skill@0.2.0`.
//!
//! A skill declares the parameters it takes and the output it returns as serde types, and
//! implements [`Skill`]. The SDK decodes the round's `params` into the parameter type before
//! `run` is called (an error names the field: `params.steps: invalid type ...`), encodes the
//! output, and turns every [`Error`] into the host's typed `skill-error`. Inside `run` a skill
//! may look tools up in the host's [`registry`] and call them through [`tools`]; that is all a
//! skill can do (no files, network, clocks or randomness: the world imports nothing else).
//!
//! A whole skill:
//!
//! ```no_run
//! use agentic_skill_sdk::{Error, Round, Skill, ToolKind, registry, tools};
//! use serde::{Deserialize, Serialize};
//!
//! /// What the controller may pass (the host adds `seed_start`, which this skill ignores).
//! #[derive(Deserialize)]
//! struct Params {
//!     dataset: String,
//!     #[serde(default = "default_steps")]
//!     steps: u64,
//! }
//! fn default_steps() -> u64 {
//!     2000
//! }
//!
//! #[derive(Serialize)]
//! struct Proposal {
//!     candidate: String,
//!     summary: String,
//! }
//!
//! /// What the trainer's output schema promises (only the fields this skill reads).
//! #[derive(Deserialize)]
//! struct Trained {
//!     checkpoint: String,
//! }
//!
//! struct Retrain;
//!
//! impl Skill for Retrain {
//!     const NAME: &'static str = "retrain";
//!     const VERSION: &'static str = "0.1.0";
//!     type Params = Params;
//!     type Output = Proposal;
//!
//!     fn run(round: Round<Params>) -> Result<Proposal, Error> {
//!         let champion = round.champion.clone().ok_or_else(|| Error::other("retrain needs a champion"))?;
//!         registry::tool_of_kind("trainer", ToolKind::Trainer)?;
//!         let args = serde_json::json!({ "dataset": round.params.dataset, "resume": champion, "steps": round.params.steps });
//!         let trained: Trained = tools::output("trainer", &args)?;
//!         Ok(Proposal { candidate: trained.checkpoint, summary: format!("retrain: +{} steps", round.params.steps) })
//!     }
//! }
//!
//! agentic_skill_sdk::export_skill!(Retrain);
//! ```

/// The WIT world's generated bindings (what the typed API below wraps).
#[allow(clippy::too_many_arguments)]
pub mod bindings {
    wit_bindgen::generate!({
        path: "../../wit/0.2.0",
        world: "skill",
        pub_export_macro: true,
        export_macro_name: "export_world",
        default_bindings_module: "agentic_skill_sdk::bindings",
    });
}

use serde::Serialize;
use serde::de::DeserializeOwned;

pub use bindings::agentic_robotics::skill::types::{
    CallOutcome, CheckedOutput, Envelope, ErrorCode, Lifecycle, Quality, Refusal, RefusalReason, RoundInput, SkillError, SkillInfo, ToolKind, ToolStatus, ToolSummary,
};

/// The round a skill runs in, with its parameters decoded into the skill's own type.
#[derive(Debug, Clone)]
pub struct Round<P> {
    pub round: u64,
    /// The benchmark (suite) tool quality is read on.
    pub benchmark: String,
    /// The champion's artifact (a path inside the run directory), if there is one.
    pub champion: Option<String>,
    /// Where this round's outputs go (inside the run directory).
    pub workdir: String,
    /// This skill's lifecycle: the run's evidence for it, else the library's.
    pub lifecycle: Lifecycle,
    /// The success rate tool statuses are decided against (the objective's).
    pub quality_threshold: f64,
    pub params: P,
}

/// A skill: a name, a version, the parameters it takes, the output it returns, and `run`.
pub trait Skill {
    const NAME: &'static str;
    const VERSION: &'static str;
    /// Decoded from the round's `params` (a JSON object) before `run` is called.
    type Params: DeserializeOwned;
    /// Encoded as the skill's JSON proposal (the host expects an object).
    type Output: Serialize;
    fn run(round: Round<Self::Params>) -> Result<Self::Output, Error>;
}

/// Why a skill gave up: the host records it as the run's typed `skill-error`.
#[derive(Debug, Clone, PartialEq)]
pub struct Error {
    pub code: ErrorCode,
    pub message: String,
    /// The field it concerns (`params.dataset`, `output.checkpoint`).
    pub field: Option<String>,
    /// The tool it concerns.
    pub tool: Option<String>,
}

impl Error {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Error {
        Error { code, message: message.into(), field: None, tool: None }
    }

    /// `params` (or the round) lacks `field` or has it wrong.
    pub fn invalid_params(field: impl Into<String>, message: impl Into<String>) -> Error {
        Error::new(ErrorCode::InvalidParams, message).field(field)
    }

    /// No tool the skill needs is usable.
    pub fn no_usable_tool(message: impl Into<String>) -> Error {
        Error::new(ErrorCode::NoUsableTool, message)
    }

    pub fn other(message: impl Into<String>) -> Error {
        Error::new(ErrorCode::Other, message)
    }

    pub fn field(mut self, field: impl Into<String>) -> Error {
        self.field = Some(field.into());
        self
    }

    pub fn tool(mut self, tool: impl Into<String>) -> Error {
        self.tool = Some(tool.into());
        self
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// A refused call is the skill's error unless the skill handles it: `tool-refused`, naming the
/// tool and the argument the host named.
impl From<Refusal> for Error {
    fn from(r: Refusal) -> Error {
        Error { code: ErrorCode::ToolRefused, message: format!("{}: {}", reason_name(r.reason), r.message), field: r.argument, tool: Some(r.tool) }
    }
}

impl From<Error> for SkillError {
    fn from(e: Error) -> SkillError {
        SkillError { code: e.code, message: e.message, field: e.field, tool: e.tool }
    }
}

/// A refusal reason as the host's WIT spells it.
pub fn reason_name(r: RefusalReason) -> &'static str {
    match r {
        RefusalReason::NotAllowed => "not-allowed",
        RefusalReason::BudgetExhausted => "budget-exhausted",
        RefusalReason::UnknownTool => "unknown-tool",
        RefusalReason::NotInvocable => "not-invocable",
        RefusalReason::SchemaViolation => "schema-violation",
        RefusalReason::PathEscape => "path-escape",
        RefusalReason::ExecutableNotAllowed => "executable-not-allowed",
        RefusalReason::EpisodeSeeds => "episode-seeds",
        RefusalReason::KeyConflict => "key-conflict",
        RefusalReason::KeyStale => "key-stale",
        RefusalReason::KeyCompensated => "key-compensated",
        RefusalReason::OrphanedPath => "orphaned-path",
        RefusalReason::NotRecorded => "not-recorded",
    }
}

/// Decodes `json` as a `T`; the error is the field it failed at, under `root` (`params.steps`,
/// `output.checkpoint`), and serde's message.
pub fn decode<T: DeserializeOwned>(json: &str, root: &str) -> Result<T, (String, String)> {
    let mut de = serde_json::Deserializer::from_str(json);
    serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let message = e.inner().to_string();
        let message = message.split(" at line ").next().unwrap_or(&message).to_string();
        let mut field = if path == "." { root.to_string() } else { format!("{root}.{path}") };
        // serde names a missing field in its message, at the path of the struct that lacks it.
        if let Some(name) = message.strip_prefix("missing field `").and_then(|m| m.split('`').next()) {
            field = format!("{field}.{name}");
        }
        (field, message)
    })
}

#[doc(hidden)]
pub fn run_typed<S: Skill>(input: RoundInput) -> Result<String, SkillError> {
    let params: S::Params = decode(&input.params_json, "params").map_err(|(field, message)| Error::invalid_params(field, message))?;
    let round =
        Round { round: input.round, benchmark: input.benchmark, champion: input.champion, workdir: input.workdir, lifecycle: input.lifecycle, quality_threshold: input.quality_threshold, params };
    let output = S::run(round)?;
    serde_json::to_string(&output).map_err(|e| Error::other(format!("the output does not encode as JSON: {e}")).into())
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
            fn run(input: $crate::RoundInput) -> Result<String, $crate::SkillError> {
                $crate::run_typed::<$t>(input)
            }
        }
        $crate::bindings::export_world!(__AgenticSkillExport);
    };
}

/// The host's registry: what it derived about each tool (never what the tool claims).
pub mod registry {
    use super::{Error, Quality, ToolKind, ToolStatus, ToolSummary};
    use crate::bindings::agentic_robotics::skill::registry as host;

    /// Every tool in the registry.
    pub fn list_tools() -> Vec<ToolSummary> {
        host::list_tools()
    }

    pub fn describe_tool(name: &str) -> Option<ToolSummary> {
        host::describe_tool(name)
    }

    /// A tool's measured quality on `benchmark`.
    pub fn tool_quality(name: &str, benchmark: &str) -> Option<Quality> {
        host::tool_quality(name, benchmark)
    }

    /// A kind as descriptors spell it (`dataset-editor`).
    pub fn kind_name(k: ToolKind) -> &'static str {
        match k {
            ToolKind::Policy => "policy",
            ToolKind::Trainer => "trainer",
            ToolKind::Evaluator => "evaluator",
            ToolKind::Recorder => "recorder",
            ToolKind::DatasetEditor => "dataset-editor",
            ToolKind::Calibrator => "calibrator",
            ToolKind::Other => "other",
        }
    }

    /// A status as the registry spells it (`unvalidated`).
    pub fn status_name(s: ToolStatus) -> &'static str {
        match s {
            ToolStatus::Unvalidated => "unvalidated",
            ToolStatus::Effective => "effective",
            ToolStatus::Ineffective => "ineffective",
            ToolStatus::Stale => "stale",
            ToolStatus::Deprecated => "deprecated",
        }
    }

    /// Whether an unattended round may rely on a tool of this status: measured, not stale, not
    /// deprecated.
    pub fn usable(status: ToolStatus) -> bool {
        matches!(status, ToolStatus::Effective | ToolStatus::Ineffective)
    }

    /// The invocable, usable tool of `kind` with the highest Wilson lower bound.
    pub fn best_tool(kind: ToolKind) -> Option<ToolSummary> {
        list_tools().into_iter().filter(|t| t.kind == kind && t.invocable && usable(t.status)).max_by(|a, b| a.wilson_lower.total_cmp(&b.wilson_lower))
    }

    /// The named tool if it exists, is invocable, and is of `kind`; otherwise `no-usable-tool`
    /// naming it.
    pub fn tool_of_kind(name: &str, kind: ToolKind) -> Result<ToolSummary, Error> {
        match describe_tool(name) {
            Some(t) if t.kind == kind && t.invocable => Ok(t),
            Some(t) => Err(Error::no_usable_tool(format!("tool {name} is a {} (invocable: {}), not an invocable {}", kind_name(t.kind), t.invocable, kind_name(kind))).tool(name)),
            None => Err(Error::no_usable_tool(format!("no tool named {name}")).tool(name)),
        }
    }
}

/// Calls through the host's invocation pipeline (recorded, schema-checked, keyed).
pub mod tools {
    use serde::Serialize;
    use serde::de::DeserializeOwned;

    use super::{CallOutcome, CheckedOutput, Envelope, Error, ErrorCode};
    use crate::bindings::agentic_robotics::skill::tools as host;

    /// Calls `name` with `args`. A refusal is `Err(tool-refused)`; a call that ran is `Ok`,
    /// however it ended (read `outcome`).
    pub fn invoke<A: Serialize + ?Sized>(name: &str, args: &A) -> Result<Envelope, Error> {
        let json = serde_json::to_string(args).map_err(|e| Error::new(ErrorCode::Other, format!("the arguments do not encode as JSON: {e}")).tool(name))?;
        Ok(host::invoke(name, &json)?)
    }

    /// [`invoke`], insisting the call ended `ok`; otherwise `tool-failed` (or `bad-tool-output`
    /// when only the output failed its schema), saying how.
    pub fn run<A: Serialize + ?Sized>(name: &str, args: &A) -> Result<Envelope, Error> {
        let e = invoke(name, args)?;
        let why = match e.outcome {
            CallOutcome::Ok => return Ok(e),
            CallOutcome::Failed => match (&e.error, e.exit_code, e.signal) {
                (Some(err), _, _) => format!("raised {err}"),
                (None, _, Some(sig)) => format!("was killed by signal {sig}"),
                (None, code, None) => format!("exited with {code:?}: {}", e.stderr.lines().last().unwrap_or("")),
            },
            CallOutcome::TimedOut => format!("timed out after {:.0} ms", e.duration_ms),
            CallOutcome::Cancelled => "was cancelled by the host".to_string(),
            CallOutcome::LaunchFailed => format!("did not start: {}", e.launch_error.as_deref().unwrap_or("")),
            CallOutcome::OutputInvalid => {
                let why = match &e.output {
                    CheckedOutput::Invalid(why) => why.as_str(),
                    _ => "",
                };
                return Err(Error::new(ErrorCode::BadToolOutput, format!("{name}'s output does not match its schema: {why}")).tool(name));
            }
        };
        Err(Error::new(ErrorCode::ToolFailed, format!("{name} {why}")).tool(name))
    }

    /// [`run`], then the call's output decoded as an `O`. The output is the host's checked one;
    /// a tool that declares no output schema has its stdout read as JSON instead. A field that is
    /// missing or of the wrong type is `bad-tool-output` naming it (`output.checkpoint`).
    pub fn output<O: DeserializeOwned, A: Serialize + ?Sized>(name: &str, args: &A) -> Result<O, Error> {
        decode_output(&run(name, args)?)
    }

    /// The output of a call that ran, decoded as an `O` (see [`output`]).
    pub fn decode_output<O: DeserializeOwned>(e: &Envelope) -> Result<O, Error> {
        let text = match &e.output {
            CheckedOutput::Valid(json) => json.as_str(),
            CheckedOutput::Unchecked => e.stdout.as_str(),
            CheckedOutput::Invalid(why) => return Err(Error::new(ErrorCode::BadToolOutput, format!("{}'s output does not match its schema: {why}", e.tool)).tool(&e.tool)),
        };
        super::decode(text, "output").map_err(|(field, message)| Error::new(ErrorCode::BadToolOutput, format!("{}: {field}: {message}", e.tool)).field(field).tool(&e.tool))
    }

    /// How many more calls this run may make.
    pub fn calls_left() -> u32 {
        host::calls_left()
    }

    /// The tools this skill may call (its allowed-tools).
    pub fn allowed() -> Vec<String> {
        host::allowed_tools()
    }
}
