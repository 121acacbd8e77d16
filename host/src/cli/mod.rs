//! The `agentic-robot` command line. Results go to stdout (JSON behind `--json`, which every
//! command takes), diagnostics and errors to stderr (and, under `--json`, the error as a JSON
//! object on stdout too). A run is named the same way everywhere: as the first argument where
//! it is what the command acts on, or as `--run RUN` (every command that takes a run accepts the
//! flag); an objective likewise, or `--objective OBJECTIVE`. The exit status says what happened
//! ([`code`]). Each command family with options of its own has a submodule here, so no domain
//! module depends on the command line.

pub mod compare;
pub mod export;
pub mod gate;
pub mod measure;
pub mod scaffold;
pub mod skill;
pub mod tools;

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::{CommandFactory, Parser, Subcommand};
use serde_json::json;

use crate::campaign::{self, Outcome, RunOptions};
use agentic_engine::replay;
use agentic_engine::round::Halt;
use agentic_ledger::{Ledger, LedgerError};
use agentic_objective::{self as objective, ObjectiveError};

/// The process's exit status, for scripts: what happened, not only whether something failed.
pub mod code {
    /// Done; for `run` and `resume`, the champion met the target (or the run paused as asked).
    pub const OK: i32 = 0;
    /// Problems found: an invalid objective, a replay violation, a failed verify, a tool that
    /// failed, a run that could not go on.
    pub const PROBLEMS: i32 = 1;
    /// Input that cannot be read or parsed (a flag's JSON, a missing run or folder).
    pub const BAD_INPUT: i32 = 2;
    /// The run halted (its objective changed) or another controller holds it.
    pub const HALTED: i32 = 3;
    /// The run needs a person: no round the controller may run.
    pub const NEEDS_PERSON: i32 = 4;
    /// The run exited on its budget (rounds, episodes or wall time) without meeting the target.
    pub const BUDGET_SPENT: i32 = 5;
    /// Interrupted (Ctrl-C, SIGTERM); every committed phase is durable, `resume` continues.
    pub const INTERRUPTED: i32 = 130;
}

const EXIT_CODES: &str = "Exit status: 0 done (run, resume: the target was met, or paused as asked); 1 problems found (invalid objective, replay violation, failed verify, failed tool); 2 bad input; 3 the run halted (objective changed) or is locked; 4 the run needs a person; 5 the run exited on its budget without meeting the target; 130 interrupted (resume continues).";

#[derive(Parser, Debug)]
#[command(name = "agentic-robot", version, about = "Unattended, evidence-gated robot-policy improvement", after_help = EXIT_CODES)]
pub struct Cli {
    /// Print the result as JSON (errors too, as {"ok": false, "error": ...} on stdout).
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: Command,
}

/// A run folder, as the first argument or as `--run RUN`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArg {
    /// The run folder (an objective's `run_dir`).
    #[arg(value_name = "RUN", required_unless_present = "run_flag")]
    run: Option<PathBuf>,
    /// The run folder, as a flag (the same as the first argument).
    #[arg(long = "run", id = "run_flag", value_name = "RUN", conflicts_with = "run")]
    run_flag: Option<PathBuf>,
}

impl RunArg {
    pub fn path(&self) -> PathBuf {
        self.run.clone().or_else(|| self.run_flag.clone()).unwrap_or_default()
    }
}

/// An objective file, as the first argument or as `--objective OBJECTIVE`.
#[derive(clap::Args, Debug, Clone)]
pub struct ObjectiveArg {
    /// The objective file (YAML or JSON).
    #[arg(value_name = "OBJECTIVE", required_unless_present = "objective_flag")]
    objective: Option<PathBuf>,
    /// The objective file, as a flag (the same as the first argument).
    #[arg(long = "objective", id = "objective_flag", value_name = "OBJECTIVE", conflicts_with = "objective")]
    objective_flag: Option<PathBuf>,
}

impl ObjectiveArg {
    pub fn path(&self) -> PathBuf {
        self.objective.clone().or_else(|| self.objective_flag.clone()).unwrap_or_default()
    }
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Check an objective file: every problem with its field path (exit 1), or OK and its sha256.
    Validate {
        #[command(flatten)]
        objective: ObjectiveArg,
    },
    /// Write a commented example objective; never overwrites.
    Init {
        /// Where to write it (`.yaml` or `.json`).
        objective: PathBuf,
    },
    /// Start a run from an objective and drive it to its exit condition. The run goes in the
    /// objective's `run_dir`; once the run there has exited, a new run goes beside it
    /// (`RUN_DIR-2`, ...). A run that has not exited is never replaced or passed over: `run`
    /// refuses and names the `resume` command that continues it.
    Run {
        #[command(flatten)]
        objective: ObjectiveArg,
        /// Create the run in this folder instead (it must hold no run).
        #[arg(long, value_name = "RUN")]
        run: Option<PathBuf>,
        /// Create the run (its ledger, bound to the objective) and start no controller: a run an
        /// LLM agent drives over MCP (`agentic-robot mcp RUN`).
        #[arg(long)]
        no_start: bool,
        #[command(flatten)]
        opts: DriveArgs,
    },
    /// Continue an interrupted run: complete the first missing phase, then go on.
    Resume {
        #[command(flatten)]
        run: RunArg,
        #[command(flatten)]
        opts: DriveArgs,
    },
    /// Print a run's id, objective digest, round, phase, champion and stagnation counter.
    Status {
        #[command(flatten)]
        run: RunArg,
    },
    /// List every run of an objective (the run folders beside its `run_dir` that it created),
    /// oldest first, with its status and champion.
    Runs {
        #[command(flatten)]
        objective: ObjectiveArg,
    },
    /// Compare runs: each champion with its interval, the champion curves overlaid (an HTML
    /// page), and, where two champions were measured on the same episodes, McNemar's paired test.
    Compare(compare::CompareArgs),
    /// Export a run: its ledger as JSON lines (the default), or logged to MLflow.
    Export(export::ExportArgs),
    /// Re-check every recorded invariant of a run's ledger (a pure function of the ledger).
    Replay {
        #[command(flatten)]
        run: RunArg,
    },
    /// Re-derive every measurement from the run's artifacts and check every signature.
    Verify {
        #[command(flatten)]
        run: RunArg,
        /// The descriptor folder of a registry evaluator (default: the objective's `tools`).
        #[arg(long)]
        tools: Option<PathBuf>,
    },
    /// Serve a run to an LLM agent over MCP (stdio): its tools, skills and round transaction.
    Mcp {
        #[command(flatten)]
        run: RunArg,
    },
    /// Write RUN/report.html (self-contained, plots inline) and RUN/report.md; print their paths.
    Report {
        #[command(flatten)]
        run: RunArg,
        /// Write them into this folder instead of the run's.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Measure a checkpoint the way the host does: the objective's evaluator on its episodes.
    Measure(measure::MeasureArgs),
    /// The skill library: list, show, check, build, test.
    #[command(subcommand)]
    Skill(skill::SkillCommand),
    /// The tool registry: list, show, call, quality, check.
    #[command(subcommand)]
    Tools(tools::ToolsCommand),
    /// The promotion gate's statistics: compare, mcnemar, wilson, eprocess, study.
    #[command(subcommand)]
    Gate(gate::GateCommand),
    /// Print a shell completion script (`source <(agentic-robot completions bash)`).
    Completions {
        /// bash, zsh, fish, elvish or powershell.
        shell: clap_complete::Shell,
    },
    /// Serve Python backend calls over stdio (started by the host itself; not for people).
    #[command(hide = true)]
    BackendWorker {
        /// The folder holding the backend package (prepended to sys.path).
        #[arg(long)]
        python_path: PathBuf,
        /// A venv whose site-packages the embedded interpreter adds.
        #[arg(long)]
        venv: Option<PathBuf>,
    },
    /// Measure the host (prints numbers; see `bench --help`).
    #[command(subcommand)]
    Bench(crate::bench::BenchCommand),
}

#[derive(clap::Args, Debug)]
struct DriveArgs {
    /// Stop, resumably, after this many phases (recovery drills, benchmarks).
    #[arg(long, hide = true)]
    max_phases: Option<u64>,
    /// No round headers, look lines or per-round summary lines.
    #[arg(long)]
    quiet: bool,
}

impl DriveArgs {
    fn options(&self, json: bool) -> RunOptions {
        RunOptions { max_phases: self.max_phases, quiet: self.quiet || json }
    }
}

/// Parses arguments, runs the command, prints errors to stderr (and as JSON on stdout under
/// `--json`); returns the exit status ([`code`]).
pub fn main() -> i32 {
    tracing_subscriber::fmt().with_writer(std::io::stderr).with_env_filter(tracing_subscriber::EnvFilter::from_env("AGENTIC_ROBOT_LOG")).init();
    let json_wanted = std::env::args().any(|a| a == "--json");
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version are answers, not errors; a usage error is bad input (exit 2).
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) if json_wanted => {
            let message = e.to_string();
            println!("{}", json!({ "ok": false, "error": { "message": message.trim(), "exit_code": code::BAD_INPUT } }));
            e.exit()
        }
        Err(e) => e.exit(),
    };
    if only_prints(&cli.command) {
        // `status RUN | head -1`: a reader whose pipe closes ends quietly, like any Unix tool.
        // (Commands that drive backend workers keep SIGPIPE ignored: a worker that dies while
        // the host writes to it is an error the host handles, never the host's death.)
        // SAFETY: restores the default disposition of one signal before any thread starts.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let json = cli.json;
    match dispatch(cli.command, json) {
        Ok(code) => code,
        Err(e) => {
            let status = exit_code(&e);
            eprintln!("error: {e:#}");
            if json {
                println!("{}", json!({ "ok": false, "error": { "message": format!("{e:#}"), "exit_code": status } }));
            }
            status
        }
    }
}

/// What the interrupt handler prints: set once, before the handler is installed, so the handler
/// only reads initialised bytes.
static INTERRUPT_MESSAGE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();

/// Ctrl-C (or SIGTERM) while driving the run at `run_dir`: every committed phase is already
/// durable, so the process only says how to continue (with the run's real path) and exits 130;
/// the backend worker dies with it.
fn on_interrupt_say_resume(run_dir: &Path) {
    let run_dir = std::path::absolute(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    let message = format!("\ninterrupted: the run stops at its last durable phase; continue it with `agentic-robot resume {}`\n", run_dir.display());
    let _ = INTERRUPT_MESSAGE.set(message.into_bytes());
    extern "C" fn handler(_: libc::c_int) {
        let message = INTERRUPT_MESSAGE.get().map_or(&[][..], Vec::as_slice);
        // SAFETY: write(2) and _exit(2) are async-signal-safe; the message was set before the
        // handler was installed and is never changed.
        unsafe {
            libc::write(2, message.as_ptr().cast(), message.len());
            libc::_exit(130);
        }
    }
    // SAFETY: installs an async-signal-safe handler for two signals of this process.
    unsafe {
        libc::signal(libc::SIGINT, handler as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, handler as *const () as libc::sighandler_t);
    }
}

/// Whether a command only reads and prints (no backend worker, no ledger write).
fn only_prints(command: &Command) -> bool {
    matches!(
        command,
        Command::Validate { .. }
            | Command::Status { .. }
            | Command::Runs { .. }
            | Command::Compare(_)
            | Command::Replay { .. }
            | Command::Verify { .. }
            | Command::Gate(_)
            | Command::Completions { .. }
    ) || matches!(command, Command::Export(e) if !e.to_mlflow())
        || matches!(command, Command::Tools(t) if !matches!(t, tools::ToolsCommand::Call { .. }))
        || matches!(command, Command::Skill(s) if matches!(s, skill::SkillCommand::List { .. } | skill::SkillCommand::Show { .. } | skill::SkillCommand::Check { .. }))
}

/// Input on the command line that cannot be parsed (`--args`, `--input`): exit 2, naming the flag.
#[derive(Debug)]
pub struct BadInput(pub String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

fn exit_code(e: &anyhow::Error) -> i32 {
    if e.downcast_ref::<agentic_tools::invoke::Refusal>().is_some() {
        return code::PROBLEMS;
    }
    if e.downcast_ref::<BadInput>().is_some() {
        return code::BAD_INPUT;
    }
    if let Some(o) = e.downcast_ref::<ObjectiveError>() {
        return o.exit_code();
    }
    if e.downcast_ref::<Halt>().is_some() || matches!(e.downcast_ref::<LedgerError>(), Some(LedgerError::Locked(_))) {
        return code::HALTED;
    }
    if matches!(e.downcast_ref::<LedgerError>(), Some(LedgerError::Missing(_))) {
        return code::BAD_INPUT;
    }
    code::PROBLEMS
}

fn dispatch(command: Command, json: bool) -> Result<i32> {
    match command {
        Command::Validate { objective } => validate(&objective.path(), json),
        Command::Init { objective } => init(&objective, json),
        Command::Run { objective, run, no_start, opts } => {
            let objective = objective.path();
            // Where the run will go (a problem with the objective or the folder is `run`'s to report).
            let loaded = agentic_objective::load(&objective).ok();
            let placed = loaded.as_ref().and_then(|l| campaign::new_run_dir(l, run.as_deref()).ok());
            if let (Some(l), Some(dir), None) = (&loaded, &placed, &run)
                && *dir != l.run_dir
            {
                eprintln!("note: {} holds an earlier run that has exited; this run is {} (`agentic-robot runs {}` lists them)", l.run_dir.display(), dir.display(), objective.display());
            }
            if let Some(dir) = &placed {
                on_interrupt_say_resume(dir);
            }
            let mut options = opts.options(json);
            if no_start {
                options.max_phases = Some(0);
            }
            // The folder placed above, so the note and the interrupt message name the run made.
            let (run_dir, outcome) = campaign::run(&objective, placed.as_deref().or(run.as_deref()), &options)?;
            if no_start {
                let run = run_dir.display();
                if json {
                    println!("{}", json!({ "ok": true, "run": run_dir, "outcome": "created" }));
                } else {
                    crate::watch::say(&format!("{run}: created; drive it over MCP (`agentic-robot mcp {run}`) or with the autopilot (`agentic-robot resume {run}`)"));
                }
                return Ok(code::OK);
            }
            report_outcome(&run_dir, &outcome, json)
        }
        Command::Resume { run, opts } => {
            let run = run.path();
            on_interrupt_say_resume(&run);
            let outcome = campaign::resume(&run, &opts.options(json))?;
            report_outcome(&run, &outcome, json)
        }
        Command::Status { run } => status(&run.path(), json),
        Command::Runs { objective } => runs(&objective.path(), json),
        Command::Compare(args) => compare::run(&args, json),
        Command::Export(args) => export::run(&args, json),
        Command::Replay { run } => replay_cmd(&run.path(), json),
        Command::Verify { run, tools } => measure::verify(&run.path(), tools.as_deref(), json),
        Command::Measure(m) => measure::measure(&m, json),
        Command::Mcp { run } => {
            crate::mcp::serve(&run.path())?;
            Ok(code::OK)
        }
        Command::Report { run, out } => {
            let run = run.path();
            let (html, md) = agentic_engine::report::write(&run, out.as_deref())?;
            if json {
                println!("{}", json!({ "ok": true, "html": html, "markdown": md }));
            } else {
                println!("{}\n{}", html.display(), md.display());
            }
            Ok(code::OK)
        }
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "agentic-robot", &mut std::io::stdout());
            Ok(code::OK)
        }
        Command::BackendWorker { python_path, venv } => {
            crate::worker::serve(&agentic_backend::Config { python_path, venv })?;
            Ok(code::OK)
        }
        Command::Bench(b) => crate::bench::run(b, json),
        Command::Gate(g) => gate::run(g, json),
        Command::Tools(t) => tools::run(t, json),
        Command::Skill(s) => skill::run(s, json),
    }
}

/// Exit code of a run that stopped because a person must act ([`Outcome::NeedsPerson`]).
pub const NEEDS_PERSON: i32 = code::NEEDS_PERSON;

/// Says how the drive ended (one JSON object under `--json`); returns the exit status: the
/// target met or a pause is [`code::OK`], a spent budget [`code::BUDGET_SPENT`], a run that
/// needs a person [`code::NEEDS_PERSON`].
fn report_outcome(run_dir: &Path, outcome: &Outcome, json: bool) -> Result<i32> {
    let run = run_dir.display();
    let (status, said, doc) = match outcome {
        Outcome::Exited(exit) => {
            let status = if exit.reason == agentic_ledger::schema::ExitReason::ExitTargetMet { code::OK } else { code::BUDGET_SPENT };
            (status, format!("{run}: {} ({})", exit.reason.as_str(), exit.detail), json!({ "outcome": "exited", "exit": { "reason": exit.reason.as_str(), "detail": exit.detail } }))
        }
        Outcome::Paused => (code::OK, format!("{run}: paused; continue with `agentic-robot resume {run}`"), json!({ "outcome": "paused" })),
        Outcome::NeedsPerson(why) => (
            code::NEEDS_PERSON,
            format!(
                "{run}: NEEDS_PERSON: {why}.\nAdd a skill to the library (a new objective may list it in explore_skills), or propose the next round yourself over MCP (`agentic-robot mcp {run}`, tool round_run); then `agentic-robot resume {run}`."
            ),
            json!({ "outcome": "needs_person", "why": why }),
        ),
    };
    if json {
        let state = Ledger::open_read_only(run_dir)?.state()?;
        let mut doc = doc;
        doc["ok"] = json!(status == code::OK);
        doc["run"] = json!(run_dir);
        doc["exit_code"] = json!(status);
        doc["rounds"] = json!(state.round.round);
        doc["champion"] = json!(state.champion);
        doc["episodes_spent"] = json!(state.episodes_spent);
        println!("{doc}");
    } else {
        crate::watch::say(&said);
    }
    Ok(status)
}

fn validate(path: &Path, json: bool) -> Result<i32> {
    // An objective that parses but that no run could start with is not OK either.
    let checked = objective::load(path).and_then(|loaded| match campaign::check_can_run(&loaded) {
        Ok(()) => Ok(loaded),
        Err(e) => Err(ObjectiveError::Invalid { path: path.to_path_buf(), problems: vec![objective::Problem::new("(run)", format!("{e:#}"))] }),
    });
    match checked {
        Ok(loaded) => {
            if json {
                println!("{}", serde_json::json!({ "ok": true, "digest": loaded.digest }));
            } else {
                println!("OK {}", loaded.digest);
            }
            Ok(0)
        }
        Err(ObjectiveError::Invalid { problems, .. }) => {
            if json {
                println!("{}", serde_json::json!({ "ok": false, "problems": problems }));
            } else {
                for p in &problems {
                    println!("{p}");
                }
                eprintln!("{}: {} problem(s)", path.display(), problems.len());
            }
            Ok(1)
        }
        Err(e) => Err(e.into()),
    }
}

fn init(path: &Path, json: bool) -> Result<i32> {
    let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            anyhow::anyhow!("{} already exists; init never overwrites", path.display())
        } else {
            anyhow::anyhow!("cannot create {}: {e}", path.display())
        }
    })?;
    f.write_all(objective::example_for(path).as_bytes())?;
    if json {
        println!("{}", json!({ "ok": true, "wrote": path }));
    } else {
        println!("wrote {}; check it with `agentic-robot validate {}`", path.display(), path.display());
    }
    Ok(0)
}

fn status(run: &Path, json: bool) -> Result<i32> {
    let ledger = Ledger::open_read_only(run)?;
    if ledger.is_recovered_copy() {
        eprintln!("note: {} was not closed cleanly (its process was killed?); this is its last committed state, and `agentic-robot resume` recovers the file itself", run.display());
    }
    let header = ledger.header()?;
    let state = ledger.state()?;
    let phase = state.next_phase().map_or("EXITED", |p| p.as_str());
    let outside = ledger.outside()?;
    if json {
        let v = serde_json::json!({
            "ok": true,
            "run_id": header.run_id,
            "objective_digest": header.objective_digest,
            "round": state.round.round,
            "next_phase": phase,
            "last_completed": state.round.completed.map(|p| p.as_str()),
            "champion": state.champion,
            "stagnation": state.stagnation,
            "episodes_spent": state.episodes_spent,
            "between_rounds": outside,
            "exit": state.exit,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("run        {}", header.run_id);
        println!("objective  {} ({})", header.objective_digest, header.objective_path);
        println!("round      {}", state.round.round);
        println!("phase      next {phase}, last completed {}", state.round.completed.map_or("-", |p| p.as_str()));
        match &state.champion {
            Some(c) => println!("champion   round {} {:.3} ({}/{}) {}", c.round, c.value, c.successes, c.episodes, c.candidate_digest),
            None => println!("champion   none"),
        }
        println!("stagnation {}", state.stagnation);
        println!("episodes   {}", state.episodes_spent);
        if outside.calls > 0 {
            println!("between    {} episode(s) in {} call(s) between rounds", outside.episodes, outside.calls);
        }
        if let Some(x) = &state.exit {
            println!("exit       {}: {}", x.reason.as_str(), x.detail);
        }
    }
    Ok(0)
}

/// `runs OBJECTIVE`: every run of the objective, oldest first.
fn runs(objective: &Path, json: bool) -> Result<i32> {
    let runs = campaign::runs_of(objective)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&json!({ "ok": true, "objective": objective, "runs": runs }))?);
        return Ok(code::OK);
    }
    if runs.is_empty() {
        println!("no runs of {} yet (start one with `agentic-robot run {}`)", objective.display(), objective.display());
        return Ok(code::OK);
    }
    println!("{:<40} {:<17} {:<28} {:<24} objective", "run", "id", "status", "champion");
    for r in &runs {
        let champion = r.champion.as_ref().map_or("none".into(), |c| format!("round {} {:.3} ({}/{})", c["round"], c["value"].as_f64().unwrap_or(f64::NAN), c["successes"], c["episodes"]));
        println!("{:<40} {:<17} {:<28} {:<24} {}", r.dir.display(), r.run_id, r.status, champion, if r.objective_unchanged { "as bound" } else { "edited since" });
    }
    Ok(code::OK)
}

fn replay_cmd(run: &Path, json: bool) -> Result<i32> {
    let ledger = Ledger::open_read_only(run)?;
    let snapshot = replay::Snapshot::read(&ledger)?;
    let result = replay::check(&snapshot);
    if json {
        println!(
            "{}",
            match &result {
                Ok(r) => serde_json::json!({ "ok": true, "report": r }),
                Err(v) => serde_json::json!({ "ok": false, "violation": v }),
            }
        );
    } else {
        match &result {
            Ok(r) => println!("OK — {} round(s) replay consistently ({} event(s), {} generation(s), {} measurement(s))", r.rounds, r.events, r.generations, r.measurements),
            Err(v) => println!("REPLAY VIOLATION: {v}"),
        }
    }
    Ok(if result.is_ok() { 0 } else { 1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every command and every argument a person can see says what it is for.
    #[test]
    fn every_command_and_argument_has_help() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for arg in cmd.get_arguments().filter(|a| !a.is_hide_set() && !matches!(a.get_id().as_str(), "help" | "version")) {
                if arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{path} {}", arg.get_id()));
                }
            }
            for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set() && s.get_name() != "help") {
                let here = format!("{path} {}", sub.get_name());
                if sub.get_about().is_none() {
                    missing.push(format!("{here} (the command)"));
                }
                walk(sub, &here, missing);
            }
        }
        let mut missing = Vec::new();
        walk(&Cli::command(), "agentic-robot", &mut missing);
        assert!(missing.is_empty(), "no help text: {missing:#?}");
        Cli::command().debug_assert();
    }
}
