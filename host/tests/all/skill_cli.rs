//! `agentic-robot skill ...` on the shipped library: check, list, every skill's fixtures, and a
//! tampered component refused.

use crate::common;

use crate::common::bin;
use predicates::prelude::*;

const SKILLS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../skills");
const NAMES: [&str; 6] = ["collect-demos", "continue-training", "dagger-relabel", "evaluate-tool", "survey-collect", "survey-tools"];

#[test]
fn the_library_checks_and_every_skill_passes_its_fixtures() {
    bin().args(["skill", "check", "--skills", SKILLS]).assert().success().stdout("OK 6 skill(s)\n");
    let out = bin().args(["skill", "list", "--json", "--skills", SKILLS]).assert().success().get_output().stdout.clone();
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    let names: Vec<&str> = v["skills"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, NAMES);
    assert!(v["skills"][0]["caller"].as_str().unwrap().starts_with("skill:collect-demos@sha256:"));
    for name in NAMES {
        bin().args(["skill", "test", name, "--skills", SKILLS]).assert().success().stdout(predicate::str::contains(" 0 failed"));
    }
}

fn copy_library(to: &std::path::Path) {
    for entry in walk(std::path::Path::new(SKILLS)) {
        let rel = entry.strip_prefix(SKILLS).unwrap();
        let dest = to.join(rel);
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        std::fs::copy(&entry, dest).unwrap();
    }
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() { out.extend(walk(&p)) } else { out.push(p) }
    }
    out
}

#[test]
fn a_component_whose_digest_differs_from_its_manifest_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    copy_library(dir.path());
    let wasm = dir.path().join("continue-training/skill.wasm");
    let mut bytes = std::fs::read(&wasm).unwrap();
    bytes.extend_from_slice(b"\0");
    std::fs::write(&wasm, bytes).unwrap();
    let lib = dir.path().to_str().unwrap();
    bin().args(["skill", "check", "--skills", lib]).assert().code(1).stdout(predicate::str::contains("continue-training: metadata.sha256: component skill.wasm hashes to"));
    bin().args(["skill", "test", "continue-training", "--skills", lib]).assert().code(1).stderr(predicate::str::contains("is not admitted"));
    // A failing expectation fails the test command.
    std::fs::write(
        dir.path().join("evaluate-tool/tests/wrong.json"),
        r#"{ "input": { "params": {} }, "tools": [ { "name": "policy", "kind": "policy", "status": "stale" } ], "expect": { "output": { "measure_tool": "other" } } }"#,
    )
    .unwrap();
    bin()
        .args(["skill", "test", "evaluate-tool", "--skills", lib])
        .assert()
        .code(1)
        .stdout(predicate::str::contains("FAIL evaluate-tool").and(predicate::str::contains("output.measure_tool = \"policy\", expected \"other\"")));
}

#[test]
fn a_skill_calls_real_tools_through_the_pipeline_recorded_under_its_digest() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::paused_run_allowing_python3(dir.path(), 3);
    let run_s = run.to_str().unwrap();
    let tools = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/tools-for-skills");
    let input = r#"{"round": 0, "champion": "ckpt", "workdir": "scratch/round-0", "params": {"dataset": "data/demos", "steps": 7}}"#;
    let out = bin().args(["skill", "run", "continue-training", "--skills", SKILLS, "--tools", tools, "--run", run_s, "--input", input]).assert().success().get_output().stdout.clone();
    let report: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(report["outcome"]["Ok"]["candidate"], "checkpoints/fake.npz", "the trainer's own output names the candidate: {report}");
    assert!(run.join("checkpoints/fake.npz").is_file());
    // An argument that escapes the run dir is refused by the pipeline, and the skill reports it.
    let escape = r#"{"champion": "c", "workdir": "w", "params": {"dataset": "../../etc"}}"#;
    bin().args(["skill", "run", "continue-training", "--skills", SKILLS, "--tools", tools, "--run", run_s, "--input", escape]).assert().code(1);
    let events = bin().args(["export", run_s, "--jsonl"]).assert().success().get_output().stdout.clone();
    let events: Vec<serde_json::Value> = String::from_utf8(events).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let called: Vec<&serde_json::Value> = events.iter().filter(|e| e["event"] == "tool_called").collect();
    assert_eq!(called.len(), 1);
    assert!(called[0]["caller"].as_str().unwrap().starts_with("skill:continue-training@sha256:"), "{}", called[0]);
    let refused: Vec<&serde_json::Value> = events.iter().filter(|e| e["event"] == "tool_call_refused").collect();
    assert_eq!(refused.len(), 1);
    let ran: Vec<&serde_json::Value> = events.iter().filter(|e| e["event"] == "skill_ran").collect();
    assert_eq!(ran.iter().map(|e| e["outcome"].as_str().unwrap()).collect::<Vec<_>>(), ["ok", "skill"], "each run's classified outcome is recorded");
    assert!(ran[0]["fuel"].as_u64().unwrap() > 0);
    assert!(refused[0]["reason"].as_str().unwrap().contains("outside the run directory"));
    // A person's skill run carries keys in the request stream: never one ACT's attempt would
    // take for the same caller, tool and position.
    let ledger = agentic_ledger::Ledger::open_read_only(&run).unwrap();
    let call = ledger.calls().unwrap().pop().unwrap();
    let stamp = call.effect.expect("the skill's call carries a key");
    let record = ledger.effect(&stamp.key).unwrap().unwrap();
    assert!(!record.in_act && record.receipt == Some(call.call_id), "{record:?}");
    let material = |stream: &str| agentic_ledger::schema::EffectKeyMaterial {
        v: agentic_ledger::schema::EffectKeyMaterial::VERSION,
        run_id: ledger.header().unwrap().run_id,
        round: call.round,
        stream: stream.into(),
        caller: call.caller.clone(),
        effect_type: call.tool.clone(),
        position: stamp.position,
    };
    assert_eq!(String::from(material("request").key()), stamp.key);
    assert_ne!(String::from(material("act").key()), stamp.key);
    drop(ledger);
    bin().args(["replay", run_s]).assert().success();
}

#[test]
fn manifest_limits_bound_the_run() {
    let dir = tempfile::tempdir().unwrap();
    copy_library(dir.path());
    let manifest = dir.path().join("continue-training/SKILL.md");
    let text = std::fs::read_to_string(&manifest).unwrap().replace("  component: skill.wasm\n", "  component: skill.wasm\n  limits: { tool_calls: 0 }\n");
    std::fs::write(&manifest, text).unwrap();
    // Locked with these grants (as `skill admit` of a version built with them would lock it).
    use agentic_library::{self as library, Lock, Locked};
    let lock_path = dir.path().join("LIBRARY.lock");
    let mut lock: Lock = toml::from_str(&std::fs::read_to_string(&lock_path).unwrap()).unwrap();
    let (m, _, _) = library::read_manifest(&dir.path().join("continue-training")).unwrap();
    let component = lock["continue-training"]["0.3.0"].component().to_string();
    lock.get_mut("continue-training").unwrap().insert("0.3.0".into(), Locked::Granted { component: component.into(), grants: library::grants_digest(&m), source: None });
    std::fs::write(&lock_path, toml::to_string(&lock).unwrap()).unwrap();
    let fixture = dir.path().join("continue-training/tests/resumes-the-champion.json");
    bin()
        .args(["skill", "test", "continue-training", "--skills", dir.path().to_str().unwrap(), "--fixture", fixture.to_str().unwrap()])
        .assert()
        .code(1)
        .stdout(predicate::str::contains("failed: tool-call budget exhausted"));
}

#[test]
fn admit_checks_the_component_against_its_manifest_and_the_lock() {
    let dir = tempfile::tempdir().unwrap();
    copy_library(dir.path());
    let lib = dir.path().to_str().unwrap();
    let current = dir.path().join("continue-training/skill.wasm");
    // Re-admitting the locked component is a no-op.
    bin().args(["skill", "admit", "continue-training", "--skills", lib, "--component", current.to_str().unwrap()]).assert().success();
    bin().args(["skill", "check", "--skills", lib]).assert().success();
    // Another skill's component describes itself as that skill.
    let other = dir.path().join("evaluate-tool/skill.wasm");
    bin()
        .args(["skill", "admit", "continue-training", "--skills", lib, "--component", other.to_str().unwrap()])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("describes itself as evaluate-tool 0.2.0, its SKILL.md as continue-training 0.3.0"));
    // Changed bytes (an extra custom section) under a locked version need a version bump.
    let mut changed = std::fs::read(&current).unwrap();
    changed.extend_from_slice(&[0x00, 0x04, 0x03, b'x', b'y', b'z']);
    let changed_path = dir.path().join("changed.wasm");
    std::fs::write(&changed_path, changed).unwrap();
    bin()
        .args(["skill", "admit", "continue-training", "--skills", lib, "--component", changed_path.to_str().unwrap()])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("the component changed but metadata.version is still 0.3.0"));
    // A component that imports WASI is refused at admission.
    let wasi = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/hostile/imports-wasi.wat");
    bin().args(["skill", "admit", "continue-training", "--skills", lib, "--component", wasi]).assert().code(1).stderr(predicate::str::contains("wasi:cli/environment"));
    bin().args(["skill", "check", "--skills", lib]).assert().success();
}

/// The lock covers what a manifest grants: widening a skill's allowed-tools or limits under a
/// locked version is refused like a changed component, and no grant may pass the host's maxima.
#[test]
fn grants_are_locked_with_the_component_and_bounded_by_the_host() {
    let dir = tempfile::tempdir().unwrap();
    copy_library(dir.path());
    let lib_s = dir.path().to_str().unwrap();
    bin().args(["skill", "check", "--skills", lib_s]).assert().success();
    let manifest = dir.path().join("continue-training/SKILL.md");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let line = text.lines().find(|l| l.starts_with("allowed-tools:")).unwrap().to_string();
    std::fs::write(&manifest, text.replace(&line, &format!("{line} evaluator"))).unwrap();
    bin()
        .args(["skill", "check", "--skills", lib_s])
        .assert()
        .code(1)
        .stdout(predicate::str::contains("continue-training: allowed-tools: allowed-tools or metadata.limits differ from what continue-training 0.3.0 was locked with"));
    let limits = text.replace("  component:", "  limits: { memory_bytes: 17179869184 }\n  component:");
    assert_ne!(limits, text);
    std::fs::write(&manifest, limits).unwrap();
    bin().args(["skill", "check", "--skills", lib_s]).assert().code(1).stdout(predicate::str::contains("metadata.limits.memory_bytes: 17179869184 is over the host's maximum of 4294967296"));
}

/// The authoring loop end to end: bump a skill's version in its source and SKILL.md, rebuild,
/// and both versions stay addressable: the lock holds both, the old component moves to
/// `.archive/`, and `skill run --digest` runs either.
#[test]
fn a_version_bump_archives_the_old_component_and_both_versions_run_by_digest() {
    let dir = tempfile::tempdir().unwrap();
    let (lib, sources) = (dir.path().join("skills"), dir.path().join("skills-wasm"));
    std::fs::create_dir(&lib).unwrap();
    copy_library(&lib);
    for part in ["skills-wasm", "wit"] {
        let status = std::process::Command::new("cp").arg("-r").arg(format!("{}/../{part}", env!("CARGO_MANIFEST_DIR"))).arg(dir.path()).status().unwrap();
        assert!(status.success());
    }
    let bump = |path: std::path::PathBuf, from: &str, to: &str| {
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(from), "{} has no {from:?}", path.display());
        std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
    };
    bump(sources.join("continue-training/src/lib.rs"), r#"const VERSION: &'static str = "0.3.0";"#, r#"const VERSION: &'static str = "0.4.0";"#);
    bump(lib.join("continue-training/SKILL.md"), "version: \"0.3.0\"", "version: \"0.4.0\"");
    let lock = |lib: &std::path::Path| toml::from_str::<agentic_library::Lock>(&std::fs::read_to_string(lib.join("LIBRARY.lock")).unwrap()).unwrap();
    let before = lock(&lib);
    let old = before["continue-training"]["0.3.0"].component().to_string();
    let (lib_s, src_s) = (lib.to_str().unwrap(), sources.to_str().unwrap());
    let repo = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let (js, py, wit) = (format!("{repo}/skills-js"), format!("{repo}/skills-py"), dir.path().join("wit"));
    bin().args(["skill", "build", "--skills", lib_s, "--sources", src_s, "--js", &js, "--python", &py, "--wit", wit.to_str().unwrap()]).assert().success();
    let after = lock(&lib);
    assert_eq!(after["continue-training"]["0.3.0"], before["continue-training"]["0.3.0"], "the old version stays locked");
    let new = after["continue-training"]["0.4.0"].component().to_string();
    assert_ne!(new, old);
    assert!(lib.join(".archive").join(format!("{}.wasm", old.trim_start_matches("sha256:"))).is_file(), "the old component is archived by digest");
    for other in ["collect-demos", "dagger-relabel", "evaluate-tool", "survey-collect", "survey-tools"] {
        assert_eq!(after[other], before[other], "{other} rebuilt to the same bytes (reproducible builds), or left as locked (its source unchanged)");
    }
    bin().args(["skill", "check", "--skills", lib_s]).assert().success();
    let tools = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/tools-for-skills");
    let input = r#"{"round": 0, "champion": "ckpt", "workdir": "w", "params": {"dataset": "data/demos", "steps": 7}}"#;
    for digest in [&old, &new] {
        let out = bin().args(["skill", "run", "continue-training", "--skills", lib_s, "--tools", tools, "--digest", digest, "--input", input]).assert().success().get_output().stdout.clone();
        let report: serde_json::Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(report["outcome"]["Ok"]["candidate"], "checkpoints/fake.npz", "{digest}: {report}");
    }
    bin()
        .args(["skill", "run", "continue-training", "--skills", lib_s, "--tools", tools, "--digest", "sha256:0000", "--input", input])
        .assert()
        .code(1)
        .stderr(predicate::str::contains("no locked version of continue-training has that digest"));
}

#[test]
fn the_objectives_skill_limits_bound_skill_runs_in_its_run() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 3);
    let text = std::fs::read_to_string(&obj).unwrap().replace("allowed_executables: [python]", "allowed_executables: [python, python3]\nskill_limits: { tool_calls: 0 }");
    std::fs::write(&obj, text).unwrap();
    bin().args(["validate", obj.to_str().unwrap()]).assert().success();
    bin().args(["run", obj.to_str().unwrap(), "--max-phases", "3"]).assert().success();
    let run = common::run_dir(dir.path());
    let tools = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/tools-for-skills");
    let input = r#"{"round": 0, "champion": "ckpt", "workdir": "scratch/round-0", "params": {"dataset": "data/demos", "steps": 7}}"#;
    let out = bin().args(["skill", "run", "continue-training", "--skills", SKILLS, "--tools", tools, "--run", run.to_str().unwrap(), "--input", input]).assert().code(1).get_output().stdout.clone();
    let report: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert!(report["outcome"].to_string().contains("call_budget") || report["outcome"].to_string().contains("tool-call budget"), "{report}");
    // A limit the schema does not know is refused with its field.
    let bad = std::fs::read_to_string(&obj).unwrap().replace("skill_limits: { tool_calls: 0 }", "skill_limits: { tool_calls: 0, gpus: 1 }");
    std::fs::write(dir.path().join("bad.yaml"), bad).unwrap();
    bin().args(["validate", dir.path().join("bad.yaml").to_str().unwrap()]).assert().code(1).stdout(predicate::str::contains("skill_limits"));
}
