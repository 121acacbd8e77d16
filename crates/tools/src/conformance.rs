//! The effect contract's conformance suite: eight properties a keyed backend must keep
//! (docs/effects.md), checked by driving one of its tools through the real invocation pipeline
//! with keys the suite chooses, and the crash-injection tally between effect and receipt.
//!
//! The tool under test follows the suite's effect protocol: arguments `{token, hold_ms,
//! fail_once}`; each physical application appends one line `TOKEN NONCE` to
//! `conformance/effects.log` in the call's folder and the call returns `{token, nonce}`; it
//! honours `_effect.crash` (kills its process at that point). So the suite counts effects from
//! the log, and tells a replay (the stored nonce) from a second execution (a new one).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::Serialize;
use serde_json::{Value, json};

use crate::effect::{EffectKeyMaterial, Meta};
use crate::invoke::{self, CallContext, Cancel};
use crate::registry::Tool;

/// The points at which a keyed backend must survive a kill, in protocol order: before the
/// effect, after it and before its receipt, during the receipt's commit, and after it while
/// the effect is applied.
pub const CRASH_POINTS: &[&str] = &["after_claim", "after_effect", "during_receipt", "after_receipt", "during_apply", "after_apply"];

/// The eight properties, in report order.
pub const PROPERTIES: &[&str] = &["dedup", "crash-windows", "fingerprint-conflict", "fencing", "key-isolation", "durable-replay", "error-policy", "random-history"];

/// One property's verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Property {
    pub name: &'static str,
    pub passed: bool,
    /// What was checked, or the first thing that broke.
    pub detail: String,
}

/// Kills between effect and receipt: how many, and the duplicates and losses they caused.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CrashTally {
    pub injected: u64,
    pub duplicates: u64,
    pub lost: u64,
    /// Per crash point: (injected, duplicates, lost).
    pub per_point: BTreeMap<String, (u64, u64, u64)>,
}

/// The suite's sizes.
#[derive(Debug, Clone)]
pub struct Options {
    /// Operations in the randomized history.
    pub history: usize,
    /// Crash injections for the tally (spread over [`CRASH_POINTS`]); 0 skips it.
    pub crashes: u64,
    pub seed: u64,
}

/// The whole report for one tool.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub tool: String,
    pub properties: Vec<Property>,
    pub crashes: CrashTally,
}

impl Report {
    pub fn passed(&self) -> bool {
        self.properties.iter().all(|p| p.passed) && self.crashes.duplicates == 0 && self.crashes.lost == 0
    }
}

/// How one call ended, as the suite sees it.
#[derive(Debug, Clone, PartialEq)]
enum Answer {
    Ok { nonce: String },
    Failed(String),
}

/// One property's check: what it saw, or the first thing that broke.
type Check = fn(&Harness, &Options) -> Result<String, String>;

struct Harness<'a> {
    tool: &'a Tool,
    ctx: CallContext,
    run_id: String,
    next: AtomicU64,
}

/// Runs the eight properties (and the crash tally) against `tool` in a scratch folder.
pub fn run(tool: &Tool, options: &Options) -> std::io::Result<Report> {
    let dir = tempfile::Builder::new().prefix("agentic-conformance-").tempdir()?;
    let h = Harness { tool, ctx: CallContext::new("conformance", dir.path()), run_id: format!("conformance-{}", options.seed), next: AtomicU64::new(0) };
    let checks: [Check; 8] = [dedup, crash_windows, fingerprint_conflict, fencing, key_isolation, durable_replay, error_policy, random_history];
    let properties = PROPERTIES.iter().zip(checks).map(|(name, check)| {
        let (passed, detail) = match check(&h, options) {
            Ok(d) => (true, d),
            Err(d) => (false, d),
        };
        Property { name, passed, detail }
    });
    let properties = properties.collect();
    let crashes = tally(&h, options.crashes);
    Ok(Report { tool: tool.name().to_string(), properties, crashes })
}

impl Harness<'_> {
    /// A key no other call of the suite uses, at generation 1.
    fn fresh(&self) -> (Meta, String) {
        let n = self.next.fetch_add(1, Ordering::SeqCst);
        (self.meta(n, 1), format!("t{n}"))
    }

    fn meta(&self, position: u64, generation: u64) -> Meta {
        let material = EffectKeyMaterial {
            v: EffectKeyMaterial::VERSION,
            run_id: self.run_id.clone(),
            round: 0,
            stream: "request".into(),
            caller: "conformance".into(),
            effect_type: self.tool.name().into(),
            position,
        };
        Meta {
            key: material.key().into(),
            fingerprint: String::new(),
            generation,
            effect_type: self.tool.name().into(),
            store: self.ctx.run_dir.join(crate::effect::STORE_DIR),
            crash: None,
            probe: false,
        }
    }

    /// Calls the tool under `meta` (the pipeline takes the fingerprint from `args`).
    fn call(&self, meta: &Meta, args: Value, cancel: Option<Cancel>) -> Answer {
        let mut ctx = self.ctx.clone();
        ctx.cancel = cancel;
        match invoke::call_with_key(self.tool, &args, &ctx, meta) {
            Err(refusal) => Answer::Failed(refusal.to_string()),
            Ok(e) => match (e.failure(), e.output.as_ref().and_then(|o| o.get("nonce")).and_then(Value::as_str)) {
                (None, Some(nonce)) => Answer::Ok { nonce: nonce.to_string() },
                (None, None) => Answer::Failed(format!("no nonce in the output: {:?}", e.output)),
                (Some(why), _) => Answer::Failed(why),
            },
        }
    }

    fn crash(&self, meta: &Meta, point: &str) -> Meta {
        Meta { crash: Some(point.to_string()), ..meta.clone() }
    }

    /// Physical applications of `token` so far.
    fn lines(&self, token: &str) -> usize {
        let log = std::fs::read_to_string(self.ctx.run_dir.join("conformance/effects.log")).unwrap_or_default();
        log.lines().filter(|l| l.split(' ').next() == Some(token)).count()
    }
}

fn ok(a: &Answer, what: &str) -> Result<String, String> {
    match a {
        Answer::Ok { nonce } => Ok(nonce.clone()),
        Answer::Failed(why) => Err(format!("{what}: expected an answer, got a failure: {why}")),
    }
}

fn once(h: &Harness, token: &str, what: &str) -> Result<(), String> {
    match h.lines(token) {
        1 => Ok(()),
        n => Err(format!("{what}: the effect was applied {n} times, expected once")),
    }
}

/// Five repetitions of one key, then four concurrent callers of another: one execution each.
fn dedup(h: &Harness, _: &Options) -> Result<String, String> {
    let (meta, token) = h.fresh();
    let nonces: Vec<String> = (0..5).map(|i| ok(&h.call(&meta, json!({ "token": token }), None), &format!("repetition {i}"))).collect::<Result<_, _>>()?;
    if nonces.iter().any(|n| *n != nonces[0]) {
        return Err(format!("repetitions answered with different results: {nonces:?}"));
    }
    once(h, &token, "repeated key")?;
    let (meta, token) = h.fresh();
    let answers: Vec<Answer> = std::thread::scope(|s| {
        let calls: Vec<_> = (0..4).map(|_| s.spawn(|| h.call(&meta, json!({ "token": token, "hold_ms": 300 }), None))).collect();
        calls.into_iter().map(|c| c.join().expect("a caller thread")).collect()
    });
    let nonces: Vec<String> = answers.iter().map(|a| ok(a, "concurrent caller")).collect::<Result<_, _>>()?;
    once(h, &token, "concurrent callers")?;
    if nonces.iter().any(|n| *n != nonces[0]) {
        return Err(format!("concurrent callers got different results: {nonces:?}"));
    }
    Ok("5 repetitions and 4 concurrent callers: one execution each, one result".into())
}

/// A kill at each point of the protocol, then a retry: exactly one application, and later
/// calls replay the retry's result.
fn crash_windows(h: &Harness, _: &Options) -> Result<String, String> {
    for point in CRASH_POINTS {
        let (meta, token) = h.fresh();
        if let Answer::Ok { .. } = h.call(&h.crash(&meta, point), json!({ "token": token }), None) {
            return Err(format!("{point}: the call asked to crash there answered"));
        }
        let first = ok(&h.call(&meta, json!({ "token": token }), None), &format!("retry after a kill at {point}"))?;
        once(h, &token, &format!("kill at {point}"))?;
        let again = ok(&h.call(&meta, json!({ "token": token }), None), &format!("replay after a kill at {point}"))?;
        if again != first {
            return Err(format!("{point}: the replay after the retry ran again"));
        }
    }
    Ok(format!("a kill at each of {} points, then a retry: one application each", CRASH_POINTS.len()))
}

/// The same key with other arguments is refused, and applies nothing.
fn fingerprint_conflict(h: &Harness, _: &Options) -> Result<String, String> {
    let (meta, token) = h.fresh();
    let first = ok(&h.call(&meta, json!({ "token": token }), None), "first call")?;
    let other = format!("{token}-other");
    if let Answer::Ok { .. } = h.call(&meta, json!({ "token": other }), None) {
        return Err("the key reused with other arguments answered instead of a conflict".into());
    }
    if h.lines(&other) != 0 {
        return Err("the conflicting call applied its effect".into());
    }
    let again = ok(&h.call(&meta, json!({ "token": token }), None), "the original arguments after the conflict")?;
    if again != first {
        return Err("the original arguments ran again after the conflict".into());
    }
    Ok("a reused key with other arguments: conflict, nothing applied".into())
}

/// A generation older than the newest that used the key is refused.
fn fencing(h: &Harness, _: &Options) -> Result<String, String> {
    let (meta, token) = h.fresh();
    let newest = Meta { generation: 7, ..meta.clone() };
    let first = ok(&h.call(&newest, json!({ "token": token }), None), "generation 7")?;
    if let Answer::Ok { .. } = h.call(&Meta { generation: 5, ..meta.clone() }, json!({ "token": token }), None) {
        return Err("generation 5 was served after generation 7 used the key".into());
    }
    let later = ok(&h.call(&Meta { generation: 8, ..meta }, json!({ "token": token }), None), "generation 8")?;
    once(h, &token, "fenced key")?;
    if later != first {
        return Err("generation 8 ran the effect again instead of replaying it".into());
    }
    Ok("generation 5 refused after 7; 8 replays".into())
}

/// Keys of near-identical material are distinct, and each runs its own effect.
fn key_isolation(h: &Harness, _: &Options) -> Result<String, String> {
    let m = |run: &str, round, stream: &str, caller: &str, effect: &str, position| {
        EffectKeyMaterial { v: EffectKeyMaterial::VERSION, run_id: run.into(), round, stream: stream.into(), caller: caller.into(), effect_type: effect.into(), position }.key()
    };
    let keys = [
        m("r", 1, "act", "a", "bc", 0),
        m("r", 1, "act", "ab", "c", 0),
        m("r1", 1, "act", "a", "bc", 0),
        m("r", 11, "act", "a", "bc", 0),
        m("r", 1, "act", "a", "bc", 10),
        m("r", 1, "act", "a\"", "bc", 0),
        m("r", 1, "request", "a", "bc", 0),
    ];
    let distinct: std::collections::BTreeSet<_> = keys.iter().collect();
    if distinct.len() != keys.len() {
        return Err(format!("near-identical key material collided: {keys:?}"));
    }
    let token = format!("t{}", h.next.fetch_add(1, Ordering::SeqCst));
    let mut nonces = std::collections::BTreeSet::new();
    for key in &keys {
        let meta = Meta { key: key.to_string(), ..h.meta(0, 1) };
        nonces.insert(ok(&h.call(&meta, json!({ "token": token }), None), "an isolated key")?);
    }
    match (h.lines(&token), nonces.len()) {
        (n, k) if n == keys.len() && k == keys.len() => Ok(format!("{} near-identical keys: distinct, one execution each", keys.len())),
        (n, k) => Err(format!("{} keys with the same arguments ran {n} effects with {k} distinct results", keys.len())),
    }
}

/// A finished key is replayed by a fresh process.
fn durable_replay(h: &Harness, _: &Options) -> Result<String, String> {
    let (meta, token) = h.fresh();
    let first = ok(&h.call(&meta, json!({ "token": token }), None), "first call")?;
    if let Some(config) = h.tool.worker_config() {
        agentic_backend::stop_idle(&config);
    }
    let again = ok(&h.call(&meta, json!({ "token": token }), None), "after a restart")?;
    once(h, &token, "after a restart")?;
    if again != first {
        return Err("after a restart the key ran again instead of replaying".into());
    }
    Ok("a restarted backend replays the stored result".into())
}

/// A failed call is not cached: the retry runs and succeeds.
fn error_policy(h: &Harness, _: &Options) -> Result<String, String> {
    let (meta, token) = h.fresh();
    let args = json!({ "token": token, "fail_once": format!("markers/{token}") });
    if let Answer::Ok { .. } = h.call(&meta, args.clone(), None) {
        return Err("the transient failure did not fail".into());
    }
    let retry = ok(&h.call(&meta, args.clone(), None), "the retry after a transient error")?;
    once(h, &token, "retry after an error")?;
    let again = ok(&h.call(&meta, args, None), "a replay after the retry")?;
    if again != retry {
        return Err("the successful retry was not the key's stored result".into());
    }
    Ok("an error is not cached; the retry runs once and is then replayed".into())
}

/// Random calls over a moving window of four keys (a new key joins now and then), killed at
/// random instants, under rising generations: afterwards every key applied once, every answer
/// of a key the same, and nothing lost.
fn random_history(h: &Harness, o: &Options) -> Result<String, String> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(o.seed);
    let mut keys: Vec<(Meta, String)> = (0..4).map(|_| h.fresh()).collect();
    // Each key's arguments are fixed (a key is one request); its hold spreads the kills' instants.
    let args = |token: &str, i: usize| json!({ "token": token, "hold_ms": 30 + 30 * (i % 4) as u64 });
    let mut answers: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    let (mut generation, mut kills) = (1u64, 0u64);
    for _ in 0..o.history {
        if rng.random_range(0..2u32) == 0 {
            keys.push(h.fresh());
        }
        let i = keys.len() - 1 - rng.random_range(0..4usize);
        generation += u64::from(rng.random_range(0..4u32) == 0);
        let meta = Meta { generation, ..keys[i].0.clone() };
        let cancel = (rng.random_range(0..2u32) == 0).then(Cancel::default);
        let delay = Duration::from_millis(rng.random_range(0..100));
        let answer = std::thread::scope(|s| {
            if let Some(c) = cancel.clone() {
                s.spawn(move || {
                    std::thread::sleep(delay);
                    c.cancel();
                });
            }
            h.call(&meta, args(&keys[i].1, i), cancel.clone())
        });
        match answer {
            Answer::Ok { nonce } => answers.entry(i).or_default().push(nonce),
            Answer::Failed(_) => kills += 1,
        }
    }
    for (i, (meta, token)) in keys.iter().enumerate() {
        let last = ok(&h.call(&Meta { generation, ..meta.clone() }, args(token, i), None), "the final call of a key")?;
        let seen = answers.entry(i).or_default();
        seen.push(last);
        once(h, token, &format!("key {i} of the history"))?;
        if seen.iter().any(|n| *n != seen[0]) {
            return Err(format!("key {i} answered with {} different results", seen.iter().collect::<std::collections::BTreeSet<_>>().len()));
        }
    }
    Ok(format!("{} operations on {} keys, {kills} killed mid-call: one application per key, one result", o.history, keys.len()))
}

/// `n` kills spread over [`CRASH_POINTS`], each followed by a retry: counts duplicates (more
/// than one application) and losses (none after the retry, or a retry that failed).
fn tally(h: &Harness, n: u64) -> CrashTally {
    let mut t = CrashTally::default();
    for i in 0..n {
        let point = CRASH_POINTS[i as usize % CRASH_POINTS.len()];
        let (meta, token) = h.fresh();
        let _ = h.call(&h.crash(&meta, point), json!({ "token": token }), None);
        let retried = matches!(h.call(&meta, json!({ "token": token }), None), Answer::Ok { .. });
        let applied = h.lines(&token);
        let (dup, lost) = (u64::from(applied > 1), u64::from(applied == 0 || !retried));
        let e = t.per_point.entry(point.to_string()).or_default();
        *e = (e.0 + 1, e.1 + dup, e.2 + lost);
        t.injected += 1;
        t.duplicates += dup;
        t.lost += lost;
    }
    t
}

/// The report as text: one line per property, then the tally.
pub fn render(r: &Report) -> String {
    let mut out = format!("conformance of {}\n", r.tool);
    for p in &r.properties {
        out += &format!("  {:<22} {}  {}\n", p.name, if p.passed { "PASS" } else { "FAIL" }, p.detail);
    }
    if r.crashes.injected > 0 {
        out += &format!("  crash injections: {} between claim and apply, {} duplicates, {} lost\n", r.crashes.injected, r.crashes.duplicates, r.crashes.lost);
        for (point, (k, d, l)) in &r.crashes.per_point {
            out += &format!("    {point:<16} {k:>6} injected {d:>4} duplicates {l:>4} lost\n");
        }
    }
    out
}
