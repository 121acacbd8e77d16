//! Fuzzing over the host's real inputs: objectives, tool descriptors, SKILL.md frontmatter, MCP
//! framing, and the ledger decoder. Each property is "returns, with a value or an error, and
//! never panics, aborts or hangs"; the generators start from real documents and mutate them
//! (replace a field by a hostile value, truncate, flip bytes), which reaches the checks far more
//! often than random bytes alone.
//!
//! `make test` runs each target with proptest's default 256 cases. A release run goes longer:
//! `PROPTEST_CASES=20000 cargo test --release --test all fuzz::` (see tests/README.md).

use crate::common;

use std::path::Path;

use agentic_core::document;
use agentic_ledger as ledger;
use agentic_library as library;
use agentic_objective as objective;
use agentic_robotics::mcp::{self, jsonrpc};
use agentic_tools::registry::Registry;
use proptest::prelude::*;
use serde_json::{Value, json};

/// Values that have broken (or could break) a check: extremes, wrong types, deep and wide
/// structures, long strings, duplicate-key YAML, floats that look like integers.
fn hostile_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(json!(u64::MAX)),
        Just(json!(i64::MIN)),
        Just(json!(1u64 << 63)),
        Just(json!(4_294_967_296u64)),
        Just(json!(1e300)),
        Just(json!(-0.0)),
        Just(json!(5000.0)),
        Just(json!(0)),
        Just(json!("")),
        Just(json!("x".repeat(5000))),
        Just(json!("$(whoami); rm -rf /")),
        Just(json!("../../etc/passwd")),
        Just(json!("{checkpoint}{eval_dir}{nope}")),
        Just(Value::Null),
        Just(json!(true)),
        any::<i64>().prop_map(|v| json!(v)),
        any::<f64>().prop_filter("finite", |f| f.is_finite()).prop_map(|v| json!(v)),
        "[ -~]{0,40}".prop_map(Value::String),
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..8).prop_map(Value::Array),
            proptest::collection::btree_map("[a-z_]{1,12}", inner, 0..6).prop_map(|m| Value::Object(m.into_iter().collect())),
            Just(json!({ "start": u64::MAX, "count": u64::MAX })),
            Just(json!({ "start": 0, "count": 1_000_000_000_000u64 })),
        ]
    })
}

/// `base` with the value at a random object path replaced by `with` (or a new key added where
/// the path ends at an empty object).
fn mutate(mut base: Value, path: &[prop::sample::Index], with: Value) -> Value {
    let mut pointer = String::new();
    for pick in path {
        let Some(Value::Object(map)) = base.pointer(&pointer) else { break };
        if map.is_empty() {
            break;
        }
        let key = map.keys().nth(pick.index(map.len())).cloned().expect("a key");
        pointer = format!("{pointer}/{}", key.replace('~', "~0").replace('/', "~1"));
    }
    match base.pointer_mut(&pointer) {
        Some(Value::Object(map)) if map.is_empty() => {
            map.insert("extra".into(), with);
        }
        Some(slot) => *slot = with,
        None => {}
    }
    base
}

fn example() -> Value {
    document::parse_yaml(objective::EXAMPLE).unwrap()
}

proptest! {
    #[test]
    fn objectives_are_judged_never_panic(path in proptest::collection::vec(any::<prop::sample::Index>(), 1..4), with in hostile_value(), cut in any::<prop::sample::Index>()) {
        let mutated = mutate(example(), &path, with);
        let yaml = serde_norway::to_string(&mutated).unwrap();
        let _ = objective::parse(Path::new("/fuzz/objective.yaml"), yaml.as_bytes());
        let toml_text = toml::to_string(&mutated).unwrap_or_default();
        let _ = objective::parse(Path::new("/fuzz/objective.toml"), toml_text.as_bytes());
        // Truncated anywhere, and as raw bytes.
        let bytes = objective::EXAMPLE.as_bytes();
        let _ = objective::parse(Path::new("/fuzz/objective.yaml"), &bytes[..cut.index(bytes.len())]);
    }

    #[test]
    fn arbitrary_bytes_are_never_an_objective_or_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        prop_assert!(objective::parse(Path::new("/fuzz/o.yaml"), &bytes).is_err() || std::str::from_utf8(&bytes).is_ok());
        let _ = objective::parse(Path::new("/fuzz/o.toml"), &bytes);
    }

    #[test]
    fn tool_descriptors_are_admitted_or_rejected_never_panic(path in proptest::collection::vec(any::<prop::sample::Index>(), 1..4), with in hostile_value()) {
        let base: Value = toml::from_str(&std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../tools/trainer.toml")).unwrap()).unwrap();
        let mutated = mutate(base, &path, with);
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("t.json"), serde_json::to_vec(&mutated).unwrap()).unwrap();
        if let Ok(text) = toml::to_string(&mutated) {
            std::fs::write(dir.path().join("t.toml"), text).unwrap();
        }
        let reg = Registry::load(dir.path(), Some(&["python".to_string()])).unwrap();
        prop_assert!(reg.len() + reg.rejected.len() >= 1, "every file is admitted or rejected");
    }

    #[test]
    fn skill_manifests_are_checked_never_panic(with in hostile_value(), field in prop::sample::select(vec!["name", "description", "allowed-tools", "metadata"])) {
        let dir = tempfile::tempdir().unwrap();
        let skill = dir.path().join("s");
        std::fs::create_dir_all(&skill).unwrap();
        let mut front = json!({ "name": "s", "description": "d", "allowed-tools": "trainer", "metadata": { "version": "0.1.0", "lifecycle": "candidate", "evidence_tier": "none", "safety": "reversible", "strategy_class": "s", "component": "skill.wasm", "sha256": "sha256:00", "limits": { "fuel": 5 } } });
        front[field] = with;
        let text = format!("---\n{}---\n# s\n", serde_norway::to_string(&front).unwrap());
        std::fs::write(skill.join("SKILL.md"), text).unwrap();
        let lib = library::Library::load(dir.path()).unwrap();
        prop_assert!(lib.entries.is_empty(), "no lock, no component: never admitted");
    }

    #[test]
    fn mcp_framing_answers_every_line(bytes in proptest::collection::vec(any::<u8>(), 0..600), message in hostile_value(), version in hostile_value(), capabilities in hostile_value()) {
        let mut input = bytes.clone();
        input.push(b'\n');
        input.extend(serde_json::to_vec(&json!({ "jsonrpc": "2.0", "id": 1, "method": "tools/call", "params": message })).unwrap());
        // A stateless envelope with hostile values where the version and capabilities go.
        input.push(b'\n');
        let envelope = json!({ mcp::era::VERSION_KEY: version, mcp::era::CAPABILITIES_KEY: capabilities });
        input.extend(serde_json::to_vec(&json!({ "jsonrpc": "2.0", "id": 2, "method": "tools/list", "params": { "_meta": envelope } })).unwrap());
        let mut reader = std::io::BufReader::new(&input[..]);
        while let Some(line) = jsonrpc::read_line(&mut reader).unwrap() {
            if let Ok(text) = line
                && let jsonrpc::Incoming::Request { id, method, params } = jsonrpc::parse(&text)
            {
                // Classified, or answered with an error; stateless only at a served version.
                if let Ok(mcp::Era::Stateless { version, .. }) = mcp::Era::of(&id, &method, &params) {
                    prop_assert!(mcp::STATELESS_VERSIONS.contains(&version.as_str()), "{version}");
                }
            }
        }
    }

    #[test]
    fn the_ledger_decoder_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600), with in hostile_value()) {
        let _ = serde_json::from_slice::<ledger::Event>(&bytes);
        let event = json!({ "seq": 1, "txn": 1, "at_us": 1, "generation": 1, "round": 0, "event": "phase_completed", "receipt": with });
        let _ = serde_json::from_value::<ledger::Event>(event);
    }
}

/// A real ledger file with bytes flipped or cut is opened, read and replayed, or refused as
/// damaged: never a panic and never a hang.
#[test]
fn damaged_ledger_files_are_refused_not_panicked_on() {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), 2);
    common::bin().args(["run", obj.to_str().unwrap(), "--quiet"]).assert().code(5);
    let run = common::run_dir(dir.path());
    let file = run.join(ledger::LEDGER_FILE);
    let pristine = std::fs::read(&file).unwrap();
    std::fs::remove_file(run.join(ledger::TIP_FILE)).ok();
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|c| c.parse::<usize>().ok()).unwrap_or(64);
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for case in 0..cases {
        let mut bytes = pristine.clone();
        if case % 4 == 0 {
            bytes.truncate((next() as usize) % bytes.len());
        } else {
            for _ in 0..1 + case % 8 {
                let at = (next() as usize) % bytes.len();
                bytes[at] ^= 1 << (next() % 8);
            }
        }
        std::fs::write(&file, &bytes).unwrap();
        // In process, so a panic fails this test (the guarded open turns redb's into errors).
        if let Ok(l) = ledger::Ledger::open_read_only(&run)
            && let Ok(snapshot) = agentic_engine::replay::Snapshot::read(&l)
        {
            let _ = agentic_engine::replay::check(&snapshot);
        }
    }
}
