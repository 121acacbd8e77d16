//! Suites: the benchmark a campaign is measured on, declared as data rather than code.
//!
//! A suite names Gymnasium environment ids (any installed package that registers them), how an
//! episode is observed, how long it lasts and how its success is read from `info`. The Python
//! backend builds every environment from this declaration alone: the host passes the resolved
//! suite to each tool that takes one (`"x-suite": true` in its argument schema), over anything a
//! caller gave, so every tool of a run plays the same episodes.
//!
//! An objective's `suite` is the name of a shipped suite (`suites/*.toml`, compiled in), a path
//! to a suite file (`.toml`, `.yaml`, `.json`), or the suite itself inline. Whichever it is, the
//! run records the whole suite when it is created; editing a suite file afterwards stops the run.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::{Problem, SeedPools};

/// The suite schema, shipped in the repository and compiled into the binary.
pub const SCHEMA: &str = include_str!("../../../schemas/suite.schema.json");

/// The suites that ship with the host, by name.
pub const SHIPPED: &[(&str, &str)] = &[
    ("quick", include_str!("../../../suites/quick.toml")),
    ("mw10", include_str!("../../../suites/mw10.toml")),
    ("mt10", include_str!("../../../suites/mt10.toml")),
    ("fetch", include_str!("../../../suites/fetch.toml")),
];

/// The suite a tool gets when no objective names one (a `tools call` outside any run).
pub const DEFAULT: &str = "mw10";

/// A checked suite: built only by [`shipped`] and [`resolve`], so every instance passed the
/// schema and the checks below (unique task names, a state key list only where it applies).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub family: Family,
    /// Python modules imported before any id is looked up: their import registers the ids.
    #[serde(default)]
    pub imports: Vec<String>,
    #[serde(default)]
    pub observation: ObservationMode,
    /// A dict observation's keys, flattened in this order (default: every key, sorted).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub state_keys: Vec<String>,
    /// The camera image observations come from (`pixels` and `both` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<Camera>,
    /// Steps per episode; an episode also ends when the environment terminates it.
    pub horizon: u32,
    /// Frames per second of the recorded datasets (the environment's control rate).
    pub fps: u32,
    #[serde(default = "default_robot")]
    pub robot_type: String,
    #[serde(default)]
    pub success: Success,
    /// MetaWorld only: how an episode seed picks the task variation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variations: Option<Variations>,
    /// Pools an objective on this suite uses unless it names its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_pools: Option<SeedPools>,
    pub tasks: Vec<Task>,
}

/// How environments are built.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// `gymnasium.make(env, max_episode_steps=horizon)`, reset with the episode seed.
    Gymnasium,
    /// MetaWorld v3's own classes, with its scripted experts as the default demonstrators.
    Metaworld,
}

/// What a policy sees.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ObservationMode {
    #[default]
    State,
    /// Rendered images only (MuJoCo offscreen, `MUJOCO_GL=egl`).
    Pixels,
    /// The state vector and rendered images.
    Both,
}

/// A rendered camera.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    #[serde(default = "default_camera")]
    pub name: String,
    pub width: u32,
    pub height: u32,
}

/// How an episode's success is read: `info[key]` truthy at any step, or at the last one.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct Success {
    pub key: String,
    #[serde(default)]
    pub when: SuccessWhen,
}

impl Default for Success {
    fn default() -> Self {
        Success { key: "success".into(), when: SuccessWhen::Any }
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SuccessWhen {
    #[default]
    Any,
    Final,
}

/// MetaWorld's task variations.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Variations {
    /// The episode seed draws the variation from the environment's own distribution.
    Seeded,
    /// MT10's published variations (`MT10(seed=0)`'s 50 per task): seed s < 50 plays variation s, any
    /// other seed a fresh one from the environment's own distribution.
    Benchmark,
}

/// One task of a suite.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Task {
    /// The name objectives and tools use.
    pub name: String,
    /// The Gymnasium id (or MetaWorld's environment name).
    pub env: String,
    /// The language instruction datasets record as the task string.
    pub instruction: String,
    /// Who demonstrates it: `module:function` (returns an object with `get_action(obs)`) or
    /// `checkpoint:PATH` (a policy checkpoint); MetaWorld's scripted expert by default there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expert: Option<String>,
    /// Keyword arguments for `gymnasium.make`.
    #[serde(default, skip_serializing_if = "serde_json::Map::is_empty")]
    pub kwargs: serde_json::Map<String, Value>,
}

fn default_robot() -> String {
    "unknown".into()
}
fn default_camera() -> String {
    "default".into()
}

impl Suite {
    /// The task names, in declared order.
    pub fn task_names(&self) -> Vec<&str> {
        self.tasks.iter().map(|t| t.name.as_str()).collect()
    }

    /// The suite as the JSON a tool receives.
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).expect("a suite serialises")
    }
}

/// The shipped suite `name`, if there is one.
pub fn shipped(name: &str) -> Option<Suite> {
    // Parsed and checked once: every call context of a run bound before suites were recorded
    // (and every scripted one) looks its suite up here.
    static PARSED: OnceLock<Vec<Suite>> = OnceLock::new();
    let parsed = PARSED.get_or_init(|| {
        SHIPPED
            .iter()
            .map(|(_, text)| {
                let value: Value = toml::from_str(text).expect("a shipped suite is TOML");
                checked(&value, "suite").expect("a shipped suite passes its checks")
            })
            .collect()
    });
    parsed.iter().find(|s| s.name == name).cloned()
}

/// The names of the shipped suites.
pub fn shipped_names() -> Vec<&'static str> {
    SHIPPED.iter().map(|(n, _)| *n).collect()
}

/// What an objective's `suite` field resolved to: the suite, and the file it came from.
#[derive(Debug, Clone)]
pub struct Resolved {
    pub suite: Suite,
    pub file: Option<PathBuf>,
}

/// Whether `given` names a file rather than a shipped suite.
pub fn is_path(given: &str) -> bool {
    given.contains('/') || [".toml", ".yaml", ".yml", ".json"].iter().any(|e| given.ends_with(e))
}

/// Resolves an objective's `suite` value (a shipped name, a file relative to `base`, or an
/// inline suite); every problem is located under `suite`.
pub fn resolve(given: &Value, base: &Path) -> Result<Resolved, Vec<Problem>> {
    match given {
        Value::String(name) if !is_path(name) => shipped(name).map(|suite| Resolved { suite, file: None }).ok_or_else(|| {
            vec![Problem::new("suite", format!("{name:?} is not a shipped suite ({}); name a suite file (e.g. suites/{name}.toml) or declare the suite inline", shipped_names().join(", ")))]
        }),
        Value::String(file) => {
            let path = crate::absolute_under(base, Path::new(file));
            let bytes = std::fs::read(&path).map_err(|e| vec![Problem::new("suite", format!("cannot read suite file {}: {e}", path.display()))])?;
            let value = crate::parse_text(&path, &bytes)
                .map_err(|(line, column, message)| vec![Problem::new("suite", format!("cannot parse suite file {} at line {line}, column {column}: {message}", path.display()))])?;
            let suite = checked(&value, "suite")?;
            Ok(Resolved { suite, file: Some(path) })
        }
        Value::Object(_) => Ok(Resolved { suite: checked(given, "suite")?, file: None }),
        _ => Err(vec![Problem::new("suite", "expected a shipped suite's name, a suite file's path, or an inline suite")]),
    }
}

fn validator() -> &'static jsonschema::Validator {
    static VALIDATOR: OnceLock<jsonschema::Validator> = OnceLock::new();
    VALIDATOR.get_or_init(|| {
        let schema: Value = serde_json::from_str(SCHEMA).expect("shipped suite schema is JSON");
        jsonschema::validator_for(&schema).expect("shipped suite schema compiles")
    })
}

/// `value` checked against the schema and the rules it cannot express, as a [`Suite`].
pub fn checked(value: &Value, field: &str) -> Result<Suite, Vec<Problem>> {
    let at = |pointer: &str| {
        let inner = crate::field_path(pointer);
        if inner == "(root)" { field.to_string() } else { format!("{field}.{inner}") }
    };
    let mut problems: Vec<Problem> = validator().iter_errors(value).map(|e| Problem::new(at(e.instance_path().as_str()), e.to_string())).collect();
    if !problems.is_empty() {
        return Err(problems);
    }
    let suite: Suite = serde_json::from_value(value.clone()).map_err(|e| vec![Problem::new(field, e.to_string())])?;
    let (mut names, mut instructions) = (BTreeSet::new(), BTreeSet::new());
    for (i, t) in suite.tasks.iter().enumerate() {
        if !names.insert(t.name.as_str()) {
            problems.push(Problem::new(format!("{field}.tasks[{i}].name"), format!("{:?} names two tasks; task names are unique", t.name)));
        }
        // Datasets key tasks by their instruction (LeRobot's task string): two tasks with one
        // instruction would read back as one.
        if !instructions.insert(t.instruction.as_str()) {
            problems.push(Problem::new(format!("{field}.tasks[{i}].instruction"), format!("{:?} is another task's instruction; each task's is its own", t.instruction)));
        }
    }
    let family = |what: &str, f: Family| Problem::new(format!("{field}.{what}"), format!("applies to the {} family only", if f == Family::Metaworld { "metaworld" } else { "gymnasium" }));
    if suite.family == Family::Gymnasium && suite.variations.is_some() {
        problems.push(family("variations", Family::Metaworld));
    }
    if suite.family == Family::Metaworld && !suite.state_keys.is_empty() {
        problems.push(family("state_keys", Family::Gymnasium));
    }
    match (suite.observation, &suite.camera) {
        (ObservationMode::State, Some(_)) => problems.push(Problem::new(format!("{field}.camera"), "is for image observations; set `observation: pixels` or `both`, or drop the camera")),
        (ObservationMode::Pixels | ObservationMode::Both, None) => problems.push(Problem::new(format!("{field}.camera"), "image observations need a camera: {name, width, height}")),
        _ => {}
    }
    if problems.is_empty() { Ok(suite) } else { Err(problems) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn every_shipped_suite_passes_its_checks() {
        for name in shipped_names() {
            let s = shipped(name).unwrap();
            assert_eq!(s.name, name, "the file's name matches its key");
        }
        assert_eq!(shipped("mw10").unwrap().task_names(), crate::MW10);
        assert_eq!(shipped("quick").unwrap().task_names(), ["reach", "push", "pick-place"]);
        let mt10 = shipped("mt10").unwrap();
        assert_eq!((mt10.horizon, mt10.variations, mt10.tasks.len()), (500, Some(Variations::Benchmark), 10));
        assert_eq!(shipped("fetch").unwrap().family, Family::Gymnasium);
    }

    #[test]
    fn an_unknown_name_lists_the_shipped_suites() {
        let e = resolve(&json!("mw50"), Path::new(".")).unwrap_err();
        assert_eq!(e[0].field, "suite");
        assert!(e[0].message.contains("quick, mw10, mt10, fetch"), "{}", e[0].message);
    }

    fn inline() -> Value {
        json!({ "name": "mine", "family": "gymnasium", "horizon": 20, "fps": 10,
                "tasks": [{ "name": "a", "env": "CartPole-v1", "instruction": "balance" }] })
    }

    #[test]
    fn an_inline_suite_is_checked_field_by_field() {
        let s = resolve(&inline(), Path::new(".")).unwrap().suite;
        assert_eq!((s.success.key.as_str(), s.success.when, s.observation), ("success", SuccessWhen::Any, ObservationMode::State));
        let mut bad = inline();
        bad["horizon"] = json!(0);
        bad["tasks"][0]["envv"] = json!("x");
        let problems = resolve(&bad, Path::new(".")).unwrap_err();
        let fields: Vec<&str> = problems.iter().map(|p| p.field.as_str()).collect();
        assert!(fields.contains(&"suite.horizon") && fields.contains(&"suite.tasks[0]"), "{problems:?}");
        let mut twice = inline();
        twice["tasks"] = json!([{ "name": "a", "env": "X-v0", "instruction": "i" }, { "name": "a", "env": "Y-v0", "instruction": "j" }, { "name": "b", "env": "Y-v0", "instruction": "i" }]);
        twice["variations"] = json!("seeded");
        twice["observation"] = json!("pixels");
        let fields: Vec<String> = resolve(&twice, Path::new(".")).unwrap_err().into_iter().map(|p| p.field).collect();
        assert_eq!(fields, ["suite.tasks[1].name", "suite.tasks[2].instruction", "suite.variations", "suite.camera"]);
    }

    #[test]
    fn a_suite_file_is_read_relative_to_the_objective_and_kept_for_the_digest() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("mine.yaml"), serde_json::to_string(&inline()).unwrap()).unwrap();
        let r = resolve(&json!("mine.yaml"), dir.path()).unwrap();
        assert_eq!(r.suite.name, "mine");
        assert!(r.file.as_ref().is_some_and(|p| p.ends_with("mine.yaml")));
        let missing = resolve(&json!("./gone.toml"), dir.path()).unwrap_err();
        assert!(missing[0].message.contains("cannot read suite file"), "{missing:?}");
        std::fs::write(dir.path().join("bad.toml"), "name = = 1").unwrap();
        let bad = resolve(&json!("bad.toml"), dir.path()).unwrap_err();
        assert!(bad[0].message.contains("line 1"), "{bad:?}");
    }
}
