//! Skills: the "how" of a round, as WebAssembly components run in the sandbox of `runtime`.
//!
//! `runtime` owns the wasmtime engine, admission and the bounded runs; `fixture` is the scripted
//! host `skill test` uses (a registry snapshot and canned tool replies); `componentize` wraps a
//! core module built for `wasm32-unknown-unknown` into a component.

pub mod fixture;
pub mod host;
pub mod runtime;

/// Wraps a core wasm module (with its embedded `component-type` section, as wit-bindgen emits
/// it) into a component. The module must not need WASI: a skill built for
/// `wasm32-unknown-unknown` imports only the skill world.
pub fn componentize(core: &[u8]) -> anyhow::Result<Vec<u8>> {
    let mut encoder = wit_component::ComponentEncoder::default().module(core)?.validate(true);
    encoder.encode()
}
