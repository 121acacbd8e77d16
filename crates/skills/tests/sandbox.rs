//! The skill sandbox with real components: a Rust skill driving fixture tools, admission of
//! hostile imports, and every hostile behaviour contained with its class while the host keeps
//! serving the next skill.

use std::path::PathBuf;

use agentic_skills::componentize;
use agentic_skills::fixture::{Fixture, FixtureHost, FixtureTool, Reply};
use agentic_skills::runtime::{AdmissionError, Admitted, Failure, Limits, Runtime};
use serde_json::json;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

fn core_module(crate_name: &str) -> Vec<u8> {
    let path = PathBuf::from(ROOT).join(format!("skills-wasm/target/wasm32-unknown-unknown/release/{crate_name}.wasm"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}; build the skills first (scripts/build-skills.sh; `make test` does)", path.display()))
}

fn admit(rt: &Runtime, crate_name: &str) -> Admitted {
    let component = componentize(&core_module(crate_name)).unwrap();
    rt.admit(&component).unwrap()
}

fn tool(name: &str, kind: &str, invocable: bool) -> FixtureTool {
    serde_json::from_value(json!({ "name": name, "kind": kind, "invocable": invocable, "status": "effective", "wilson_lower": 0.4 })).unwrap()
}

fn fixture() -> Fixture {
    Fixture {
        tools: vec![tool("trainer", "trainer", true), tool("evaluator", "evaluator", false), tool("dataset-editor", "dataset-editor", true)],
        replies: [("trainer".to_string(), vec![Reply { exit_code: Some(0), stdout: "{\"checkpoint\":\"ok\"}".into(), ..Reply::default() }])].into_iter().collect(),
    }
}

fn host() -> Box<FixtureHost> {
    Box::new(FixtureHost::new(fixture()))
}

/// A host whose tool calls take `delay` (a real trainer takes seconds to minutes).
struct SlowHost {
    inner: FixtureHost,
    delay: std::time::Duration,
}

impl agentic_skills::runtime::SkillHost for SlowHost {
    fn list_tools(&mut self) -> Vec<agentic_skills::runtime::ToolSummary> {
        self.inner.list_tools()
    }
    fn describe_tool(&mut self, name: &str) -> Option<agentic_skills::runtime::ToolSummary> {
        self.inner.describe_tool(name)
    }
    fn tool_quality(&mut self, name: &str, benchmark: &str) -> Option<agentic_skills::runtime::Quality> {
        self.inner.tool_quality(name, benchmark)
    }
    fn invoke(&mut self, name: &str, args_json: &str) -> Result<agentic_skills::runtime::Envelope, agentic_skills::runtime::Refusal> {
        std::thread::sleep(self.delay);
        self.inner.invoke(name, args_json)
    }
}

#[test]
fn the_deadline_counts_the_guests_time_not_its_tools() {
    let rt = Runtime::new(None).unwrap();
    let skill = admit(&rt, "continue_training");
    let input = json!({ "round": 3, "champion": "c", "workdir": "w", "params": { "dataset": "d" } });
    let limits = Limits { deadline_ms: 50, ..Limits::default() };
    let slow = Box::new(SlowHost { inner: FixtureHost::new(fixture()), delay: std::time::Duration::from_millis(400) });
    let report = rt.run(&skill, slow, &["trainer".into()], &limits, &input);
    assert!(report.outcome.is_ok(), "a 400 ms tool call under a 50 ms guest deadline: {:?}", report.outcome);
    assert!(report.wall_ms >= 400.0, "{}", report.wall_ms);
}

#[test]
fn a_rust_skill_drives_its_tools_through_the_host() {
    let rt = Runtime::new(None).unwrap();
    let skill = admit(&rt, "continue_training");
    let info = rt.describe(&skill, host()).unwrap();
    assert_eq!((info.name.as_str(), info.version.as_str()), ("continue-training", "0.3.0"));
    assert_eq!(skill.abi, agentic_skills::abi::Abi::V0_2);
    let input = json!({ "round": 3, "benchmark": "quick", "champion": "ckpt/r2", "workdir": "scratch/r3", "params": { "dataset": "data/demos", "steps": 500 } });
    let report = rt.run(&skill, host(), &["trainer".into()], &Limits::default(), &input);
    let out = report.outcome.unwrap();
    assert_eq!(out["candidate"], "ok", "the candidate is what the trainer reported");
    assert_eq!(report.attempts.len(), 1);
    assert_eq!(report.attempts[0].tool, "trainer");
    let args: serde_json::Value = serde_json::from_str(&report.attempts[0].args_json).unwrap();
    assert_eq!(args, json!({ "dataset": "data/demos", "resume": "ckpt/r2", "steps": 500, "seed": 3 }));
    assert!(report.fuel_used > 0);
    // Without the trainer in allowed-tools the same skill is refused, and says why.
    let report = rt.run(&skill, host(), &[], &Limits::default(), &input);
    assert!(matches!(&report.outcome, Err(Failure::Skill(m)) if m.starts_with("tool-refused: not-allowed: ") && m.ends_with("(tool trainer)")), "{:?}", report.outcome);
    assert!(report.attempts[0].refused.as_deref().unwrap().starts_with("not-allowed"));
}

#[test]
fn hostile_imports_are_refused_at_admission() {
    let rt = Runtime::new(None).unwrap();
    let wasi = std::fs::read_to_string(PathBuf::from(ROOT).join("tests/hostile/imports-wasi.wat")).unwrap();
    assert_eq!(rt.admit(wasi.as_bytes()).err().unwrap(), AdmissionError::ForbiddenImport("wasi:cli/environment@0.2.0".into()));
    let newer = std::fs::read_to_string(PathBuf::from(ROOT).join("tests/hostile/newer-wit-major.wat")).unwrap();
    let err = rt.admit(newer.as_bytes()).err().unwrap();
    assert_eq!(err, AdmissionError::WitVersion { import: "agentic-robotics:skill/registry@1.0.0".into(), found: "1.0.0".into() });
    assert!(err.to_string().contains("this host serves agentic-robotics:skill@0.1.0 and @0.2.0"), "{err}");
    let mixed = std::fs::read_to_string(PathBuf::from(ROOT).join("tests/hostile/mixed-wit-versions.wat")).unwrap();
    let err = rt.admit(mixed.as_bytes()).err().unwrap();
    assert_eq!(err, AdmissionError::MixedVersions { first: agentic_skills::abi::Abi::V0_1, second: agentic_skills::abi::Abi::V0_2 });
    assert_eq!(err.to_string(), "imports both agentic-robotics:skill@0.1.0 and agentic-robotics:skill@0.2.0; a component is built against one version of the skill world");
    assert!(matches!(rt.admit(b"not wasm"), Err(AdmissionError::Invalid(_))));
}

/// The memory bound is the store's: many instances, many memories or one huge table cannot
/// multiply it (70 instances of a 64 MiB memory reached about 4 GB and were classed `trap`).
#[test]
fn memory_is_bounded_for_the_whole_store() {
    let rt = Runtime::new(None).unwrap();
    let good = admit(&rt, "continue_training");
    for name in ["many-instances", "many-memories", "large-table"] {
        let wat = std::fs::read_to_string(PathBuf::from(ROOT).join(format!("tests/hostile/{name}.wat"))).unwrap();
        let skill = rt.admit(wat.as_bytes()).unwrap_or_else(|e| panic!("{name}: {e}"));
        let report = rt.run(&skill, host(), &[], &Limits::default(), &json!({}));
        assert_eq!(report.outcome, Err(Failure::Memory), "{name}");
        let ok = rt.run(&good, host(), &["trainer".into()], &Limits::default(), &json!({ "champion": "c", "workdir": "w", "params": { "dataset": "d" } }));
        assert!(ok.outcome.is_ok(), "after {name}: {:?}", ok.outcome);
    }
    // Within the bound the same shape runs: the corpus is refused for its size, not its form.
    let wat = std::fs::read_to_string(PathBuf::from(ROOT).join("tests/hostile/many-instances.wat")).unwrap();
    let skill = rt.admit(wat.as_bytes()).unwrap();
    let roomy = Limits { memory_bytes: 71 * (64 << 20), instances: 100, memories: 100, ..Limits::default() };
    assert_eq!(rt.run(&skill, host(), &[], &roomy, &json!({})).outcome, Ok(json!({})));
}

#[test]
fn every_hostile_behaviour_is_contained_with_its_class() {
    let rt = Runtime::new(None).unwrap();
    let hostile = admit(&rt, "hostile");
    let good = admit(&rt, "continue_training");
    let limits = Limits { fuel: 2_000_000_000, deadline_ms: 2_000, memory_bytes: 32 << 20, ..Limits::default() };
    let allowed = vec!["trainer".to_string(), "evaluator".to_string()];
    type Expect = fn(&Failure) -> bool;
    let cases: Vec<(&str, Expect)> = vec![
        ("loop", |f| matches!(f, Failure::OutOfFuel | Failure::Deadline)),
        ("allocate", |f| *f == Failure::Memory),
        // A Rust guest's frames live on its shadow stack in linear memory, which runs out before
        // wasmtime's native stack limit: an out-of-bounds trap (a wasm-native deep recursion
        // would trap with "call stack exhausted"). Either way: a trap, contained.
        ("recurse", |f| matches!(f, Failure::Trap(m) if m.contains("out of bounds") || m.contains("stack"))),
        ("trap", |f| matches!(f, Failure::Trap(_))),
        ("huge-output", |f| *f == Failure::Memory),
        ("big-output", |f| matches!(f, Failure::OutputTooLarge(_))),
        ("undeclared-tool", |f| matches!(f, Failure::Skill(m) if m.starts_with("tool-refused: not-allowed"))),
        ("evaluator", |f| matches!(f, Failure::Skill(m) if m.starts_with("tool-refused: not-invocable"))),
        ("spam-calls", |f| matches!(f, Failure::CallBudget(_))),
        ("invalid-json", |f| matches!(f, Failure::InvalidOutput(_))),
    ];
    for (mode, expected) in cases {
        let report = rt.run(&hostile, host(), &allowed, &limits, &json!({ "params": { "mode": mode } }));
        match &report.outcome {
            Err(f) => assert!(expected(f), "{mode}: unexpected class {f:?}"),
            Ok(v) => panic!("{mode}: the hostile run succeeded with {v}"),
        }
        // The host keeps serving: the next skill runs normally.
        let ok = rt.run(&good, host(), &["trainer".into()], &Limits::default(), &json!({ "champion": "c", "workdir": "w", "params": { "dataset": "d" } }));
        assert!(ok.outcome.is_ok(), "after {mode}: {:?}", ok.outcome);
    }
    let spam = rt.run(&hostile, host(), &allowed, &limits, &json!({ "params": { "mode": "spam-calls" } }));
    assert_eq!(spam.attempts.iter().filter(|a| a.refused.is_none()).count(), limits.tool_calls as usize, "calls beyond the budget never ran");
    let fine = rt.run(&hostile, host(), &allowed, &limits, &json!({ "params": { "mode": "ok" } }));
    assert_eq!(fine.outcome.unwrap(), json!({ "fine": true }));
}

#[test]
fn compiled_code_is_cached_by_digest_and_engine() {
    let dir = tempfile::tempdir().unwrap();
    let component = componentize(&core_module("continue_training")).unwrap();
    let rt = Runtime::new(Some(dir.path())).unwrap();
    let a = rt.admit(&component).unwrap();
    let cached: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert_eq!(cached.len(), 1);
    assert!(cached[0].starts_with(agentic_core::digest::hex_of(&a.digest)) && cached[0].ends_with(".cwasm"), "{cached:?}");
    // A second runtime loads it from the cache and runs it the same way.
    let rt2 = Runtime::new(Some(dir.path())).unwrap();
    let b = rt2.admit(&component).unwrap();
    assert_eq!(rt2.describe(&b, host()).unwrap().name, "continue-training");
}

/// Every refusal the host can make, and every way a call can end, reaches a 0.2.0 guest as the
/// typed value it is: the hostile skill's `probe` mode reports what its one call got.
#[test]
fn every_refusal_and_outcome_reaches_the_guest_typed() {
    use agentic_skills::abi::RefusalReason;
    let rt = Runtime::new(None).unwrap();
    let hostile = admit(&rt, "hostile");
    let probe = |reply: serde_json::Value| {
        let fixture: Fixture = serde_json::from_value(json!({ "tools": [ { "name": "trainer", "kind": "trainer" } ], "replies": { "trainer": [reply] } })).unwrap();
        let report = rt.run(&hostile, Box::new(FixtureHost::new(fixture)), &["trainer".into()], &Limits::default(), &json!({ "params": { "mode": "probe" } }));
        report.outcome.unwrap()
    };
    for reason in RefusalReason::ALL {
        let got = probe(json!({ "refuse": format!("{}: scripted", reason.as_str()) }));
        assert_eq!(got["refused"], reason.as_str(), "{got}");
        assert_eq!(got["tool"], "trainer");
        assert_eq!(got["calls_left"], Limits::default().tool_calls, "a refused call does not count against the budget");
    }
    let cases = [
        (json!({ "exit_code": 0, "output": { "checkpoint": "c" } }), "Ok", json!({ "valid": "{\"checkpoint\":\"c\"}" })),
        (json!({ "exit_code": 0, "stdout": "{", "output_error": "output.checkpoint: missing" }), "OutputInvalid", json!({ "invalid": "output.checkpoint: missing" })),
        (json!({ "exit_code": 0, "stdout": "plain" }), "Ok", json!({ "unchecked": null })),
        (json!({ "exit_code": 3 }), "Failed", json!({ "unchecked": null })),
        (json!({ "exit_code": 1, "error": "ValueError: no" }), "Failed", json!({ "unchecked": null })),
        (json!({ "signal": 9 }), "Failed", json!({ "unchecked": null })),
        (json!({ "timed_out": true }), "TimedOut", json!({ "unchecked": null })),
        (json!({ "timed_out": true, "cancelled": true }), "Cancelled", json!({ "unchecked": null })),
        (json!({ "launch_error": "no such file" }), "LaunchFailed", json!({ "unchecked": null })),
    ];
    for (reply, outcome, output) in cases {
        let got = probe(reply.clone());
        assert_eq!(got["outcome"], format!("CallOutcome::{outcome}"), "{reply}: {got}");
        assert_eq!(got["output"], output, "{reply}: {got}");
        assert_eq!(got["calls_left"], Limits::default().tool_calls - 1);
    }
    let got = probe(json!({ "exit_code": 0, "replayed": true, "signal": null }));
    assert_eq!(got["replayed"], true);
    // A fixture naming a reason the host does not have is refused when it is read.
    let bad = serde_json::from_value::<Fixture>(json!({ "tools": [], "replies": { "t": [ { "refuse": "nope: x" } ] } })).unwrap_err();
    assert!(bad.to_string().contains("\"nope\" is not a refusal reason"), "{bad}");
}

/// A 0.2.0 skill gets a typed round input: a context that does not fit is refused, naming the
/// field, before the skill's code runs; its parameters are decoded by the SDK, naming the field.
#[test]
fn a_round_input_that_does_not_fit_is_refused_by_field() {
    let rt = Runtime::new(None).unwrap();
    let skill = admit(&rt, "continue_training");
    let run = |input: serde_json::Value| rt.run(&skill, host(), &["trainer".into()], &Limits::default(), &input).outcome;
    let refused = |input: serde_json::Value| match run(input) {
        Err(Failure::InvalidInput(m)) => m,
        other => panic!("not refused as invalid input: {other:?}"),
    };
    assert_eq!(refused(json!({ "round": "three" })), "input.round: invalid type: string \"three\", expected u64");
    assert_eq!(refused(json!({ "params": [1] })), "input.params: invalid type: sequence, expected a map");
    assert!(refused(json!({ "parms": {} })).starts_with("input.parms: unknown field `parms`, expected one of `round`"));
    assert_eq!(refused(json!({ "quality_threshold": 1.5 })), "input.quality_threshold: 1.5 is not a success rate in [0, 1]");
    let missing = run(json!({ "champion": "c", "params": {} }));
    assert_eq!(missing, Err(Failure::Skill("invalid-params: missing field `dataset` (field params.dataset)".into())));
    let wrong = run(json!({ "champion": "c", "params": { "dataset": "d", "steps": 5000.5 } }));
    assert!(matches!(&wrong, Err(Failure::Skill(m)) if m.starts_with("invalid-params: invalid type: floating point `5000.5`, expected u64 (field params.steps)")), "{wrong:?}");
    assert!(matches!(run(json!({ "params": { "dataset": "d" } })), Err(Failure::Skill(m)) if m.starts_with("other: continue-training needs a champion")));
}
