//! The worker's wire format: one JSON object per line in each direction.
//!
//! The host writes a [`Request`]; the worker answers with zero or more progress lines and then
//! exactly one [`Outcome`] line for that request id. The first line a worker writes, before any
//! request, is [`Ready`]. Nothing else ever appears on the worker's protocol stream: the worker
//! points the process's fd 1 at stderr before Python starts, so a stray `print` (or a C library
//! writing to stdout) lands in the call's stderr instead of corrupting the protocol.

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The line a worker writes to stderr after each answered call, so the host can tell where one
/// call's stderr ends (stderr and the protocol are separate pipes with no common order).
pub fn stderr_marker(id: u64) -> Vec<u8> {
    format!("\u{1e}agentic-worker call {id} done\n").into_bytes()
}

/// One call: run `entry` (`package.module:function`) with `args` in `cwd`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Request {
    pub id: u64,
    pub entry: String,
    pub args: Value,
    pub cwd: String,
}

/// The worker's first line: which interpreter it embeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ready {
    pub python: String,
    pub executable: String,
    pub pid: u32,
}

/// Long work reports `done` of `total` units (training steps, episodes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub done: u64,
    pub total: u64,
    pub message: String,
}

/// How a call ended inside a live worker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The function returned this (JSON-serialisable) value.
    Ok(Value),
    /// The function raised; `traceback` is Python's formatted traceback.
    Exception { kind: String, message: String, traceback: String },
    /// The request itself was unusable (malformed line, bad entry point).
    BadRequest(String),
}

/// Every line after `Ready`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    pub id: u64,
    #[serde(flatten)]
    pub body: ReplyBody,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplyBody {
    Progress(Progress),
    Done(Outcome),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reply_lines_have_a_stable_shape() {
        let done = Reply { id: 3, body: ReplyBody::Done(Outcome::Ok(serde_json::json!({"x": 1}))) };
        assert_eq!(serde_json::to_string(&done).unwrap(), r#"{"id":3,"done":{"ok":{"x":1}}}"#);
        let p = Reply { id: 3, body: ReplyBody::Progress(Progress { done: 1, total: 2, message: "m".into() }) };
        assert_eq!(serde_json::to_string(&p).unwrap(), r#"{"id":3,"progress":{"done":1,"total":2,"message":"m"}}"#);
        let back: Reply = serde_json::from_str(r#"{"id":4,"done":{"exception":{"kind":"ValueError","message":"x","traceback":"t"}}}"#).unwrap();
        assert!(matches!(back.body, ReplyBody::Done(Outcome::Exception { .. })));
    }
}
