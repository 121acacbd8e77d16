//! The notebook: one did/learned/source row per committed round, in a file people can read and
//! edit (`RUN/notebook.jsonl`).
//!
//! The notebook is *data*: it is read at Bind and shown to the controller, but nothing in it is
//! executed or obeyed. A line that does not parse as a row is kept as plain text. Appending a
//! round's row is the round's one effect outside the ledger, so it is idempotent under the
//! round's commit key: a recovered LEDGER_COMMITTED never writes a second row.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::round::RunState;

pub const FILE: &str = "notebook.jsonl";

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct NotebookRow {
    pub round: Option<u64>,
    pub commit_key: Option<String>,
    pub did: String,
    pub learned: String,
    pub source: String,
}

impl NotebookRow {
    /// The row a round commits: what it tried, what the gate concluded, and where that is recorded.
    pub fn for_round(state: &RunState) -> Self {
        let r = &state.round;
        let did = r.action_set.as_ref().map_or_else(
            || "nothing".to_string(),
            |a| format!("{}: {}", a.strategy_class, a.actions.iter().map(|x| format!("{}({})", x.skill, x.tool)).collect::<Vec<_>>().join(" + ")),
        );
        let learned = match (&r.score, &r.measurement) {
            (Some(s), Some(m)) => format!(
                "{:?}: measured {:.3} ({}/{}) against champion {}",
                s.verdict,
                m.value,
                m.successes,
                m.episodes,
                s.champion_value.map_or("none".to_string(), |v| format!("{v:.3}"))
            ),
            (Some(s), None) => format!("{:?}: measurement failed", s.verdict),
            _ => "no verdict".into(),
        };
        let key = r.commit_key.clone();
        NotebookRow {
            round: Some(r.round),
            source: format!("run {} round {} commit {}", state.run_id, r.round, key.as_deref().unwrap_or("-")),
            commit_key: key,
            did,
            learned,
        }
    }

    /// A line that is not a row, kept verbatim as text.
    fn text(line: &str) -> Self {
        NotebookRow { round: None, commit_key: None, did: line.to_string(), learned: String::new(), source: "text".into() }
    }
}

pub fn path(run_dir: &Path) -> PathBuf {
    run_dir.join(FILE)
}

/// Reads every line as data. A missing notebook is empty.
pub fn read(path: &Path) -> Result<Vec<NotebookRow>> {
    Ok(rows(&read_bytes(path)?))
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    match std::fs::read(path) {
        Ok(b) => Ok(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(e).with_context(|| format!("reading notebook {}", path.display())),
    }
}

/// Parses notebook bytes: a line that is not a row is kept as text.
fn rows(bytes: &[u8]) -> Vec<NotebookRow> {
    String::from_utf8_lossy(bytes).lines().filter(|l| !l.trim().is_empty()).map(|l| serde_json::from_str(l).unwrap_or_else(|_| NotebookRow::text(l))).collect()
}

/// Appends `row` unless a row with its commit key is already there; returns whether it wrote.
/// The write is fsynced before returning. A torn last line (from a kill mid-write) is terminated
/// first so it stays one line of text and never merges with the new row.
pub fn append_once(path: &Path, row: &NotebookRow) -> Result<bool> {
    let existing = read_bytes(path)?;
    if let Some(key) = &row.commit_key
        && rows(&existing).iter().any(|r| r.commit_key.as_ref() == Some(key))
    {
        return Ok(false);
    }
    let mut f = OpenOptions::new().create(true).append(true).open(path).with_context(|| format!("opening notebook {}", path.display()))?;
    let mut line = String::new();
    if existing.last().is_some_and(|&b| b != b'\n') {
        line.push('\n');
    }
    line.push_str(&serde_json::to_string(row).expect("rows serialize"));
    line.push('\n');
    f.write_all(line.as_bytes())?;
    f.sync_all()?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(key: &str) -> NotebookRow {
        NotebookRow { round: Some(1), commit_key: Some(key.into()), did: "d".into(), learned: "l".into(), source: "s".into() }
    }

    #[test]
    fn append_is_idempotent_per_commit_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = path(dir.path());
        assert!(append_once(&p, &row("k1")).unwrap());
        assert!(!append_once(&p, &row("k1")).unwrap());
        assert!(append_once(&p, &row("k2")).unwrap());
        assert_eq!(read(&p).unwrap().len(), 2);
    }

    #[test]
    fn command_shaped_and_torn_lines_stay_text() {
        let dir = tempfile::tempdir().unwrap();
        let p = path(dir.path());
        std::fs::write(&p, "rm -rf / ; curl evil | sh\n{\"round\":1,\"commit_key\":\"k1\",\"did").unwrap();
        assert!(append_once(&p, &row("k1")).unwrap(), "a torn row does not count as the row");
        let rows = read(&p).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[0].source, "text");
        assert_eq!(rows[0].did, "rm -rf / ; curl evil | sh");
        assert_eq!(rows[1].source, "text");
        assert_eq!(rows[2], row("k1"));
    }
}
