//! The bounds a sandboxed skill run is held to, and how a run that broke one is classified.
//!
//! They live with the library, not the runtime, because a SKILL.md grants them and the engine
//! classifies an ACT failure by them, and neither needs the WebAssembly runtime to do so.

use serde::{Deserialize, Serialize};

/// The bounds of one run. Defaults suit a skill that orchestrates a few tool calls.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// wasmtime fuel (about 1e9 per 60 ms of tight loop in release).
    pub fuel: u64,
    /// Wall-clock bound on the guest's own execution (tool calls run on the host and are bounded
    /// by their descriptors' timeouts).
    pub deadline_ms: u64,
    /// The whole store's linear memories and tables together (every instance's), in bytes.
    pub memory_bytes: usize,
    pub instances: usize,
    pub tables: usize,
    pub memories: usize,
    pub output_bytes: usize,
    pub tool_calls: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { fuel: 5_000_000_000, deadline_ms: 10_000, memory_bytes: 64 << 20, instances: 64, tables: 64, memories: 64, output_bytes: 1 << 20, tool_calls: 32 }
    }
}

pub use agentic_objective::LimitOverrides;

impl Limits {
    /// The most any SKILL.md or objective may grant one run (the objective schema repeats these
    /// bounds): an hour of guest time, 4 GiB of memory and tables, 64 MiB of output.
    pub const MAX: Limits =
        Limits { fuel: 1_000_000_000_000, deadline_ms: 3_600_000, memory_bytes: 4 << 30, instances: 1_000, tables: 1_000, memories: 1_000, output_bytes: 64 << 20, tool_calls: 10_000 };

    /// The fields of `o` above [`Limits::MAX`], as (field, granted, maximum).
    pub fn beyond_max(o: &LimitOverrides) -> Vec<(&'static str, u64, u64)> {
        let m = Limits::MAX;
        let fields = [
            ("fuel", o.fuel, m.fuel),
            ("deadline_ms", o.deadline_ms, m.deadline_ms),
            ("memory_bytes", o.memory_bytes.map(|v| v as u64), m.memory_bytes as u64),
            ("instances", o.instances.map(|v| v as u64), m.instances as u64),
            ("tables", o.tables.map(|v| v as u64), m.tables as u64),
            ("memories", o.memories.map(|v| v as u64), m.memories as u64),
            ("output_bytes", o.output_bytes.map(|v| v as u64), m.output_bytes as u64),
            ("tool_calls", o.tool_calls.map(u64::from), u64::from(m.tool_calls)),
        ];
        fields.into_iter().filter_map(|(f, v, max)| v.filter(|v| *v > max).map(|v| (f, v, max))).collect()
    }

    /// These limits with `o`'s fields applied.
    pub fn with(self, o: &LimitOverrides) -> Limits {
        Limits {
            fuel: o.fuel.unwrap_or(self.fuel),
            deadline_ms: o.deadline_ms.unwrap_or(self.deadline_ms),
            memory_bytes: o.memory_bytes.unwrap_or(self.memory_bytes),
            instances: o.instances.unwrap_or(self.instances),
            tables: o.tables.unwrap_or(self.tables),
            memories: o.memories.unwrap_or(self.memories),
            output_bytes: o.output_bytes.unwrap_or(self.output_bytes),
            tool_calls: o.tool_calls.unwrap_or(self.tool_calls),
        }
    }
}

/// Why a run failed. Every limit has its own class.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "class", content = "message", rename_all = "snake_case")]
pub enum Failure {
    #[error("out of fuel")]
    OutOfFuel,
    #[error("deadline exceeded")]
    Deadline,
    #[error("memory limit exceeded")]
    Memory,
    #[error("tool-call budget exhausted: {0}")]
    CallBudget(String),
    #[error("output too large: {0}")]
    OutputTooLarge(String),
    #[error("output is not JSON: {0}")]
    InvalidOutput(String),
    /// The skill returned its own error.
    #[error("skill error: {0}")]
    Skill(String),
    #[error("trap: {0}")]
    Trap(String),
    /// The round context does not fit the skill's ABI (a 0.2.0 skill's typed `round-input`).
    #[error("invalid round input: {0}")]
    InvalidInput(String),
}

impl Failure {
    /// The failure's class as the ledger and every report name it (its serde tag).
    pub fn class(&self) -> &'static str {
        match self {
            Failure::OutOfFuel => "out_of_fuel",
            Failure::Deadline => "deadline",
            Failure::Memory => "memory",
            Failure::CallBudget(_) => "call_budget",
            Failure::OutputTooLarge(_) => "output_too_large",
            Failure::InvalidOutput(_) => "invalid_output",
            Failure::Skill(_) => "skill",
            Failure::Trap(_) => "trap",
            Failure::InvalidInput(_) => "invalid_input",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The objective schema repeats `Limits::MAX` as the maxima of `skill_limits`.
    #[test]
    fn the_objective_schemas_skill_limit_maxima_are_limits_max() {
        let schema: serde_json::Value = serde_json::from_str(agentic_objective::SCHEMA).unwrap();
        let limits = &schema["properties"]["skill_limits"]["properties"];
        let max = Limits::MAX;
        for (field, value) in [
            ("fuel", max.fuel),
            ("deadline_ms", max.deadline_ms),
            ("memory_bytes", max.memory_bytes as u64),
            ("instances", max.instances as u64),
            ("tables", max.tables as u64),
            ("memories", max.memories as u64),
            ("output_bytes", max.output_bytes as u64),
            ("tool_calls", u64::from(max.tool_calls)),
        ] {
            assert_eq!(limits[field]["maximum"].as_u64(), Some(value), "skill_limits.{field}");
        }
    }
}
