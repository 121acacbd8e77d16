//! Comparing runs: each run's champion with its 95% Wilson interval, the champions' curves over
//! rounds overlaid, and for each pair of runs whose champions were read on the same episodes
//! ((task, seed) pairs of the same suite under the same evaluator, which start from the same
//! state in every process), McNemar's paired test from the gate library on exactly those
//! episodes. Runs read on disjoint episodes, or on another suite or evaluator, are compared by
//! their intervals alone, and the page says why.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Result;
use serde::Serialize;

use super::chart::{Axis, Chart, PALETTE, Point, Scale, Series, Style};
use super::{Facts, esc, gather_from, interval};
use agentic_core::artifacts::ArtifactStore;
use agentic_gate::{McNemar, discordant, mcnemar};
use agentic_ledger::Ledger;

/// One run's side of a comparison.
#[derive(Debug, Clone, Serialize)]
pub struct RunSide {
    pub dir: PathBuf,
    pub run_id: String,
    /// How the run is shown: its folder's name, or `parent/name` where two runs share a name.
    pub name: String,
    pub suite: String,
    /// The suite and evaluator as the objective names them: only runs that agree on both read
    /// a (task, seed) episode the same way.
    #[serde(skip)]
    pub protocol: String,
    pub exit: Option<String>,
    pub rounds: usize,
    /// The champion's round, digest, pooled successes / episodes over its own round's looks, and
    /// their Wilson interval.
    pub champion_round: Option<u64>,
    pub champion_digest: Option<String>,
    pub successes: Option<u64>,
    pub episodes: Option<u64>,
    pub wilson95: Option<(f64, f64)>,
    /// The champion after each round (the curve).
    #[serde(skip)]
    pub curve: Vec<(u64, f64)>,
    /// Every episode the champion was read on: (task, seed) -> success (its first read).
    #[serde(skip)]
    pub outcomes: BTreeMap<(String, u64), bool>,
}

/// McNemar's test between two runs' champions on the episodes both were read on.
#[derive(Debug, Clone, Serialize)]
pub struct Paired {
    pub a: usize,
    pub b: usize,
    /// Episodes both champions were read on.
    pub episodes: u64,
    /// Successes of each on those episodes.
    pub a_successes: u64,
    pub b_successes: u64,
    /// Discordant pairs: only `a` succeeded, only `b` succeeded.
    pub only_a: u64,
    pub only_b: u64,
    pub test: McNemar,
}

#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub runs: Vec<RunSide>,
    /// One entry per pair of runs with common episodes; pairs without any are listed in `unpaired`.
    pub paired: Vec<Paired>,
    /// Pairs of runs with no paired test, and why.
    pub unpaired: Vec<(usize, usize, String)>,
}

/// Reads one run for a comparison (read-only: a controller may be driving it).
pub fn side(run_dir: &Path) -> Result<RunSide> {
    let ledger = Ledger::open_read_only(run_dir)?;
    let f: Facts = gather_from(&ledger)?;
    let champion = f.champion();
    let digest = champion.and_then(|c| c.candidate.clone());
    let mut outcomes = BTreeMap::new();
    if let Some(d) = &digest {
        let store = ArtifactStore::open(run_dir.join("artifacts"))?;
        // Its own round's looks, later rounds' champion reads, its exit read: every measurement
        // of the same artifact, in the order the ledger recorded them.
        for m in ledger.measurements()?.into_iter().filter(|m| m.candidate_digest.as_str() == d.as_str()) {
            let raw = store.get(&m.evidence_digest)?;
            for o in raw.split(|&b| b == b'\n').filter_map(|l| serde_json::from_slice::<agentic_measure::EpisodeOutcome>(l).ok()) {
                outcomes.entry((o.task, o.seed)).or_insert(o.success);
            }
        }
    }
    let (successes, episodes) = (champion.and_then(|c| c.successes), champion.and_then(|c| c.episodes));
    let wilson95 = champion.and_then(interval);
    Ok(RunSide {
        dir: run_dir.to_path_buf(),
        run_id: f.run_id.clone(),
        name: run_dir.file_name().map_or_else(|| f.run_id.clone(), |n| n.to_string_lossy().into_owned()),
        protocol: serde_json::json!([f.objective["suite"], f.objective["evaluator"]]).to_string(),
        suite: f.suite.clone(),
        exit: f.exit.clone(),
        rounds: f.rounds.len(),
        champion_round: f.champion_round,
        champion_digest: digest,
        successes,
        episodes,
        wilson95,
        curve: f.rounds.iter().filter_map(|r| r.champion.map(|c| (r.round, c))).collect(),
        outcomes,
    })
}

/// McNemar's test on the episodes both champions were read on; `None` when they share none.
/// The caller checks that the two read episodes alike ([`RunSide::protocol`]).
pub fn paired(a: &RunSide, b: &RunSide, ia: usize, ib: usize) -> Option<Paired> {
    let common: Vec<(&bool, &bool)> = a.outcomes.iter().filter_map(|(k, x)| b.outcomes.get(k).map(|y| (x, y))).collect();
    if common.is_empty() {
        return None;
    }
    let xa: Vec<bool> = common.iter().map(|(x, _)| **x).collect();
    let xb: Vec<bool> = common.iter().map(|(_, y)| **y).collect();
    let (only_a, only_b) = discordant(&xa, &xb).ok()?;
    Some(Paired {
        a: ia,
        b: ib,
        episodes: common.len() as u64,
        a_successes: xa.iter().filter(|s| **s).count() as u64,
        b_successes: xb.iter().filter(|s| **s).count() as u64,
        only_a,
        only_b,
        test: mcnemar(only_a, only_b),
    })
}

/// Compares the runs at `dirs`, in the order given.
pub fn compare(dirs: &[PathBuf]) -> Result<Comparison> {
    let mut runs: Vec<RunSide> = dirs.iter().map(|d| side(d)).collect::<Result<_>>()?;
    let names: Vec<String> = runs.iter().map(|r| r.name.clone()).collect();
    for r in &mut runs {
        if names.iter().filter(|n| **n == r.name).count() > 1 {
            let parent = r.dir.parent().and_then(Path::file_name).map(|p| p.to_string_lossy().into_owned()).unwrap_or_default();
            r.name = format!("{parent}/{} ({})", r.name, r.run_id);
        }
    }
    let mut out = Comparison { runs, paired: Vec::new(), unpaired: Vec::new() };
    for i in 0..out.runs.len() {
        for j in i + 1..out.runs.len() {
            if out.runs[i].protocol != out.runs[j].protocol {
                out.unpaired.push((i, j, "another suite or evaluator: the same (task, seed) is not the same episode".into()));
                continue;
            }
            match paired(&out.runs[i], &out.runs[j], i, j) {
                Some(p) => out.paired.push(p),
                None => out.unpaired.push((i, j, "no episode read by both champions".into())),
            }
        }
    }
    Ok(out)
}

/// A run's name on the page ([`RunSide::name`]).
pub fn name(side: &RunSide) -> String {
    side.name.clone()
}

/// The champions' curves over rounds, one series per run.
pub fn curves(c: &Comparison) -> Chart {
    let last = c.runs.iter().flat_map(|r| r.curve.iter().map(|p| p.0)).max().unwrap_or(1).max(1);
    let series = c
        .runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let n = r.curve.len();
            let points = r.curve.iter().enumerate().map(|(k, &(round, v))| Point { label: (k + 1 == n).then(|| format!("{v:.2}")), ..Point::at(round as f64, v) }).collect();
            Series { name: name(r), colour: PALETTE[i % PALETTE.len()].into(), style: Style::Step, points }
        })
        .collect();
    Chart {
        title: "champion per round, each run".into(),
        x: Axis::new("round", Scale::Linear { min: 0.0, max: last as f64 }).labelled((0..=last).map(|r| (r as f64, r.to_string())).collect()),
        y: Axis::new("champion's success rate", Scale::Linear { min: 0.0, max: 1.0 }),
        series,
        references: Vec::new(),
    }
}

/// `0.450 [0.356, 0.548] (45/100)`.
pub fn champion_figure(r: &RunSide) -> String {
    match (r.successes, r.episodes, r.wilson95) {
        (Some(k), Some(n), Some((lo, hi))) if n > 0 => format!("{:.3} [{lo:.3}, {hi:.3}] ({k}/{n})", k as f64 / n as f64),
        _ => "none".into(),
    }
}

/// `McNemar exact p = 0.0213: b better on 12 of 15 discordant pairs`.
pub fn paired_figure(c: &Comparison, p: &Paired) -> String {
    let (a, b) = (name(&c.runs[p.a]), name(&c.runs[p.b]));
    let test = match p.test.p_value {
        Some(pv) => format!("McNemar {} p = {pv:.4}", serde_json::to_value(p.test.method).ok().and_then(|v| v.as_str().map(str::to_owned)).unwrap_or_default()),
        None => "McNemar inconclusive (fewer than 6 discordant pairs)".into(),
    };
    format!("{a} {}/{n} vs {b} {}/{n} on {n} common episode(s); only {a} succeeded on {}, only {b} on {}: {test}", p.a_successes, p.b_successes, p.only_a, p.only_b, n = p.episodes)
}

/// The comparison page: self-contained like the report.
pub fn page(c: &Comparison) -> String {
    let mut s = String::from(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; style-src 'unsafe-inline'\"><title>agentic-robotics: comparison</title><style>body{font:14px system-ui,sans-serif;max-width:980px;margin:2em auto;padding:0 1em;color:#222}table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:13px}th{background:#f4f4f4}svg{max-width:100%;height:auto}</style></head><body><h1>Comparison of runs</h1>",
    );
    s.push_str("<h2>Champions</h2><table><tr><th>run</th><th>suite</th><th>rounds</th><th>champion (pooled over its round's looks, 95% Wilson)</th><th>ended</th></tr>");
    for r in &c.runs {
        let _ = write!(
            s,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&name(r)),
            esc(&r.suite),
            r.rounds,
            esc(&format!("round {} {}", r.champion_round.map_or("-".into(), |x| x.to_string()), champion_figure(r))),
            esc(r.exit.as_deref().unwrap_or("not exited"))
        );
    }
    s.push_str("</table>");
    let _ = write!(s, "<h2>Champion per round</h2>{}", curves(c).svg());
    s.push_str("<h2>Paired comparisons</h2>");
    if c.paired.is_empty() {
        s.push_str("<p>No two champions were read on a common episode; compare their intervals above.</p>");
    }
    for p in &c.paired {
        let _ = write!(s, "<p>{}</p>", esc(&paired_figure(c, p)));
    }
    for (a, b, why) in &c.unpaired {
        let _ = write!(s, "<p>{} and {}: no paired test ({}); compare their intervals.</p>", esc(&name(&c.runs[*a])), esc(&name(&c.runs[*b])), esc(why));
    }
    s.push_str("</body></html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn side_with(outcomes: &[(&str, u64, bool)]) -> RunSide {
        RunSide {
            dir: PathBuf::from("/runs/x"),
            run_id: "run-x".into(),
            name: "x".into(),
            suite: "quick".into(),
            protocol: String::new(),
            exit: None,
            rounds: 1,
            champion_round: Some(0),
            champion_digest: None,
            successes: None,
            episodes: None,
            wilson95: None,
            curve: vec![(0, 0.5)],
            outcomes: outcomes.iter().map(|(t, s, ok)| ((t.to_string(), *s), *ok)).collect(),
        }
    }

    #[test]
    fn pairs_only_the_common_episodes_and_tests_their_discordance() {
        // a wins on seeds 0..7 where b fails; both succeed on 8, 9; seed 10 only a has.
        let mut a: Vec<(&str, u64, bool)> = (0..10).map(|s| ("reach", s, true)).collect();
        a.push(("reach", 10, false));
        let b: Vec<(&str, u64, bool)> = (0..10).map(|s| ("reach", s, s >= 8)).collect();
        let p = paired(&side_with(&a), &side_with(&b), 0, 1).unwrap();
        assert_eq!((p.episodes, p.a_successes, p.b_successes, p.only_a, p.only_b), (10, 10, 2, 8, 0));
        // Exact two-sided binomial on 8 discordant pairs, 0 for b: 2 * 0.5^8 = 0.0078125.
        assert!((p.test.p_value.unwrap() - 0.0078125).abs() < 1e-12, "{:?}", p.test);
        assert!(paired(&side_with(&[("push", 1, true)]), &side_with(&[("push", 2, true)]), 0, 1).is_none(), "disjoint episodes are not paired");
    }
}
