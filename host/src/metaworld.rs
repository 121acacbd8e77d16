//! The MetaWorld backend: strategy classes carried out with the six registry tools, and the
//! host's own evaluation with the objective's evaluator.
//!
//! A candidate artifact is the trainer's checkpoint (`.npz`) bytes. The dataset a checkpoint
//! was trained on is named inside it (`config.dataset_digest`) and lives content-addressed under
//! `RUN/datasets/`, so a later round can extend it without any state beyond the champion.
//! Every tool call goes through `invoke::call` (schema, run-path confinement, timeout, worker)
//! as `controller:CLASS`; the evaluator runs only through [`measure::run_evaluator`].

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

use crate::invoke::{self, CallContext};
use crate::measure::{self, EpisodeId};
use crate::objective::{Evaluator, Objective};
use crate::registry::Registry;
use crate::round::{ActOutput, ActionSet, Backend, Evaluation};

/// The tasks of the `mw10` suite (MetaWorld v3 names without `-v3`); the Python package's
/// `suite.MW10` must list the same (a test checks it through the worker).
pub const MW10: &[&str] = &["reach", "push", "pick-place", "peg-insert-side", "assembly", "pick-place-wall", "push-wall", "coffee-push", "shelf-place", "box-close"];

/// The strategy classes this backend carries out.
pub const CLASSES: &[&str] = &["continue-training", "collect-demos", "dagger-relabel"];

/// Sizes of each class's work (per task where it says so).
#[derive(Debug, Clone)]
pub struct Budget {
    pub baseline_demos: u64,
    pub more_demos: u64,
    pub train_steps: u64,
    pub more_steps: u64,
    pub dagger_rollouts: u64,
}

impl Default for Budget {
    fn default() -> Self {
        Budget { baseline_demos: 5, more_demos: 5, train_steps: 3000, more_steps: 2000, dagger_rollouts: 3 }
    }
}

pub struct MetaWorldBackend {
    registry: Registry,
    run_dir: PathBuf,
    tasks: Vec<String>,
    evaluator: String,
    allowlist: Vec<String>,
    pub budget: Budget,
}

impl MetaWorldBackend {
    /// The backend for a run of `objective` (loaded from `objective_path`) in `run_dir`.
    pub fn new(objective: &Objective, objective_path: &Path, run_dir: &Path) -> Result<Self> {
        let tools = objective.tools_dir(objective_path);
        let registry = Registry::load(&tools, Some(&objective.allowed_executables)).with_context(|| format!("reading tool descriptors in {}", tools.display()))?;
        let Evaluator::Tool { tool, .. } = &objective.evaluator else { bail!("objective.evaluator: the metaworld backend measures with a registry evaluator tool") };
        Ok(MetaWorldBackend { registry, run_dir: run_dir.to_path_buf(), tasks: objective.tasks.clone(), evaluator: tool.clone(), allowlist: objective.allowed_executables.clone(), budget: Budget::default() })
    }

    /// Calls `tool` as `controller:CLASS`; a refusal or an unclean envelope is an error naming
    /// the tool and its reason. Returns the tool's output.
    fn call(&self, class: &str, round: u64, tool: &str, args: Value) -> Result<Value> {
        let t = self.registry.get(tool).with_context(|| format!("no tool {tool:?} in the registry"))?;
        let mut ctx = CallContext::new(&format!("controller:{class}"), &self.run_dir);
        ctx.round = round;
        ctx.allowlist = Some(self.allowlist.clone());
        let e = invoke::call(t, &args, &ctx)?;
        if !e.clean() {
            let why = e.error.clone().or(e.launch_error.clone()).or(e.output_error.clone()).unwrap_or_else(|| format!("exit code {:?}, timed out {}", e.exit_code, e.timed_out));
            bail!("{tool} failed: {why}\n{}", e.stderr.text);
        }
        e.output.with_context(|| format!("{tool} returned no output"))
    }

    /// Writes the champion's bytes where the tools can read them; returns its run-relative path.
    fn stage(&self, scratch: &Path, name: &str, bytes: &[u8]) -> Result<String> {
        let path = scratch.join(name);
        std::fs::write(&path, bytes)?;
        Ok(path.strip_prefix(&self.run_dir).unwrap_or(&path).to_string_lossy().into_owned())
    }

    fn train(&self, class: &str, round: u64, dataset: &str, resume: &str, steps: u64) -> Result<(Vec<u8>, Value)> {
        let out = self.call(class, round, "trainer", json!({ "dataset": dataset, "resume": resume, "steps": steps, "seed": round }))?;
        let path = str_field(&out, "checkpoint")?;
        let bytes = std::fs::read(self.run_dir.join(path)).with_context(|| format!("reading the trainer's checkpoint {path}"))?;
        Ok((bytes, out))
    }

    /// The dataset a checkpoint was trained on, from its `config.dataset_digest`.
    fn dataset_of(&self, class: &str, round: u64, champion: &str) -> Result<String> {
        let out = self.call(class, round, "calibrator", json!({ "op": "describe", "checkpoint": champion }))?;
        let digest = str_field(&out, "dataset_digest")?;
        Ok(format!("datasets/{}", digest.trim_start_matches(crate::digest::PREFIX)))
    }
}

fn str_field<'a>(v: &'a Value, field: &str) -> Result<&'a str> {
    v.get(field).and_then(Value::as_str).with_context(|| format!("tool output has no string field {field:?}: {v}"))
}

impl Backend for MetaWorldBackend {
    fn act(&mut self, round: u64, champion: Option<&[u8]>, actions: &ActionSet, scratch: &Path) -> Result<ActOutput> {
        let class = actions.strategy_class.as_str();
        let b = self.budget.clone();
        let tasks = &self.tasks;
        let (bytes, summary) = match (class, champion) {
            ("baseline", _) => {
                let demos = self.call(class, round, "recorder", json!({ "tasks": tasks, "episodes": b.baseline_demos }))?;
                let (bytes, t) = self.train(class, round, str_field(&demos, "dataset")?, "", b.train_steps)?;
                (bytes, format!("baseline: {} expert demos/task, {} steps (loss {:.4})", b.baseline_demos, b.train_steps, t["loss"].as_f64().unwrap_or(f64::NAN)))
            }
            (_, None) => bail!("{class} needs a champion to start from"),
            ("continue-training", Some(c)) => {
                let ckpt = self.stage(scratch, "champion.npz", c)?;
                let dataset = self.dataset_of(class, round, &ckpt)?;
                let (bytes, t) = self.train(class, round, &dataset, &ckpt, b.more_steps)?;
                (bytes, format!("continue-training: +{} steps to {} (loss {:.4})", b.more_steps, t["steps"], t["loss"].as_f64().unwrap_or(f64::NAN)))
            }
            ("collect-demos", Some(c)) => {
                let ckpt = self.stage(scratch, "champion.npz", c)?;
                let dataset = self.dataset_of(class, round, &ckpt)?;
                // Fresh seeds each round: demonstration seeds never repeat, never meet evaluation's.
                let seed_start = 100_000 + 1_000 * round;
                let demos = self.call(class, round, "recorder", json!({ "tasks": tasks, "episodes": b.more_demos, "seed_start": seed_start }))?;
                let merged = self.call(class, round, "dataset-editor", json!({ "op": "merge", "inputs": [dataset, str_field(&demos, "dataset")?] }))?;
                let (bytes, t) = self.train(class, round, str_field(&merged, "dataset")?, &ckpt, b.more_steps)?;
                (bytes, format!("collect-demos: +{} demos/task ({} episodes), +{} steps (loss {:.4})", b.more_demos, merged["episodes"], b.more_steps, t["loss"].as_f64().unwrap_or(f64::NAN)))
            }
            ("dagger-relabel", Some(c)) => {
                let ckpt = self.stage(scratch, "champion.npz", c)?;
                let dataset = self.dataset_of(class, round, &ckpt)?;
                let seeds = json!({ "start": 200_000 + 1_000 * round, "count": b.dagger_rollouts });
                let relabelled = self.call(class, round, "policy", json!({ "op": "rollout", "checkpoint": ckpt, "tasks": tasks, "seeds": seeds, "relabel": true }))?;
                let merged = self.call(class, round, "dataset-editor", json!({ "op": "add", "inputs": [dataset, str_field(&relabelled, "dataset")?] }))?;
                let (bytes, t) = self.train(class, round, str_field(&merged, "dataset")?, &ckpt, b.more_steps)?;
                (bytes, format!("dagger-relabel: {} relabelled rollouts/task, +{} steps (loss {:.4})", b.dagger_rollouts, b.more_steps, t["loss"].as_f64().unwrap_or(f64::NAN)))
            }
            (other, Some(_)) => bail!("the metaworld backend has no strategy class `{other}` (known: baseline, {})", CLASSES.join(", ")),
        };
        Ok(ActOutput { artifact: bytes, summary, measures_tool: None })
    }

    fn evaluate(&mut self, round: u64, candidate: &[u8], episodes: &[EpisodeId]) -> Result<Evaluation> {
        let tool = self.registry.get(&self.evaluator).with_context(|| format!("objective.evaluator.tool: no tool {:?} in the registry", self.evaluator))?;
        let dir = crate::round::scratch_dir(&self.run_dir, round).join(format!("eval-{}", crate::ledger::now_us()));
        std::fs::create_dir_all(&dir)?;
        let checkpoint = dir.join("candidate.npz");
        std::fs::write(&checkpoint, candidate)?;
        let mut ctx = CallContext::new("host", &self.run_dir);
        ctx.round = round;
        ctx.allowlist = Some(self.allowlist.clone());
        let (evaluation, _) = measure::run_evaluator(tool, &checkpoint, &dir.join("eval"), episodes, &ctx)?;
        Ok(evaluation)
    }
}
