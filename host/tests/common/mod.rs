//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The shipped quick objective with a different round budget, written into `dir`.
pub fn objective(dir: &Path, max_rounds: u64) -> PathBuf {
    let text = agentic_robotics::objective::EXAMPLE.replace("max_rounds: 12", &format!("max_rounds: {max_rounds}"));
    let path = dir.join("objective.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The run folder the shipped objective names, relative to its file.
pub fn run_dir(dir: &Path) -> PathBuf {
    dir.join("runs/quick")
}

pub fn bin() -> assert_cmd::Command {
    assert_cmd::Command::cargo_bin("agentic-robot").unwrap()
}
