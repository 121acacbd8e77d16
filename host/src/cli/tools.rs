//! `agentic-robot tools ...`: list, show, call, quality, check.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde_json::{Value, json};

use agentic_ledger::Ledger;
use agentic_objective as objective;
use agentic_tools::invoke::{self, CallContext};
use agentic_tools::registry::{Registry, Tool, reliability};

#[derive(clap::Args, Debug, Clone)]
pub struct Scope {
    /// The descriptor folder (default: with --run, the run's own; else ./tools).
    #[arg(long)]
    tools: Option<PathBuf>,
    /// A run: its objective gives the allowlist, benchmark and threshold; its ledger the quality
    /// records and call log.
    #[arg(long)]
    run: Option<PathBuf>,
    /// An objective (allowlist, benchmark, threshold) when there is no run.
    #[arg(long, conflicts_with = "run")]
    objective: Option<PathBuf>,
}

#[derive(clap::Subcommand, Debug)]
pub enum ToolsCommand {
    /// Every tool: kind, invocable, status on the benchmark, Wilson lower bound, reliability.
    List {
        #[command(flatten)]
        scope: Scope,
    },
    /// One tool's descriptor, artifact digest, quality and reliability.
    Show {
        /// The tool's name (its descriptor's file stem).
        name: String,
        #[command(flatten)]
        scope: Scope,
    },
    /// Run a tool through the invocation pipeline and print its envelope (JSON); exit 1 when
    /// the tool failed (its envelope says how).
    Call {
        /// The tool's name (its descriptor's file stem).
        name: String,
        /// The arguments as a JSON object.
        #[arg(long, default_value = "{}")]
        args: String,
        /// Outside a run: the working directory that run-path arguments stay inside, kept after
        /// the call (default: a temporary one, removed afterwards).
        #[arg(long, conflicts_with = "run")]
        dir: Option<PathBuf>,
        #[command(flatten)]
        scope: Scope,
    },
    /// A tool's measured quality on the benchmark.
    Quality {
        /// The tool's name (its descriptor's file stem).
        name: String,
        #[command(flatten)]
        scope: Scope,
    },
    /// Validate every descriptor; exit 1 listing every problem.
    Check {
        #[command(flatten)]
        scope: Scope,
    },
    /// Run the effect contract's eight-property conformance suite against a keyed tool that
    /// follows the suite's effect protocol (docs/effects.md); exit 1 if any property fails.
    Conformance {
        /// The tool under test (a descriptor in --tools).
        name: String,
        /// The descriptor folder.
        #[arg(long)]
        tools: PathBuf,
        /// Operations in the randomized history (with random kills).
        #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        history: u64,
        /// Crash injections between claim and apply, each followed by a retry (0: none).
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=1_000_000))]
        crashes: u64,
        /// The seed of the randomized history (the same seed replays the same history).
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// What a scope resolves to.
struct Resolved {
    registry: Registry,
    ledger: Option<Ledger>,
    run_dir: Option<PathBuf>,
    objective: Option<objective::Objective>,
}

impl Scope {
    fn resolve(&self, write: bool) -> Result<Resolved> {
        let (ledger, objective, run_dir, tools) = match &self.run {
            Some(run) => {
                let scope = crate::campaign::open_for_calls(run, self.tools.as_deref(), write)?;
                let run_dir = scope.ledger.run_dir().to_path_buf();
                (Some(scope.ledger), Some(scope.loaded.objective), Some(run_dir), scope.tools)
            }
            None => (None, self.objective.as_deref().map(objective::load).transpose()?.map(|l| l.objective), None, self.tools.clone().unwrap_or_else(|| PathBuf::from(crate::campaign::DEFAULT_TOOLS))),
        };
        let registry = load_registry(&tools, objective.as_ref())?;
        Ok(Resolved { registry, ledger, run_dir, objective })
    }
}

/// The descriptors at `--tools` under the objective's allowlist (if any); a folder that cannot
/// be read is input error (exit 2).
pub(super) fn load_registry(tools: &Path, objective: Option<&objective::Objective>) -> Result<Registry> {
    Registry::load(tools, objective.map(|o| o.allowed_executables.as_slice())).map_err(|e| super::BadInput(format!("--tools {}: cannot read the tool descriptors: {e}", tools.display())).into())
}

impl Resolved {
    fn benchmark(&self) -> Option<&str> {
        self.objective.as_ref().map(|o| o.suite.as_str())
    }

    fn threshold(&self) -> f64 {
        self.objective.as_ref().map_or(0.5, objective::Objective::quality_threshold)
    }

    fn tool(&self, name: &str) -> Result<&Tool> {
        self.registry.get(name).with_context(|| match self.registry.rejected.iter().find(|r| r.file.file_stem().is_some_and(|s| s == name)) {
            Some(r) => format!("tool {name:?} was rejected: {r}"),
            None => format!("no tool named {name:?} in the registry"),
        })
    }

    /// Quality on the objective's benchmark, and reliability from the call log.
    fn summary(&self, tool: &Tool) -> Result<Value> {
        let quality = match (self.benchmark(), &self.ledger) {
            (Some(b), ledger) => {
                let record = ledger.as_ref().map(|l| l.quality_of(tool.name(), b)).transpose()?.flatten();
                Some(self.registry.quality(tool, b, record.as_ref(), self.threshold()))
            }
            (None, _) => None,
        };
        let calls: Vec<_> = match &self.ledger {
            Some(l) => l.calls()?.into_iter().filter(|c| c.tool == tool.name()).collect(),
            None => Vec::new(),
        };
        let rel = reliability(&calls).map(|(ok, n, lb)| json!({ "clean": ok, "calls": n, "wilson_lower": lb }));
        Ok(json!({
            "name": tool.name(),
            "kind": tool.descriptor.kind,
            "invocable": tool.descriptor.invocable,
            "artifact_digest": tool.artifact_digest(),
            "quality": quality,
            "reliability": rel,
        }))
    }
}

/// Runs one tools command; `json` prints its result as one JSON document.
pub fn run(cmd: ToolsCommand, json: bool) -> Result<i32> {
    match cmd {
        ToolsCommand::Conformance { name, tools, history, crashes, seed } => {
            let registry = load_registry(&tools, None)?;
            let tool = registry
                .get(&name)
                .ok_or_else(|| super::BadInput(format!("no tool {name:?} in {} (rejected: {})", tools.display(), registry.rejected.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))))?;
            if tool.descriptor.effects.contract != agentic_tools::effect::Contract::Keyed {
                return Err(super::BadInput(format!("{name}: effects.contract is not `keyed`; the suite tests a backend that keeps keys itself")).into());
            }
            let options = agentic_tools::conformance::Options { history: history as usize, crashes, seed };
            let report = agentic_tools::conformance::run(tool, &options)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", agentic_tools::conformance::render(&report));
            }
            Ok(if report.passed() { 0 } else { 1 })
        }
        ToolsCommand::List { scope } => {
            let r = scope.resolve(false)?;
            let rows: Vec<Value> = r.registry.tools().map(|t| r.summary(t)).collect::<Result<_>>()?;
            if json {
                println!("{}", serde_json::to_string_pretty(&json!({ "tools": rows, "rejected": r.registry.rejected }))?);
            } else {
                let bench = r.benchmark().unwrap_or("(no benchmark: give --run or --objective)");
                println!("{:<18} {:<15} {:<10} {:<12} {:>9} {:>12}   on {bench}", "tool", "kind", "invocable", "status", "wilson_lb", "reliability");
                for row in &rows {
                    let q = &row["quality"];
                    let rel = row["reliability"].get("wilson_lower").and_then(Value::as_f64).map_or("-".into(), |v| format!("{v:.3}"));
                    println!(
                        "{:<18} {:<15} {:<10} {:<12} {:>9} {:>12}",
                        row["name"].as_str().unwrap_or(""),
                        row["kind"].as_str().unwrap_or(""),
                        if row["invocable"] == true { "yes" } else { "no" },
                        q.get("status").and_then(Value::as_str).unwrap_or("-"),
                        q.get("wilson_lower").and_then(Value::as_f64).map_or("-".into(), |v| format!("{v:.3}")),
                        rel
                    );
                }
                for rej in &r.registry.rejected {
                    eprintln!("rejected: {rej}");
                }
            }
            Ok(0)
        }
        ToolsCommand::Show { name, scope } => {
            let r = scope.resolve(false)?;
            let t = r.tool(&name)?;
            let mut v = r.summary(t)?;
            v["descriptor"] = serde_json::to_value(&t.descriptor)?;
            v["file"] = json!(t.file);
            v["descriptor_digest"] = json!(t.descriptor_digest);
            println!("{}", serde_json::to_string_pretty(&v)?);
            Ok(0)
        }
        ToolsCommand::Quality { name, scope } => {
            let r = scope.resolve(false)?;
            let t = r.tool(&name)?;
            let v = r.summary(t)?;
            let Some(q) = v.get("quality").filter(|q| !q.is_null()) else {
                return Err(super::BadInput("no benchmark to read quality on: give --run RUN or --objective OBJECTIVE".into()).into());
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&json!({ "tool": name, "quality": q, "reliability": v["reliability"] }))?);
            } else {
                println!("{}: {} on {} — {}", name, q["status"].as_str().unwrap_or("-"), q["benchmark"].as_str().unwrap_or("-"), q["note"].as_str().unwrap_or(""));
            }
            Ok(0)
        }
        ToolsCommand::Call { name, args, dir, scope } => call(&name, &args, dir.as_deref(), &scope),
        ToolsCommand::Check { scope } => {
            let r = scope.resolve(false)?;
            let ok = r.registry.rejected.is_empty();
            if json {
                let problems: Vec<String> = r.registry.rejected.iter().map(ToString::to_string).collect();
                println!("{}", serde_json::to_string_pretty(&json!({ "ok": ok, "tools": r.registry.len(), "problems": problems, "allowlist_checked": r.objective.is_some() }))?);
                return Ok(if ok { 0 } else { 1 });
            }
            for rej in &r.registry.rejected {
                println!("{rej}");
            }
            if r.objective.is_none() {
                eprintln!("note: allowlist not checked (give --objective or --run)");
            }
            if ok {
                println!("OK {} tool(s)", r.registry.len());
                Ok(0)
            } else {
                eprintln!("{} descriptor problem(s); {} tool(s) loaded", r.registry.rejected.len(), r.registry.len());
                Ok(1)
            }
        }
    }
}

fn call(name: &str, args: &str, dir: Option<&Path>, scope: &Scope) -> Result<i32> {
    let args: Value = serde_json::from_str(args).map_err(|e| super::BadInput(format!("--args is not JSON: {e}")))?;
    if !args.is_object() {
        return Err(super::BadInput(format!("--args must be a JSON object of the tool's arguments, not {args}")).into());
    }
    let r = scope.resolve(true)?;
    let tool = r.tool(name)?;
    let scratch;
    let run_dir: &Path = match (r.run_dir.as_deref(), dir) {
        (Some(d), _) | (None, Some(d)) => d,
        (None, None) => {
            scratch = invoke::scratch_run_dir()?;
            scratch.path()
        }
    };
    let mut ctx = CallContext::new("cli", run_dir);
    if let Some(o) = &r.objective {
        ctx = ctx.under(o);
    }
    if let Some(l) = &r.ledger {
        ctx = ctx.requested_in(l)?;
    }
    let envelope = invoke::call_recorded(tool, &args, &ctx, r.ledger.as_ref())??;
    println!("{}", serde_json::to_string_pretty(&envelope)?);
    // The envelope is the answer either way; the status says whether the tool did its work.
    match envelope.failure() {
        Some(why) => {
            eprintln!("error: {name} failed: {why}");
            Ok(1)
        }
        None => Ok(0),
    }
}
