//! The gate's settings as an objective states them: the direction of improvement
//! ([`Comparison`]), the rule and its error rate ([`GateConfig`]). They live with the
//! statistics so the gate depends on nothing else of the host; `objective` re-exports them.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Direction of the objective: `candidate <cmp> target` is the exit test, and the sign of an
/// improvement follows it (`<=`/`<` minimise).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
pub enum Comparison {
    #[serde(rename = ">=")]
    Ge,
    #[serde(rename = ">")]
    Gt,
    #[serde(rename = "<=")]
    Le,
    #[serde(rename = "<")]
    Lt,
}

impl Comparison {
    /// Whether `value` satisfies `value <cmp> target`.
    pub fn holds(self, value: f64, target: f64) -> bool {
        match self {
            Comparison::Ge => value >= target,
            Comparison::Gt => value > target,
            Comparison::Le => value <= target,
            Comparison::Lt => value < target,
        }
    }

    /// +1 when larger is better, -1 when smaller is better.
    pub fn sign(self) -> f64 {
        match self {
            Comparison::Ge | Comparison::Gt => 1.0,
            Comparison::Le | Comparison::Lt => -1.0,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Comparison::Ge => ">=",
            Comparison::Gt => ">",
            Comparison::Le => "<=",
            Comparison::Lt => "<",
        }
    }
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum GateRule {
    Fixed,
    /// The default: the betting e-process, continued across fresh looks (`gate::procedure`).
    #[default]
    EProcess,
    Msprt,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GateConfig {
    #[serde(default)]
    pub rule: GateRule,
    #[serde(default = "default_alpha")]
    pub alpha: f64,
    #[serde(default = "default_margin")]
    pub margin: f64,
    #[serde(default)]
    pub min_delta: Option<f64>,
    /// Looks a sequential rule may take on one challenger, each on a fresh block (default
    /// [`crate::procedure::DEFAULT_MAX_LOOKS`]); `fixed` always takes at most two.
    #[serde(default)]
    pub max_looks: Option<u32>,
    /// Paired episodes one challenger may use over all its looks.
    #[serde(default)]
    pub max_episodes: Option<u64>,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig { rule: GateRule::EProcess, alpha: default_alpha(), margin: default_margin(), min_delta: None, max_looks: None, max_episodes: None }
    }
}

fn default_alpha() -> f64 {
    0.05
}
fn default_margin() -> f64 {
    1.5
}
