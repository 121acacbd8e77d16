//! agentic-robotics: an outer loop for robot-policy improvement that can run unattended.
//!
//! This crate is the application on top of the workspace's floors (ARCHITECTURE.md, "The crate
//! graph"): the [`cli`], the [`campaign`] loop and its [`autopilot`], the [`metaworld`] backend that
//! runs skills in ACT (and the [`ray`] cluster its shards may run on), the [`mcp`] server, the [`bench`]marks, and the pyo3 backend [`worker`]
//! (the only code that links libpython).

pub mod autopilot;
pub mod bench;
pub mod campaign;
pub mod cli;
pub mod mcp;
pub mod metaworld;
pub mod ray;
pub mod watch;
pub mod worker;
