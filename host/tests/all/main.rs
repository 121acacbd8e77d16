//! The host's integration tests, one binary with a module per area, so a change links one test
//! binary against wasmtime and libpython instead of one per area.

mod acceptance;
mod architecture;
mod backend;
mod bench;
mod cli;
mod common;
#[cfg(feature = "failpoints")]
mod crash;
mod effects;
mod fanout;
mod fuzz;
mod gate_cli;
mod invoke;
mod lerobot;
mod mcp;
mod metaworld;
mod promotion;

mod quality;
mod recovery;
mod replay;
mod skill_authoring;
mod skill_cli;
mod suites;
mod tools_cli;
mod truncation;
mod verify;
