//! Every `agentic-robot bench` runs here at a small size, so a change that breaks one is caught
//! by the test suite; the figures themselves are never asserted (benchmarks are not tests of speed).

use crate::common::bin;
use serde_json::Value;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");

fn json(args: &[&str]) -> Value {
    let out = bin().args(args).arg("--json").current_dir(ROOT).assert().success().get_output().stdout.clone();
    serde_json::from_slice(&out).unwrap_or_else(|e| panic!("{args:?}: not JSON ({e})"))
}

#[test]
fn resume_builds_ledgers_past_the_autopilots_dead_end_and_times_them() {
    // 60 rounds: past the point where the autopilot closes every scripted class.
    let rows = json(&["bench", "resume", "--rounds", "5,60", "--samples", "2"]);
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.iter().map(|r| r["rounds"].as_u64().unwrap()).collect::<Vec<_>>(), [5, 60]);
    assert!(rows[1]["events"].as_u64() > rows[0]["events"].as_u64());
    assert!(rows.iter().all(|r| r["median_ms"].as_f64().unwrap() > 0.0));
}

#[test]
fn invoke_and_registry_benchmarks_run_small() {
    let invoke = json(&["bench", "invoke", "--calls", "5"]);
    assert!(invoke["recorded_with_key_ms"]["p50"].as_f64().unwrap() > 0.0, "{invoke}");
    let report = json(&["tools", "conformance", "conformance", "--tools", "tests/fixtures/tools-conformance", "--history", "4", "--crashes", "6"]);
    assert_eq!(report["crashes"]["injected"], 6, "{report}");
    let registry = json(&["bench", "registry", "--tools", "20", "--lookups", "100"]);
    assert!(registry.is_object(), "{registry}");
}

#[test]
fn skills_and_backend_benchmarks_run_small() {
    let skills = json(&["bench", "skills", "--runs", "3"]);
    let languages: Vec<&str> = skills["languages"].as_array().unwrap().iter().map(|l| l["language"].as_str().unwrap()).collect();
    assert_eq!(languages, ["rust", "python", "javascript"], "{skills}");
    for l in skills["languages"].as_array().unwrap() {
        for field in ["bytes", "cold_compile_ms", "cache_load_ms", "run_ms_p50"] {
            assert!(l[field].as_f64().is_some_and(|v| v > 0.0), "{field}: {l}");
        }
    }
    let backend = json(&["bench", "backend", "--episodes", "1", "--tasks", "reach", "--calls", "3", "--repeats", "1"]);
    assert!(backend.is_object(), "{backend}");
    let fetch = json(&["bench", "backend", "--suite", "fetch", "--episodes", "1", "--calls", "3", "--repeats", "1"]);
    assert_eq!((fetch["suite"].as_str(), fetch["episodes"].as_u64()), (Some("fetch"), Some(2)), "{fetch}");
}
