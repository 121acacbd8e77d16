//! `agentic-robot measure` and `agentic-robot verify`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::json;

use agentic_gate::{Counts, wilson};
use agentic_measure::{episode_set, parse_episodes, run_evaluator, successes, verify as verify_run};
use agentic_objective::{self as objective, Evaluator};
use agentic_tools::invoke::CallContext;
use agentic_tools::registry::Registry;

#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("episodes").required(true).args(["objective", "run"])))]
pub struct MeasureArgs {
    /// The checkpoint to measure (a trainer checkpoint, or `{"policy": "expert"}` JSON).
    checkpoint: PathBuf,
    /// The objective whose evaluator, tasks and seeds define the measurement.
    #[arg(long)]
    objective: Option<PathBuf>,
    /// A run instead: the objective it is bound to (its stored bytes) defines the measurement.
    #[arg(long, conflicts_with = "objective")]
    run: Option<PathBuf>,
    /// Keep the evaluator's working folder here (default: a temporary one).
    #[arg(long)]
    keep: Option<PathBuf>,
}

/// Runs the objective's registry evaluator on a checkpoint and recomputes the metric from the
/// per-episode lines, exactly as the MEASURE phase does (nothing is recorded or signed: there
/// is no run).
pub fn measure(args: &MeasureArgs, json: bool) -> Result<i32> {
    let loaded = match (&args.run, &args.objective) {
        (Some(run), _) => crate::campaign::bound_objective(&agentic_ledger::Ledger::open_read_only(run)?)?,
        (None, Some(path)) => objective::load(path)?,
        (None, None) => bail!("measure: give --objective OBJECTIVE or --run RUN"),
    };
    let o = &loaded.objective;
    let Evaluator::Tool { tool, .. } = &o.evaluator else { bail!("objective.evaluator: `measure` needs a registry evaluator tool, the objective gives a command") };
    let tools = o.tools_dir(&loaded.path);
    let registry = Registry::load(&tools, Some(&o.allowed_executables)).with_context(|| format!("reading tool descriptors in {}", tools.display()))?;
    let tool = registry.get(tool).with_context(|| format!("objective.evaluator.tool: no tool {tool:?} in {}", tools.display()))?;
    let scratch;
    let dir: &Path = match &args.keep {
        Some(d) => {
            std::fs::create_dir_all(d)?;
            d
        }
        None => {
            scratch = agentic_tools::invoke::scratch_run_dir()?;
            scratch.path()
        }
    };
    let name = args.checkpoint.file_name().context("the checkpoint path has no file name")?;
    let checkpoint = dir.join(name);
    copy_tree(&args.checkpoint, &checkpoint).with_context(|| format!("reading {}", args.checkpoint.display()))?;
    let episodes = episode_set(&o.tasks, &o.seeds.to_vec());
    let mut ctx = CallContext::new("host", dir);
    ctx.allowlist = Some(o.allowed_executables.clone());
    ctx.suite = o.suite_spec(); // the objective's episodes, as the MEASURE phase plays them
    let (evaluation, envelope) = run_evaluator(tool, &checkpoint, &dir.join("eval"), &episodes, &ctx)?;
    let outcomes = parse_episodes(&evaluation.raw, &episodes).context("the evaluator's per-episode file is not a valid measurement")?;
    let k = successes(&outcomes);
    let n = outcomes.len() as u64;
    let (lo, hi) = wilson(Counts { k, n }, 0.95)?;
    let per_task: Vec<_> = o
        .tasks
        .iter()
        .map(|t| {
            let of_task: Vec<_> = outcomes.iter().filter(|e| &e.task == t).collect();
            (t.clone(), of_task.iter().filter(|e| e.success).count() as f64 / of_task.len() as f64)
        })
        .collect();
    let seconds = envelope.duration_ms / 1e3;
    if json {
        println!(
            "{}",
            json!({ "successes": k, "episodes": n, "value": k as f64 / n as f64, "wilson95": [lo, hi], "per_task": per_task.iter().cloned().collect::<std::collections::BTreeMap<_, _>>(), "seconds": seconds, "seconds_per_episode": seconds / n as f64, "outcomes_digest": agentic_measure::outcomes_digest(&outcomes) })
        );
    } else {
        println!("{}: {k}/{n} = {:.3} [{lo:.3}, {hi:.3}] (Wilson 95%), {seconds:.1} s ({:.3} s/episode)", o.metric, k as f64 / n as f64, seconds / n as f64);
        for (t, r) in &per_task {
            println!("  {t:<18} {r:.3}");
        }
    }
    Ok(0)
}

/// Copies a checkpoint file, or a checkpoint folder (a LeRobot `pretrained_model`) recursively.
fn copy_tree(from: &Path, to: &Path) -> std::io::Result<()> {
    if !from.is_dir() {
        return std::fs::copy(from, to).map(|_| ());
    }
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        copy_tree(&e.path(), &to.join(e.file_name()))?;
    }
    Ok(())
}

/// Verifies a run's measurements; exit 1 listing every failure.
pub fn verify(run: &Path, tools: Option<&Path>, json: bool) -> Result<i32> {
    let report = verify_run::verify(run, tools)?;
    if json {
        println!("{}", serde_json::to_string(&json!({ "ok": report.ok(), "report": report }))?);
    } else if report.ok() {
        println!("OK — {} measurement(s) re-derived from their artifacts; every signature verifies", report.measurements);
    } else {
        for f in &report.failures {
            println!("measurement {} (round {}): {}: {}", f.measurement, f.round, f.check, f.detail);
        }
        println!("VERIFY FAILED: {} problem(s) in {} measurement(s)", report.failures.len(), report.measurements);
    }
    Ok(if report.ok() { 0 } else { 1 })
}
