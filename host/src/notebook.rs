//! The notebook: one did/learned/source row per committed round, in a file people can read and
//! edit, shared by every run of a suite (`notebooks/SUITE.jsonl` beside the objective, or the
//! objective's `notebook`), so what one campaign learned is on the table for the next.
//!
//! The notebook is *data*: it is read at Bind and shown to the controller, but nothing in it is
//! executed or obeyed. A line that does not parse as a row is kept as plain text. Appending a
//! round's row is the round's one effect outside the ledger, so it is idempotent under the
//! round's commit key: a recovered LEDGER_COMMITTED never writes a second row. Rows are keyed
//! by (run id, commit key): two runs of one deterministic objective can share a commit key, and
//! each still gets its row.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::ledger::schema::{RunState, pooled};

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct NotebookRow {
    /// The run that committed the row (absent on text lines and hand-written rows).
    #[serde(default)]
    pub run_id: Option<String>,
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
        let did = r
            .action_set
            .as_ref()
            .map_or_else(|| "nothing".to_string(), |a| format!("{}: {}", a.strategy_class, a.actions.iter().map(|x| format!("{}({})", x.skill, x.tool)).collect::<Vec<_>>().join(" + ")));
        // The candidate's reads pooled over the round's looks, as the verdict saw them.
        let pooled = pooled(r.looks.iter().map(|l| &l.candidate)).filter(|_| r.measure_error.is_none());
        let learned = match (&r.score, pooled) {
            (Some(s), Some((k, n))) => {
                let champion = s.champion_value.map_or("none".to_string(), |v| format!("{v:.3}"));
                format!("{:?}: measured {:.3} ({k}/{n}, {} look(s)) against champion {champion}", s.verdict, k as f64 / n as f64, r.looks.len())
            }
            (Some(s), None) => format!("{:?}: measurement failed", s.verdict),
            _ => "no verdict".into(),
        };
        let key = r.commit_key.clone();
        NotebookRow {
            run_id: Some(state.run_id.clone()),
            round: Some(r.round),
            source: format!("run {} round {} commit {}", state.run_id, r.round, key.as_deref().unwrap_or("-")),
            commit_key: key,
            did,
            learned,
        }
    }

    /// A line that is not a row, kept verbatim as text.
    fn text(line: &str) -> Self {
        NotebookRow { run_id: None, round: None, commit_key: None, did: line.to_string(), learned: String::new(), source: "text".into() }
    }
}

/// The notebook the run at `run_dir` writes to (from its bound objective).
pub fn of_run(run_dir: &Path) -> Result<PathBuf> {
    let header = crate::ledger::Ledger::open_read_only(run_dir)?.header()?;
    let loaded = crate::objective::load(Path::new(&header.objective_path))?;
    Ok(loaded.objective.notebook_path(&loaded.path))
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

/// Appends `row` unless a row of its run with its commit key is already there; returns whether
/// it wrote. Creates the notebook's folder if needed.
/// The write is fsynced before returning. A torn last line (from a kill mid-write) is terminated
/// first so it stays one line of text and never merges with the new row.
pub fn append_once(path: &Path, row: &NotebookRow) -> Result<bool> {
    let existing = read_bytes(path)?;
    if let Some(key) = &row.commit_key
        && rows(&existing).iter().any(|r| r.commit_key.as_ref() == Some(key) && r.run_id == row.run_id)
    {
        return Ok(false);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating the notebook folder {}", dir.display()))?;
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
        NotebookRow { run_id: Some("run-a".into()), round: Some(1), commit_key: Some(key.into()), did: "d".into(), learned: "l".into(), source: "s".into() }
    }

    #[test]
    fn append_is_idempotent_per_run_and_commit_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("notebooks/quick.jsonl");
        assert!(append_once(&p, &row("k1")).unwrap());
        assert!(!append_once(&p, &row("k1")).unwrap());
        assert!(append_once(&p, &row("k2")).unwrap());
        // Another run of the same objective may reach the same commit key: it gets its own row.
        assert!(append_once(&p, &NotebookRow { run_id: Some("run-b".into()), ..row("k1") }).unwrap());
        assert_eq!(read(&p).unwrap().len(), 3);
    }

    #[test]
    fn command_shaped_and_torn_lines_stay_text() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("notebook.jsonl");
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
