//! The shapes of a `tools/call` answer, shared by the catalog and the external controller: a
//! structured result, a tool-level error the agent reads, or a [`CallError`] that becomes a
//! JSON-RPC error.

use serde_json::{Value, json};

/// Why a `tools/call` produced no result: a protocol error (unknown tool, malformed params) or a
/// failure of the host itself.
#[derive(Debug)]
pub enum CallError {
    Protocol(i64, String),
    Internal(anyhow::Error),
}

impl From<anyhow::Error> for CallError {
    fn from(e: anyhow::Error) -> Self {
        CallError::Internal(e)
    }
}

impl From<agentic_ledger::LedgerError> for CallError {
    fn from(e: agentic_ledger::LedgerError) -> Self {
        CallError::Internal(e.into())
    }
}

/// A successful tool result: `structured` as `structuredContent` and as its text block.
pub fn structured(value: Value) -> Value {
    json!({ "content": [{ "type": "text", "text": value.to_string() }], "structuredContent": value, "isError": false })
}

/// A tool-level failure the agent should read (bad arguments, a refusal, a failed run).
pub fn tool_error(text: &str) -> Value {
    json!({ "content": [{ "type": "text", "text": text }], "isError": true })
}
