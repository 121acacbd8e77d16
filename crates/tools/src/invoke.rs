//! The invocation pipeline: the one function every caller (CLI, skills, MCP, the controller) uses
//! to run a tool.
//!
//! `call` validates the arguments against the descriptor's schema (defaults applied first),
//! refuses run-path arguments that escape the run directory, renders the argv template (a value
//! is always exactly one argv element; no shell is ever involved), checks the executable against
//! the allowlist, runs the process in its own process group under the descriptor's timeout, and
//! captures stdout/stderr up to a cap (full sizes and digests are kept). A launch failure or a
//! timeout is a *result* in the [`Envelope`], not an error; a [`Refusal`] means nothing ran.
//! When the call ends, the whole process group is killed, so a tool leaves nothing running.

use std::io::Read;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use sha2::{Digest as _, Sha256};

use crate::effect::{self, Contract, EffectStamp, Intent, KeyRefusal, Meta, ORPHANED_DIR};
use crate::registry::{Invoke, Tool};
use agentic_backend::CallEnd;
use agentic_backend::protocol::Outcome;
use agentic_core::digest::{self, Sha256Hex};
use agentic_ledger::{CallRecord, Counter, EventKind, Ledger, now_us};
use agentic_objective::{Problem, field_path, preflight};

/// Arguments only the host sets: a call that names one is refused.
pub const RESERVED_ARGS: &[&str] = &[effect::META_ARG, crate::split::PART_DIR];

/// Default cap on captured bytes per stream.
pub const OUTPUT_CAP: usize = 64 * 1024;

/// Who is calling, on behalf of which generation and round, and within which bounds.
#[derive(Debug, Clone)]
pub struct CallContext {
    /// `cli`, `mcp`, `controller`, or `skill:NAME@sha256:...`.
    pub caller: String,
    pub generation: u64,
    pub round: u64,
    /// The run directory: the process's working directory and the bound for run-path arguments.
    pub run_dir: PathBuf,
    /// The objective's executable allowlist, when known.
    pub allowlist: Option<Vec<String>>,
    pub output_cap: usize,
    /// The run's episode guard (evaluation pool and holdout): a call whose episode-seed
    /// arguments would read either is refused.
    pub guard: Option<std::sync::Arc<crate::episode_args::Guard>>,
    /// Set by the caller to stop the call in flight (the process or worker is killed).
    pub cancel: Option<Cancel>,
    /// Where a Python tool's progress goes besides the terminal bar.
    pub progress: Option<ProgressSink>,
    /// Run a Python tool as a task on this Ray cluster instead of in the worker itself.
    pub ray: Option<agentic_backend::Ray>,
    /// Backend workers the call may use at once (a tool that declares `invoke.split` runs as
    /// that many parts); 1 outside a run, the objective's `executor.workers` under it.
    pub workers: usize,
    /// Where the call's idempotency key comes from; every call recorded in a run has one (a
    /// call outside any run has none and carries no key).
    pub effects: Option<crate::effect::Scope>,
    /// The run's suite, which every `"x-suite"` argument gets (`crate::suite_arg`).
    pub suite: Option<agentic_objective::suite::Suite>,
    /// The run's budget: a call between rounds (an effect scope of [`effect::Positions::Durable`])
    /// is refused when its episodes would pass `max_episodes`, or once `max_wall_time_s` is spent.
    pub budget: Option<agentic_objective::Budget>,
}

/// A flag a caller raises to stop a call in flight (an MCP `notifications/cancelled`): the
/// tool's process group, or the backend worker, is killed and the envelope says `cancelled`.
#[derive(Debug, Clone, Default)]
pub struct Cancel(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl Cancel {
    pub fn cancel(&self) {
        self.0.store(true, std::sync::atomic::Ordering::SeqCst);
    }
    pub fn is_cancelled(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::SeqCst)
    }
}

/// Receives a tool's progress reports (e.g. to forward them as MCP `notifications/progress`).
#[derive(Clone)]
pub struct ProgressSink(pub std::sync::Arc<dyn Fn(&agentic_backend::protocol::Progress) + Send + Sync>);

impl std::fmt::Debug for ProgressSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ProgressSink")
    }
}

/// One captured output stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stream {
    /// The first `output_cap` bytes, as (lossy) UTF-8.
    pub text: String,
    /// The full size of the stream.
    pub bytes: u64,
    /// sha256 of the full stream.
    pub digest: Sha256Hex,
    pub truncated: bool,
}

/// The result of a call that ran (or tried to): a failed launch and a timeout are results here.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Set once the call is recorded in a run's ledger.
    pub call_id: Option<u64>,
    pub tool: String,
    pub caller: String,
    pub generation: u64,
    pub round: u64,
    /// The arguments after defaults, as validated.
    pub args: Value,
    pub args_digest: Sha256Hex,
    pub argv: Vec<String>,
    pub started_us: u64,
    pub ended_us: u64,
    pub duration_ms: f64,
    pub exit_code: Option<i32>,
    /// The signal that ended the process, if one did.
    pub signal: Option<i32>,
    pub timed_out: bool,
    /// The caller cancelled the call; what ran was killed.
    #[serde(default)]
    pub cancelled: bool,
    pub launch_error: Option<String>,
    pub stdout: Stream,
    pub stderr: Stream,
    /// stdout parsed as JSON and checked against the output schema, when the tool declares one.
    pub output: Option<Value>,
    pub output_error: Option<String>,
    /// A Python tool's exception (`Kind: message`; the traceback is in stderr) or a worker crash.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The idempotency key the call carried, and whether the answer was a stored one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub effect: Option<EffectStamp>,
    /// For a call that ran between rounds, the episodes it named: recording it adds it (and its
    /// wall time) to the run's work between rounds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub between_rounds: Option<u64>,
}

impl Envelope {
    /// Exit 0, no timeout, no launch error, and (with an output schema) a conforming output.
    pub fn clean(&self) -> bool {
        self.exit_code == Some(0) && !self.timed_out && !self.cancelled && self.launch_error.is_none() && self.output_error.is_none() && self.error.is_none()
    }

    /// Why the call is not [`clean`](Envelope::clean), in one line (`None` when it is).
    pub fn failure(&self) -> Option<String> {
        if self.clean() {
            return None;
        }
        if self.cancelled {
            return Some("cancelled by the caller".into());
        }
        let why = self.error.clone().or(self.launch_error.clone()).or(self.output_error.clone());
        Some(why.unwrap_or_else(|| match (self.timed_out, self.exit_code, self.signal) {
            (true, _, _) => "timed out (killed)".into(),
            (false, Some(code), _) => format!("exited with status {code}"),
            (false, None, Some(signal)) => format!("killed by signal {signal}"),
            (false, None, None) => "ended without an exit status".into(),
        }))
    }
}

/// Why the host refused to run a call. Nothing was started.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error("no tool named {0:?} in the registry")]
    UnknownTool(String),
    #[error("tool {tool} is not invocable: {reason}")]
    NotInvocable { tool: String, reason: String },
    #[error("invalid arguments for {tool}: {}", problems.iter().map(|p| p.to_string()).collect::<Vec<_>>().join("; "))]
    InvalidArgs { tool: String, problems: Vec<Problem> },
    #[error("argument {arg} = {value:?} is outside the run directory {run_dir}")]
    PathEscape { arg: String, value: String, run_dir: PathBuf },
    #[error("tool {tool}: executable `{exe}` is not in allowed_executables")]
    NotAllowed { tool: String, exe: String },
    #[error("tool {tool}: {reason}")]
    /// Its episode seeds meet the evaluation pool or the acceptance holdout.
    EpisodeSeeds { tool: String, reason: String },
    #[error("tool {tool}: {refusal}")]
    /// Its idempotency key was used with other arguments, by a newer generation, or compensated.
    Key { tool: String, refusal: KeyRefusal },
    #[error("argument {arg} = {value:?} is under {ORPHANED_DIR}/: a compensated effect's product is never reused")]
    Orphaned { arg: String, value: String },
    #[error("tool {tool}: {reason}")]
    /// A call between rounds that the run's budget has no room for.
    Budget { tool: String, reason: String },
}

/// Validates, renders and runs one call (carrying no key). A tool that is not invocable (the
/// evaluator) is refused: only the host's own measurement runs it, through [`execute_for_host`].
pub fn call(tool: &Tool, args: &Value, ctx: &CallContext) -> Result<Envelope, Refusal> {
    let (args, _) = admitted(tool, args, ctx)?;
    let rendered = render_call(tool, &args, ctx)?;
    Ok(run_rendered(tool, &args, ctx, rendered, None))
}

/// The arguments of a call the host may run (an invocable tool, defaults applied, episode seeds
/// clear of the evaluation pool and the holdout), and the episodes they name.
fn admitted(tool: &Tool, args: &Value, ctx: &CallContext) -> Result<(Value, u64), Refusal> {
    let d = &tool.descriptor;
    if !d.invocable {
        return Err(Refusal::NotInvocable { tool: d.name.clone(), reason: d.reason.clone().unwrap_or_default() });
    }
    let (args, spans) = normalised(tool, args, ctx)?;
    let tasks = crate::episode_args::tasks_named(&args);
    if let Some(reason) = ctx.guard.as_ref().and_then(|g| g.refuses(tasks.as_deref(), &spans)) {
        return Err(Refusal::EpisodeSeeds { tool: d.name.clone(), reason });
    }
    // A call naming no task runs on every task of its suite (an `"x-suite"` tool's), or the run's.
    let on = match (&tasks, &ctx.suite, &ctx.guard) {
        (Some(t), ..) => t.len(),
        (None, Some(suite), _) if crate::suite_arg::takes_suite(&d.args_schema) => suite.tasks.len(),
        (None, _, Some(g)) => g.task_count(),
        (None, ..) => 1,
    };
    Ok((args, crate::episode_args::episodes(&spans, on)))
}

/// `args` with the schema's defaults applied and its episode-seed arguments in canonical form,
/// and the spans of seeds they name.
fn normalised(tool: &Tool, args: &Value, ctx: &CallContext) -> Result<(Value, Vec<crate::episode_args::Span>), Refusal> {
    let d = &tool.descriptor;
    // The host's own arguments: no caller may choose a key, a store or a part's folder.
    if let Some(name) = args.as_object().and_then(|a| a.keys().find(|k| RESERVED_ARGS.contains(&k.as_str()))) {
        return Err(Refusal::InvalidArgs { tool: d.name.clone(), problems: vec![Problem::new(format!("args.{name}"), "is reserved for the host".to_string())] });
    }
    let refused = |p| Refusal::InvalidArgs { tool: d.name.clone(), problems: vec![p] };
    let args = crate::suite_arg::fill(&d.args_schema, &with_defaults(&d.args_schema, args), ctx.suite.as_ref()).map_err(refused)?;
    crate::episode_args::normalise(&d.args_schema, &args).map_err(refused)
}

/// [`call`] without the invocability check, for the host's measurement only: `agentic-measure`
/// (`run_evaluator`) is its one caller, which the host's architecture test checks, so no CLI,
/// MCP or skill path can reach an evaluator descriptor.
pub fn execute_for_host(tool: &Tool, args: &Value, ctx: &CallContext) -> Result<Envelope, Refusal> {
    let args = normalised(tool, args, ctx)?.0;
    let rendered = render_call(tool, &args, ctx)?;
    Ok(run_rendered(tool, &args, ctx, rendered, None))
}

/// [`call`] under an explicit key (its fingerprint taken from the arguments after defaults, as
/// for every key), with no ledger: how the conformance suite drives a backend's side of the
/// contract directly.
pub fn call_with_key(tool: &Tool, args: &Value, ctx: &CallContext, meta: &Meta) -> Result<Envelope, Refusal> {
    let (args, _) = admitted(tool, args, ctx)?;
    let rendered = render_call(tool, &args, ctx)?;
    let meta = Meta { fingerprint: digest::canonical_sha256(&args).into(), ..meta.clone() };
    Ok(run_rendered(tool, &args, ctx, rendered, Some(&meta)))
}

/// A call ready to run: a Python entry point with its resolved arguments, or an argv.
enum Rendered {
    Python { entry: String, resolved: Map<String, Value> },
    Argv(Vec<String>),
}

/// Validates and renders arguments [`normalised`] already prepared: run-path arguments resolved
/// inside the run directory (and never under `orphaned/`), the argv checked against the allowlist.
fn render_call(tool: &Tool, args: &Value, ctx: &CallContext) -> Result<Rendered, Refusal> {
    let d = &tool.descriptor;
    let problems: Vec<Problem> = tool.args_validator.iter_errors(args).map(|e| Problem::new(arg_field(e.instance_path().as_str()), e.to_string())).collect();
    if !problems.is_empty() {
        return Err(Refusal::InvalidArgs { tool: d.name.clone(), problems });
    }
    let mut values: Map<String, Value> = args.as_object().cloned().unwrap_or_default();
    let root = preflight::normalize(&ctx.run_dir);
    for name in tool.run_path_args() {
        let resolve = |v: &str| {
            // An empty value names no path (a fresh start, not the run directory itself).
            if v.is_empty() {
                return Ok(Value::String(String::new()));
            }
            let resolved = preflight::normalize(&ctx.run_dir.join(v));
            if !resolved.starts_with(&root) {
                return Err(Refusal::PathEscape { arg: name.clone(), value: v.to_string(), run_dir: ctx.run_dir.clone() });
            }
            if resolved.starts_with(root.join(ORPHANED_DIR)) {
                return Err(Refusal::Orphaned { arg: name.clone(), value: v.to_string() });
            }
            Ok(Value::String(resolved.to_string_lossy().into_owned()))
        };
        let resolved = match values.get(&name) {
            Some(Value::String(v)) => resolve(v)?,
            Some(Value::Array(items)) => Value::Array(items.iter().map(|i| i.as_str().map_or_else(|| Ok(i.clone()), resolve)).collect::<Result<_, _>>()?),
            _ => continue,
        };
        values.insert(name, resolved);
    }
    let template = match &d.invoke {
        Invoke::Argv { argv } => argv.clone(),
        Invoke::Python { python, .. } => return Ok(Rendered::Python { entry: python.clone(), resolved: values }),
    };
    values.insert(crate::registry::TOOL_DIR.to_string(), Value::String(tool.dir().to_string_lossy().into_owned()));
    let argv = render(&template, &values).map_err(|p| Refusal::InvalidArgs { tool: d.name.clone(), problems: vec![p] })?;
    if let Some(allow) = &ctx.allowlist
        && !allow.iter().any(|a| a == &argv[0])
    {
        return Err(Refusal::NotAllowed { tool: d.name.clone(), exe: argv[0].clone() });
    }
    Ok(Rendered::Argv(argv))
}

/// Runs a rendered call; a keyed one carries `meta` (a Python tool gets it as `_effect`, an argv
/// tool as `AGENTIC_EFFECT_*` environment variables).
fn run_rendered(tool: &Tool, args: &Value, ctx: &CallContext, rendered: Rendered, meta: Option<&Meta>) -> Envelope {
    match rendered {
        Rendered::Python { entry, mut resolved } => {
            if let Some(m) = meta {
                resolved.insert(effect::META_ARG.to_string(), serde_json::to_value(m).expect("a key serialises"));
            }
            run_python(tool, args, ctx, &entry, &Value::Object(resolved), meta)
        }
        Rendered::Argv(argv) => run(tool, args, ctx, argv, meta),
    }
}

/// Applies the top-level `default`s of an object schema to missing keys.
fn with_defaults(schema: &Value, args: &Value) -> Value {
    let Value::Object(given) = args else { return args.clone() };
    let mut out = given.clone();
    if let Some(props) = schema.get("properties").and_then(Value::as_object) {
        for (k, p) in props {
            if let (false, Some(default)) = (out.contains_key(k), p.get("default")) {
                out.insert(k.clone(), default.clone());
            }
        }
    }
    Value::Object(out)
}

fn arg_field(pointer: &str) -> String {
    let f = field_path(pointer);
    if f == "(root)" { "args".into() } else { format!("args.{f}") }
}

/// Renders each template element; a placeholder's value never splits into several elements.
fn render(template: &[String], values: &Map<String, Value>) -> Result<Vec<String>, Problem> {
    template
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let names = preflight::placeholder_names(t).map_err(|m| Problem::new(format!("invoke.argv[{i}]"), m))?;
            let mut pairs = Vec::new();
            for n in &names {
                let v = values.get(n).ok_or_else(|| Problem::new(format!("args.{n}"), format!("required by the command template ({t:?}); give it or declare a default")))?;
                pairs.push((
                    n.as_str(),
                    match v {
                        Value::String(s) => s.clone(),
                        Value::Null => String::new(),
                        other => other.to_string(),
                    },
                ));
            }
            let refs: Vec<(&str, &str)> = pairs.iter().map(|(n, v)| (*n, v.as_str())).collect();
            preflight::render(t, &refs).map_err(|m| Problem::new(format!("invoke.argv[{i}]"), m))
        })
        .collect()
}

fn empty_stream() -> Stream {
    Stream { text: String::new(), bytes: 0, digest: digest::sha256(b""), truncated: false }
}

fn base_envelope(tool: &Tool, args: &Value, ctx: &CallContext, argv: Vec<String>, started_us: u64) -> Envelope {
    Envelope {
        call_id: None,
        tool: tool.name().to_string(),
        caller: ctx.caller.clone(),
        generation: ctx.generation,
        round: ctx.round,
        args: args.clone(),
        args_digest: digest::canonical_sha256(args),
        argv,
        started_us,
        ended_us: started_us,
        duration_ms: 0.0,
        exit_code: None,
        signal: None,
        timed_out: false,
        cancelled: false,
        launch_error: None,
        stdout: empty_stream(),
        stderr: empty_stream(),
        output: None,
        output_error: None,
        error: None,
        effect: None,
        between_rounds: None,
    }
}

fn not_launched(tool: &Tool, args: &Value, ctx: &CallContext, argv: Vec<String>, started_us: u64, error: String) -> Envelope {
    let mut e = base_envelope(tool, args, ctx, argv, started_us);
    e.ended_us = now_us();
    e.launch_error = Some(error);
    e
}

fn run(tool: &Tool, args: &Value, ctx: &CallContext, argv: Vec<String>, meta: Option<&Meta>) -> Envelope {
    let started_us = now_us();
    let started = Instant::now();
    let mut cmd = Command::new(&argv[0]);
    cmd.args(&argv[1..]).current_dir(&ctx.run_dir).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).process_group(0);
    // The tool dies with the host (a kill of the host must not leave it writing what a resume
    // sets aside); the calling thread waits for the call, so the signal cannot fire early.
    // SAFETY: prctl only changes this child's death signal, between fork and exec.
    unsafe {
        cmd.pre_exec(|| if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) });
    }
    if let Some(m) = meta {
        cmd.env("AGENTIC_EFFECT_KEY", &m.key).env("AGENTIC_EFFECT_FINGERPRINT", &m.fingerprint).env("AGENTIC_EFFECT_GENERATION", m.generation.to_string()).env("AGENTIC_EFFECT_STORE", &m.store);
    }
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => {
            let msg = format!("cannot start `{}`: {e}", argv[0]);
            return not_launched(tool, args, ctx, argv, started_us, msg);
        }
    };
    let pgid = child.id() as i32;
    let cap = ctx.output_cap;
    let out = capture(child.stdout.take().expect("piped"), cap);
    let err = capture(child.stderr.take().expect("piped"), cap);
    let (tx, rx) = std::sync::mpsc::channel();
    let waiter = std::thread::spawn(move || {
        let status = child.wait();
        let _ = tx.send(());
        status
    });
    let deadline = Instant::now() + Duration::from_secs_f64(tool.descriptor.timeout_s);
    let (timed_out, cancelled) = loop {
        match rx.recv_timeout(deadline.saturating_duration_since(Instant::now()).min(agentic_backend::STOP_POLL)) {
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if ctx.stopped() => break (false, true),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if Instant::now() >= deadline => break (true, false),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            _ => break (false, false),
        }
    };
    // Kill the whole group: on timeout or cancel to stop the tool, afterwards to reap anything it left.
    kill_group(pgid);
    let status = waiter.join().expect("waiter thread");
    let stdout = out.join().expect("stdout reader");
    let stderr = err.join().expect("stderr reader");
    let mut e = base_envelope(tool, args, ctx, argv, started_us);
    e.ended_us = now_us();
    e.duration_ms = started.elapsed().as_secs_f64() * 1e3;
    e.timed_out = timed_out;
    e.cancelled = cancelled;
    match status {
        Ok(s) => {
            e.exit_code = s.code();
            e.signal = s.signal();
        }
        Err(err) => e.launch_error = Some(format!("waiting for the process failed: {err}")),
    }
    if let Some(v) = &tool.output_validator
        && !timed_out
        && !cancelled
    {
        match parse_output(&stdout, v) {
            Ok(value) => e.output = Some(value),
            Err(msg) => e.output_error = Some(msg),
        }
    }
    e.stdout = stdout;
    e.stderr = stderr;
    e
}

/// Runs a Python entry point in the backend worker. The function's return value plays the part
/// of stdout (checked against the output schema like any tool's); an exception becomes exit
/// code 1 with its traceback in stderr and `error`; a worker crash keeps its exit code or
/// signal; a timeout kills the worker. Progress is drawn on stderr when it is a terminal.
fn run_python(tool: &Tool, args: &Value, ctx: &CallContext, entry: &str, resolved: &Value, meta: Option<&Meta>) -> Envelope {
    let started_us = now_us();
    let config = tool.worker_config().expect("python tools have a worker config");
    let bar = indicatif::ProgressBar::new(0).with_style(indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}").expect("valid template")).with_prefix(tool.name().to_string());
    let mut on_progress = |p: &agentic_backend::protocol::Progress| {
        bar.set_length(p.total);
        bar.set_position(p.done);
        bar.set_message(p.message.clone());
        if let Some(sink) = &ctx.progress {
            (sink.0)(p);
        }
    };
    let timeout = Duration::from_secs_f64(tool.descriptor.timeout_s);
    let mut argv = vec![format!("python:{entry}")];
    let parts = match crate::split::parts(tool, resolved, ctx.workers, &ctx.run_dir) {
        Ok(parts) => parts,
        Err(e) => {
            let mut env = base_envelope(tool, args, ctx, argv, started_us);
            env.launch_error = Some(format!("cannot make the parts' folders under {}: {e}", ctx.run_dir.display()));
            return env;
        }
    };
    let finished = match (&ctx.ray, &parts) {
        (Some(ray), _) => agentic_backend::call(
            &config,
            agentic_backend::RAY_DRIVER,
            &ray.wrap(&config, entry, resolved, &ctx.run_dir),
            &ctx.run_dir,
            timeout,
            &mut agentic_backend::Hooks { on_progress: &mut on_progress, stop: &|| ctx.stopped() },
        ),
        (None, Some(parts)) => {
            argv.push(format!("split: {} parts over {}, merged by {}", parts.args.len(), parts.split.over, parts.split.merge));
            crate::split::run(&config, entry, parts, &ctx.run_dir, timeout, &mut on_progress, &|| ctx.stopped())
        }
        (None, None) => agentic_backend::call(&config, entry, resolved, &ctx.run_dir, timeout, &mut agentic_backend::Hooks { on_progress: &mut on_progress, stop: &|| ctx.stopped() }),
    };
    drop(parts);
    bar.finish_and_clear();
    let mut e = base_envelope(tool, args, ctx, argv, started_us);
    e.ended_us = now_us();
    e.duration_ms = finished.elapsed.as_secs_f64() * 1e3;
    let mut stderr = finished.stderr;
    let mut stdout = Vec::new();
    match finished.end {
        CallEnd::Answered(Outcome::Ok(mut value)) => {
            e.exit_code = Some(0);
            let replayed = effect::take_replay_marker(&mut value);
            e.effect = meta.map(|m| EffectStamp { key: m.key.clone(), position: 0, contract: Contract::Keyed, replayed });
            stdout = serde_json::to_vec(&value).expect("values serialise");
        }
        CallEnd::Answered(Outcome::Exception { kind, message, traceback }) => {
            e.exit_code = Some(1);
            e.error = Some(format!("{kind}: {message}"));
            stderr.extend_from_slice(traceback.as_bytes());
        }
        CallEnd::Answered(Outcome::BadRequest(reason)) => e.launch_error = Some(reason),
        CallEnd::TimedOut => e.timed_out = true,
        CallEnd::Cancelled => e.cancelled = true,
        CallEnd::Crashed { exit_code, signal, reason } => {
            e.exit_code = exit_code;
            e.signal = signal;
            e.error = Some(format!("backend worker crashed: {reason}"));
        }
    }
    e.stdout = stream_of(&stdout, ctx.output_cap);
    e.stderr = stream_of(&stderr, ctx.output_cap);
    if let Some(v) = &tool.output_validator
        && e.exit_code == Some(0)
    {
        match parse_output(&e.stdout, v) {
            Ok(value) => e.output = Some(value),
            Err(msg) => e.output_error = Some(msg),
        }
    } else if e.exit_code == Some(0) {
        e.output = serde_json::from_slice(&stdout).ok();
    }
    e
}

fn stream_of(bytes: &[u8], cap: usize) -> Stream {
    let kept = &bytes[..bytes.len().min(cap)];
    Stream { text: String::from_utf8_lossy(kept).into_owned(), bytes: bytes.len() as u64, digest: digest::sha256(bytes), truncated: kept.len() < bytes.len() }
}

fn parse_output(stdout: &Stream, validator: &jsonschema::Validator) -> Result<Value, String> {
    if stdout.truncated {
        return Err(format!("stdout was truncated at {} of {} bytes; output not parsed", stdout.text.len(), stdout.bytes));
    }
    let value: Value = serde_json::from_str(stdout.text.trim()).map_err(|e| format!("stdout is not one JSON document: {e}"))?;
    let problems: Vec<String> = validator.iter_errors(&value).map(|e| format!("{}: {e}", field_path(e.instance_path().as_str()))).collect();
    if problems.is_empty() { Ok(value) } else { Err(format!("output does not match output_schema: {}", problems.join("; "))) }
}

fn kill_group(pgid: i32) {
    // SAFETY: killpg only sends a signal; a group that no longer exists yields ESRCH, ignored.
    unsafe {
        libc::killpg(pgid, libc::SIGKILL);
    }
}

/// Reads a stream to its end on a thread, keeping the first `cap` bytes and hashing all of it.
fn capture(mut r: impl Read + Send + 'static, cap: usize) -> std::thread::JoinHandle<Stream> {
    std::thread::spawn(move || {
        let mut kept = Vec::new();
        let mut hasher = Sha256::new();
        let mut total = 0u64;
        let mut buf = [0u8; 8192];
        loop {
            match r.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    hasher.update(&buf[..n]);
                    total += n as u64;
                    let room = cap.saturating_sub(kept.len());
                    kept.extend_from_slice(&buf[..n.min(room)]);
                }
            }
        }
        Stream { text: String::from_utf8_lossy(&kept).into_owned(), bytes: total, digest: digest::finish(hasher.finalize().into()), truncated: total as usize > kept.len() }
    })
}

/// [`call`], with its outcome recorded in `ledger` when there is one: an envelope as a call
/// record, a refusal as a `tool_call_refused` event. Under an effect scope the call carries an
/// idempotency key: its intent is durable before it runs ([`effect::intend`]), a keyed tool's
/// backend gets the key, a guarded tool's finished call is replayed from the ledger, and a clean
/// call's record is the key's receipt. The outer error is a failure to record.
pub fn call_recorded(tool: &Tool, args: &Value, ctx: &CallContext, ledger: Option<&Ledger>) -> agentic_ledger::Result<Result<Envelope, Refusal>> {
    let prepared = admitted(tool, args, ctx).and_then(|(args, episodes)| Ok((render_call(tool, &args, ctx)?, args, episodes)));
    let (rendered, args, episodes) = match prepared {
        Ok(p) => p,
        Err(refusal) => return refused(ledger, ctx, tool, refusal),
    };
    // Work asked for between rounds counts against the run's budget, and is refused past it;
    // its episodes are reserved while it runs, so concurrent calls cannot pass it together.
    let between_rounds = ctx.effects.as_ref().is_some_and(|s| matches!(s.positions, effect::Positions::Durable));
    let _reserved = match (ledger, &ctx.budget) {
        (Some(l), Some(budget)) if between_rounds => match l.reserve_outside(episodes, |used, state| over_budget(budget, used, episodes, state.created_at_us))? {
            Ok(r) => Some(r),
            Err(reason) => return refused(ledger, ctx, tool, Refusal::Budget { tool: tool.name().to_string(), reason }),
        },
        _ => None,
    };
    let (Some(l), Some(scope)) = (ledger, &ctx.effects) else {
        let mut envelope = run_rendered(tool, &args, ctx, rendered, None);
        if let Some(l) = ledger {
            record(l, &mut envelope, &tool.descriptor.effects)?;
        }
        return Ok(Ok(envelope));
    };
    let d = &tool.descriptor;
    let fingerprint = digest::canonical_sha256(&args);
    let call = effect::Call { tool: &d.name, effects: &d.effects, caller: &ctx.caller, round: ctx.round, generation: ctx.generation, fingerprint: &fingerprint, args: &args };
    let mut envelope = match effect::intend(l, scope, &call)? {
        Err(refusal) => return refused(ledger, ctx, tool, Refusal::Key { tool: d.name.clone(), refusal }),
        Ok(Intent::Replay { stamp, stored }) => replayed(tool, &args, ctx, stamp, &stored),
        Ok(Intent::Run { meta, stamp, set_aside }) => {
            if !set_aside.is_empty() {
                let moved = effect::set_aside(&ctx.run_dir, &meta.key, &set_aside).map_err(agentic_ledger::LedgerError::storage)?;
                l.write(ctx.generation, |w| {
                    let kind = EventKind::EffectCompensated { key: meta.key.clone(), tool: d.name.clone(), moved: moved.clone(), reason: "an interrupted call left it; the call runs again".into() };
                    w.append(ctx.round, kind).map(|_| ())
                })?;
            }
            let keyed = (d.effects.contract == Contract::Keyed).then_some(&meta);
            let mut envelope = run_rendered(tool, &args, ctx, rendered, keyed);
            let replayed = envelope.effect.as_ref().is_some_and(|e| e.replayed);
            envelope.effect = Some(EffectStamp { replayed, ..stamp });
            envelope.between_rounds = between_rounds.then_some(episodes);
            envelope
        }
    };
    record(l, &mut envelope, &d.effects)?;
    Ok(Ok(envelope))
}

/// Why a call between rounds naming `episodes` must not run under `budget`, given the episodes
/// `used` so far (evaluations, earlier calls between rounds, running ones) and when the run
/// started, if it must not: it would pass `max_episodes`, or `max_wall_time_s` has passed.
fn over_budget(budget: &agentic_objective::Budget, used: u64, episodes: u64, started_us: u64) -> Option<String> {
    if let Some(max) = budget.max_episodes
        && used.saturating_add(episodes) > max
    {
        return Some(format!("its {episodes} episode(s) would take the run past budget.max_episodes = {max} ({used} used by evaluations and calls between rounds)"));
    }
    let elapsed = now_us().saturating_sub(started_us) as f64 / 1e6;
    budget.max_wall_time_s.filter(|max| elapsed >= *max).map(|max| format!("budget.max_wall_time_s = {max} is spent ({elapsed:.0} s since the run started)"))
}

/// Records `refusal` when there is a ledger, and returns it as the call's outcome.
fn refused(ledger: Option<&Ledger>, ctx: &CallContext, tool: &Tool, refusal: Refusal) -> agentic_ledger::Result<Result<Envelope, Refusal>> {
    if let Some(l) = ledger {
        record_refusal(l, ctx, tool.name(), &refusal)?;
    }
    Ok(Err(refusal))
}

/// The envelope of a guarded tool's finished call, from what the host stored at its receipt.
fn replayed(tool: &Tool, args: &Value, ctx: &CallContext, stamp: EffectStamp, stored: &Value) -> Envelope {
    let mut e = base_envelope(tool, args, ctx, vec![format!("replayed: {}", stamp.key)], now_us());
    e.exit_code = Some(0);
    e.stdout = stream_of(stored.get("stdout").and_then(Value::as_str).unwrap_or_default().as_bytes(), ctx.output_cap);
    e.output = stored.get("output").filter(|o| !o.is_null()).cloned();
    e.effect = Some(stamp);
    e
}

/// Appends the call to the run's call log (record + event, one transaction) and sets `call_id`;
/// a clean call that carried a key is that key's receipt, with the products it made (`effects`).
pub fn record(ledger: &Ledger, envelope: &mut Envelope, effects: &effect::Effects) -> agentic_ledger::Result<u64> {
    let receipt = envelope.effect.as_ref().filter(|_| envelope.clean()).map(|stamp| {
        let products = effect::products(effects, &envelope.args, envelope.output.as_ref(), ledger.run_dir());
        let stored = (stamp.contract == Contract::Guarded).then(|| serde_json::json!({ "stdout": envelope.stdout.text, "output": envelope.output }));
        (stamp.key.clone(), products, stored)
    });
    let id = ledger.write(envelope.generation, |w| {
        let id = w.next(Counter::Call)?;
        w.put_call(&CallRecord {
            call_id: id,
            tool: envelope.tool.clone(),
            caller: envelope.caller.clone(),
            generation: envelope.generation,
            round: envelope.round,
            args_digest: envelope.args_digest.clone(),
            argv: envelope.argv.clone(),
            started_us: envelope.started_us,
            ended_us: envelope.ended_us,
            exit_code: envelope.exit_code,
            timed_out: envelope.timed_out,
            cancelled: envelope.cancelled,
            launch_error: envelope.launch_error.clone(),
            stdout_digest: envelope.stdout.digest.clone(),
            stderr_digest: envelope.stderr.digest.clone(),
            clean: Some(envelope.clean()),
            effect: envelope.effect.clone(),
        })?;
        if let Some((key, products, stored)) = &receipt {
            effect::receipt(w, key, id, products.clone(), stored.clone())?;
        }
        if let Some(episodes) = envelope.between_rounds {
            w.add_outside(episodes, envelope.duration_ms as u64)?;
        }
        w.append(envelope.round, EventKind::ToolCalled { call: id, tool: envelope.tool.clone(), caller: envelope.caller.clone(), clean: envelope.clean() })?;
        Ok(id)
    })?;
    envelope.call_id = Some(id);
    Ok(id)
}

/// Logs a refused call (nothing ran) in the run's ledger.
pub fn record_refusal(ledger: &Ledger, ctx: &CallContext, tool: &str, refusal: &Refusal) -> agentic_ledger::Result<()> {
    ledger.write(ctx.generation, |w| w.append(ctx.round, EventKind::ToolCallRefused { tool: tool.to_string(), caller: ctx.caller.clone(), reason: refusal.to_string() }).map(|_| ()))
}

/// The working directory for calls made outside any run (`tools call` without `--run`).
pub fn scratch_run_dir() -> std::io::Result<tempfile::TempDir> {
    tempfile::Builder::new().prefix("agentic-robot-call-").tempdir()
}

impl CallContext {
    /// A context for a call from `caller` into `run_dir`, outside any controller generation.
    pub fn new(caller: &str, run_dir: &Path) -> Self {
        CallContext {
            caller: caller.to_string(),
            generation: 0,
            round: 0,
            run_dir: run_dir.to_path_buf(),
            allowlist: None,
            output_cap: OUTPUT_CAP,
            guard: None,
            cancel: None,
            progress: None,
            ray: None,
            workers: 1,
            effects: None,
            suite: None,
            budget: None,
        }
    }

    /// Whether the caller has cancelled this call.
    pub fn stopped(&self) -> bool {
        self.cancel.as_ref().is_some_and(Cancel::is_cancelled)
    }

    /// Binds a person's or an agent's call (CLI, MCP) to the run `ledger` holds: its current
    /// generation and round, and a fresh key position per call ([`effect::Scope::durable`]).
    pub fn requested_in(mut self, ledger: &Ledger) -> agentic_ledger::Result<Self> {
        let state = ledger.state()?;
        self.generation = ledger.high_water(Counter::Generation)?;
        self.round = state.round.round;
        self.effects = Some(effect::Scope::durable(&state.run_id));
        Ok(self)
    }

    /// Binds the call to a run's objective: its executable allowlist and its holdout guard.
    pub fn under(mut self, objective: &agentic_objective::Objective) -> Self {
        self.allowlist = Some(objective.allowed_executables.clone());
        self.guard = Some(std::sync::Arc::new(crate::episode_args::Guard::of(objective)));
        self.workers = objective.executor.workers();
        self.suite = objective.suite_spec();
        self.budget = Some(objective.budget.clone());
        self
    }
}
