//! The immutable objective: what a run optimises, how it is measured, when it may stop.
//!
//! An objective is loaded once per controller start and once per round (Bind). Loading never
//! half-applies: the file is parsed, checked against `schemas/objective.schema.json`, then checked
//! semantically (command preflight, seed/episode consistency, holdout disjointness), and only a
//! file with no problem at all becomes an [`Objective`]. Its digest is the sha256 of the file's
//! exact bytes, so a whitespace edit is a change too.

pub mod preflight;
pub mod suite;

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use agentic_core::digest::{self, Sha256Hex};
use agentic_core::document;
pub use agentic_gate::config::{Comparison, GateConfig, GateRule};

/// The objective schema, shipped in the repository and compiled into the binary.
pub const SCHEMA: &str = include_str!("../../../schemas/objective.schema.json");

/// The only placeholders an evaluator command may use.
pub const EVAL_PLACEHOLDERS: &[&str] = &["checkpoint", "eval_dir"];

/// The built-in evaluator tool of the scripted backend.
pub const SCRIPTED_EVALUATOR: &str = "scripted.evaluate";

/// A validated objective. Constructed only by [`load`] / [`parse`], so every instance passed
/// every check.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Objective {
    pub run_dir: PathBuf,
    /// The suite's name (tool quality and the notebook are keyed by it).
    pub suite: String,
    /// The Python backend's suite, whole, as the run records it in `run_created`: a later
    /// release's shipped suite or an edited suite file never changes a run's episodes. (A run
    /// recorded before suites were declared has none and keeps its shipped suite by name.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub suite_spec: Option<suite::Suite>,
    #[serde(default)]
    pub backend: BackendKind,
    pub metric: String,
    pub comparison: Comparison,
    pub target: f64,
    pub evaluator: Evaluator,
    #[serde(default = "default_tasks")]
    pub tasks: Vec<String>,
    pub seeds: Seeds,
    pub episodes: u32,
    #[serde(default)]
    pub gate: GateConfig,
    /// Where the host draws episodes from: every look a fresh evaluation block, every
    /// demonstration or rollout from the training pool; the two never meet.
    #[serde(default)]
    pub seed_pools: SeedPools,
    /// What the read that decides `EXIT_TARGET_MET` must show.
    #[serde(default)]
    pub exit_criterion: ExitCriterion,
    #[serde(default = "default_stagnation")]
    pub stagnation_rounds: u32,
    pub budget: Budget,
    pub allowed_executables: Vec<String>,
    #[serde(default)]
    pub acceptance: Option<Acceptance>,
    /// The rate a tool must be shown to reach (Wilson lower bound) to be labelled effective on
    /// this benchmark; defaults to `target`.
    #[serde(default)]
    pub tool_quality_threshold: Option<f64>,
    /// The tool descriptor folder, relative to the objective's folder (default `tools` there).
    #[serde(default)]
    pub tools: Option<PathBuf>,
    /// The tool each kind resolves to for skills (`trainer: lerobot-train`): a skill asks for
    /// "the trainer" and gets this campaign's. Unlisted kinds resolve to the tool named like the kind.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub kinds: BTreeMap<String, String>,
    /// The skill library folder, relative to the objective's folder (default `skills` there).
    #[serde(default)]
    pub skills: Option<PathBuf>,
    /// The notebook shared by every run of the suite, relative to the objective's folder
    /// (default `notebooks/SUITE.jsonl` there).
    #[serde(default)]
    pub notebook: Option<PathBuf>,
    /// Candidate skills an unattended controller may use for exploration (validated skills need
    /// no listing; deprecated ones never run).
    #[serde(default)]
    pub explore_skills: Vec<String>,
    /// The Python backend's sizes for each class's work; unset fields keep its defaults.
    #[serde(default, skip_serializing_if = "Work::is_default")]
    pub work: Work,
    /// Bounds for every skill run in this campaign, applied over each SKILL.md's own limits.
    #[serde(default)]
    pub skill_limits: LimitOverrides,
    /// Where the host's evaluations run: shards on a local pool of backend workers (the
    /// default) or as Ray tasks.
    #[serde(default, skip_serializing_if = "Executor::is_default")]
    pub executor: Executor,
}

/// Where an evaluation's shards run. Every evaluation the host runs is split into `shards`
/// rectangles (all tasks x a share of the seeds) per reading; at most `workers` run at once.
/// The results do not depend on either: the host assembles the shards in declared order.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq, Default)]
pub struct Executor {
    #[serde(default)]
    pub kind: ExecutorKind,
    /// Shards evaluated at once (default: this machine's cores).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workers: Option<u32>,
    /// Shards per reading (default: `workers`); more shards than workers balance uneven work.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shards: Option<u32>,
    /// `ray` only: an existing cluster (`HOST:PORT`, or `auto`); without one the run starts a
    /// local cluster of `workers` CPUs and stops it when the run ends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub address: Option<String>,
}

/// Which engine runs the shards.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ExecutorKind {
    /// Backend worker processes on this machine.
    #[default]
    Local,
    /// Ray tasks on a cluster.
    Ray,
}

impl Executor {
    fn is_default(&self) -> bool {
        *self == Executor::default()
    }

    /// Shards evaluated at once: `workers`, or this machine's cores.
    pub fn workers(&self) -> usize {
        self.workers.map_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()), |w| w as usize)
    }

    /// Shards per reading: `shards`, or [`Executor::workers`].
    pub fn shards(&self) -> usize {
        self.shards.map_or_else(|| self.workers(), |s| s as usize)
    }
}

impl Objective {
    /// The stagnation rule, the one place it is written: after `stagnation` non-improving rounds
    /// in a row the next round must switch strategy class (never, with `stagnation_rounds: 0`).
    pub fn must_switch(&self, stagnation: u32) -> bool {
        self.stagnation_rounds > 0 && stagnation >= self.stagnation_rounds
    }

    /// The skill library for an objective loaded from `objective_path`.
    pub fn skills_dir(&self, objective_path: &Path) -> PathBuf {
        beside(objective_path, self.skills.as_deref(), "skills")
    }

    /// The descriptor folder for an objective loaded from `objective_path`.
    pub fn tools_dir(&self, objective_path: &Path) -> PathBuf {
        beside(objective_path, self.tools.as_deref(), "tools")
    }

    /// The suite's notebook for an objective loaded from `objective_path`.
    pub fn notebook_path(&self, objective_path: &Path) -> PathBuf {
        beside(objective_path, self.notebook.as_deref(), &format!("notebooks/{}.jsonl", self.suite))
    }

    /// The seeds of evaluation block `block`: `seeds` shifted by `block` spans (the span is
    /// `max - min + 1` of `seeds`), so block 0 is `seeds` itself and blocks never overlap;
    /// `None` once a block would leave `seed_pools.evaluation`.
    pub fn block_seeds(&self, block: u64) -> Option<Vec<u64>> {
        let seeds = self.seeds.to_vec();
        let (min, max) = (*seeds.iter().min()?, *seeds.iter().max()?);
        let shift = (max - min + 1).checked_mul(block)?;
        let pool = &self.seed_pools.evaluation;
        let top = max.checked_add(shift)?;
        (top < pool.end()).then(|| seeds.iter().map(|s| s + shift).collect())
    }

    /// The suite this objective is measured on, when it is one the Python backend can build
    /// (declared, or shipped under this name); `None` for the scripted backend's labels.
    pub fn suite_spec(&self) -> Option<suite::Suite> {
        self.suite_spec.clone().or_else(|| suite::shipped(&self.suite))
    }

    /// The tool a skill's request for `name` resolves to: the tool `kinds` maps that kind to,
    /// or `name` itself.
    pub fn tool_for<'a>(&'a self, name: &'a str) -> &'a str {
        self.kinds.get(name).map_or(name, String::as_str)
    }

    /// The effective/ineffective threshold for tool quality.
    pub fn quality_threshold(&self) -> f64 {
        self.tool_quality_threshold.unwrap_or(self.target)
    }
}

/// `given` (or `default`) resolved against the objective file's folder.
fn beside(objective_path: &Path, given: Option<&Path>, default: &str) -> PathBuf {
    absolute_under(objective_path.parent().unwrap_or(Path::new(".")), given.unwrap_or(Path::new(default)))
}

/// Which backend executes actions and evaluations.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    /// The deterministic in-process backend of `scripted.rs` (demo and crash tests).
    #[default]
    Scripted,
    /// The Python backend: the suite's Gymnasium environments (MetaWorld, Gymnasium Robotics,
    /// any registered id) and the registry's tools (`metaworld.rs`). `gymnasium` names it too.
    #[serde(alias = "gymnasium")]
    Metaworld,
}

/// How a candidate is measured: a registry tool, or an argv template.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Evaluator {
    Tool {
        tool: String,
        #[serde(default)]
        args: serde_json::Map<String, Value>,
    },
    Command {
        command: Vec<String>,
    },
}

/// Sizes of the Python backend's work per strategy class (`None`: the backend's default).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Work {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline_demos: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub more_demos: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_steps: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub more_steps: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dagger_rollouts: Option<u64>,
}

impl Work {
    fn is_default(&self) -> bool {
        *self == Work::default()
    }
}

/// Overrides of a skill run's sandbox limits (`agentic_library::bounds::Limits`), from an objective's
/// `skill_limits` or a SKILL.md's `metadata.limits`; unset fields keep the default.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitOverrides {
    pub fuel: Option<u64>,
    pub deadline_ms: Option<u64>,
    pub memory_bytes: Option<usize>,
    pub instances: Option<usize>,
    pub tables: Option<usize>,
    pub memories: Option<usize>,
    pub output_bytes: Option<usize>,
    pub tool_calls: Option<u32>,
}

/// The tasks of the shipped `mw10` suite (MetaWorld v3 names without `-v3`); `suites/mw10.toml`
/// lists the same (a unit test of `suite` checks it).
pub const MW10: &[&str] = &["reach", "push", "pick-place", "peg-insert-side", "assembly", "pick-place-wall", "push-wall", "coffee-push", "shelf-place", "box-close"];

/// The most seeds one `seeds` field may name (so one look is at most this many per task).
pub const MAX_SEEDS: u64 = 100_000;

/// Seeds are below 2^32: the backends' generators (numpy's legacy seeding, MuJoCo's) take 32-bit seeds.
pub const SEED_SPACE: u64 = 1 << 32;

/// The fixed evaluation seeds; every candidate is evaluated on the same ones (paired).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Seeds {
    List(Vec<u64>),
    Range { start: u64, count: u64 },
}

impl Seeds {
    pub fn to_vec(&self) -> Vec<u64> {
        match self {
            Seeds::List(v) => v.clone(),
            Seeds::Range { start, count } => (*start..start + count).collect(),
        }
    }
}

/// A contiguous range of seeds, `start .. start + count`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct SeedRange {
    pub start: u64,
    pub count: u64,
}

impl SeedRange {
    /// One past the last seed (saturating: a range reaching u64::MAX ends there).
    pub fn end(&self) -> u64 {
        self.start.saturating_add(self.count)
    }

    pub fn contains(&self, seed: u64) -> bool {
        (self.start..self.end()).contains(&seed)
    }

    pub fn overlaps(&self, other: &SeedRange) -> bool {
        self.start < other.end() && other.start < self.end()
    }
}

/// The host's seed pools. Evaluation blocks (selection and confirmation looks, exit reads) come
/// from `evaluation`; data a tool or skill collects (demonstrations, DAgger rollouts) from
/// `training`. The acceptance holdout has its own seeds, outside both.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub struct SeedPools {
    #[serde(default = "default_evaluation_pool")]
    pub evaluation: SeedRange,
    #[serde(default = "default_training_pool")]
    pub training: SeedRange,
}

impl Default for SeedPools {
    fn default() -> Self {
        SeedPools { evaluation: default_evaluation_pool(), training: default_training_pool() }
    }
}

fn default_evaluation_pool() -> SeedRange {
    SeedRange { start: 0, count: 100_000 }
}

fn default_training_pool() -> SeedRange {
    SeedRange { start: 100_000, count: 900_000 }
}

/// What the exit read (the holdout, or a fresh evaluation block when there is none) must show
/// for `EXIT_TARGET_MET`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ExitCriterion {
    /// The one-sided Wilson bound, at the level this read's share of alpha allows, clears the
    /// target (the lower bound for `>=`/`>`, the upper for `<=`/`<`).
    #[default]
    LowerBound,
    /// The read's point estimate meets the target.
    Point,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Budget {
    #[serde(default)]
    pub max_rounds: Option<u64>,
    #[serde(default)]
    pub max_episodes: Option<u64>,
    #[serde(default)]
    pub max_wall_time_s: Option<f64>,
}

/// The locked holdout: read only in the acceptance phase.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Acceptance {
    pub evaluator: Evaluator,
    #[serde(default = "default_tasks")]
    pub tasks: Vec<String>,
    pub seeds: Seeds,
    pub episodes: u32,
    pub target: f64,
}

fn default_tasks() -> Vec<String> {
    vec!["default".to_string()]
}
fn default_stagnation() -> u32 {
    2
}

/// One thing wrong with an objective, located by its field path (`gate.alpha`, `evaluator.command[2]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    pub field: String,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

impl Problem {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Problem { field: field.into(), message: message.into() }
    }
}

/// Why an objective could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ObjectiveError {
    #[error("cannot read objective {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("cannot parse objective {path} at line {line}, column {column}: {message}")]
    Parse { path: PathBuf, line: usize, column: usize, message: String },
    #[error("objective {path} has {} problem(s):\n{}", .problems.len(), list(.problems))]
    Invalid { path: PathBuf, problems: Vec<Problem> },
}

fn list(problems: &[Problem]) -> String {
    problems.iter().map(|p| format!("  {p}")).collect::<Vec<_>>().join("\n")
}

impl ObjectiveError {
    /// Exit status for the CLI: 1 for a file with problems, 2 for one that cannot be read or parsed.
    pub fn exit_code(&self) -> i32 {
        match self {
            ObjectiveError::Invalid { .. } => 1,
            ObjectiveError::Read { .. } | ObjectiveError::Parse { .. } => 2,
        }
    }
}

/// A loaded objective together with the facts the run binds: its digest and where it came from.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub objective: Objective,
    /// sha256 of the file's exact bytes.
    pub digest: Sha256Hex,
    /// The objective file, as given.
    pub path: PathBuf,
    /// The run directory, resolved against the objective file's folder.
    pub run_dir: PathBuf,
    /// The suite file the objective names: before each generation's decisions the engine
    /// resolves it again and refuses to go on unless it still declares the run's suite.
    pub suite_file: Option<PathBuf>,
}

/// The example objective in the format `path`'s extension selects: the commented YAML, or the
/// same objective as TOML (`.toml`) or JSON (`.json`), which carry no comments.
pub fn example_for(path: &Path) -> String {
    let value = || document::parse_yaml(EXAMPLE).expect("the shipped example parses");
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => {
            format!("# An agentic-robotics objective; `agentic-robot init objective.yaml` writes it with comments.\n{}", toml::to_string_pretty(&value()).expect("the example is TOML-representable"))
        }
        Some("json") => serde_json::to_string_pretty(&value()).expect("serializes") + "\n",
        _ => EXAMPLE.to_owned(),
    }
}

/// Reads, parses and fully checks an objective file.
pub fn load(path: &Path) -> Result<Loaded, ObjectiveError> {
    let bytes = std::fs::read(path).map_err(|source| ObjectiveError::Read { path: path.to_path_buf(), source })?;
    parse(path, &bytes)
}

/// Parses and checks objective bytes; `path` picks the format (`.toml` is TOML, anything else
/// YAML, which JSON also is) and anchors relative paths.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<Loaded, ObjectiveError> {
    parse_bound(path, bytes, None)
}

/// [`parse`] for the objective bytes a run bound, with `recorded`: the objective as its
/// `run_created` event recorded it. The run's suite is the recorded one, so a run replays,
/// verifies and exports without its suite file (the engine still compares that file with it
/// before driving the run on); a run recorded before suites were declared keeps its suite by
/// name.
pub fn parse_bound(path: &Path, bytes: &[u8], recorded: Option<&Value>) -> Result<Loaded, ObjectiveError> {
    let mut value = parse_document(path, bytes)?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut problems = schema_problems(&value);
    let suite_file = match with_suite(&mut value, &base, recorded) {
        Ok(file) => file,
        Err(p) => {
            problems.extend(p);
            None
        }
    };
    problems.extend(semantic_problems(&value, &base));
    if !problems.is_empty() {
        return Err(ObjectiveError::Invalid { path: path.to_path_buf(), problems });
    }
    let objective: Objective = serde_json::from_value(value).map_err(|e| ObjectiveError::Invalid { path: path.to_path_buf(), problems: vec![Problem::new("(root)", e.to_string())] })?;
    let run_dir = absolute_under(&base, &objective.run_dir);
    Ok(Loaded { objective, digest: digest::sha256(bytes), path: path.to_path_buf(), run_dir, suite_file })
}

/// Resolves the Python backend's suite in place: `suite` becomes its name, the suite is kept as
/// `suite_spec` (the run records it), and the suite's tasks and seed pools fill the objective's
/// where it gives none, pool by pool (so every later check sees what the run will use). With
/// `recorded` (a run's), the recorded suite stands in for a suite file. Returns the suite file
/// the objective names.
fn with_suite(value: &mut Value, base: &Path, recorded: Option<&Value>) -> Result<Option<PathBuf>, Vec<Problem>> {
    let python = value.get("backend").and_then(Value::as_str).is_some_and(|b| b != "scripted");
    let Some(given) = value.get("suite").cloned() else { return Ok(None) };
    if !python {
        return match given.as_str() {
            Some(label) if !label.is_empty() && label.len() <= 64 && label.bytes().all(|b| b.is_ascii_alphanumeric() || b"_.-".contains(&b)) => Ok(None),
            _ => Err(vec![Problem::new("suite", "the scripted backend takes a suite name as a label ([A-Za-z0-9_.-], at most 64 characters); declared suites are for the Python backend")]),
        };
    }
    let file = given.as_str().filter(|g| suite::is_path(g)).map(|g| absolute_under(base, Path::new(g)));
    let (spec, record) = match recorded {
        Some(r) => match r.get("suite_spec") {
            Some(spec) => (suite::checked(spec, "suite")?, true),
            // Bound before suites were declared: the shipped suite of that name, unrecorded.
            None => (suite::resolve(&given, base)?.suite, false),
        },
        None => (suite::resolve(&given, base)?.suite, true),
    };
    let Value::Object(o) = value else { return Ok(None) };
    o.insert("suite".into(), Value::String(spec.name.clone()));
    if record {
        o.insert("suite_spec".into(), spec.to_json());
    }
    o.entry("tasks").or_insert_with(|| spec.task_names().into());
    if let Some(pools) = &spec.seed_pools {
        let Value::Object(given) = o.entry("seed_pools").or_insert_with(|| Value::Object(Default::default())) else { return Ok(file) };
        for (name, pool) in [("evaluation", pools.evaluation), ("training", pools.training)] {
            given.entry(name).or_insert_with(|| serde_json::to_value(pool).expect("a pool serialises"));
        }
    }
    Ok(file)
}

fn parse_document(path: &Path, bytes: &[u8]) -> Result<Value, ObjectiveError> {
    parse_text(path, bytes).map_err(|(line, column, message)| ObjectiveError::Parse { path: path.to_path_buf(), line, column, message })
}

/// A hand-written document (an objective, a suite file) as JSON: TOML for `.toml`, else YAML
/// (which JSON also is), each bounded before it is parsed; an error is (line, column, message).
fn parse_text(path: &Path, bytes: &[u8]) -> Result<Value, (usize, usize, String)> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let (line, column) = document::line_column(bytes, e.valid_up_to());
        (line, column, "file is not UTF-8".to_string())
    })?;
    if path.extension().is_some_and(|e| e == "toml") {
        document::check_bounds(text).map_err(|r| (r.line, r.column, r.message))?;
        toml::from_str::<Value>(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| document::line_column(bytes, s.start));
            (line, column, e.message().to_string())
        })
    } else {
        document::parse_yaml(text).map_err(|r| (r.line, r.column, r.message))
    }
}

fn validator() -> &'static jsonschema::Validator {
    static VALIDATOR: OnceLock<jsonschema::Validator> = OnceLock::new();
    VALIDATOR.get_or_init(|| {
        let schema: Value = serde_json::from_str(SCHEMA).expect("shipped objective schema is JSON");
        jsonschema::validator_for(&schema).expect("shipped objective schema compiles")
    })
}

fn schema_problems(value: &Value) -> Vec<Problem> {
    validator().iter_errors(value).map(|e| Problem::new(field_path(e.instance_path().as_str()), e.to_string())).collect()
}

/// Turns a JSON pointer (`/evaluator/command/2`) into a field path (`evaluator.command[2]`).
pub fn field_path(pointer: &str) -> String {
    if pointer.is_empty() {
        return "(root)".into();
    }
    let mut out = String::new();
    for segment in pointer.split('/').skip(1) {
        let segment = segment.replace("~1", "/").replace("~0", "~");
        if segment.bytes().all(|b| b.is_ascii_digit()) && !out.is_empty() {
            out.push_str(&format!("[{segment}]"));
        } else {
            if !out.is_empty() {
                out.push('.');
            }
            out.push_str(&segment);
        }
    }
    out
}

/// Checks the schema cannot express. They read the raw document so that they run (and report)
/// even when the schema already found problems elsewhere.
fn semantic_problems(value: &Value, base: &Path) -> Vec<Problem> {
    let mut problems = Vec::new();
    let run_dir = value.get("run_dir").and_then(Value::as_str).map(|d| absolute_under(base, Path::new(d)));
    let allowed: Vec<String> = strings(value.get("allowed_executables"));

    for (field, evaluator) in [("evaluator", value.get("evaluator")), ("acceptance.evaluator", value.pointer("/acceptance/evaluator"))] {
        if let Some(argv) = evaluator.and_then(|e| e.get("command")).and_then(Value::as_array) {
            let argv: Vec<String> = argv.iter().filter_map(|a| a.as_str().map(str::to_owned)).collect();
            problems.extend(preflight::check(&format!("{field}.command"), &argv, EVAL_PLACEHOLDERS, &allowed, run_dir.as_deref()));
        }
    }

    let backend = value.get("backend").and_then(Value::as_str).unwrap_or("scripted");
    if backend == "scripted" {
        let tool = value.pointer("/evaluator/tool").and_then(Value::as_str);
        if tool != Some(SCRIPTED_EVALUATOR) {
            problems.push(Problem::new("evaluator", format!("the scripted backend measures with the built-in tool `{SCRIPTED_EVALUATOR}`; give `evaluator: {{tool: {SCRIPTED_EVALUATOR}}}`")));
        }
    }

    if backend != "scripted" {
        if value.pointer("/evaluator/tool").and_then(Value::as_str).is_none() {
            problems.push(Problem::new("evaluator", "the Python backend measures with a registry evaluator: give `evaluator: {tool: evaluator}`"));
        }
        let spec = value.get("suite_spec").and_then(|s| serde_json::from_value::<suite::Suite>(s.clone()).ok()).or_else(|| value.get("suite").and_then(Value::as_str).and_then(suite::shipped));
        if let Some(spec) = spec {
            let names = spec.task_names();
            for (field, tasks) in [("tasks", value.get("tasks")), ("acceptance.tasks", value.pointer("/acceptance/tasks"))] {
                for (i, t) in tasks.and_then(Value::as_array).into_iter().flatten().enumerate() {
                    if let Some(t) = t.as_str().filter(|t| !names.contains(t)) {
                        problems.push(Problem::new(format!("{field}[{i}]"), format!("{t:?} is not a task of suite {}; expected one of {}", spec.name, names.join(", "))));
                    }
                }
            }
        }
    }

    if backend == "scripted" && value.get("kinds").and_then(Value::as_object).is_some_and(|k| !k.is_empty()) {
        problems.push(Problem::new("kinds", "chooses the tools skills reach on the Python backend; the scripted backend runs no registry tools"));
    }
    // Every skill starts a run as a candidate, so with none listed for exploration no round
    // after the baseline could ever run (each would need a person).
    if value.get("explore_skills").and_then(Value::as_array).is_none_or(Vec::is_empty) {
        problems.push(Problem::new("explore_skills", "lists no skill; every skill starts a run as a candidate, so no round after the baseline could run unattended. List the skills the campaign may explore, e.g. [continue-training, collect-demos, dagger-relabel]"));
    }
    let ray = value.pointer("/executor/kind").and_then(Value::as_str) == Some("ray");
    if !ray && value.pointer("/executor/address").is_some() {
        problems.push(Problem::new("executor.address", "names a Ray cluster, but executor.kind is not `ray`; give `kind: ray` or drop the address"));
    }
    if ray && backend != "metaworld" {
        problems.push(Problem::new("executor.kind", format!("`ray` runs the evaluator tool's Python shards on a cluster; the {backend} backend evaluates in-process (use `kind: local`)")));
    }
    check_episodes(value, "", &mut problems);
    check_episodes(value, "/acceptance", &mut problems);
    check_success_rate_targets(value, &mut problems);
    check_seed_pools(value, &mut problems);

    if let (Some(max), Some(per_eval)) = (value.pointer("/budget/max_episodes").and_then(Value::as_u64), value.get("episodes").and_then(Value::as_u64))
        && max < per_eval
    {
        problems.push(Problem::new("budget.max_episodes", format!("{max} is fewer than one evaluation ({per_eval} episodes); the baseline could not be measured")));
    }
    problems
}

fn strings(value: Option<&Value>) -> Vec<String> {
    value.and_then(Value::as_array).map_or_else(Vec::new, |a| a.iter().filter_map(|s| s.as_str().map(str::to_owned)).collect())
}

/// The seeds a `seeds` field names, or `None` where the schema refuses it (a range too long to
/// list or past the seed space is never expanded: these checks run before the schema's verdict).
fn seeds_of(value: Option<&Value>) -> Option<Vec<u64>> {
    let seeds: Seeds = serde_json::from_value(value?.clone()).ok()?;
    match seeds {
        Seeds::Range { start, count } if count > MAX_SEEDS || start.saturating_add(count) > SEED_SPACE => None,
        seeds => Some(seeds.to_vec()),
    }
}

fn tasks_of(section: Option<&Value>) -> Vec<String> {
    match section.and_then(|s| s.get("tasks")) {
        Some(t) => strings(Some(t)),
        None => default_tasks(),
    }
}

/// `episodes` must equal len(tasks) x len(seeds): every episode is one (task, seed) pair.
fn check_episodes(root: &Value, section: &str, problems: &mut Vec<Problem>) {
    let Some(s) = root.pointer(section) else {
        return;
    };
    let (Some(episodes), Some(seeds)) = (s.get("episodes").and_then(Value::as_u64), seeds_of(s.get("seeds"))) else {
        return;
    };
    let tasks = tasks_of(Some(s)).len() as u64;
    let pairs = tasks * seeds.len() as u64;
    if episodes != pairs {
        let prefix = if section.is_empty() { String::new() } else { format!("{}.", &section[1..]) };
        problems.push(Problem::new(format!("{prefix}episodes"), format!("{episodes} does not match {tasks} task(s) x {} seed(s) = {pairs}; each episode is one (task, seed) pair", seeds.len())));
    }
}

fn check_success_rate_targets(root: &Value, problems: &mut Vec<Problem>) {
    if root.get("metric").and_then(Value::as_str) != Some("success_rate") {
        return;
    }
    for field in ["target", "acceptance.target"] {
        let pointer = format!("/{}", field.replace('.', "/"));
        if let Some(t) = root.pointer(&pointer).and_then(Value::as_f64)
            && !(0.0..=1.0).contains(&t)
        {
            problems.push(Problem::new(field, format!("{t} is not a success rate; expected a number in [0, 1]")));
        }
    }
}

/// The pools never meet: `seeds` (evaluation block 0) lies in the evaluation pool, the training
/// pool is disjoint from it, and the holdout shares no seed with either pool on a shared task.
fn check_seed_pools(root: &Value, problems: &mut Vec<Problem>) {
    let pools: SeedPools = match root.get("seed_pools").map(|p| serde_json::from_value(p.clone())) {
        None => SeedPools::default(),
        Some(Ok(p)) => p,
        Some(Err(_)) => return, // the schema reported it
    };
    let (eval, train) = (pools.evaluation, pools.training);
    let show = |r: &SeedRange| format!("{}..{}", r.start, r.end());
    for (pool, name) in [(eval, "evaluation"), (train, "training")] {
        if pool.end() > SEED_SPACE {
            problems.push(Problem::new(format!("seed_pools.{name}"), format!("{} ends past 2^32; the backends' generators take 32-bit seeds", show(&pool))));
        }
    }
    if eval.overlaps(&train) {
        problems.push(Problem::new("seed_pools.training", format!("{} overlaps the evaluation pool {}; training data must never come from evaluation episodes", show(&train), show(&eval))));
    }
    if let Some(sel) = seeds_of(root.get("seeds"))
        && let Some(out) = sel.iter().find(|s| !eval.contains(**s))
    {
        problems.push(Problem::new("seeds", format!("seed {out} is outside the evaluation pool {} (seed_pools.evaluation)", show(&eval))));
    }
    let Some(acc) = root.get("acceptance") else {
        return;
    };
    let Some(hold) = seeds_of(acc.get("seeds")) else {
        return;
    };
    let sel_tasks: BTreeSet<String> = tasks_of(Some(root)).into_iter().collect();
    let hold_tasks: BTreeSet<String> = tasks_of(Some(acc)).into_iter().collect();
    if sel_tasks.is_disjoint(&hold_tasks) {
        return;
    }
    for (pool, name) in [(eval, "evaluation"), (train, "training")] {
        let shared: Vec<String> = hold.iter().filter(|s| pool.contains(**s)).take(5).map(u64::to_string).collect();
        if !shared.is_empty() {
            problems.push(Problem::new(
                "acceptance.seeds",
                format!("seed(s) {} lie in the {name} pool {} on a shared task; a holdout must not overlap any episode the campaign selects or trains on", shared.join(", "), show(&pool)),
            ));
        }
    }
}

/// `path` if absolute, else `base/path`, with `.` and `..` folded lexically.
pub fn absolute_under(base: &Path, path: &Path) -> PathBuf {
    let joined = if path.is_absolute() {
        path.to_path_buf()
    } else {
        let base = if base.as_os_str().is_empty() { Path::new(".") } else { base };
        let base = std::path::absolute(base).unwrap_or_else(|_| base.to_path_buf());
        base.join(path)
    };
    preflight::normalize(&joined)
}

/// The commented example `agentic-robot init` writes.
pub const EXAMPLE: &str = include_str!("../../../examples/quick/objective.yaml");

#[cfg(test)]
mod tests;
