//! What an experiment tracker (MLflow) gets of a run: the objective as flat parameters, one step
//! per round for every metric (the candidate's pooled read and its interval, the champion, the
//! e-value, each task's rate, the training loss), tags for the run's identity and every verdict,
//! and the files worth keeping (the reports, the champion, every round's checkpoint). A pure
//! function of the report's [`Facts`], so the export says what the report says.

use std::path::Path;

use serde_json::{Map, Value, json};

use super::{Facts, interval};

/// MLflow's limit on a parameter value's length; longer values are cut and marked.
const PARAM_CHARS: usize = 6000;

/// The objective flattened to dotted keys (`gate.alpha`), arrays as JSON text.
pub fn params(objective: &Value) -> Map<String, Value> {
    fn walk(prefix: &str, v: &Value, out: &mut Map<String, Value>) {
        match v {
            Value::Object(m) if !m.is_empty() => {
                for (k, v) in m {
                    walk(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, v, out);
                }
            }
            Value::Null => {}
            Value::String(s) => {
                out.insert(prefix.into(), Value::String(cut(s)));
            }
            other => {
                out.insert(prefix.into(), Value::String(cut(&other.to_string())));
            }
        }
    }
    let mut out = Map::new();
    walk("", objective, &mut out);
    out
}

fn cut(s: &str) -> String {
    if s.chars().count() <= PARAM_CHARS { s.to_string() } else { format!("{}…", s.chars().take(PARAM_CHARS - 1).collect::<String>()) }
}

/// One `{key, value, step}` per metric per round (step = round).
pub fn metrics(f: &Facts) -> Vec<Value> {
    let mut out = Vec::new();
    let m = &f.metric;
    for r in &f.rounds {
        let mut push = |key: String, value: Option<f64>| {
            if let Some(v) = value.filter(|v| v.is_finite()) {
                out.push(json!({ "key": key, "value": v, "step": r.round }));
            }
        };
        push(format!("candidate.{m}"), r.value);
        if let Some((lo, hi)) = interval(r) {
            push(format!("candidate.{m}.wilson95_lower"), Some(lo));
            push(format!("candidate.{m}.wilson95_upper"), Some(hi));
        }
        push(format!("champion.{m}"), r.champion);
        push("looks".into(), Some(f64::from(r.looks)));
        push("e_value".into(), r.e_value);
        push("alpha".into(), r.alpha);
        for (task, (k, n)) in &r.per_task {
            push(format!("candidate.{m}.{task}"), (*n > 0).then(|| *k as f64 / *n as f64));
        }
        push("training.loss".into(), r.made["training"]["loss"].as_f64());
        push("training.steps".into(), r.made["training"]["steps"].as_f64());
        push("promoted".into(), Some(f64::from(u8::from(matches!(r.verdict.as_str(), "BASELINE" | "PROGRESS")))));
    }
    out
}

/// Tags: the run's identity and ending, and each round's verdict and class.
pub fn tags(f: &Facts, run_dir: &Path) -> Map<String, Value> {
    let mut t = Map::new();
    let mut put = |k: &str, v: String| {
        t.insert(k.into(), Value::String(v));
    };
    put("mlflow.runName", run_dir.file_name().map_or_else(|| f.run_id.clone(), |n| n.to_string_lossy().into_owned()));
    put("agentic.run_id", f.run_id.clone());
    put("agentic.run_dir", run_dir.display().to_string());
    put("agentic.objective_digest", f.objective_digest.clone());
    put("agentic.suite", f.suite.clone());
    put("agentic.gate", f.rule.clone());
    put("agentic.exit", f.exit.clone().unwrap_or_else(|| "not exited".into()));
    if let Some(reason) = &f.exit_reason {
        put("agentic.exit_reason", reason.clone());
    }
    if let Some(c) = f.champion_round {
        put("agentic.champion_round", c.to_string());
    }
    for r in &f.rounds {
        put(&format!("round.{}.verdict", r.round), r.verdict.clone());
        put(&format!("round.{}.class", r.round), r.class.clone());
    }
    t
}

/// The run's files worth keeping: `(path in the run folder, artifact folder in the tracker)`.
/// Only files that exist are listed.
pub fn files(f: &Facts, run_dir: &Path) -> Vec<(std::path::PathBuf, String)> {
    let mut out = Vec::new();
    let store = run_dir.join("artifacts");
    for r in &f.rounds {
        let champion = f.champion_round == Some(r.round);
        let file = match (&r.checkpoint, &r.candidate) {
            (Some(path), _) => Some(run_dir.join(path)),
            // A backend that writes no checkpoint file: the candidate's bytes in the store.
            (None, Some(digest)) => Some(store.join(agentic_core::digest::hex_of(digest))),
            (None, None) => None,
        };
        let Some(file) = file.filter(|p| p.is_file()) else { continue };
        out.push((file.clone(), format!("checkpoints/round-{}", r.round)));
        if champion {
            out.push((file, "champion".into()));
        }
    }
    out
}

/// The whole document the exporter logs.
pub fn document(f: &Facts, run_dir: &Path, experiment: &str) -> Value {
    let files: Vec<Value> = files(f, run_dir).into_iter().map(|(p, at)| json!({ "path": p, "artifact_path": at })).collect();
    // The objective names where its first run goes; this run's own folder is the one to show.
    let mut params = params(&f.objective);
    params.insert("run_dir".into(), Value::String(run_dir.display().to_string()));
    json!({
        "experiment": experiment,
        "params": params,
        "metrics": metrics(f),
        "summary": { "alpha_spent": f.alpha_spent, "comparisons": f.comparisons, "episodes_spent": f.episodes_spent, "rounds": f.rounds.len() },
        "tags": tags(f, run_dir),
        "files": files,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_objective_becomes_flat_params_and_each_round_one_step_per_metric() {
        let p = params(&json!({ "suite": "quick", "gate": { "rule": "e-process", "alpha": 0.05 }, "tasks": ["reach", "push"], "acceptance": null }));
        assert_eq!(Value::Object(p), json!({ "suite": "quick", "gate.rule": "e-process", "gate.alpha": "0.05", "tasks": "[\"reach\",\"push\"]" }));
        let mut f = Facts { metric: "success_rate".into(), ..Facts::default() };
        for (round, k) in [(0u64, 30u64), (1, 45)] {
            f.rounds.push(super::super::RoundRow {
                round,
                verdict: if round == 0 { "BASELINE".into() } else { "PROGRESS".into() },
                successes: Some(k),
                episodes: Some(100),
                value: Some(k as f64 / 100.0),
                champion: Some(k as f64 / 100.0),
                per_task: [("reach".to_string(), (k / 2, 50))].into(),
                looks: 1,
                ..Default::default()
            });
        }
        let m = metrics(&f);
        let series = |key: &str| m.iter().filter(|x| x["key"] == key).map(|x| (x["step"].as_u64().unwrap(), x["value"].as_f64().unwrap())).collect::<Vec<_>>();
        assert_eq!(series("candidate.success_rate"), [(0, 0.30), (1, 0.45)]);
        assert_eq!(series("candidate.success_rate.reach"), [(0, 0.30), (1, 0.44)]);
        // Wilson 95% of 45/100, hand-checked: [0.356, 0.548].
        assert!((series("candidate.success_rate.wilson95_lower")[1].1 - 0.3561).abs() < 1e-3);
        assert_eq!(series("promoted"), [(0, 1.0), (1, 1.0)]);
        assert!(series("e_value").is_empty(), "a rule without e-values logs none");
        let t = tags(&f, Path::new("/runs/quick-2"));
        assert_eq!(t["mlflow.runName"], "quick-2");
        assert_eq!(t["round.1.verdict"], "PROGRESS");
    }
}
