//! The ground floor: what every other crate of the host may use and nothing of ours is below.
//!
//! Content digests ([`digest`]), the content-addressed artifact store ([`artifacts`]), the named
//! crash boundaries the crash-injection tests abort at ([`crash`]), the bounded strict YAML
//! decoder for hand-written documents ([`document`]), and the episode vocabulary ([`episodes`]).

pub mod artifacts;
pub mod crash;
pub mod digest;
pub mod document;
pub mod episodes;
