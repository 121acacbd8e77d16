//! Effects that happen once: the idempotency key the host derives for every effectful call made
//! in a run, the durable intent written before the call, the receipt after it, and the saga
//! compensation of a round that failed.
//!
//! The key is the host's, never the caller's: the canonical sha256 of (run, round, stream,
//! caller, effect type, position), where the position counts the caller's calls of that tool in
//! the round's stream ([`Positions`]: an attempt at ACT, or a person's or agent's requests). Within ACT the count restarts with each attempt, so a skill resumed
//! after a kill makes the same calls under the same keys and gets the stored results; from the
//! MCP server and the CLI each call takes a new position. The fingerprint is the canonical sha256
//! of the arguments after defaults; the generation travels with the key as its fencing token.
//!
//! Guarantees: no effectful call in a run starts before its intent is durable (a full disk
//! refuses the call, nothing runs); a key reused with other arguments, or by a generation older
//! than the newest that used it, is refused before anything runs; a `keyed` tool's backend gets
//! the key as `_effect` and keeps the contract itself (docs/effects.md); a `guarded` tool's
//! finished call is replayed from the host's own record, and what an interrupted one left at its
//! declared products is set aside under `orphaned/` before it runs again.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use serde_json::Value;

pub use agentic_ledger::schema::{Contract, EffectKeyMaterial, EffectRecord, EffectStamp};
use agentic_ledger::{EventKind, Ledger, Writer};
use agentic_objective::preflight;

/// The argument a keyed Python tool gets its [`Meta`] in.
pub const META_ARG: &str = "_effect";
/// What a keyed backend's replayed answer carries under [`META_ARG`] (removed by the host).
pub const REPLAYED: &str = "replayed";
/// A probe's answer under [`META_ARG`] when the key has no finished effect.
pub const ABSENT: &str = "absent";

/// Removes a replayed answer's marker; whether it was there.
pub fn take_replay_marker(output: &mut Value) -> bool {
    match output.as_object_mut() {
        Some(o) if o.get(META_ARG).and_then(Value::as_str) == Some(REPLAYED) => o.remove(META_ARG).is_some(),
        _ => false,
    }
}

/// The folder (under the run) where a keyed backend keeps its store.
pub const STORE_DIR: &str = "effects";
/// The folder (under the run) where set-aside products go; nothing under it is ever an argument.
pub const ORPHANED_DIR: &str = "orphaned";

/// What a descriptor declares about its effects (`[effects]`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Effects {
    #[serde(default)]
    pub contract: Contract,
    /// What a call makes, as `output.FIELD` (a path in the output) or `args.NAME` (a run-path
    /// argument): compensation sets these aside.
    #[serde(default)]
    pub products: Vec<String>,
}

/// How calls take their positions in a round.
#[derive(Debug, Clone)]
pub enum Positions {
    /// Counted from 0 for each (caller, tool) in this attempt at ACT.
    Attempt(Arc<Mutex<HashMap<(String, String), u64>>>),
    /// The next unused position of (round, caller, tool) in the ledger: every call is new.
    Durable,
}

/// Where a call's key comes from: the run and how positions are counted.
#[derive(Debug, Clone)]
pub struct Scope {
    pub run_id: String,
    pub positions: Positions,
}

impl Positions {
    /// The stream the key names (`act` or `request`), so an ACT attempt's keys and a person's
    /// or an agent's calls never meet, even under the same caller name.
    pub fn stream(&self) -> &'static str {
        match self {
            Positions::Attempt(_) => "act",
            Positions::Durable => "request",
        }
    }
}

impl Scope {
    /// The scope of one attempt at a round's ACT (the backend's and its skill's calls).
    pub fn attempt(run_id: &str) -> Self {
        Scope { run_id: run_id.to_string(), positions: Positions::Attempt(Default::default()) }
    }

    /// The scope of calls a person or an agent makes (CLI, MCP): each takes a fresh position.
    pub fn durable(run_id: &str) -> Self {
        Scope { run_id: run_id.to_string(), positions: Positions::Durable }
    }
}

/// The key a call carries to a keyed backend (`args._effect`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    pub key: String,
    pub fingerprint: String,
    pub generation: u64,
    pub effect_type: String,
    /// The backend's store folder (`RUN/effects`).
    pub store: PathBuf,
    /// Conformance tests only: the point at which the backend kills itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub crash: Option<String>,
    /// Ask for the stored result without running (`{"_effect": "absent"}` when there is none).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub probe: bool,
}

/// What the intent found, and so what the call does.
#[derive(Debug, Clone)]
pub enum Intent {
    /// Run it (a keyed tool with `meta`; a guarded one after setting aside `set_aside`).
    Run { meta: Meta, stamp: EffectStamp, set_aside: Vec<String> },
    /// A guarded tool's finished call: the host's stored output is the answer.
    Replay { stamp: EffectStamp, stored: Value },
}

/// Why the host refused a key before anything ran.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KeyRefusal {
    #[error("idempotency key {key} was used with other arguments (fingerprint {was}, now {now}); nothing ran")]
    Conflict { key: String, was: String, now: String },
    #[error("idempotency key {key}: generation {generation} is older than generation {newest}, which has used the key; nothing ran")]
    Stale { key: String, generation: u64, newest: u64 },
    #[error("idempotency key {key} belongs to an effect that was compensated; nothing ran")]
    Compensated { key: String },
}

/// The call an intent is for: the tool (the effect type) and what it declares, who calls at
/// which generation in which round, and the arguments after defaults with their fingerprint.
#[derive(Debug, Clone, Copy)]
pub struct Call<'a> {
    pub tool: &'a str,
    pub effects: &'a Effects,
    pub caller: &'a str,
    pub round: u64,
    pub generation: u64,
    pub fingerprint: &'a str,
    pub args: &'a Value,
}

/// Writes the durable intent of `call` in one transaction and says what the call does. The
/// outer error is a failure to record (nothing ran).
pub fn intend(ledger: &Ledger, scope: &Scope, call: &Call<'_>) -> agentic_ledger::Result<Result<Intent, KeyRefusal>> {
    let Call { tool, effects, caller, round, generation, fingerprint, args } = *call;
    let run_dir = ledger.run_dir().to_path_buf();
    let store = run_dir.join(STORE_DIR);
    // An attempt's counter moves only once the intent is durable: a refused or failed write
    // leaves the position for the retry, so a resumed attempt's keys stay in step.
    let mut counts = match &scope.positions {
        Positions::Attempt(counts) => Some(counts.lock().expect("positions lock")),
        Positions::Durable => None,
    };
    let counter = (caller.to_string(), tool.to_string());
    let attempt_position = counts.as_ref().map(|c| c.get(&counter).copied().unwrap_or(0));
    let in_act = attempt_position.is_some();
    let outcome = ledger.write(generation, |w| {
        let position = match attempt_position {
            Some(p) => p,
            None => w.effects()?.iter().filter(|r| !r.in_act && r.round == round && r.caller == caller && r.tool == tool).map(|r| r.position + 1).max().unwrap_or(0),
        };
        let material = EffectKeyMaterial {
            v: EffectKeyMaterial::VERSION,
            run_id: scope.run_id.clone(),
            round,
            stream: scope.positions.stream().into(),
            caller: caller.to_string(),
            effect_type: tool.to_string(),
            position,
        };
        let key = String::from(material.key());
        let existing = w.effect(&key)?;
        let mut record = match existing.clone() {
            Some(r) if r.fingerprint != fingerprint => return Ok(Err(KeyRefusal::Conflict { key, was: r.fingerprint.to_string(), now: fingerprint.to_string() })),
            Some(r) if r.newest_generation > generation => return Ok(Err(KeyRefusal::Stale { key, generation, newest: r.newest_generation })),
            Some(r) if r.compensated => return Ok(Err(KeyRefusal::Compensated { key })),
            Some(r) => r,
            None => EffectRecord {
                key: key.clone(),
                tool: tool.to_string(),
                caller: caller.to_string(),
                round,
                position,
                contract: effects.contract,
                fingerprint: fingerprint.into(),
                newest_generation: generation,
                receipt: None,
                // What the call will make at its declared arguments, so a call that never
                // finishes is compensated too; the receipt adds its outputs.
                products: products(effects, args, None, &run_dir),
                stored: None,
                compensated: false,
                in_act,
                intended_us: agentic_ledger::now_us(),
            },
        };
        record.newest_generation = generation;
        let stamp = EffectStamp { key: key.clone(), position, contract: effects.contract, replayed: false };
        let intent = match (effects.contract, record.receipt, &record.stored) {
            (Contract::Guarded, Some(_), Some(stored)) => Intent::Replay { stamp: EffectStamp { replayed: true, ..stamp }, stored: stored.clone() },
            (Contract::Guarded, None, _) if existing.is_some() => {
                let set_aside = record.products.iter().filter(|p| run_dir.join(p).exists()).cloned().collect();
                Intent::Run { meta: meta(&key, fingerprint, generation, tool, &store), stamp, set_aside }
            }
            _ => Intent::Run { meta: meta(&key, fingerprint, generation, tool, &store), stamp, set_aside: Vec::new() },
        };
        w.append(round, EventKind::EffectIntended { key: key.clone(), tool: tool.to_string(), caller: caller.to_string(), position, fingerprint: fingerprint.into() })?;
        w.put_effect(&record)?;
        Ok(Ok(intent))
    })?;
    if let (Some(counts), Ok(_)) = (counts.as_mut(), &outcome) {
        counts.insert(counter, attempt_position.unwrap_or(0) + 1);
    }
    Ok(outcome)
}

fn meta(key: &str, fingerprint: &str, generation: u64, tool: &str, store: &Path) -> Meta {
    Meta { key: key.to_string(), fingerprint: fingerprint.to_string(), generation, effect_type: tool.to_string(), store: store.to_path_buf(), crash: None, probe: false }
}

/// The run-relative products a call names: its declared `output.FIELD`s (of `output`, once
/// there is one) and `args.NAME`s. A path outside the run directory is no product of the run.
pub fn products(effects: &Effects, args: &Value, output: Option<&Value>, run_dir: &Path) -> Vec<String> {
    let root = preflight::normalize(run_dir);
    effects
        .products
        .iter()
        .filter_map(|p| match p.split_once('.') {
            Some(("output", f)) => output.and_then(|o| o.get(f)).and_then(Value::as_str),
            Some(("args", a)) => args.get(a).and_then(Value::as_str),
            _ => None,
        })
        .filter(|p| !p.is_empty())
        .filter_map(|p| preflight::normalize(&root.join(p)).strip_prefix(&root).ok().filter(|r| !r.as_os_str().is_empty()).map(|r| r.to_string_lossy().into_owned()))
        .collect()
}

/// The receipt of a clean call under its key, in the transaction that records the call: the
/// call record's id, its products and (for a guarded tool) what the host replays.
pub fn receipt(w: &mut Writer, key: &str, call: u64, products: Vec<String>, stored: Option<Value>) -> agentic_ledger::Result<()> {
    let Some(mut record) = w.effect(key)? else { return Ok(()) };
    record.receipt = Some(call);
    record.products = products;
    record.stored = stored;
    w.put_effect(&record)
}

/// Moves each run-relative `path` that exists to `orphaned/<key>/<n>/path`, `n` the first slot
/// free for it (a product set aside before a re-run, and again when its round fails, keeps
/// both); returns the paths that are under `orphaned/<key>/` now (moved now, or by an earlier try
/// that a kill stopped before it was recorded). A path that is absolute or climbs out is skipped.
pub fn set_aside(run_dir: &Path, key: &str, paths: &[String]) -> std::io::Result<Vec<String>> {
    let folder = run_dir.join(ORPHANED_DIR).join(agentic_core::digest::hex_of(key));
    let mut moved = Vec::new();
    for p in paths {
        let relative = Path::new(p);
        if !relative.components().all(|c| matches!(c, std::path::Component::Normal(_))) {
            continue;
        }
        let from = run_dir.join(relative);
        let slots = (0u32..).map(|n| folder.join(n.to_string()).join(relative));
        if from.exists() {
            let to = slots.take(10_000).find(|t| !t.exists()).ok_or_else(|| std::io::Error::other(format!("{p}: no free slot under {}", folder.display())))?;
            std::fs::create_dir_all(to.parent().unwrap_or(&folder))?;
            std::fs::rename(&from, &to)?;
            moved.push(p.clone());
        } else if folder.join("0").join(relative).exists() {
            // Slots fill in order for each path: slot 0 taken means it was set aside before.
            moved.push(p.clone());
        }
    }
    Ok(moved)
}

/// One effect compensation decided: the record and the products it sets aside.
#[derive(Debug, Clone)]
pub struct Compensation {
    pub record: EffectRecord,
    pub moved: Vec<String>,
    pub reason: String,
}

/// Compensates round `round`'s ACT effects: all of them when the round `failed`, otherwise those
/// no call of `final_generation` (the attempt whose ACT finished) used. A product another effect,
/// not compensated, also names is kept, and so is one older than the effect's first intent (a
/// content-addressed product that existed already: the call's publish was a no-op). Moves happen
/// here (idempotent: a product already moved counts as moved); [`record_compensations`] writes
/// them in the phase's transaction.
pub fn compensate(ledger: &Ledger, round: u64, failed: bool, final_generation: u64) -> std::io::Result<Vec<Compensation>> {
    let records = ledger.effects().map_err(std::io::Error::other)?;
    let chosen: Vec<&EffectRecord> = records.iter().filter(|r| r.round == round && r.in_act && !r.compensated && (failed || r.newest_generation < final_generation)).collect();
    let kept: Vec<&str> = records.iter().filter(|r| !r.compensated && !chosen.iter().any(|c| c.key == r.key)).flat_map(|r| r.products.iter().map(String::as_str)).collect();
    let reason = if failed { "the round failed" } else { "an abandoned attempt made it" };
    chosen
        .into_iter()
        .map(|r| {
            let made_by_it = |p: &&String| {
                let modified = std::fs::symlink_metadata(ledger.run_dir().join(p)).and_then(|m| m.modified()).ok();
                modified.and_then(|m| m.duration_since(std::time::UNIX_EPOCH).ok()).is_none_or(|m| m.as_micros() as u64 + 1_000_000 >= r.intended_us)
            };
            let paths: Vec<String> = r.products.iter().filter(|p| !kept.contains(&p.as_str())).filter(made_by_it).cloned().collect();
            Ok(Compensation { moved: set_aside(ledger.run_dir(), &r.key, &paths)?, record: r.clone(), reason: reason.to_string() })
        })
        .collect()
}

/// Records compensations: one `effect_compensated` event each, and the records closed.
pub fn record_compensations(w: &mut Writer, round: u64, done: &[Compensation]) -> agentic_ledger::Result<()> {
    for c in done {
        w.append(round, EventKind::EffectCompensated { key: c.record.key.clone(), tool: c.record.tool.clone(), moved: c.moved.clone(), reason: c.reason.clone() })?;
        w.put_effect(&EffectRecord { compensated: true, ..c.record.clone() })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use agentic_core::digest;
    use agentic_ledger::Header;
    use agentic_ledger::schema::RunState;
    use serde_json::json;

    /// The byte form documented in docs/ledger-format.md; changing it changes every stored key
    /// and every backend store's keys with it.
    #[test]
    fn effect_key_byte_form_is_pinned() {
        let m = EffectKeyMaterial { v: 1, run_id: "run-1".into(), round: 3, stream: "act".into(), caller: "skill:collect-demos@sha256:ab".into(), effect_type: "trainer".into(), position: 2 };
        let bytes = String::from_utf8(digest::canonical_json(&m)).unwrap();
        assert_eq!(bytes, r#"{"caller":"skill:collect-demos@sha256:ab","effect_type":"trainer","position":2,"round":3,"run_id":"run-1","stream":"act","v":1}"#);
        assert_eq!(m.key(), digest::sha256(bytes.as_bytes()));
        assert_eq!(m.key(), "sha256:374c3cffbbda339ee1f0f44c46d9f9adc20abae473959ff95e5b4651e4bdd8a4");
    }

    fn ledger(dir: &Path) -> Ledger {
        let header = Header { run_id: "run-1".into(), objective_digest: Default::default(), objective_path: "o.yaml".into(), format_version: agentic_ledger::FORMAT_VERSION, key_fingerprint: None };
        Ledger::create(dir, &header, &Value::Null, &RunState::new("run-1".into(), Default::default())).unwrap()
    }

    fn guarded() -> Effects {
        Effects { contract: Contract::Guarded, products: vec!["args.out".into(), "output.made".into()] }
    }

    /// A clean call's record, as `invoke::record` writes it.
    fn finish(l: &Ledger, key: &str, stored: Value) {
        l.write(1, |w| receipt(w, key, 1, vec!["out".into()], Some(stored))).unwrap();
    }

    fn run_of(i: Intent) -> (Meta, EffectStamp, Vec<String>) {
        match i {
            Intent::Run { meta, stamp, set_aside } => (meta, stamp, set_aside),
            other => panic!("expected a run, got {other:?}"),
        }
    }

    #[test]
    fn a_resumed_attempt_replays_a_finished_guarded_call_and_sets_aside_an_interrupted_one() {
        let dir = tempfile::tempdir().unwrap();
        let l = ledger(dir.path());
        let args = json!({ "out": "out" });
        let fp = digest::canonical_sha256(&args);
        let fx = guarded();
        let call = |generation| Call { tool: "t", effects: &fx, caller: "skill:s", round: 0, generation, fingerprint: &fp, args: &args };
        let intend_in = |scope: &Scope, generation| intend(&l, scope, &call(generation)).unwrap().unwrap();
        // Attempt 1: position 0 finishes; position 1 is interrupted after making `out`.
        let first = Scope::attempt("run-1");
        let (a, _, aside) = run_of(intend_in(&first, 1));
        assert!(aside.is_empty());
        finish(&l, &a.key, json!({ "stdout": "{\"made\":\"x\"}", "output": { "made": "x" } }));
        let (b, stamp, _) = run_of(intend_in(&first, 1));
        assert_eq!((stamp.position, stamp.replayed), (1, false));
        std::fs::write(dir.path().join("out"), b"half").unwrap();
        // Attempt 2 (a new generation): the same positions, so the same keys.
        let second = Scope::attempt("run-1");
        match intend_in(&second, 2) {
            Intent::Replay { stamp, stored } => assert_eq!((stamp.key.as_str(), stamp.replayed, &stored["output"]["made"]), (a.key.as_str(), true, &json!("x"))),
            other => panic!("a finished guarded call replays: {other:?}"),
        }
        let (again, _, aside) = run_of(intend_in(&second, 2));
        assert_eq!((again.key.as_str(), aside), (b.key.as_str(), vec!["out".to_string()]));
        assert_eq!(set_aside(dir.path(), &b.key, &["out".into()]).unwrap(), vec!["out".to_string()]);
        let slot = |n: &str| dir.path().join(ORPHANED_DIR).join(digest::hex_of(&b.key)).join(n).join("out");
        assert!(!dir.path().join("out").exists() && slot("0").is_file());
        // A redo of the move (a kill before it was recorded) reports it moved, and moves nothing.
        assert_eq!(set_aside(dir.path(), &b.key, &["out".into()]).unwrap(), vec!["out".to_string()]);
        // The re-run makes `out` again and its round fails: the second copy takes the next slot.
        std::fs::write(dir.path().join("out"), b"whole").unwrap();
        assert_eq!(set_aside(dir.path(), &b.key, &["out".into(), "../escape".into(), "/abs".into()]).unwrap(), vec!["out".to_string()]);
        assert_eq!((std::fs::read(slot("0")).unwrap(), std::fs::read(slot("1")).unwrap()), (b"half".to_vec(), b"whole".to_vec()));
        // Generation 1 is fenced off now that generation 2 used the keys.
        let stale = intend(&l, &Scope::attempt("run-1"), &call(1)).unwrap();
        assert!(matches!(stale, Err(KeyRefusal::Stale { generation: 1, newest: 2, .. })), "{stale:?}");
    }

    #[test]
    fn a_key_reused_with_other_arguments_is_a_conflict_and_durable_positions_never_repeat() {
        let dir = tempfile::tempdir().unwrap();
        let l = ledger(dir.path());
        let keyed = Effects { contract: Contract::Keyed, products: vec![] };
        let (a, b) = (json!({ "x": 1 }), json!({ "x": 2 }));
        let (fa, fb) = (digest::canonical_sha256(&a), digest::canonical_sha256(&b));
        let call = |caller, fingerprint, args| Call { tool: "t", effects: &keyed, caller, round: 0, generation: 1, fingerprint, args };
        intend(&l, &Scope::attempt("run-1"), &call("c", &fa, &a)).unwrap().unwrap();
        let conflict = intend(&l, &Scope::attempt("run-1"), &call("c", &fb, &b)).unwrap();
        assert!(matches!(conflict, Err(KeyRefusal::Conflict { .. })), "{conflict:?}");
        // Durable positions: each call a new one, whatever the arguments.
        let durable = Scope::durable("run-1");
        let positions: Vec<u64> = (0..3).map(|_| run_of(intend(&l, &durable, &call("mcp", &fa, &a)).unwrap().unwrap()).1.position).collect();
        assert_eq!(positions, vec![0, 1, 2]);
        let intents = l.events().unwrap().iter().filter(|e| matches!(e.kind, EventKind::EffectIntended { .. })).count();
        assert_eq!(intents, 4, "every intent that was not refused is in the log");
    }

    #[test]
    fn products_are_read_from_the_declared_fields_and_made_run_relative() {
        let run = Path::new("/runs/r");
        let fx = Effects { contract: Contract::Keyed, products: vec!["output.dataset".into(), "args.out".into(), "output.missing".into()] };
        let got = products(&fx, &json!({ "out": "/runs/r/ckpt/x/../a" }), Some(&json!({ "dataset": "/runs/r/./datasets/d" })), run);
        assert_eq!(got, vec!["datasets/d".to_string(), "ckpt/a".to_string()]);
        // Relative to the run, normalised; nothing outside it is a product of the run.
        let got = products(&fx, &json!({ "out": "ckpt/b" }), Some(&json!({ "dataset": "/elsewhere/d" })), Path::new("/runs/r/../r"));
        assert_eq!(got, vec!["ckpt/b".to_string()]);
        let mut out = json!({ "x": 1, "_effect": "replayed" });
        assert!(take_replay_marker(&mut out) && out == json!({ "x": 1 }));
        assert!(!take_replay_marker(&mut json!({ "_effect": "other" })));
    }
}
