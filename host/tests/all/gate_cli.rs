//! `agentic-robot gate ...` prints the documented values, and a campaign runs under every rule.

use crate::common;

use crate::common::bin;
use predicates::prelude::*;
use serde_json::Value;

fn json(args: &[&str]) -> Value {
    let out = bin().args(args).arg("--json").assert().success().get_output().stdout.clone();
    serde_json::from_slice(&out).unwrap()
}

fn close(v: &Value, expected: f64, tol: f64) {
    let x = v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"));
    assert!((x - expected).abs() <= tol, "{x} vs {expected}");
}

#[test]
fn compare_mcnemar_wilson_print_the_papers_values() {
    let c = json(&["gate", "compare", "--champion", "55/100", "--challenger", "63/100"]);
    close(&c["half_width"], 0.134644, 5e-7);
    close(&c["threshold"], 0.201966, 5e-7);
    assert_eq!(c["verdict"], "CONFIRM");
    let c = json(&["gate", "compare", "--champion", "55/100", "--challenger", "75/100"]);
    close(&c["half_width"], 0.128368, 5e-7);
    assert_eq!(c["verdict"], "PROGRESS");
    let c = json(&["gate", "compare", "--champion", "55/100", "--challenger", "75/100", "--comparison", "<="]);
    assert_eq!(c["verdict"], "REGRESSION");

    let m = json(&["gate", "mcnemar", "--b", "3", "--c", "15"]);
    assert_eq!(m["method"], "exact");
    close(&m["p_value"], 0.007538, 5e-7);
    let m = json(&["gate", "mcnemar", "--b", "10", "--c", "25"]);
    assert_eq!(m["method"], "chi2");
    close(&m["statistic"], 5.6, 1e-9);
    close(&m["p_value"], 0.01796, 5e-6);
    assert_eq!(json(&["gate", "mcnemar", "--b", "2", "--c", "3"])["method"], "inconclusive");

    close(&json(&["gate", "wilson", "2/2"])["lower"], 0.3424, 5e-5);
    close(&json(&["gate", "wilson", "46/100"])["lower"], 0.3656, 5e-5);
}

#[test]
fn bad_gate_inputs_name_the_argument() {
    bin().args(["gate", "compare", "--champion", "101/100", "--challenger", "3/4"]).assert().code(2).stderr(predicate::str::contains("--champion"));
    bin().args(["gate", "compare", "--champion", "5/0", "--challenger", "3/4"]).assert().code(2).stderr(predicate::str::contains("N > 0"));
    bin().args(["gate", "wilson", "3/4", "--confidence", "1.2"]).assert().code(1).stderr(predicate::str::contains("confidence = 1.2"));
    bin().args(["gate", "compare", "--champion", "1/2", "--challenger", "1/2", "--margin=-1"]).assert().code(1).stderr(predicate::str::contains("margin = -1"));
    // --k 4294967295 aborted allocating 34 GB; sizes are bounded where they are parsed.
    bin().args(["gate", "study", "selection", "--k", "4294967295"]).assert().code(2).stderr(predicate::str::contains("--k").and(predicate::str::contains("2..=10000")));
    bin().args(["gate", "study", "campaign", "--candidates", "0"]).assert().code(2).stderr(predicate::str::contains("--candidates"));
    // A u64 sum of these wrapped around to 4 and read "inconclusive".
    let huge = json(&["gate", "mcnemar", "--b", "18446744073709551612", "--c", "10"]);
    assert_eq!(huge["method"], "chi2");
    assert!(huge["p_value"].as_f64().unwrap() < 1e-300, "{huge}");
}

#[test]
fn eprocess_on_empty_files_is_an_error_not_a_verdict() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.jsonl");
    std::fs::write(&empty, "").unwrap();
    let e = empty.to_str().unwrap();
    bin().args(["gate", "eprocess", "--outcomes", &format!("{e},{e}")]).assert().code(1).stderr(predicate::str::contains("empty.jsonl has no episode lines"));
}

fn episodes(dir: &std::path::Path, name: &str, successes: impl Fn(u64) -> bool, n: u64) -> String {
    let lines: String = (0..n).map(|s| format!("{{\"task\":\"reach\",\"seed\":{s},\"success\":{}}}\n", successes(s))).collect();
    let path = dir.join(name);
    std::fs::write(&path, lines).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn eprocess_reads_paired_outcome_files() {
    let dir = tempfile::tempdir().unwrap();
    let champ = episodes(dir.path(), "champion.jsonl", |s| s % 2 == 0, 400);
    let better = episodes(dir.path(), "better.jsonl", |s| s % 2 == 0 || s % 3 == 0, 400);
    let e = json(&["gate", "eprocess", "--outcomes", &format!("{champ},{better}")]);
    assert_eq!(e["decision"], "PROGRESS");
    assert_eq!(e["path"].as_array().unwrap().len(), 4);
    assert_eq!(e["state"]["n_minus"], 0);
    let same = json(&["gate", "eprocess", "--outcomes", &format!("{champ},{champ}"), "--rule", "msprt"]);
    assert_eq!(same["decision"], "NO_PROGRESS");
    assert_eq!(same["path"][3]["e_value"], 1.0);
    // Unpaired files are an error naming the file and the episode.
    let short = episodes(dir.path(), "short.jsonl", |_| true, 399);
    bin().args(["gate", "eprocess", "--outcomes", &format!("{champ},{short}")]).assert().code(1).stderr(predicate::str::contains("short.jsonl").and(predicate::str::contains("(reach, 399)")));
}

#[test]
fn study_prints_every_rule_beside_the_papers_figures() {
    let s = json(&["gate", "study", "--replicates", "2000", "--seed", "3"]);
    let rules: Vec<&str> = s["rules"].as_array().unwrap().iter().map(|r| r["rule"].as_str().unwrap()).collect();
    assert_eq!(rules, ["fixed-ac-1.5", "fixed-12pt", "mcnemar-peeking", "mcnemar-peeking-2s", "e-process-agrapa", "e-process", "msprt"]);
    assert_eq!(s["rules"][6]["paper"]["power"], 0.86);
    let sel = json(&["gate", "study", "selection", "--k", "27", "--replicates", "2000"]);
    assert_eq!(sel["rows"][0]["rule"], "best-of-27");
    assert_eq!(sel["rows"][0]["paper_optimism"], 0.098);
}

#[test]
fn a_campaign_runs_under_each_gate_rule_and_replays() {
    for rule in ["fixed", "e-process", "msprt"] {
        let dir = tempfile::tempdir().unwrap();
        let obj = common::objective(dir.path(), 4);
        let text = std::fs::read_to_string(&obj).unwrap().replace("rule: e-process", &format!("rule: {rule}"));
        std::fs::write(&obj, text).unwrap();
        let run = common::run_dir(dir.path());
        bin().args(["run", obj.to_str().unwrap()]).assert().code(5).stdout(predicate::str::contains("round   3"));
        bin().args(["replay", run.to_str().unwrap()]).assert().success();
        let events = bin().args(["export", run.to_str().unwrap(), "--jsonl"]).assert().success().get_output().stdout.clone();
        let scores: Vec<Value> = String::from_utf8(events)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap())
            .filter(|e| e["receipt"]["phase"] == "SCORE")
            .map(|e| e["receipt"]["effect"]["score"]["detail"].clone())
            .collect();
        assert_eq!(scores.len(), 4);
        // Round 1 compares: its progress covers every look, each of 100 fresh paired episodes,
        // and spends the first comparison's share of alpha.
        let looks = scores[1]["looks"].as_u64().unwrap();
        assert_eq!(scores[1]["progress"]["episodes"], 100 * looks, "{rule}: {}", scores[1]);
        assert_eq!(scores[1]["alpha"], 0.05 * 6.0 / (std::f64::consts::PI * std::f64::consts::PI));
        if rule == "fixed" {
            assert!(looks <= 2 && scores[1]["progress"]["screen"].is_object(), "{}", scores[1]);
        } else {
            assert_eq!(scores[1]["progress"]["better"]["episodes"], 100 * looks, "{rule}: {}", scores[1]);
            assert_eq!(scores[1]["progress"]["e_values"].as_array().unwrap().len() as u64, looks);
            assert!(scores[1]["e_value"].as_f64().unwrap() > 0.0);
        }
    }
}
