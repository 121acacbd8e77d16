//! Tools: what a backend can do, and the only way anyone reaches it.
//!
//! The [`registry`] of tool descriptors with their measured quality, the [`invoke`]ation pipeline
//! every call goes through (a call that can be [`split`] runs as parts on the worker pool), the
//! episode-seed arguments and their guard ([`episode_args`]), and the locked holdout the guard
//! protects ([`acceptance`]).

pub mod acceptance;
pub mod episode_args;
pub mod invoke;
pub mod registry;
pub mod split;
