//! Digests and the canonical JSON byte form they are taken over.
//!
//! Every key the host derives (commit keys, evidence digests, artifact names) is a sha256 over
//! bytes whose form is fixed here, so that a ledger written today re-derives the same keys
//! tomorrow. The canonical form is documented in `docs/ledger-format.md` and pinned by tests.

use std::fmt;

use serde::{Deserialize, Serialize};
use sha2::{Digest as _, Sha256};

/// A sha256 digest, written (and stored, by serde, as a plain string) `sha256:<64 lowercase
/// hex>`. The host makes them with [`sha256`] and [`canonical_sha256`]; a value read back from a
/// record or a file is taken as written ([`is_sha256`] says whether it is well formed), so a
/// ledger's digests round-trip byte for byte. Code that needs the bare hex or a short name asks
/// for [`Digest::hex`] or [`Digest::short`] instead of slicing the prefix off.
#[derive(Clone, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Digest(String);

/// The name the stored types use for a digest field.
pub type Sha256Hex = Digest;

/// The prefix every digest string carries, so a digest is never mistaken for another hash.
pub const PREFIX: &str = "sha256:";

impl Digest {
    /// The whole digest, prefix included.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The hex after the prefix (the whole string if a hand-written value has no prefix).
    pub fn hex(&self) -> &str {
        hex_of(&self.0)
    }

    /// The first `n` hex digits (fewer if the digest is shorter): for names and people.
    pub fn short(&self, n: usize) -> &str {
        short_of(&self.0, n)
    }
}

/// The hex of a digest written as a string (a JSON field, a path): `sha256:` removed when present.
pub fn hex_of(digest: &str) -> &str {
    digest.strip_prefix(PREFIX).unwrap_or(digest)
}

/// The first `n` hex digits of a digest written as a string (fewer if it is shorter).
pub fn short_of(digest: &str, n: usize) -> &str {
    let hex = hex_of(digest);
    &hex[..hex.char_indices().nth(n).map_or(hex.len(), |(i, _)| i)]
}

impl std::ops::Deref for Digest {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl AsRef<str> for Digest {
    fn as_ref(&self) -> &str {
        &self.0
    }
}

impl AsRef<std::path::Path> for Digest {
    fn as_ref(&self) -> &std::path::Path {
        self.0.as_ref()
    }
}

impl std::borrow::Borrow<str> for Digest {
    fn borrow(&self) -> &str {
        &self.0
    }
}

/// Debug-formats as the string it is (`"sha256:..."`), so messages read as they did when digests
/// were plain strings.
impl fmt::Debug for Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(&self.0, f)
    }
}

impl fmt::Display for Digest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<String> for Digest {
    fn from(s: String) -> Digest {
        Digest(s)
    }
}

impl From<&str> for Digest {
    fn from(s: &str) -> Digest {
        Digest(s.to_string())
    }
}

impl From<Digest> for String {
    fn from(d: Digest) -> String {
        d.0
    }
}

impl PartialEq<str> for Digest {
    fn eq(&self, other: &str) -> bool {
        self.0 == other
    }
}

impl PartialEq<&str> for Digest {
    fn eq(&self, other: &&str) -> bool {
        self.0 == *other
    }
}

impl PartialEq<String> for Digest {
    fn eq(&self, other: &String) -> bool {
        &self.0 == other
    }
}

impl PartialEq<Digest> for str {
    fn eq(&self, other: &Digest) -> bool {
        self == other.0
    }
}

impl PartialEq<Digest> for &str {
    fn eq(&self, other: &Digest) -> bool {
        *self == other.0
    }
}

impl PartialEq<Digest> for String {
    fn eq(&self, other: &Digest) -> bool {
        *self == other.0
    }
}

/// sha256 of exact bytes, as `sha256:<hex>`.
pub fn sha256(bytes: &[u8]) -> Digest {
    finish(Sha256::digest(bytes).into())
}

/// The digest of what a streaming hasher was fed (for bytes read in pieces).
pub fn finish(hash: [u8; 32]) -> Digest {
    Digest(format!("{PREFIX}{}", hex::encode(hash)))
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
    fn a_digest_gives_its_hex_and_a_short_name_without_slicing() {
        let d = sha256(b"abc");
        assert_eq!(d.hex(), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        assert_eq!(d.short(12), "ba7816bf8f01");
        assert_eq!(short_of("sha256:ab", 12), "ab", "shorter than asked");
        assert_eq!(hex_of("ab12"), "ab12", "a hand-written value without the prefix");
        // Stored as the plain string, so records written before the type existed read the same.
        assert_eq!(serde_json::to_string(&d).unwrap(), format!("\"{d}\""));
        assert_eq!(serde_json::from_str::<Digest>(&format!("\"{d}\"")).unwrap(), d);
        assert!(d == *d.as_str() && d.as_str() == d);
        assert_eq!(format!("{:?}", Some(&d)), format!("Some({:?})", d.as_str()));
    }

    #[test]
    fn digest_shape_is_checked() {
        assert!(is_sha256(&sha256(b"")));
        assert!(!is_sha256("sha256:ABC"));
        assert!(!is_sha256(&sha256(b"").replace("sha256:", "md5:")));
    }
}
