//! Tools: what a backend can do, and the only way anyone reaches it.
//!
//! The [`registry`] of tool descriptors with their measured quality, the [`invoke`]ation pipeline
//! every call goes through (a call that can be [`split`] runs as parts on the worker pool), the
//! episode-seed arguments and their guard ([`episode_args`]), the locked holdout the guard
//! protects ([`acceptance`]), and the idempotency keys and compensation of effects ([`effect`]).

pub mod acceptance;
pub mod conformance;
pub mod effect;
pub mod episode_args;
pub mod invoke;
pub mod registry;
pub mod split;
pub mod suite_arg;
