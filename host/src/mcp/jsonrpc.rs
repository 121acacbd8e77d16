//! JSON-RPC 2.0 framing for the MCP stdio transport: one message per line.
//!
//! [`parse`] classifies a line without ever failing: a line that is not JSON, not an object, or
//! not a well-formed message becomes the error reply the spec asks for (`-32700` parse error,
//! `-32600` invalid request, with `id: null` when no id could be read).

use serde_json::{Map, Value, json};

pub const PARSE_ERROR: i64 = -32700;
pub const INVALID_REQUEST: i64 = -32600;
pub const METHOD_NOT_FOUND: i64 = -32601;
pub const INVALID_PARAMS: i64 = -32602;
pub const INTERNAL_ERROR: i64 = -32603;
/// This server: a `tools/call` past the in-flight bound (an implementation-defined server error).
pub const SERVER_BUSY: i64 = -32001;
/// MCP: `resources/read` of a URI the server does not have.
pub const RESOURCE_NOT_FOUND: i64 = -32002;

/// The longest message line read; a longer one is answered `-32700` and skipped, never buffered.
pub const MAX_LINE_BYTES: usize = 16 << 20;

/// Reads the next line of `input` as one message: `Ok(None)` at end of input, `Ok(Some(Err(reply)))`
/// for a line that cannot be a message (over [`MAX_LINE_BYTES`], or not UTF-8), which is consumed
/// whole so the next line is read cleanly.
pub fn read_line(input: &mut impl std::io::BufRead) -> std::io::Result<Option<Result<String, Value>>> {
    let mut line = Vec::new();
    let mut too_long = false;
    let mut any = false;
    loop {
        let chunk = input.fill_buf()?;
        if chunk.is_empty() {
            break;
        }
        any = true;
        let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (chunk.len(), false),
        };
        if !too_long {
            line.extend_from_slice(&chunk[..take]);
            if line.len() > MAX_LINE_BYTES + 1 {
                too_long = true;
                line = Vec::new();
            }
        }
        input.consume(take);
        if done {
            break;
        }
    }
    if !any {
        return Ok(None);
    }
    if too_long {
        return Ok(Some(Err(error(Value::Null, PARSE_ERROR, &format!("parse error: a message line is longer than {MAX_LINE_BYTES} bytes"), None))));
    }
    while line.last().is_some_and(|b| *b == b'\n' || *b == b'\r') {
        line.pop();
    }
    Ok(Some(String::from_utf8(line).map_err(|e| error(Value::Null, PARSE_ERROR, &format!("parse error: the line is not UTF-8 (invalid byte at offset {})", e.utf8_error().valid_up_to()), None))))
}

/// One incoming line, classified.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    Request {
        id: Value,
        method: String,
        params: Map<String, Value>,
    },
    Notification {
        method: String,
        params: Map<String, Value>,
    },
    /// A reply to a request of ours (this server sends none, so replies are ignored).
    Response,
    /// Not a valid message: answer with this error.
    Invalid(Value),
}

/// Classifies one line of input.
pub fn parse(line: &str) -> Incoming {
    let value: Value = match serde_json::from_str(line) {
        Ok(v) => v,
        Err(e) => return Incoming::Invalid(error(Value::Null, PARSE_ERROR, &format!("parse error: {e}"), None)),
    };
    let Value::Object(mut m) = value else {
        let why = if value.is_array() { "batches are not supported: send one message per line" } else { "a message must be a JSON object" };
        return Incoming::Invalid(error(Value::Null, INVALID_REQUEST, why, None));
    };
    let id = m.remove("id");
    if let Some(id) = &id
        && !(id.is_string() || id.is_i64() || id.is_u64())
    {
        return Incoming::Invalid(error(Value::Null, INVALID_REQUEST, "id must be a string or an integer", None));
    }
    let reply_id = id.clone().unwrap_or(Value::Null);
    if m.get("jsonrpc") != Some(&json!("2.0")) {
        return Incoming::Invalid(error(reply_id, INVALID_REQUEST, "jsonrpc must be \"2.0\"", None));
    }
    let params = match m.remove("params") {
        None => Map::new(),
        Some(Value::Object(p)) => p,
        Some(_) => return Incoming::Invalid(error(reply_id, INVALID_PARAMS, "params must be an object", None)),
    };
    match (m.remove("method"), id) {
        (Some(Value::String(method)), Some(id)) => Incoming::Request { id, method, params },
        (Some(Value::String(method)), None) => Incoming::Notification { method, params },
        (Some(_), _) => Incoming::Invalid(error(reply_id, INVALID_REQUEST, "method must be a string", None)),
        (None, Some(_)) if m.contains_key("result") || m.contains_key("error") => Incoming::Response,
        (None, _) => Incoming::Invalid(error(reply_id, INVALID_REQUEST, "a request needs a method", None)),
    }
}

pub fn result(id: Value, result: Value) -> Value {
    json!({ "jsonrpc": "2.0", "id": id, "result": result })
}

pub fn error(id: Value, code: i64, message: &str, data: Option<Value>) -> Value {
    let mut e = json!({ "code": code, "message": message });
    if let Some(d) = data {
        e["data"] = d;
    }
    json!({ "jsonrpc": "2.0", "id": id, "error": e })
}

pub fn notification(method: &str, params: Value) -> Value {
    json!({ "jsonrpc": "2.0", "method": method, "params": params })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn code(i: Incoming) -> (Value, i64) {
        match i {
            Incoming::Invalid(e) => (e["id"].clone(), e["error"]["code"].as_i64().unwrap()),
            other => panic!("expected an error, got {other:?}"),
        }
    }

    #[test]
    fn every_malformed_message_gets_its_json_rpc_code() {
        assert_eq!(code(parse("{not json")), (Value::Null, PARSE_ERROR));
        assert_eq!(code(parse("[]")), (Value::Null, INVALID_REQUEST));
        assert_eq!(code(parse("3")), (Value::Null, INVALID_REQUEST));
        assert_eq!(code(parse(r#"{"jsonrpc":"1.0","id":4,"method":"ping"}"#)), (json!(4), INVALID_REQUEST));
        assert_eq!(code(parse(r#"{"jsonrpc":"2.0","id":{"x":1},"method":"ping"}"#)), (Value::Null, INVALID_REQUEST));
        assert_eq!(code(parse(r#"{"jsonrpc":"2.0","id":"a","method":7}"#)), (json!("a"), INVALID_REQUEST));
        assert_eq!(code(parse(r#"{"jsonrpc":"2.0","id":5,"method":"tools/list","params":[1]}"#)), (json!(5), INVALID_PARAMS));
        assert_eq!(code(parse(r#"{"jsonrpc":"2.0","id":6}"#)), (json!(6), INVALID_REQUEST));
    }

    #[test]
    fn lines_that_cannot_be_messages_are_answered_and_skipped() {
        let mut big = vec![b'x'; MAX_LINE_BYTES + 10];
        big.push(b'\n');
        let mut input: Vec<u8> = b"{\"a\":1}\r\n\xff\xfe bad\n".to_vec();
        input.extend_from_slice(&big);
        input.extend_from_slice(b"last");
        let mut reader = std::io::BufReader::with_capacity(4096, &input[..]);
        assert_eq!(read_line(&mut reader).unwrap(), Some(Ok("{\"a\":1}".to_string())));
        let not_utf8 = read_line(&mut reader).unwrap().unwrap().unwrap_err();
        assert_eq!(not_utf8["error"]["code"], PARSE_ERROR);
        assert!(not_utf8["error"]["message"].as_str().unwrap().contains("not UTF-8"));
        let long = read_line(&mut reader).unwrap().unwrap().unwrap_err();
        assert!(long["error"]["message"].as_str().unwrap().contains("longer than"));
        assert_eq!(read_line(&mut reader).unwrap(), Some(Ok("last".to_string())), "the line after a skipped one is read whole");
        assert_eq!(read_line(&mut reader).unwrap(), None);
    }

    #[test]
    fn requests_notifications_and_replies_are_told_apart() {
        assert_eq!(parse(r#"{"jsonrpc":"2.0","id":1,"method":"ping"}"#), Incoming::Request { id: json!(1), method: "ping".into(), params: Map::new() });
        assert!(matches!(parse(r#"{"jsonrpc":"2.0","method":"notifications/initialized"}"#), Incoming::Notification { method, .. } if method == "notifications/initialized"));
        assert_eq!(parse(r#"{"jsonrpc":"2.0","id":1,"result":{}}"#), Incoming::Response);
    }
}
