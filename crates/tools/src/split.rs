//! One Python call run as several parts at once on the backend worker pool, then merged: how a
//! tool whose descriptor declares `invoke.split` (the recorder, DAgger rollouts) uses the
//! executor's workers.
//!
//! A part gets the call's arguments with its share of the `over` items (contiguous shares, in
//! order) and `_part_dir`, a fresh folder under the run directory for what it leaves; the merge
//! gets `{args, parts}` and returns the call's output. Guarantees: the parts' shares cover the
//! items exactly once, in order; a part that fails fails the call (its end is the call's, with
//! every part's stderr); the part folders are removed when the call returns. What the merged
//! output is must not depend on the split: the tool keeps that promise, and its tests check it.

use std::path::Path;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::registry::{Invoke, Split, Tool};
use agentic_backend::protocol::{Outcome, Progress};
use agentic_backend::{CallEnd, Config, Finished, Hooks};

/// The argument naming a part's folder.
pub const PART_DIR: &str = "_part_dir";

/// A call's parts: each part's arguments, and the folder that holds their `_part_dir`s.
pub struct Parts<'t> {
    pub split: &'t Split,
    /// The whole call's arguments, which the merge gets.
    pub call: Value,
    pub args: Vec<Value>,
    _dirs: tempfile::TempDir,
}

/// The parts `resolved` splits into for `workers` workers, or `None` when the tool declares no
/// split, one worker is allowed, or the `over` argument has fewer than two items.
pub fn parts<'t>(tool: &'t Tool, resolved: &Value, workers: usize, run_dir: &Path) -> std::io::Result<Option<Parts<'t>>> {
    let Invoke::Python { split: Some(split), .. } = &tool.descriptor.invoke else { return Ok(None) };
    let items = match resolved.get(&split.over).and_then(Value::as_array) {
        Some(items) if workers > 1 && items.len() > 1 => items,
        _ => return Ok(None),
    };
    let n = workers.min(items.len());
    let dirs = tempfile::Builder::new().prefix(".parts-").tempdir_in(run_dir)?;
    let mut args = Vec::with_capacity(n);
    for i in 0..n {
        let dir = dirs.path().join(format!("part-{i}"));
        std::fs::create_dir(&dir)?;
        let mut part = resolved.clone();
        // A part is computation only: the call's key belongs to the merge, which makes the effect.
        part.as_object_mut().map(|o| o.remove(crate::effect::META_ARG));
        part[split.over.as_str()] = Value::Array(items[i * items.len() / n..(i + 1) * items.len() / n].to_vec());
        part[PART_DIR] = json!(dir);
        args.push(part);
    }
    Ok(Some(Parts { split, call: resolved.clone(), args, _dirs: dirs }))
}

/// Runs every part at once (each in its own warm worker), then the merge, within `timeout` in
/// all; progress is the parts' summed. Returns how the call ended, as one call would.
pub fn run(config: &Config, entry: &str, parts: &Parts<'_>, cwd: &Path, timeout: Duration, on_progress: &mut (dyn FnMut(&Progress) + Send), stop: &(dyn Fn() -> bool + Sync)) -> Finished {
    let began = Instant::now();
    // A keyed call whose effect is done already is answered by its merge's store, without parts.
    if parts.call.get(crate::effect::META_ARG).is_some() {
        let mut call = parts.call.clone();
        call[crate::effect::META_ARG]["probe"] = json!(true);
        let probe = agentic_backend::call(config, &parts.split.merge, &json!({ "args": call, "parts": [] }), cwd, timeout, &mut Hooks { on_progress: &mut |_| {}, stop });
        match &probe.end {
            CallEnd::Answered(Outcome::Ok(v)) if v.get(crate::effect::META_ARG).and_then(Value::as_str) == Some(crate::effect::ABSENT) => {}
            _ => return probe,
        }
    }
    let shared = Mutex::new((vec![(0u64, 0u64); parts.args.len()], on_progress));
    let done: Vec<Finished> = std::thread::scope(|scope| {
        let handles: Vec<_> = parts
            .args
            .iter()
            .enumerate()
            .map(|(i, args)| {
                let shared = &shared;
                scope.spawn(move || {
                    let mut progress = |p: &Progress| {
                        let mut g = shared.lock().expect("progress lock");
                        g.0[i] = (p.done, p.total);
                        let (done, total) = g.0.iter().fold((0, 0), |(d, t), (a, b)| (d + a, t + b));
                        (g.1)(&Progress { done, total, message: p.message.clone() });
                    };
                    agentic_backend::call(config, entry, args, cwd, timeout, &mut Hooks { on_progress: &mut progress, stop })
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("a part's thread panicked")).collect()
    });
    let mut stderr: Vec<u8> = done.iter().flat_map(|f| f.stderr.iter().copied()).collect();
    let start = done.iter().map(|f| f.start).max().unwrap_or_default();
    let mut outputs = Vec::with_capacity(done.len());
    for f in done {
        match f.end {
            CallEnd::Answered(Outcome::Ok(v)) => outputs.push(v),
            end => return Finished { end, stderr, start, elapsed: began.elapsed() },
        }
    }
    let merged = agentic_backend::call(
        config,
        &parts.split.merge,
        &json!({ "args": parts.call, "parts": outputs }),
        cwd,
        timeout.saturating_sub(began.elapsed()),
        &mut Hooks { on_progress: &mut |_| {}, stop },
    );
    stderr.extend_from_slice(&merged.stderr);
    Finished { end: merged.end, stderr, start, elapsed: began.elapsed() }
}
