//! The engine: the [`round`] transaction and its recovery, the [`fanout`] that evaluates in
//! fenced shards, the [`notebook`], the [`replay`]
//! validator that re-checks a run from its records, the [`report`], and the [`scripted`] backend
//! the quick campaign and most tests run on. It never runs a skill itself (a backend does), so it
//! does not link the WebAssembly runtime.

pub mod fanout;
pub mod notebook;
pub mod replay;
pub mod report;
pub mod round;
pub mod scripted;
