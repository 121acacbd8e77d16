//! The skill sandbox: wasmtime running WebAssembly components behind the `skill` world.
//!
//! Guarantees:
//! - **Only two interfaces.** The linker defines `registry` and `tools` (and their `types`) and
//!   nothing else. At admission the component's imports are inspected and anything else (any
//!   `wasi:*`, any other package, another major of this package) is refused by name.
//! - **Every run is bounded**: fuel (CPU), an epoch deadline (wall time), memory size and
//!   instance/table/memory counts, the size of the output, and a per-run tool-call budget. Hitting
//!   a bound ends the run with a classified [`Failure`]; the engine and other skills are unaffected
//!   (each run has its own `Store`).
//! - **Calls are the host's.** A skill's `invoke` goes to [`SkillHost::invoke`] only if the tool is
//!   in the skill's `allowed-tools` and within budget; otherwise it is refused and recorded.
//! - **Compiled code is cached** under a directory the host owns, keyed by the component's digest
//!   and the engine's compatibility hash; only files the host wrote there are deserialized.

use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use wasmtime::component::{Component, HasSelf, Linker};
use wasmtime::{Config, Engine, ResourceLimiter, Store, Trap, UpdateDeadline};

use agentic_core::digest::{self, Sha256Hex};

wasmtime::component::bindgen!({ path: "../../wit", world: "skill" });

pub use self::agentic_robotics::skill::types::{Envelope, InvokeError, Quality, ToolSummary};

/// The WIT package this host serves.
pub const WIT_PACKAGE: &str = "agentic-robotics:skill";
pub const WIT_VERSION: &str = "0.1.0";
const INTERFACES: [&str; 3] = ["types", "registry", "tools"];
/// Epoch ticks are this long; deadlines are rounded up to whole ticks.
const TICK: Duration = Duration::from_millis(5);

pub use agentic_library::bounds::{Failure, LimitOverrides, Limits};
/// The runtime's own error type (setting up the engine, compiling), so callers need not name wasmtime.
pub use wasmtime::Error as RuntimeError;

/// Why a component was refused at admission.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AdmissionError {
    #[error("not a valid component: {0}")]
    Invalid(String),
    #[error("imports `{0}`, which the skill world does not offer (only {WIT_PACKAGE}/registry and /tools)")]
    ForbiddenImport(String),
    #[error("imports `{import}`, built against {WIT_PACKAGE}@{found}; this host serves {WIT_PACKAGE}@{WIT_VERSION} (major versions must match)")]
    WitVersion { import: String, found: String },
    #[error("does not export the skill world: {0}")]
    Exports(String),
}

/// What a running skill may ask of the host. The real host implements it with the registry and
/// the invocation pipeline; `skill test` implements it with a fixture.
pub trait SkillHost: Send {
    fn list_tools(&mut self) -> Vec<ToolSummary>;
    fn describe_tool(&mut self, name: &str) -> Option<ToolSummary>;
    fn tool_quality(&mut self, name: &str, benchmark: &str) -> Option<Quality>;
    /// Runs an allowed, in-budget call (the runtime has checked both).
    fn invoke(&mut self, name: &str, args_json: &str) -> Result<Envelope, InvokeError>;
}

/// One tool call a skill attempted, as the runtime saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    pub tool: String,
    pub args_json: String,
    /// `None` when the call ran; the refusal otherwise.
    pub refused: Option<String>,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    pub outcome: Result<serde_json::Value, Failure>,
    pub attempts: Vec<Attempt>,
    pub fuel_used: u64,
    pub wall_ms: f64,
}

struct State {
    host: Box<dyn SkillHost>,
    allowed: Vec<String>,
    budget: u32,
    budget_hit: bool,
    attempts: Vec<Attempt>,
    limiter: Limiter,
    /// Wall time spent inside host calls (tools), which the deadline does not count.
    in_host: Duration,
}

/// Bytes one table element is charged against the memory bound (a funcref or externref slot
/// is at most two words, plus wasmtime's bookkeeping).
const TABLE_ELEMENT_BYTES: usize = 16;

/// Enforces the store's limits and remembers that it denied a growth (wasmtime reports a denied
/// growth as an ordinary error, not a `Trap`). `memory_bytes` bounds the *whole store*: every
/// linear memory of every core instance, plus every table at [`TABLE_ELEMENT_BYTES`] per
/// element, so many instances or memories cannot multiply it. wasmtime calls the growth hooks
/// for each memory's and table's initial size too, so creation is counted like growth.
struct Limiter {
    memory_bytes: usize,
    instances: usize,
    tables: usize,
    memories: usize,
    /// Bytes of memories and tables the store holds now.
    in_use: usize,
    denied: bool,
}

impl Limiter {
    fn new(limits: &Limits) -> Limiter {
        Limiter { memory_bytes: limits.memory_bytes, instances: limits.instances, tables: limits.tables, memories: limits.memories, in_use: 0, denied: false }
    }

    /// Charges growing something from `current` to `desired` bytes against the store's bound.
    fn charge(&mut self, what: &str, current: usize, desired: usize) -> wasmtime::Result<bool> {
        let total = self.in_use.saturating_sub(current).saturating_add(desired);
        if total > self.memory_bytes {
            self.denied = true;
            return Err(wasmtime::Error::msg(format!("{what} growth to {desired} bytes would bring the store's memories and tables to {total} bytes, over the limit of {}", self.memory_bytes)));
        }
        self.in_use = total;
        Ok(true)
    }
}

impl ResourceLimiter for Limiter {
    fn memory_growing(&mut self, current: usize, desired: usize, _maximum: Option<usize>) -> wasmtime::Result<bool> {
        self.charge("memory", current, desired)
    }
    fn table_growing(&mut self, current: usize, desired: usize, _maximum: Option<usize>) -> wasmtime::Result<bool> {
        self.charge("table", current.saturating_mul(TABLE_ELEMENT_BYTES), desired.saturating_mul(TABLE_ELEMENT_BYTES))
    }
    fn instances(&self) -> usize {
        self.instances
    }
    fn tables(&self) -> usize {
        self.tables
    }
    fn memories(&self) -> usize {
        self.memories
    }
}

impl self::agentic_robotics::skill::types::Host for State {}

impl self::agentic_robotics::skill::registry::Host for State {
    fn list_tools(&mut self) -> Vec<ToolSummary> {
        self.host.list_tools()
    }
    fn describe_tool(&mut self, name: String) -> Option<ToolSummary> {
        self.host.describe_tool(&name)
    }
    fn tool_quality(&mut self, name: String, benchmark: String) -> Option<Quality> {
        self.host.tool_quality(&name, &benchmark)
    }
}

impl self::agentic_robotics::skill::tools::Host for State {
    fn invoke(&mut self, name: String, args_json: String) -> Result<Envelope, InvokeError> {
        let refusal = if !self.allowed.contains(&name) {
            Some(InvokeError::NotAllowed(format!("{name} is not in this skill's allowed-tools ({})", self.allowed.join(", "))))
        } else if self.attempts.iter().filter(|a| a.refused.is_none()).count() as u32 >= self.budget {
            self.budget_hit = true;
            Some(InvokeError::BudgetExhausted(format!("{} tool call(s) allowed per run", self.budget)))
        } else {
            None
        };
        if let Some(r) = refusal {
            self.attempts.push(Attempt { tool: name, args_json, refused: Some(describe_refusal(&r)) });
            return Err(r);
        }
        let began = Instant::now();
        let result = self.host.invoke(&name, &args_json);
        self.in_host += began.elapsed();
        self.attempts.push(Attempt { tool: name, args_json, refused: result.as_ref().err().map(describe_refusal) });
        result
    }
}

/// One line for a refusal, for logs and tests.
pub fn describe_refusal(e: &InvokeError) -> String {
    match e {
        InvokeError::NotAllowed(m) => format!("not-allowed: {m}"),
        InvokeError::SchemaViolation(m) => format!("schema-violation: {m}"),
        InvokeError::NotInvocable(m) => format!("not-invocable: {m}"),
        InvokeError::BudgetExhausted(m) => format!("budget-exhausted: {m}"),
        InvokeError::UnknownTool(m) => format!("unknown-tool: {m}"),
        InvokeError::Refused(m) => format!("refused: {m}"),
    }
}

/// An admitted, compiled skill component.
#[derive(Clone)]
pub struct Admitted {
    pub digest: Sha256Hex,
    component: Component,
    pre: SkillPre<State>,
}

/// The engine, linker and compile cache shared by all runs.
pub struct Runtime {
    engine: Engine,
    linker: Linker<State>,
    cache: Option<PathBuf>,
    ticker_stop: Arc<AtomicBool>,
}

impl Drop for Runtime {
    fn drop(&mut self) {
        self.ticker_stop.store(true, Ordering::Relaxed);
    }
}

/// The per-user compile cache: `$XDG_CACHE_HOME/agentic-robotics/skills` (or `~/.cache/...`).
pub fn user_cache_dir() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME").map(PathBuf::from).or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("agentic-robotics").join("skills"))
}

impl Runtime {
    /// Builds the engine (fuel and epoch interruption on) and a linker with only the skill
    /// world's two interfaces. `cache`, if given, is where compiled code is kept.
    pub fn new(cache: Option<&Path>) -> wasmtime::Result<Runtime> {
        let mut config = Config::new();
        config.consume_fuel(true).epoch_interruption(true).wasm_component_model(true);
        let engine = Engine::new(&config)?;
        let mut linker = Linker::new(&engine);
        Skill::add_to_linker::<State, HasSelf<State>>(&mut linker, |s| s)?;
        let stop = Arc::new(AtomicBool::new(false));
        let (e, s) = (engine.clone(), stop.clone());
        std::thread::Builder::new().name("skill-epoch".into()).spawn(move || {
            while !s.load(Ordering::Relaxed) {
                std::thread::sleep(TICK);
                e.increment_epoch();
            }
        })?;
        if let Some(dir) = cache {
            std::fs::create_dir_all(dir)?;
        }
        Ok(Runtime { engine, linker, cache: cache.map(Path::to_path_buf), ticker_stop: stop })
    }

    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// Checks a component's imports and exports, compiles it (or loads it from the cache) and
    /// pre-instantiates it.
    pub fn admit(&self, bytes: &[u8]) -> Result<Admitted, AdmissionError> {
        let digest = digest::sha256(bytes);
        let component = self.compile(bytes, &digest)?;
        check_imports(&self.engine, &component)?;
        let pre = self.linker.instantiate_pre(&component).map_err(|e| AdmissionError::Exports(format!("{e:#}")))?;
        let pre = SkillPre::new(pre).map_err(|e| AdmissionError::Exports(format!("{e:#}")))?;
        Ok(Admitted { digest, component, pre })
    }

    fn cache_key(&self, digest: &str) -> String {
        let mut h = std::collections::hash_map::DefaultHasher::new();
        self.engine.precompile_compatibility_hash().hash(&mut h);
        format!("{}-{:016x}.cwasm", digest::hex_of(digest), h.finish())
    }

    fn compile(&self, bytes: &[u8], digest: &str) -> Result<Component, AdmissionError> {
        let cached = self.cache.as_ref().map(|d| d.join(self.cache_key(digest)));
        if let Some(path) = &cached
            && let Ok(serialized) = std::fs::read(path)
        {
            // SAFETY: the file is in the host's own cache directory, named by the digest of the
            // component it was compiled from and this engine's compatibility hash; only
            // `compile` below writes there.
            if let Ok(c) = unsafe { Component::deserialize(&self.engine, &serialized) } {
                return Ok(c);
            }
        }
        let component = Component::new(&self.engine, bytes).map_err(|e| AdmissionError::Invalid(format!("{e:#}")))?;
        if let (Some(path), Ok(serialized)) = (&cached, component.serialize()) {
            // A unique temporary name, so concurrent writers never rename each other's partial file.
            let tmp = path.with_extension(format!("tmp-{}-{}", std::process::id(), agentic_ledger::now_us()));
            if std::fs::write(&tmp, serialized).is_ok() {
                let _ = std::fs::rename(&tmp, path);
            }
        }
        Ok(component)
    }

    /// The component's declared name and version (`describe`), under the default limits.
    pub fn describe(&self, skill: &Admitted, host: Box<dyn SkillHost>) -> Result<SkillInfo, Failure> {
        let (mut store, instance) = self.instantiate(skill, host, &[], &Limits::default())?;
        instance.call_describe(&mut store).map_err(|e| classify(e, &store))
    }

    fn instantiate(&self, skill: &Admitted, host: Box<dyn SkillHost>, allowed: &[String], limits: &Limits) -> Result<(Store<State>, Skill), Failure> {
        let state = State { host, allowed: allowed.to_vec(), budget: limits.tool_calls, budget_hit: false, attempts: Vec::new(), limiter: Limiter::new(limits), in_host: Duration::ZERO };
        let mut store = Store::new(&self.engine, state);
        store.limiter(|s| &mut s.limiter);
        store.set_fuel(limits.fuel).map_err(|e| Failure::Trap(e.to_string()))?;
        let ticks = |d: Duration| (d.as_millis() as u64).div_ceil(TICK.as_millis() as u64).max(1);
        let deadline = Duration::from_millis(limits.deadline_ms);
        store.set_epoch_deadline(ticks(deadline));
        // The deadline bounds the guest's own execution: when it fires, time spent in tool calls
        // (bounded by their own timeouts) is given back, and only guest time can interrupt.
        let started = Instant::now();
        store.epoch_deadline_callback(move |ctx| {
            let guest = started.elapsed().saturating_sub(ctx.data().in_host);
            Ok(if guest >= deadline { UpdateDeadline::Interrupt } else { UpdateDeadline::Continue(ticks(deadline - guest)) })
        });
        let instance = skill.pre.instantiate(&mut store).map_err(|e| classify(e, &store))?;
        Ok((store, instance))
    }

    /// Runs a skill once: a fresh store, the given limits and allowed tools, `input` as JSON.
    pub fn run(&self, skill: &Admitted, host: Box<dyn SkillHost>, allowed: &[String], limits: &Limits, input: &serde_json::Value) -> RunReport {
        let started = Instant::now();
        let (outcome, attempts, fuel_used) = match self.instantiate(skill, host, allowed, limits) {
            Err(f) => (Err(f), Vec::new(), 0),
            Ok((mut store, instance)) => {
                let result = instance.call_run(&mut store, &input.to_string());
                let fuel_used = limits.fuel.saturating_sub(store.get_fuel().unwrap_or(0));
                let outcome = match result {
                    Err(e) => Err(classify(e, &store)),
                    Ok(_) if store.data().budget_hit => Err(Failure::CallBudget(format!("the skill asked for more than {} tool call(s)", limits.tool_calls))),
                    Ok(Err(msg)) => Err(Failure::Skill(msg)),
                    Ok(Ok(out)) if out.len() > limits.output_bytes => Err(Failure::OutputTooLarge(format!("{} bytes, limit {}", out.len(), limits.output_bytes))),
                    Ok(Ok(out)) => serde_json::from_str(&out).map_err(|e| Failure::InvalidOutput(e.to_string())),
                };
                (outcome, std::mem::take(&mut store.data_mut().attempts), fuel_used)
            }
        };
        RunReport { outcome, attempts, fuel_used, wall_ms: started.elapsed().as_secs_f64() * 1e3 }
    }

    /// The component behind an admitted skill (for inspection).
    pub fn component<'a>(&self, skill: &'a Admitted) -> &'a Component {
        &skill.component
    }
}

/// Admission: every import must be one of this package's interfaces at the served version.
fn check_imports(engine: &Engine, component: &Component) -> Result<(), AdmissionError> {
    for (name, _) in component.component_type().imports(engine) {
        let Some(rest) = name.strip_prefix(&format!("{WIT_PACKAGE}/")) else {
            return Err(AdmissionError::ForbiddenImport(name.to_string()));
        };
        let (iface, version) = rest.split_once('@').unwrap_or((rest, ""));
        if !INTERFACES.contains(&iface) {
            return Err(AdmissionError::ForbiddenImport(name.to_string()));
        }
        if !same_major(version, WIT_VERSION) {
            return Err(AdmissionError::WitVersion { import: name.to_string(), found: version.to_string() });
        }
    }
    Ok(())
}

/// Semver compatibility: equal major, and for 0.x equal minor too.
fn same_major(found: &str, served: &str) -> bool {
    let parts = |v: &str| v.split('.').map(|p| p.parse::<u64>().ok()).collect::<Vec<_>>();
    let (f, s) = (parts(found), parts(served));
    match (f.first(), s.first()) {
        (Some(Some(0)), Some(Some(0))) => f.get(1) == s.get(1),
        (Some(Some(a)), Some(Some(b))) => a == b,
        _ => false,
    }
}

fn classify(e: wasmtime::Error, store: &Store<State>) -> Failure {
    if store.data().limiter.denied {
        return Failure::Memory;
    }
    // wasmtime's own count limits (instances, memories, tables) refuse creation with this
    // message; like a denied growth, that is the store's memory bound, not a guest trap.
    if format!("{e:#}").contains("resource limit exceeded") {
        return Failure::Memory;
    }
    match e.downcast_ref::<Trap>() {
        Some(Trap::OutOfFuel) => Failure::OutOfFuel,
        Some(Trap::Interrupt) => Failure::Deadline,
        Some(t) => Failure::Trap(t.to_string()),
        None => Failure::Trap(format!("{e:#}")),
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn failure_classes_are_the_stored_tags() {
        let all = [
            Failure::OutOfFuel,
            Failure::Deadline,
            Failure::Memory,
            Failure::CallBudget(String::new()),
            Failure::OutputTooLarge(String::new()),
            Failure::InvalidOutput(String::new()),
            Failure::Skill(String::new()),
            Failure::Trap(String::new()),
        ];
        for f in all {
            assert_eq!(serde_json::to_value(&f).unwrap()["class"], f.class());
        }
    }
    use super::*;

    #[test]
    fn version_compatibility() {
        assert!(same_major("0.1.0", "0.1.0"));
        assert!(same_major("0.1.7", "0.1.0"));
        assert!(!same_major("0.2.0", "0.1.0"));
        assert!(!same_major("1.0.0", "0.1.0"));
        assert!(!same_major("", "0.1.0"));
    }
}
