//! The MetaWorld backend: each round's strategy class is run as its library skill (a sandboxed
//! WebAssembly component) driving the registry's tools, and candidates are evaluated with the
//! objective's evaluator, by the host.
//!
//! A candidate artifact is the trainer's checkpoint (`.npz`) bytes. The dataset a checkpoint
//! was trained on is named inside it (`config.dataset_digest`) and lives content-addressed under
//! `RUN/datasets/`, so a later round can extend it without any state beyond the champion. The
//! round context a skill gets (champion, dataset, tasks, sizes) is prepared here; every call the
//! skill makes goes through `invoke::call` as `skill:NAME@sha256:...` and lands in the run's call
//! log; the skill's classified outcome is a `skill_ran` event. The evaluator runs only through
//! [`measure::run_evaluator`].

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use serde_json::{Map, Value, json};

use agentic_engine::fanout::ShardJob;
use agentic_engine::round::{ActOutput, ActionSet, Backend, Champion, Evaluation, ParamUse, ToolStanding};
use agentic_ledger::{Counter, Ledger};
use agentic_library::Library;
use agentic_measure as measure;
use agentic_objective::{Evaluator, ExecutorKind, Objective};
use agentic_skills::host::SkillRun;
use agentic_skills::runtime::Runtime;
use agentic_tools::effect::Scope;
use agentic_tools::invoke::{self, CallContext};
use agentic_tools::registry::Registry;

pub use agentic_objective::MW10;

/// The strategy classes this backend carries out, each by the library skill of that name.
/// `survey-collect` (JavaScript) takes collect-demos' parameters.
pub const CLASSES: &[&str] = &["continue-training", "collect-demos", "dagger-relabel", "survey-collect"];

/// Sizes of each class's work (per task where it says so).
#[derive(Debug, Clone)]
pub struct WorkSizes {
    pub baseline_demos: u64,
    pub more_demos: u64,
    pub train_steps: u64,
    pub more_steps: u64,
    pub dagger_rollouts: u64,
}

impl Default for WorkSizes {
    fn default() -> Self {
        WorkSizes { baseline_demos: 5, more_demos: 5, train_steps: 3000, more_steps: 2000, dagger_rollouts: 3 }
    }
}

impl WorkSizes {
    /// The defaults with an objective's `work` laid over them.
    pub fn of(work: &agentic_objective::Work) -> Self {
        let d = WorkSizes::default();
        WorkSizes {
            baseline_demos: work.baseline_demos.unwrap_or(d.baseline_demos),
            more_demos: work.more_demos.unwrap_or(d.more_demos),
            train_steps: work.train_steps.unwrap_or(d.train_steps),
            more_steps: work.more_steps.unwrap_or(d.more_steps),
            dagger_rollouts: work.dagger_rollouts.unwrap_or(d.dagger_rollouts),
        }
    }
}

pub struct MetaWorldBackend {
    registry: Arc<Registry>,
    library: Library,
    skills_root: PathBuf,
    runtime: Runtime,
    ledger: Ledger,
    run_dir: PathBuf,
    objective: Objective,
    pub sizes: WorkSizes,
    /// The `ray` executor's cluster, connected (or started) on the first evaluation; a start that
    /// failed is tried again by the next shard.
    cluster: std::sync::Mutex<Option<Cluster>>,
}

/// The cluster shards run on, and the local head this run started, if it started one.
struct Cluster {
    ray: agentic_backend::Ray,
    _local: Option<crate::ray::LocalCluster>,
}

impl MetaWorldBackend {
    /// The backend for a run of `objective` (loaded from `objective_path`) whose ledger is
    /// `ledger` (a clone of the engine's: the skills' calls are recorded in it).
    pub fn new(objective: &Objective, objective_path: &Path, ledger: Ledger) -> Result<Self> {
        let (registry, library, skills_root) = Self::preflight(objective, objective_path)?;
        let runtime = Runtime::new(agentic_skills::runtime::user_cache_dir().as_deref()).map_err(|e| anyhow::anyhow!("starting the skill runtime: {e:#}"))?;
        let run_dir = ledger.run_dir().to_path_buf();
        agentic_backend::keep_warm(objective.executor.workers());
        Ok(MetaWorldBackend {
            registry: Arc::new(registry),
            library,
            skills_root,
            runtime,
            ledger,
            run_dir,
            objective: objective.clone(),
            sizes: WorkSizes::of(&objective.work),
            cluster: Default::default(),
        })
    }

    /// What the backend needs before any run of `objective` exists: its tool descriptors (with
    /// the evaluators it names) and a skill library without problems.
    pub fn preflight(objective: &Objective, objective_path: &Path) -> Result<(Registry, Library, std::path::PathBuf)> {
        let tools = objective.tools_dir(objective_path);
        let registry = Registry::load(&tools, Some(&objective.allowed_executables)).with_context(|| format!("reading tool descriptors in {}", tools.display()))?;
        for (field, evaluator) in std::iter::once(("objective.evaluator", &objective.evaluator)).chain(objective.acceptance.as_ref().map(|a| ("objective.acceptance.evaluator", &a.evaluator))) {
            match evaluator {
                Evaluator::Tool { tool, .. } if registry.get(tool).is_some() => {}
                Evaluator::Tool { tool, .. } => bail!("{field}: no tool {tool:?} in {}", tools.display()),
                Evaluator::Command { .. } => bail!("{field}: the metaworld backend measures with a registry evaluator tool"),
            }
            if let (ExecutorKind::Ray, Evaluator::Tool { tool, .. }) = (objective.executor.kind, evaluator) {
                let venv = registry.get(tool).and_then(|t| t.worker_config()).and_then(|c| c.venv);
                match venv {
                    Some(v) if v.join("bin/ray").is_file() => {}
                    Some(v) => bail!("executor.kind: ray, but the evaluator's venv {} has no Ray (scripts/setup-python.sh installs it)", v.display()),
                    None => bail!("executor.kind: ray needs {field} to be a Python tool with a venv; {tool:?} has none"),
                }
            }
        }
        if let Some(address) = objective.executor.address.as_deref().filter(|a| *a != "auto") {
            let reachable = std::net::ToSocketAddrs::to_socket_addrs(address).ok().and_then(|mut a| a.next()).map(|a| std::net::TcpStream::connect_timeout(&a, std::time::Duration::from_secs(3)));
            match reachable {
                Some(Ok(_)) => {}
                Some(Err(e)) => bail!("executor.address: no Ray cluster answers at {address} ({e})"),
                None => bail!("executor.address: {address} does not resolve to an address"),
            }
        }
        for (field, evaluator) in std::iter::once(("objective.evaluator", &objective.evaluator)).chain(objective.acceptance.as_ref().map(|a| ("objective.acceptance.evaluator", &a.evaluator))) {
            if let Evaluator::Tool { tool, .. } = evaluator {
                Self::check_suite(field, objective, registry.get(tool).expect("checked above"))?;
            }
        }
        for (kind, tool) in &objective.kinds {
            match registry.get(tool) {
                Some(t) if t.descriptor.kind.as_str() == kind => {}
                Some(t) => bail!("objective.kinds.{kind}: {tool:?} is a {} tool, not a {kind}", t.descriptor.kind.as_str()),
                None => bail!("objective.kinds.{kind}: no tool {tool:?} in {}", tools.display()),
            }
        }
        let skills_root = objective.skills_dir(objective_path);
        let library = Library::load(&skills_root).with_context(|| format!("reading the skill library in {}", skills_root.display()))?;
        if let Some(p) = library.problems.first() {
            bail!("skill library {}: {p:?} (run `agentic-robot skill check`)", skills_root.display());
        }
        Ok((registry, library, skills_root))
    }

    /// Whether every environment id of the objective's suite is registered in the venv the
    /// evaluator runs in (and the suite's `imports` import there), asked of a backend worker.
    /// Only an evaluator of this backend's package builds environments from the suite; another
    /// package's evaluator answers for its own.
    fn check_suite(field: &str, objective: &Objective, evaluator: &agentic_tools::registry::Tool) -> Result<()> {
        let suite = objective.suite_spec().context("suite: the Python backend needs a declared or shipped suite")?;
        let ours = matches!(&evaluator.descriptor.invoke, agentic_tools::registry::Invoke::Python { python, .. } if python.starts_with("agentic_backend."));
        let Some(config) = evaluator.worker_config().filter(|_| ours) else { return Ok(()) };
        if let Some(venv) = config.venv.as_ref().filter(|v| !v.join("bin/python").exists()) {
            bail!("{field}: {}'s venv {} does not exist (scripts/setup-python.sh makes .venv; the LeRobot extra's .venv-lerobot is scripts/setup-lerobot.sh)", evaluator.name(), venv.display());
        }
        // Without the argument the host fills, the evaluator would play the default suite.
        if !agentic_tools::suite_arg::takes_suite(&evaluator.descriptor.args_schema) {
            bail!("{field}: {} takes no suite argument (\"{}\": true in its args_schema), so it would not play suite {}", evaluator.name(), agentic_tools::suite_arg::KEYWORD, suite.name);
        }
        let scratch = tempfile::tempdir()?;
        let nothing = &mut |_: &agentic_backend::protocol::Progress| {};
        let hooks = &mut agentic_backend::Hooks { on_progress: nothing, stop: &|| false };
        let f = agentic_backend::call(&config, "agentic_backend.suite:check", &json!({ "suite": suite.to_json() }), scratch.path(), std::time::Duration::from_secs(120), hooks);
        let agentic_backend::CallEnd::Answered(agentic_backend::protocol::Outcome::Ok(out)) = &f.end else {
            bail!("suite {}: checking its ids in {}'s venv failed: {}\n{}", suite.name, evaluator.name(), f.end, String::from_utf8_lossy(&f.stderr));
        };
        let problems: Vec<String> =
            out.get("problems").and_then(Value::as_array).into_iter().flatten().map(|p| format!("  {}: {}", p["field"].as_str().unwrap_or("suite"), p["message"].as_str().unwrap_or(""))).collect();
        if !problems.is_empty() {
            bail!("suite {} does not build in {}'s venv:\n{}", suite.name, evaluator.name(), problems.join("\n"));
        }
        Ok(())
    }

    /// Calls `tool` as `controller:CLASS`, recorded in the run's call log; a refusal or an
    /// unclean envelope is an error naming the tool and its reason. Returns the tool's output.
    fn call(&self, class: &str, round: u64, tool: &str, args: Value, attempt: &Scope) -> Result<Value> {
        let t = self.registry.get(tool).with_context(|| format!("no tool {tool:?} in the registry"))?;
        let ctx = self.context(&format!("controller:{class}"), round, Some(attempt))?;
        let e = invoke::call_recorded(t, &args, &ctx, Some(&self.ledger))??;
        if let Some(why) = e.failure() {
            bail!("{tool} failed: {why}\n{}", e.stderr.text);
        }
        e.output.with_context(|| format!("{tool} returned no output"))
    }

    /// A call of `caller` in `round` under this generation; ACT's calls carry its `attempt`.
    fn context(&self, caller: &str, round: u64, attempt: Option<&Scope>) -> Result<CallContext> {
        let mut ctx = CallContext::new(caller, &self.run_dir).under(&self.objective);
        ctx.round = round;
        ctx.generation = self.ledger.high_water(Counter::Generation)?;
        ctx.effects = attempt.cloned();
        Ok(ctx)
    }

    /// Runs library skill `name` on `input` with the real tools; records its calls and outcome.
    fn run_skill(&self, name: &str, round: u64, input: &Value, attempt: &Scope) -> Result<Value> {
        let entry = self.library.get(name).with_context(|| format!("no skill {name:?} in {}", self.skills_root.display()))?;
        let ctx = self.context(&entry.caller(), round, Some(attempt))?;
        let run = SkillRun { runtime: &self.runtime, registry: self.registry.clone(), ledger: Some(&self.ledger), objective: Some(&self.objective) };
        let report = run.run(entry, &std::fs::read(&entry.component_path)?, &ctx, input)?;
        report.outcome.map_err(|f| anyhow::Error::new(f).context(format!("{} failed", entry.caller())))
    }

    /// Writes the champion's bytes where the tools can read them; returns its run-relative path.
    fn stage(&self, scratch: &Path, name: &str, bytes: &[u8]) -> Result<String> {
        let path = scratch.join(name);
        std::fs::write(&path, bytes)?;
        Ok(path.strip_prefix(&self.run_dir).unwrap_or(&path).to_string_lossy().into_owned())
    }

    /// The Ray cluster of `executor`: the one it names, or a local head of `workers` CPUs from
    /// the evaluator's venv, started once and stopped with the backend.
    fn cluster(&self, evaluator: &agentic_tools::registry::Tool) -> Result<agentic_backend::Ray> {
        let mut cluster = self.cluster.lock().expect("cluster lock");
        if let Some(c) = cluster.as_ref() {
            return Ok(c.ray.clone());
        }
        let executor = &self.objective.executor;
        let started = match &executor.address {
            Some(address) => Cluster { ray: agentic_backend::Ray { address: address.clone(), token: None }, _local: None },
            None => {
                let venv = evaluator.worker_config().and_then(|c| c.venv).with_context(|| format!("executor.kind: ray: evaluator {} names no venv to start Ray from", evaluator.name()))?;
                let local = crate::ray::LocalCluster::start(&venv, executor.workers())?;
                Cluster { ray: local.ray.clone(), _local: Some(local) }
            }
        };
        let ray = started.ray.clone();
        *cluster = Some(started);
        Ok(ray)
    }

    /// How a candidate was made, for a controller's history: its dataset's episodes per task
    /// (from the dataset's provenance) and its training (from the checkpoint's config).
    fn made(&self, class: &str, round: u64, candidate: &str, dataset: Option<&str>, attempt: &Scope) -> Result<Value> {
        let config = self.call(class, round, self.objective.tool_for("calibrator"), json!({ "op": "describe", "checkpoint": candidate }), attempt)?;
        let dataset = dataset.map(|d| {
            let path = self.run_dir.join(d);
            let provenance: Value = std::fs::read(path.join("meta/provenance.json")).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or_default();
            // Run-relative, whichever way the skill named it.
            let shown = path.strip_prefix(&self.run_dir).unwrap_or(&path).to_string_lossy().into_owned();
            json!({ "path": shown, "episodes_per_task": provenance["episodes_per_task"] })
        });
        // Run-relative, as `measure` and the report name it.
        let checkpoint = Path::new(candidate).strip_prefix(&self.run_dir).unwrap_or(Path::new(candidate)).to_string_lossy().into_owned();
        let training = json!({ "steps": config["steps"], "loss": config["loss"], "frames": config["frames"], "loss_curve": config["loss_curve"] });
        Ok(json!({ "checkpoint": checkpoint, "dataset": dataset, "training": training }))
    }

    /// The dataset a checkpoint was trained on, from its `config.dataset_digest`.
    fn dataset_of(&self, class: &str, round: u64, champion: &str, attempt: &Scope) -> Result<String> {
        let out = self.call(class, round, self.objective.tool_for("calibrator"), json!({ "op": "describe", "checkpoint": champion }), attempt)?;
        let digest = str_field(&out, "dataset_digest")?;
        Ok(format!("datasets/{}", agentic_core::digest::hex_of(digest)))
    }
}

/// The inputs of each class's skill that only the host fills.
const HOST_FILLED: &[&str] = &["dataset", "seed_start"];

impl MetaWorldBackend {
    /// What the class's skill gets when a proposal names no params: the objective's work sizes
    /// and the run's tasks.
    fn defaults(&self, class: &str) -> Map<String, Value> {
        let (b, tasks) = (&self.sizes, &self.objective.tasks);
        let params = match class {
            "continue-training" => json!({ "steps": b.more_steps }),
            "dagger-relabel" => json!({ "tasks": tasks, "rollouts": b.dagger_rollouts, "steps": b.more_steps }),
            "baseline" => json!({ "tasks": tasks, "episodes": b.baseline_demos, "steps": b.train_steps }),
            _ => json!({ "tasks": tasks, "episodes": b.more_demos, "steps": b.more_steps }),
        };
        params.as_object().cloned().unwrap_or_default()
    }
}

fn str_field<'a>(v: &'a Value, field: &str) -> Result<&'a str> {
    v.get(field).and_then(Value::as_str).with_context(|| format!("tool output has no string field {field:?}: {v}"))
}

impl Backend for MetaWorldBackend {
    fn act(&mut self, round: u64, champion: Option<&[u8]>, actions: &ActionSet, scratch: &Path) -> Result<ActOutput> {
        let class = actions.strategy_class.as_str();
        // The baseline is collect-demos from nothing: no champion, no dataset.
        let skill = if class == "baseline" { "collect-demos" } else { class };
        if !CLASSES.contains(&skill) {
            bail!("the metaworld backend has no strategy class `{class}` (known: baseline, {})", CLASSES.join(", "));
        }
        // One attempt at ACT: its calls take positions from 0, so a resumed attempt makes the
        // same calls under the same keys and gets the finished ones' stored results.
        let attempt = Scope::attempt(&self.ledger.header()?.run_id);
        let (champion_path, dataset) = match champion {
            Some(c) if class != "baseline" => {
                let path = self.stage(scratch, "champion.npz", c)?;
                let dataset = self.dataset_of(class, round, &path, &attempt)?;
                (Some(path), Some(dataset))
            }
            None if class != "baseline" => bail!("{class} needs a champion to start from"),
            _ => (None, None),
        };
        // The backend's sizes for the class, overridden key by key by a controller's params; the
        // inputs only the host fills (the champion's dataset, the round's training seeds from the
        // training pool) are set last, whatever the proposal said.
        let mut params = self.defaults(class);
        if let Some(Value::Object(given)) = actions.actions.first().map(|a| &a.params) {
            params.extend(given.clone());
        }
        if let Some(d) = &dataset {
            params.insert("dataset".into(), json!(d));
        }
        params.insert("seed_start".into(), json!(training_seeds(&self.objective, round)?));
        let params = Value::Object(params);
        let workdir = scratch.strip_prefix(&self.run_dir).unwrap_or(scratch).to_string_lossy().into_owned();
        let input = json!({ "round": round, "benchmark": self.objective.suite, "champion": champion_path, "workdir": workdir, "params": params });
        let out = self.run_skill(skill, round, &input, &attempt)?;
        let candidate = str_field(&out, "candidate")?;
        let path = agentic_objective::preflight::normalize(&self.run_dir.join(candidate));
        if !path.starts_with(agentic_objective::preflight::normalize(&self.run_dir)) {
            bail!("skill {skill} proposed a candidate outside the run directory: {candidate}");
        }
        let artifact = std::fs::read(&path).with_context(|| format!("reading the candidate {skill} proposed ({candidate})"))?;
        let summary = out.get("summary").and_then(Value::as_str).unwrap_or(skill).to_string();
        let trained_on = out.get("dataset").and_then(Value::as_str).map(str::to_owned).or(dataset);
        let made = self.made(class, round, candidate, trained_on.as_deref(), &attempt)?;
        Ok(ActOutput { artifact, summary, measures_tool: None, made })
    }

    fn params(&self, class: &str) -> ParamUse {
        ParamUse::Skill { defaults: self.defaults(class), host_filled: HOST_FILLED }
    }

    /// Every invocable registry tool, its quality derived from the run's records. None is
    /// measurable here: these tools make checkpoints (whose every one is measured by the gate);
    /// none is itself a policy artifact the evaluator can run.
    fn tool_standings(&self, ledger: &Ledger, suite: &str, threshold: f64, _champion: Option<&Champion>) -> Result<Vec<ToolStanding>> {
        self.registry
            .tools()
            .filter(|t| t.descriptor.invocable)
            .map(|t| {
                let quality = self.registry.quality(t, suite, ledger.quality_of(t.name(), suite)?.as_ref(), threshold);
                Ok(ToolStanding { name: t.name().to_string(), kind: t.descriptor.kind, quality, measurable: false })
            })
            .collect()
    }

    fn evaluate(&self, job: &ShardJob<'_>) -> Result<Evaluation> {
        let Evaluator::Tool { tool: name, .. } = job.evaluator else { bail!("objective.evaluator: the metaworld backend measures with a registry evaluator tool") };
        let tool = self.registry.get(name).with_context(|| format!("objective.evaluator.tool: no tool {name:?} in the registry"))?;
        let dir = agentic_engine::round::scratch_dir(&self.run_dir, job.round).join(format!("eval-{}-{}", job.label, agentic_ledger::now_us()));
        std::fs::create_dir_all(&dir)?;
        let checkpoint = dir.join("candidate.npz");
        std::fs::write(&checkpoint, job.candidate)?;
        let mut ctx = self.context("host", job.round, None)?;
        ctx.cancel = Some(job.cancel.clone());
        if self.objective.executor.kind == ExecutorKind::Ray {
            ctx.ray = Some(self.cluster(tool)?);
        }
        let (evaluation, _) = measure::run_evaluator(tool, &checkpoint, &dir.join("eval"), job.episodes, &ctx)?;
        Ok(evaluation)
    }
}

/// Training seeds one round may use, per task (demonstrations, DAgger rollouts).
pub const TRAINING_SEEDS_PER_ROUND: u64 = 1_000;

/// The first of round `round`'s training seeds: `seed_pools.training.start + 1000 * round`, so
/// rounds never share training episodes and no training episode is an evaluation episode.
pub fn training_seeds(objective: &agentic_objective::Objective, round: u64) -> Result<u64> {
    let pool = objective.seed_pools.training;
    let start = round.checked_mul(TRAINING_SEEDS_PER_ROUND).and_then(|o| pool.start.checked_add(o));
    match start {
        Some(s) if s.saturating_add(TRAINING_SEEDS_PER_ROUND) <= pool.end() => Ok(s),
        _ => bail!("seed_pools.training ({}..{}) has no room for round {round}'s {TRAINING_SEEDS_PER_ROUND} training seeds", pool.start, pool.end()),
    }
}
