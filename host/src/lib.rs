//! agentic-robotics: an outer loop for robot-policy improvement that can run unattended.
//!
//! The host owns everything that must be trusted: the immutable [`objective`], the [`ledger`],
//! the [`round`] transaction and its recovery, [`measure`]ment, the promotion [`gate`], and the
//! [`replay`] validator that re-checks all of it from records. See ARCHITECTURE.md for the code map.

pub mod acceptance;
pub mod artifacts;
pub mod backend;
pub mod bench;
pub mod campaign;
pub mod cli;
pub mod crash;
pub mod digest;
pub mod document;
pub mod episode_args;
pub mod episodes;
pub mod gate;
pub mod invoke;
pub mod ledger;
pub mod mcp;
pub mod measure;
pub mod metaworld;
pub mod notebook;
pub mod objective;
pub mod registry;
pub mod replay;
pub mod report;
pub mod round;
pub mod scripted;
pub mod skills;
