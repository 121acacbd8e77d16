//! Digests and the canonical JSON byte form they are taken over.
//!
//! Every key the host derives (commit keys, evidence digests, artifact names) is a sha256 over
//! bytes whose form is fixed here, so that a ledger written today re-derives the same keys
//! tomorrow. The canonical form is documented in `docs/ledger-format.md` and pinned by tests.

use serde::Serialize;
use sha2::{Digest as _, Sha256};

/// A sha256 digest written as `sha256:<64 lowercase hex>`.
pub type Sha256Hex = String;

/// The prefix every digest string carries, so a digest is never mistaken for another hash.
pub const PREFIX: &str = "sha256:";

/// sha256 of exact bytes, as `sha256:<hex>`.
pub fn sha256(bytes: &[u8]) -> Sha256Hex {
    format!("{PREFIX}{}", hex::encode(Sha256::digest(bytes)))
}

/// The canonical JSON bytes of a value: UTF-8, object keys sorted bytewise, no insignificant
/// whitespace, integers as integers, floats in shortest round-trip form.
///
/// serde_json (built without `preserve_order`) stores objects in a `BTreeMap`, so converting to a
/// `Value` first sorts every level; the compact writer then emits no whitespace.
pub fn canonical_json<T: Serialize + ?Sized>(value: &T) -> Vec<u8> {
    let value = serde_json::to_value(value).expect("host records always serialize to JSON");
    serde_json::to_vec(&value).expect("a JSON value always serializes")
}

/// sha256 of the canonical JSON form of a value.
pub fn canonical_sha256<T: Serialize + ?Sized>(value: &T) -> Sha256Hex {
    sha256(&canonical_json(value))
}

/// Whether a string is a well-formed `sha256:<hex>` digest.
pub fn is_sha256(s: &str) -> bool {
    s.strip_prefix(PREFIX).is_some_and(|h| h.len() == 64 && h.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn sha256_of_known_bytes() {
        // FIPS 180-2 test vector.
        assert_eq!(sha256(b"abc"), "sha256:ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    }

    #[test]
    fn canonical_form_sorts_keys_and_drops_whitespace() {
        let v = json!({"b": 1, "a": {"z": [1, 2.5, "x"], "y": null}, "c": 0.1});
        assert_eq!(String::from_utf8(canonical_json(&v)).unwrap(), r#"{"a":{"y":null,"z":[1,2.5,"x"]},"b":1,"c":0.1}"#);
    }

    #[test]
    fn digest_shape_is_checked() {
        assert!(is_sha256(&sha256(b"")));
        assert!(!is_sha256("sha256:ABC"));
        assert!(!is_sha256(&sha256(b"").replace("sha256:", "md5:")));
    }
}
