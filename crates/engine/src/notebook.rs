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

use agentic_gate::Verdict;
use agentic_ledger::schema::{RunState, pooled};

#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct NotebookRow {
    /// The run that committed the row (absent on text lines and hand-written rows).
    #[serde(default)]
    pub run_id: Option<String>,
    pub round: Option<u64>,
    pub commit_key: Option<String>,
    pub did: String,
    pub learned: String,
    pub source: String,
    /// The strategy class the round tried (absent on text lines and rows written before it was
    /// stored: [`NotebookRow::class`] then reads it from `did`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strategy_class: Option<String>,
    /// The gate's verdict on the round (absent like `strategy_class`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verdict: Option<Verdict>,
    /// The params the round's skill got (the host's defaults included; absent when the backend
    /// reads none) and why the controller chose the round, so rows of one class tell apart.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub params: Option<serde_json::Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rationale: Option<String>,
}

impl NotebookRow {
    /// The row a round commits: what it tried, what the gate concluded, and where that is recorded.
    pub fn for_round(state: &RunState) -> Self {
        let r = &state.round;
        let did = r.action_set.as_ref().map_or_else(|| "nothing".to_string(), |a| format!("{}: {}", a.strategy_class, a.actions.iter().map(did_action).collect::<Vec<_>>().join(" + ")));
        // The candidate's reads pooled over the round's looks, as the verdict saw them.
        let pooled = pooled(r.looks.iter().map(|l| &l.candidate)).filter(|_| r.measure_error.is_none());
        let learned = match (&r.score, pooled) {
            (Some(s), Some((k, n))) => {
                let champion = s.champion_value.map_or("none".to_string(), |v| format!("{v:.3}"));
                format!("{}: measured {:.3} ({k}/{n}, {} look(s)) against champion {champion}", s.verdict.as_str(), k as f64 / n as f64, r.looks.len())
            }
            (Some(s), None) => match &r.act_error {
                Some(e) => format!("{}: ACT failed ({}): {}", s.verdict.as_str(), e.class, e.message.chars().take(300).collect::<String>()),
                None => format!("{}: measurement failed: {}", s.verdict.as_str(), r.measure_error.as_deref().unwrap_or("-").chars().take(300).collect::<String>()),
            },
            _ => "no verdict".into(),
        };
        let key = r.commit_key.clone().map(String::from);
        NotebookRow {
            run_id: Some(state.run_id.clone()),
            round: Some(r.round),
            source: format!("run {} round {} commit {}", state.run_id, r.round, key.as_deref().unwrap_or("-")),
            commit_key: key,
            did,
            learned,
            strategy_class: r.action_set.as_ref().map(|a| a.strategy_class.clone()),
            verdict: r.score.as_ref().map(|s| s.verdict),
            params: r.action_set.as_ref().and_then(|a| a.actions.first()).map(|a| a.params.clone()).filter(|p| p.as_object().is_some_and(|m| !m.is_empty())),
            rationale: r.action_set.as_ref().map(|a| a.rationale.clone()).filter(|r| !r.is_empty()),
        }
    }

    /// The strategy class this row's round tried. Rows written before the field was stored
    /// carry it only as the prefix of `did` (`CLASS: skill(tool) + ...`).
    pub fn class(&self) -> Option<&str> {
        self.round?;
        self.strategy_class.as_deref().or_else(|| self.did.split_once(": ").map(|(class, _)| class))
    }

    /// Whether this row's round promoted its candidate. Rows written before the verdict was
    /// stored carry it only as the first word of `learned`, in either spelling it was written in.
    pub fn promoted(&self) -> bool {
        match self.verdict {
            Some(v) => v.promotes(),
            None => {
                let word = self.learned.split(':').next().unwrap_or_default();
                self.round.is_some() && matches!(word, "Progress" | "Baseline" | "PROGRESS" | "BASELINE")
            }
        }
    }

    /// A line that is not a row, kept verbatim as text.
    fn text(line: &str) -> Self {
        NotebookRow { did: line.to_string(), source: "text".into(), ..NotebookRow::default() }
    }
}

/// `skill(tool; key=value, ...)`: an action as a row's `did` shows it, with the params its skill
/// got, so two rounds of one class that differ in their params read differently.
pub fn did_action(a: &agentic_ledger::schema::Action) -> String {
    let params: Vec<String> = a.params.as_object().into_iter().flatten().map(|(k, v)| format!("{k}={v}")).collect();
    if params.is_empty() { format!("{}({})", a.skill, a.tool) } else { format!("{}({}; {})", a.skill, a.tool, params.join(", ")) }
}

/// The notebook the run at `run_dir` writes to (from its bound objective).
pub fn of_run(run_dir: &Path) -> Result<PathBuf> {
    let header = agentic_ledger::Ledger::open_read_only(run_dir)?.header()?;
    let loaded = agentic_objective::load(Path::new(&header.objective_path))?;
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
        NotebookRow {
            run_id: Some("run-a".into()),
            round: Some(1),
            commit_key: Some(key.into()),
            did: "d".into(),
            learned: "l".into(),
            source: "s".into(),
            strategy_class: None,
            verdict: None,
            params: None,
            rationale: None,
        }
    }

    #[test]
    fn a_row_names_its_class_and_verdict_and_rows_written_before_the_fields_still_read() {
        // A row as this version writes it, and two as earlier versions did (Debug-formatted
        // verdict first, then the as_str form), and a text line.
        let new =
            r#"{"run_id":"r","round":2,"commit_key":"k","did":"collect-demos: a(b)","learned":"NO_PROGRESS: measured 0.1","source":"s","strategy_class":"collect-demos","verdict":"NO_PROGRESS"}"#;
        let debug_era = r#"{"round":1,"commit_key":"k","did":"train-policy: a(b) + c(d)","learned":"Progress: measured 0.5 (5/10, 1 look(s)) against champion 0.100","source":"s"}"#;
        let failed = r#"{"round":3,"commit_key":"k","did":"tune: x(y)","learned":"Error: measurement failed","source":"s"}"#;
        let rows = rows(format!("{new}\n{debug_era}\n{failed}\nsomeone's note: Progress\n").as_bytes());
        assert_eq!(rows.iter().map(NotebookRow::class).collect::<Vec<_>>(), [Some("collect-demos"), Some("train-policy"), Some("tune"), None]);
        assert_eq!(rows.iter().map(NotebookRow::promoted).collect::<Vec<_>>(), [false, true, false, false]);
        assert_eq!(rows[0].verdict, Some(Verdict::NoProgress));
        // A stored verdict wins over the prose.
        let mut edited = rows[1].clone();
        edited.verdict = Some(Verdict::Regression);
        assert!(!edited.promoted());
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
