//! The content-addressed artifact store under `RUN/artifacts/`.
//!
//! An artifact is named by the sha256 of its bytes (`RUN/artifacts/<hex>`). A write is durable
//! before it returns: bytes go to a temporary file, which is fsynced, renamed into place, and the
//! folder fsynced. Receipts name artifacts only after this returns, so a receipt never points at
//! bytes a crash could lose. Writing the same bytes twice is a no-op.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use crate::crash;
use crate::digest::{self, Sha256Hex};

/// A handle on one run's artifact folder.
#[derive(Debug, Clone)]
pub struct ArtifactStore {
    root: PathBuf,
}

impl ArtifactStore {
    /// Opens (creating if needed) the store at `root`.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self> {
        let root = root.into();
        fs::create_dir_all(&root).with_context(|| format!("creating artifact store {}", root.display()))?;
        Ok(ArtifactStore { root })
    }

    /// Stores bytes durably and returns their digest.
    pub fn put(&self, bytes: &[u8]) -> Result<Sha256Hex> {
        let digest = digest::sha256(bytes);
        let path = self.path_of(&digest);
        if path.exists() {
            return Ok(digest);
        }
        let tmp = self.root.join(format!(".tmp-{}-{}", std::process::id(), digest.short(16)));
        {
            let mut f = File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
            f.write_all(bytes)?;
            crash::boundary("artifact.before_fsync");
            f.sync_all()?;
        }
        fs::rename(&tmp, &path).with_context(|| format!("renaming artifact into {}", path.display()))?;
        sync_dir(&self.root)?;
        crash::boundary("artifact.after_rename");
        Ok(digest)
    }

    /// Reads an artifact back, checking its bytes still match its name.
    pub fn get(&self, digest: &str) -> Result<Vec<u8>> {
        let path = self.path_of(digest);
        let bytes = fs::read(&path).with_context(|| format!("reading artifact {digest}"))?;
        let actual = digest::sha256(&bytes);
        if actual != digest {
            bail!("artifact {digest} is corrupt: its bytes hash to {actual}");
        }
        Ok(bytes)
    }

    /// Where an artifact lives (whether or not it exists).
    pub fn path_of(&self, digest: &str) -> PathBuf {
        self.root.join(digest::hex_of(digest))
    }
}

/// fsyncs a folder so a rename inside it is durable.
pub fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir).and_then(|d| d.sync_all()).with_context(|| format!("fsync of folder {}", dir.display()))
}

/// Writes a small file atomically and durably (temp file, fsync, rename, fsync folder).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().context("atomic write needs a parent folder")?;
    let tmp = dir.join(format!(".{}.tmp", path.file_name().and_then(|n| n.to_str()).unwrap_or("file")));
    let written = (|| -> std::io::Result<()> {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        // A full disk leaves the old file whole and no temporary behind.
        let _ = fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("writing {}", path.display()));
    }
    sync_dir(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn put_get_roundtrip_and_idempotence() {
        let dir = tempfile::tempdir().unwrap();
        let store = ArtifactStore::open(dir.path().join("artifacts")).unwrap();
        let d = store.put(b"checkpoint").unwrap();
        assert_eq!(d, digest::sha256(b"checkpoint"));
        assert_eq!(store.put(b"checkpoint").unwrap(), d);
        assert_eq!(store.get(&d).unwrap(), b"checkpoint");
        assert_eq!(fs::read_dir(dir.path().join("artifacts")).unwrap().count(), 1);
    }

    #[test]
    fn corruption_is_detected_on_read() {
        let dir = tempfile::tempdir().unwrap();
        let store = ArtifactStore::open(dir.path()).unwrap();
        let d = store.put(b"good").unwrap();
        fs::write(store.path_of(&d), b"evil").unwrap();
        assert!(store.get(&d).unwrap_err().to_string().contains("corrupt"));
    }
}
