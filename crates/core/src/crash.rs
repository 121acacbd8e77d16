//! Named crash boundaries: the places a process kill is injected in tests.
//!
//! Every durable write of the round transaction, the ledger and the artifact store passes a
//! boundary. With the `failpoints` feature, `FAILPOINTS="<name>=return"` (or `"<name>=3*off->return"`
//! to crash on the fourth pass) makes the process abort there, without unwinding or flushing, as a
//! kill would. Without the feature a boundary compiles to nothing.

/// Every boundary name, so the crash harness can iterate them.
pub const BOUNDARIES: &[&str] = &[
    "artifact.before_fsync",
    "artifact.after_rename",
    "ledger.before_commit",
    "ledger.after_commit",
    "round.before_phase",
    "round.after_launch",
    "round.after_effect",
    "fanout.before_offer",
    "notebook.after_append",
    "tip.before_write",
];

/// Passes a named boundary; aborts the process here when a failpoint is configured for it.
#[inline]
pub fn boundary(name: &'static str) {
    debug_assert!(BOUNDARIES.contains(&name), "unregistered crash boundary {name}");
    #[cfg(feature = "failpoints")]
    if fail::eval(name, |_| ()).is_some() {
        std::process::abort();
    }
}

/// Reads `FAILPOINTS` from the environment; returns a guard that must live for the process.
#[cfg(feature = "failpoints")]
pub fn setup() -> fail::FailScenario<'static> {
    fail::FailScenario::setup()
}
