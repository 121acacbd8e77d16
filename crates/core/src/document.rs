//! Strict YAML documents: the bounds every hand-written document (objective, SKILL.md
//! frontmatter) must meet before a parser spends time on it, and a decoder that refuses what
//! YAML would silently accept.
//!
//! Why each bound exists:
//! - [`MAX_BYTES`]: a document is a few kilobytes; anything near a megabyte is a mistake or an
//!   attack, and every later check is linear in it.
//! - [`MAX_FLOW_OPENERS`]: the YAML scanner keeps one pending key per unclosed `[`/`{` and
//!   revisits all of them at every token, so 100,000 unclosed brackets took 23 s to reject.
//!   The bound counts every `[` and `{` byte (inside strings too: it can only over-count), which
//!   caps that work at a few milliseconds. Real documents use a few dozen.
//! - Duplicate keys: YAML's data model forbids them but decoders keep the last one, so a second
//!   `target:` further down would silently replace the first.

use std::collections::HashSet;
use std::fmt;

use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Value};

/// The largest document accepted, in bytes.
pub const MAX_BYTES: usize = 256 * 1024;

/// The most `[` and `{` bytes a document may hold.
pub const MAX_FLOW_OPENERS: usize = 1024;

/// Why a document was refused, with the 1-based position where the parser stopped, if known.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub line: usize,
    pub column: usize,
    pub message: String,
}

/// Checks the size bounds of `text`.
pub fn check_bounds(text: &str) -> Result<(), Refusal> {
    if text.len() > MAX_BYTES {
        return Err(Refusal { line: 1, column: 1, message: format!("document is {} bytes; at most {MAX_BYTES} are accepted", text.len()) });
    }
    let mut openers = 0;
    for (offset, b) in text.bytes().enumerate() {
        if b == b'[' || b == b'{' {
            openers += 1;
            if openers > MAX_FLOW_OPENERS {
                let (line, column) = line_column(text.as_bytes(), offset);
                return Err(Refusal { line, column, message: format!("more than {MAX_FLOW_OPENERS} `[`/`{{` in one document") });
            }
        }
    }
    Ok(())
}

/// Parses YAML `text` into a JSON value after [`check_bounds`], refusing duplicate mapping keys
/// and non-string keys (a JSON object has only string keys).
pub fn parse_yaml(text: &str) -> Result<Value, Refusal> {
    check_bounds(text)?;
    let strict = serde_norway::Deserializer::from_str(text).deserialize_any(StrictVisitor).map_err(|e| {
        let (line, column) = e.location().map_or((1, 1), |l| (l.line(), l.column()));
        Refusal { line, column, message: e.to_string() }
    })?;
    Ok(strict)
}

/// Decodes YAML `text` strictly (see [`parse_yaml`]) into `T`.
pub fn from_yaml<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, Refusal> {
    let value = parse_yaml(text)?;
    serde_json::from_value(value).map_err(|e| Refusal { line: 1, column: 1, message: e.to_string() })
}

/// 1-based line and column of a byte offset.
pub fn line_column(bytes: &[u8], offset: usize) -> (usize, usize) {
    let before = &bytes[..offset.min(bytes.len())];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let column = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
    (line, column)
}

/// Builds a [`Value`] like `serde_json::Value`'s own visitor, but a mapping that repeats a key
/// is an error naming the key.
struct StrictVisitor;

impl<'de> de::DeserializeSeed<'de> for StrictVisitor {
    type Value = Value;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(StrictVisitor)
    }
}

impl<'de> Visitor<'de> for StrictVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a YAML value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(v.into())
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(v.into())
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        serde_json::Number::from_f64(v).map(Value::Number).ok_or_else(|| E::custom(format!("{v} is not a finite number")))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_owned()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(StrictVisitor)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element_seed(StrictVisitor)? {
            items.push(item);
        }
        Ok(Value::Array(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        let mut seen = HashSet::new();
        while let Some(key) = map.next_key_seed(StrictVisitor)? {
            let Value::String(key) = key else {
                return Err(de::Error::custom(format!("mapping key {key} is not a string")));
            };
            if !seen.insert(key.clone()) {
                return Err(de::Error::custom(format!("duplicate key `{key}`; each key may appear once")));
            }
            let value = map.next_value_seed(StrictVisitor)?;
            out.insert(key, value);
        }
        Ok(Value::Object(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicate_keys_are_refused_and_named() {
        let e = parse_yaml("target: 0.8\nsuite: x\ntarget: 0.1\n").unwrap_err();
        assert!(e.message.contains("duplicate key `target`"), "{e:?}");
        let nested = parse_yaml("gate:\n  alpha: 0.05\n  alpha: 0.5\n").unwrap_err();
        assert!(nested.message.contains("duplicate key `alpha`"), "{nested:?}");
        assert_eq!(parse_yaml("a: 1\nb: {a: 2}\n").unwrap(), serde_json::json!({"a": 1, "b": {"a": 2}}), "the same key in different mappings is fine");
    }

    #[test]
    fn values_decode_as_json_would() {
        let v = parse_yaml("a: [1, -2, 2.5, true, null, x]\nb: 18446744073709551615\n").unwrap();
        assert_eq!(v, serde_json::json!({"a": [1, -2, 2.5, true, null, "x"], "b": u64::MAX}));
        assert!(parse_yaml("? [a]\n: 1\n").unwrap_err().message.contains("not a string"));
    }

    #[test]
    fn bounds_are_checked_before_parsing() {
        let wide = format!("a: {}\n", "[ ".repeat(MAX_FLOW_OPENERS + 1));
        let e = parse_yaml(&wide).unwrap_err();
        assert!(e.message.contains("more than 1024"), "{e:?}");
        assert_eq!((e.line, e.column), (1, 4 + 2 * MAX_FLOW_OPENERS));
        let at_bound = format!("a: {}{}\n", "[".repeat(100), "]".repeat(100));
        assert!(check_bounds(&at_bound).is_ok());
        let big = "#".repeat(MAX_BYTES + 1);
        assert!(parse_yaml(&big).unwrap_err().message.contains("bytes"));
    }
}
