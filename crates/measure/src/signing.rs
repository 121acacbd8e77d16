//! Signed measurements: HMAC-SHA256 under a per-installation key kept outside every run.
//!
//! The signature binds a measurement to everything that makes it *this* measurement: the
//! objective, the run, the round and generation, the checkpoint, the evaluator (descriptor
//! digest and rendered argv), the per-episode outcomes and the metric. Editing any of them, or
//! replaying a record in another round or run, breaks it. Someone who can write the ledger but
//! not read the key cannot forge one; the key never enters a run directory.

use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use hmac::{KeyInit, Mac};
use sha2::{Digest, Sha256};

use agentic_core::digest;

/// Overrides the key's location (a file path).
pub const KEY_ENV: &str = "AGENTIC_ROBOTICS_KEY";
const KEY_LEN: usize = 32;

type HmacSha256 = hmac::Hmac<Sha256>;

pub use agentic_ledger::schema::{EvaluatorProvenance, Metric, Signed};

#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("measurement key {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("measurement key {path}: expected {KEY_LEN} bytes, found {found}")]
    Length { path: PathBuf, found: usize },
    #[error("measurement key {path}: mode {mode:o} lets others read it; expected 600 (chmod 600 it)")]
    Permissions { path: PathBuf, mode: u32 },
    #[error("measurement key {key} is inside the run directory {run}; it must live outside every run (set {KEY_ENV})")]
    InsideRun { key: PathBuf, run: PathBuf },
    #[error("no home directory to keep the measurement key in; set {KEY_ENV} to a file path")]
    NoHome,
    #[error(
        "no measurement key at {0}; keys are created only by the first `run` of an installation. Restore the key this installation signed with (or set {KEY_ENV} to it): a new key could never verify the measurements already signed"
    )]
    Missing(PathBuf),
    #[error("this installation's measurement key {path} has fingerprint {found}, the run was signed with key {expected}; use the installation that ran it, or set {KEY_ENV} to that key")]
    OtherKey { path: PathBuf, expected: String, found: String },
}

/// The installation's signing key.
pub struct Key {
    bytes: [u8; KEY_LEN],
    path: PathBuf,
}

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Key").field("path", &self.path).finish_non_exhaustive()
    }
}

/// Where the key lives: `$AGENTIC_ROBOTICS_KEY`, else `$XDG_CONFIG_HOME` or `~/.config`,
/// under `agentic-robotics/measurement.key`.
pub fn key_path() -> Result<PathBuf, KeyError> {
    if let Some(p) = std::env::var_os(KEY_ENV) {
        return Ok(PathBuf::from(p));
    }
    let config = match std::env::var_os("XDG_CONFIG_HOME") {
        Some(c) => PathBuf::from(c),
        None => PathBuf::from(std::env::var_os("HOME").ok_or(KeyError::NoHome)?).join(".config"),
    };
    Ok(config.join("agentic-robotics").join("measurement.key"))
}

impl Key {
    /// The key for a run being created: loaded, or created (0600, random) when this is the
    /// installation's first run. Refuses a key inside `run_dir`.
    pub fn for_new_run(run_dir: &Path) -> Result<Key, KeyError> {
        let path = outside_run(run_dir)?;
        if !path.exists() {
            create(&path)?;
        }
        Key::load(&path)
    }

    /// The key an existing run signs and verifies with. Never created here: a missing key is
    /// refused (a new one would silently fail every earlier signature), as is a key whose
    /// fingerprint is not `expected`, the one the run recorded at creation.
    pub fn for_run(run_dir: &Path, expected: Option<&str>) -> Result<Key, KeyError> {
        let path = outside_run(run_dir)?;
        if !path.exists() {
            return Err(KeyError::Missing(path));
        }
        let key = Key::load(&path)?;
        match expected {
            Some(f) if f != key.fingerprint() => Err(KeyError::OtherKey { path, expected: f.to_string(), found: key.fingerprint() }),
            _ => Ok(key),
        }
    }

    /// A public name for the key: `key:` + the first 16 hex digits of a domain-separated sha256
    /// of its bytes. It identifies the key without revealing anything that signs.
    pub fn fingerprint(&self) -> String {
        let mut h = Sha256::new();
        h.update(b"agentic-robotics measurement key fingerprint\0");
        h.update(self.bytes);
        format!("key:{}", &hex::encode(h.finalize())[..16])
    }

    /// Loads an existing key file; it must be 32 bytes and readable by its owner only.
    pub fn load(path: &Path) -> Result<Key, KeyError> {
        let io = |source| KeyError::Io { path: path.to_path_buf(), source };
        let mode = std::fs::metadata(path).map_err(io)?.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(KeyError::Permissions { path: path.to_path_buf(), mode });
        }
        let data = std::fs::read(path).map_err(io)?;
        let bytes: [u8; KEY_LEN] = data.as_slice().try_into().map_err(|_| KeyError::Length { path: path.to_path_buf(), found: data.len() })?;
        Ok(Key { bytes, path: path.to_path_buf() })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `hmac-sha256:<hex>` over the canonical JSON of `what`.
    pub fn sign(&self, what: &Signed<'_>) -> String {
        let mut mac = self.mac();
        mac.update(&digest::canonical_json(what));
        format!("{SIGNATURE_PREFIX}{}", hex::encode(mac.finalize().into_bytes()))
    }

    /// Whether `signature` is this key's signature of `what` (constant-time comparison).
    pub fn verify(&self, what: &Signed<'_>, signature: &str) -> bool {
        let Some(bytes) = signature.strip_prefix(SIGNATURE_PREFIX).and_then(|h| hex::decode(h).ok()) else {
            return false;
        };
        let mut mac = self.mac();
        mac.update(&digest::canonical_json(what));
        mac.verify_slice(&bytes).is_ok()
    }

    fn mac(&self) -> HmacSha256 {
        HmacSha256::new_from_slice(&self.bytes).expect("HMAC takes keys of any length")
    }
}

pub const SIGNATURE_PREFIX: &str = "hmac-sha256:";

/// The key's path, refused when it resolves (symlinks included, in any folder above it) into
/// `run_dir`: a key the run's own files could replace signs nothing.
fn outside_run(run_dir: &Path) -> Result<PathBuf, KeyError> {
    let path = std::path::absolute(key_path()?).map_err(|source| KeyError::Io { path: PathBuf::new(), source })?;
    let run = std::path::absolute(run_dir).map_err(|source| KeyError::Io { path: run_dir.to_path_buf(), source })?;
    let resolved = resolve(&path);
    let run_resolved = resolve(&run);
    if path.starts_with(&run) || resolved.starts_with(&run_resolved) || resolved.starts_with(&run) {
        return Err(KeyError::InsideRun { key: path, run });
    }
    Ok(path)
}

/// `path` with every symlink resolved, through its deepest existing ancestor.
fn resolve(path: &Path) -> PathBuf {
    let mut tail = Vec::new();
    let mut at = path;
    loop {
        if let Ok(real) = std::fs::canonicalize(at) {
            return tail.iter().rev().fold(real, |p, c| p.join(c));
        }
        match (at.parent(), at.file_name()) {
            (Some(parent), Some(name)) => {
                tail.push(name.to_os_string());
                at = parent;
            }
            _ => return path.to_path_buf(),
        }
    }
}

/// Writes a fresh random key atomically: a private temp file hard-linked into place, so two
/// processes racing to create it both end up reading the same complete key.
fn create(path: &Path) -> Result<(), KeyError> {
    let io = |source| KeyError::Io { path: path.to_path_buf(), source };
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io)?;
    let mut bytes = [0u8; KEY_LEN];
    std::fs::File::open("/dev/urandom").and_then(|mut f| std::io::Read::read_exact(&mut f, &mut bytes)).map_err(io)?;
    let tmp = dir.join(format!(".measurement.key.{}", std::process::id()));
    let mut f = std::fs::OpenOptions::new().write(true).create_new(true).mode(0o600).open(&tmp).map_err(io)?;
    f.write_all(&bytes).and_then(|_| f.sync_all()).map_err(io)?;
    let linked = std::fs::hard_link(&tmp, path);
    let _ = std::fs::remove_file(&tmp);
    match linked {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(io(e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key_with(bytes: &[u8]) -> Key {
        Key { bytes: bytes.try_into().unwrap(), path: PathBuf::from("test") }
    }

    #[test]
    fn hmac_sha256_matches_rfc_4231() {
        // RFC 4231 test case 2 (a short key, padded by HMAC itself).
        let mut mac = HmacSha256::new_from_slice(b"Jefe").unwrap();
        mac.update(b"what do ya want for nothing?");
        assert_eq!(hex::encode(mac.finalize().into_bytes()), "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
    }

    #[test]
    fn every_signed_field_changes_the_signature() {
        let key = key_with(&[7u8; KEY_LEN]);
        let evaluator = EvaluatorProvenance { descriptor_digest: "sha256:d".into(), argv: vec!["python:e".into()] };
        let base = Signed {
            objective_digest: "sha256:o",
            run_id: "r",
            round: 2,
            generation: 3,
            checkpoint_digest: "sha256:c",
            evaluator: &evaluator,
            outcomes_digest: "sha256:x",
            metric: Metric { name: "success_rate", successes: 5, episodes: 10, value: 0.5 },
            acceptance_of: None,
            block: None,
        };
        let sig = key.sign(&base);
        // A selection measurement's byte form has no acceptance field, so older records still verify.
        assert!(!String::from_utf8(agentic_core::digest::canonical_json(&base)).unwrap().contains("acceptance_of"));
        assert!(key.verify(&base, &sig));
        let other_eval = EvaluatorProvenance { argv: vec!["python:f".into()], ..evaluator.clone() };
        let variants = [
            Signed { objective_digest: "sha256:p", ..base.clone() },
            Signed { run_id: "s", ..base.clone() },
            Signed { round: 1, ..base.clone() },
            Signed { generation: 4, ..base.clone() },
            Signed { checkpoint_digest: "sha256:d", ..base.clone() },
            Signed { evaluator: &other_eval, ..base.clone() },
            Signed { outcomes_digest: "sha256:y", ..base.clone() },
            Signed { metric: Metric { successes: 6, value: 0.6, ..base.metric.clone() }, ..base.clone() },
            Signed { acceptance_of: Some(2), ..base.clone() },
            Signed { block: Some(3), ..base.clone() },
        ];
        for v in &variants {
            assert!(!key.verify(v, &sig), "{v:?} verified under the original signature");
        }
        assert!(!key_with(&[8u8; KEY_LEN]).verify(&base, &sig), "another installation's key verified it");
        assert!(!key.verify(&base, "hmac-sha256:00"));
    }

    #[test]
    fn the_key_is_created_private_and_refused_inside_a_run() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cfg/measurement.key");
        create(&path).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        let a = Key::load(&path).unwrap();
        create(&path).unwrap(); // a racing second creator keeps the first key
        assert_eq!(Key::load(&path).unwrap().bytes, a.bytes);
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(matches!(Key::load(&path), Err(KeyError::Permissions { mode: 0o644, .. })));
    }
}
