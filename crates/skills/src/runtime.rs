//! The skill sandbox: wasmtime running WebAssembly components behind the `skill` world, every
//! served version of it at once (see [`crate::abi`]).
//!
//! Guarantees:
//! - **Only two interfaces.** The linker defines `registry` and `tools` (and their `types`) of
//!   each served ABI version and nothing else. At admission the component's imports are
//!   inspected and anything else (any `wasi:*`, any other package, a version the host does not
//!   serve, two versions at once) is refused by name.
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
use wasmtime::component::{Component, Linker};
use wasmtime::{Config, Engine, ResourceLimiter, Store, Trap, UpdateDeadline};

use agentic_core::digest::{self, Sha256Hex};

use crate::abi::{self, Abi, v0_1, v0_2};
pub use crate::abi::{Envelope, Quality, Refusal, RefusalReason, SkillHost, SkillInfo, ToolSummary};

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
    #[error("imports `{0}`, which the skill world does not offer (only {pkg}/registry and /tools)", pkg = abi::PACKAGE)]
    ForbiddenImport(String),
    #[error("imports `{import}`, built against {pkg}@{found}; this host serves {served} (0.x minors must match)", pkg = abi::PACKAGE, served = abi::served_list())]
    WitVersion { import: String, found: String },
    #[error("imports both {first} and {second}; a component is built against one version of the skill world")]
    MixedVersions { first: Abi, second: Abi },
    #[error("does not export the skill world: {0}")]
    Exports(String),
}

/// One tool call a skill attempted, as the runtime saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    pub tool: String,
    pub args_json: String,
    /// `None` when the call ran; the refusal (`reason: message`) otherwise.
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

/// A run's store data: the host, the grants, and what the guest has done so far. Every served
/// ABI version's bindings reach it as its [`abi::Boundary`].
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

impl State {
    /// Calls that ran so far (refusals do not count against the budget).
    fn calls_made(&self) -> u32 {
        self.attempts.iter().filter(|a| a.refused.is_none()).count() as u32
    }
}

impl abi::Boundary for State {
    fn host(&mut self) -> &mut dyn SkillHost {
        self.host.as_mut()
    }

    fn allowed(&self) -> &[String] {
        &self.allowed
    }

    fn calls_left(&self) -> u32 {
        self.budget.saturating_sub(self.calls_made())
    }

    /// Refused unless the tool is in allowed-tools and the budget has room, then the host's;
    /// every attempt is kept for the report.
    fn invoke(&mut self, name: String, args_json: String) -> Result<Envelope, Refusal> {
        let refusal = if !self.allowed.contains(&name) {
            Some(Refusal::new(abi::RefusalReason::NotAllowed, &name, format!("{name} is not in this skill's allowed-tools ({})", self.allowed.join(", "))))
        } else if self.calls_made() >= self.budget {
            self.budget_hit = true;
            Some(Refusal::new(abi::RefusalReason::BudgetExhausted, &name, format!("{} tool call(s) allowed per run", self.budget)))
        } else {
            None
        };
        if let Some(r) = refusal {
            self.attempts.push(Attempt { tool: name, args_json, refused: Some(r.to_string()) });
            return Err(r);
        }
        let began = Instant::now();
        let result = self.host.invoke(&name, &args_json);
        self.in_host += began.elapsed();
        self.attempts.push(Attempt { tool: name, args_json, refused: result.as_ref().err().map(ToString::to_string) });
        result
    }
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

/// An admitted, compiled skill component, bound to the ABI version it was built against.
#[derive(Clone)]
pub struct Admitted {
    pub digest: Sha256Hex,
    pub abi: Abi,
    component: Component,
    pre: Pre,
}

/// The pre-instantiated component, in its version's bindings.
#[derive(Clone)]
enum Pre {
    V0_1(v0_1::SkillPre<State>),
    V0_2(v0_2::SkillPre<State>),
}

/// An instance, in its version's bindings.
enum Instance {
    V0_1(v0_1::Skill),
    V0_2(v0_2::Skill),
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
    /// world's two interfaces, at every served version. `cache`, if given, is where compiled
    /// code is kept.
    pub fn new(cache: Option<&Path>) -> wasmtime::Result<Runtime> {
        let mut config = Config::new();
        config.consume_fuel(true).epoch_interruption(true).wasm_component_model(true);
        let engine = Engine::new(&config)?;
        let mut linker = Linker::new(&engine);
        v0_1::Skill::add_to_linker::<State, abi::Bridged>(&mut linker, |s| abi::Bridge(s))?;
        v0_2::Skill::add_to_linker::<State, abi::Bridged>(&mut linker, |s| abi::Bridge(s))?;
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
    /// pre-instantiates it in the bindings of the version it imports. A component that imports
    /// nothing of the package is bound by its exports, newest version first.
    pub fn admit(&self, bytes: &[u8]) -> Result<Admitted, AdmissionError> {
        let digest = digest::sha256(bytes);
        let component = self.compile(bytes, &digest)?;
        let imported = check_imports(&self.engine, &component)?;
        let pre = self.linker.instantiate_pre(&component).map_err(|e| AdmissionError::Exports(format!("{e:#}")))?;
        let bind = |abi: Abi| match abi {
            Abi::V0_1 => v0_1::SkillPre::new(pre.clone()).map(Pre::V0_1),
            Abi::V0_2 => v0_2::SkillPre::new(pre.clone()).map(Pre::V0_2),
        };
        let (abi, pre) = match imported {
            Some((abi, found)) => {
                // A newer patch may add functions; a component that uses one cannot link here.
                let newer =
                    if found == abi.version() { String::new() } else { format!(" (built against {}@{found}, a newer patch than this host's: it may use a function added since)", abi::PACKAGE) };
                (abi, bind(abi).map_err(|e| AdmissionError::Exports(format!("{abi}{newer}: {e:#}")))?)
            }
            None => {
                let mut tried = Vec::new();
                let mut bound = None;
                for abi in abi::SERVED.into_iter().rev() {
                    match bind(abi) {
                        Ok(p) => {
                            bound = Some((abi, p));
                            break;
                        }
                        Err(e) => tried.push(format!("{abi}: {e:#}")),
                    }
                }
                bound.ok_or_else(|| AdmissionError::Exports(tried.join("; ")))?
            }
        };
        Ok(Admitted { digest, abi, component, pre })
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
        let info = match &instance {
            Instance::V0_1(i) => i.call_describe(&mut store).map(Into::into),
            Instance::V0_2(i) => i.call_describe(&mut store).map(Into::into),
        };
        info.map_err(|e| classify(e, &store))
    }

    fn instantiate(&self, skill: &Admitted, host: Box<dyn SkillHost>, allowed: &[String], limits: &Limits) -> Result<(Store<State>, Instance), Failure> {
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
        let instance = match &skill.pre {
            Pre::V0_1(p) => p.instantiate(&mut store).map(Instance::V0_1),
            Pre::V0_2(p) => p.instantiate(&mut store).map(Instance::V0_2),
        };
        let instance = instance.map_err(|e| classify(e, &store))?;
        Ok((store, instance))
    }

    /// Runs a skill once: a fresh store, the given limits and allowed tools, `input` as the JSON
    /// round context (a 0.1.0 skill gets it as it is; a 0.2.0 skill as its typed `round-input`,
    /// and a context that does not fit is [`Failure::InvalidInput`] before its code runs).
    pub fn run(&self, skill: &Admitted, host: Box<dyn SkillHost>, allowed: &[String], limits: &Limits, input: &serde_json::Value) -> RunReport {
        let started = Instant::now();
        let (outcome, attempts, fuel_used) = match self.instantiate(skill, host, allowed, limits) {
            Err(f) => (Err(f), Vec::new(), 0),
            Ok((mut store, instance)) => {
                let result = match &instance {
                    Instance::V0_1(i) => Ok(i.call_run(&mut store, &input.to_string())),
                    Instance::V0_2(i) => match v0_2::round_input(input) {
                        Err(why) => Err(Failure::InvalidInput(why)),
                        Ok(typed) => Ok(i.call_run(&mut store, &typed).map(|r| r.map_err(|e| v0_2::describe_error(&e)))),
                    },
                };
                let fuel_used = limits.fuel.saturating_sub(store.get_fuel().unwrap_or(0));
                let outcome = match result {
                    Err(f) => Err(f),
                    Ok(Err(e)) => Err(classify(e, &store)),
                    Ok(Ok(_)) if store.data().budget_hit => Err(Failure::CallBudget(format!("the skill asked for more than {} tool call(s)", limits.tool_calls))),
                    Ok(Ok(Err(msg))) => Err(Failure::Skill(msg)),
                    Ok(Ok(Ok(out))) if out.len() > limits.output_bytes => Err(Failure::OutputTooLarge(format!("{} bytes, limit {}", out.len(), limits.output_bytes))),
                    Ok(Ok(Ok(out))) => serde_json::from_str(&out).map_err(|e| Failure::InvalidOutput(e.to_string())),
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

/// Admission: every import must be one of this package's interfaces at one served version;
/// returns that version and the version string imported (a patch other than the served one, if
/// any import names one; `None` when the component imports nothing of the package).
fn check_imports(engine: &Engine, component: &Component) -> Result<Option<(Abi, String)>, AdmissionError> {
    let mut bound: Option<(Abi, String)> = None;
    for (name, _) in component.component_type().imports(engine) {
        let Some(rest) = name.strip_prefix(&format!("{}/", abi::PACKAGE)) else {
            return Err(AdmissionError::ForbiddenImport(name.to_string()));
        };
        let (iface, version) = rest.split_once('@').unwrap_or((rest, ""));
        if !abi::INTERFACES.contains(&iface) {
            return Err(AdmissionError::ForbiddenImport(name.to_string()));
        }
        let Some(abi) = Abi::of(version) else {
            return Err(AdmissionError::WitVersion { import: name.to_string(), found: version.to_string() });
        };
        match &bound {
            Some((first, _)) if *first != abi => return Err(AdmissionError::MixedVersions { first: *first, second: abi }),
            // Remember a patch other than the served one, if any import names one.
            Some(_) if version == abi.version() => {}
            _ => bound = Some((abi, version.to_string())),
        }
    }
    Ok(bound)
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
            Failure::InvalidInput(String::new()),
        ];
        for f in all {
            assert_eq!(serde_json::to_value(&f).unwrap()["class"], f.class());
        }
    }
    use super::*;
}
