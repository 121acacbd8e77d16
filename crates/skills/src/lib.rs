//! Skills: the "how" of a round, as WebAssembly components run in the sandbox of `runtime`.
//!
//! `abi` is what crosses the sandbox's boundary, in the host's terms, and the WIT worlds the host
//! serves (0.1.0 and 0.2.0, with the compatibility policy); `runtime` owns the wasmtime engine,
//! admission and the bounded runs; `host` is the real host (registry and invocation pipeline);
//! `fixture` is the scripted host `skill test` uses (a registry snapshot and canned tool
//! replies); `componentize` wraps a core module built for `wasm32-unknown-unknown` into a
//! component.

pub mod abi;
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
