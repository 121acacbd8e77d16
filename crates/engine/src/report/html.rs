//! The report page: one self-contained HTML file (inline CSS and SVG, no script, a content
//! security policy that forbids every load), read top-down as the campaign's story: how it
//! ended and why, the champion and how to use it, the metric and the evidence round by round,
//! per task, the training behind each candidate, then the rounds themselves and the run's
//! housekeeping.

use std::fmt::Write as _;

pub use super::chart::significant;
use super::chart::{Axis, Chart, HeatRow, PALETTE, Point, Reference, Scale, Series, Style, heatmap};
use super::{Facts, RoundRow, esc, interval};
use serde_json::Value;

const STYLE: &str = "body{font:14px system-ui,sans-serif;max-width:980px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:13px;vertical-align:top}\
th{background:#f4f4f4}td.num{text-align:right;font-variant-numeric:tabular-nums}code{background:#f4f4f4;padding:0 3px;overflow-wrap:anywhere}\
.heat td{text-align:center;min-width:4.5em}.heat small{color:#555}.key span{display:inline-block;padding:0 .6em;border:1px solid #ccc;margin-left:.3em}\
.lead{font-size:15px;background:#f7f7f2;border-left:4px solid #2a7;padding:.5em 1em}details summary{cursor:pointer;color:#36c}\
svg.chart{max-width:100%;height:auto}pre{background:#f4f4f4;padding:.5em;overflow-x:auto;white-space:pre-wrap}";

/// Whether a round's verdict made its candidate the champion.
fn promoted(r: &RoundRow) -> bool {
    matches!(r.verdict.as_str(), "BASELINE" | "PROGRESS")
}

/// `0.450 [0.356, 0.548]`, or `-`.
fn with_interval(r: &RoundRow) -> String {
    match (r.value, interval(r)) {
        (Some(v), Some((lo, hi))) => format!("{v:.3} [{lo:.3}, {hi:.3}]"),
        (Some(v), None) => format!("{v:.3}"),
        _ => "-".into(),
    }
}

/// A JSON value as a person reads it: numbers to four significant digits, objects as
/// `key=value` lists, long arrays shortened.
pub fn readable(v: &Value) -> String {
    match v {
        Value::Null => "-".into(),
        Value::Number(n) if n.is_f64() => significant(n.as_f64().unwrap_or(f64::NAN)),
        Value::String(s) => s.clone(),
        Value::Array(a) if a.len() > 6 => format!("[{} items]", a.len()),
        Value::Array(a) => format!("[{}]", a.iter().map(readable).collect::<Vec<_>>().join(", ")),
        Value::Object(m) => m.iter().filter(|(_, v)| !v.is_null()).map(|(k, v)| format!("{k}={}", readable(v))).collect::<Vec<_>>().join(", "),
        other => other.to_string(),
    }
}

/// Text with every long decimal in it (`loss 0.0008148530614562333`, a skill's own words)
/// cut to four significant digits (`loss 0.0008149`).
pub fn round_numbers_in(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut token = String::new();
    let flush = |token: &mut String, out: &mut String| {
        let decimals = token.split_once('.').map_or(0, |(_, d)| d.len());
        match token.parse::<f64>() {
            Ok(v) if decimals > 4 => out.push_str(&significant(v)),
            _ => out.push_str(token),
        }
        token.clear();
    };
    for c in text.chars() {
        if c.is_ascii_digit() || (c == '.' && !token.is_empty() && !token.contains('.')) {
            token.push(c);
        } else {
            flush(&mut token, &mut out);
            out.push(c);
        }
    }
    flush(&mut token, &mut out);
    out
}

/// `12 ms`, `3.4 s`, `2 min 5 s`.
pub fn duration(seconds: f64) -> String {
    if seconds < 1.0 {
        format!("{:.0} ms", seconds * 1e3)
    } else if seconds < 60.0 {
        format!("{seconds:.1} s")
    } else {
        format!("{} min {:.0} s", (seconds / 60.0).floor(), seconds % 60.0)
    }
}

/// The metric per round: each candidate's pooled read with its 95% Wilson interval and its value
/// printed, the champion as a step line, the target.
pub fn metric_chart(f: &Facts) -> Chart {
    let x = |i: usize| i as f64;
    let labels = f.rounds.iter().enumerate().map(|(i, r)| (x(i), r.round.to_string())).collect();
    let mut candidate = Vec::new();
    let mut champion = Vec::new();
    for (i, r) in f.rounds.iter().enumerate() {
        if let Some(v) = r.value {
            let iv = interval(r);
            candidate.push(Point { interval: iv, label: Some(format!("{v:.2}")), tip: Some(format!("round {}: {} {}", r.round, with_interval(r), r.verdict)), ..Point::at(x(i), v) });
        }
        if let Some(c) = r.champion {
            champion.push(Point::at(x(i), c));
        }
    }
    let mut references = Vec::new();
    if f.target.is_finite() {
        references.push(Reference { name: format!("target {}", significant(f.target)), y: f.target, colour: PALETTE[2].into(), span: None });
    }
    Chart {
        title: format!("{} per round", f.metric),
        x: Axis::new("round", Scale::Linear { min: -0.5, max: f.rounds.len().max(1) as f64 - 0.5 }).labelled(labels),
        y: Axis::new(format!("{} (95% Wilson interval)", f.metric), Scale::Linear { min: 0.0, max: 1.0 }),
        series: vec![
            Series { name: "champion".into(), colour: PALETTE[0].into(), style: Style::Step, points: champion },
            Series { name: "candidate, pooled over its looks".into(), colour: PALETTE[1].into(), style: Style::Points, points: candidate },
        ],
        references,
    }
}

/// Every e-value path across its round's looks on a log axis, each with that comparison's
/// promotion line `1/alpha_i`; `None` when the rule records none.
pub fn evalue_chart(f: &Facts) -> Option<Chart> {
    let paths: Vec<&RoundRow> = f.rounds.iter().filter(|r| !r.e_values.is_empty()).collect();
    if paths.is_empty() {
        return None;
    }
    let mut series = Vec::new();
    let mut references = Vec::new();
    let mut labels = Vec::new();
    let mut at = 0usize;
    for (k, r) in paths.iter().enumerate() {
        let colour = PALETTE[(k + 1) % PALETTE.len()];
        let last = r.e_values.len() - 1;
        let points = r
            .e_values
            .iter()
            .enumerate()
            .map(|(i, e)| {
                labels.push(((at + i) as f64, format!("{}.{}", r.round, i + 1)));
                Point { label: (i == last).then(|| significant(*e)), tip: Some(format!("round {} look {}: e = {}", r.round, i + 1, significant(*e))), ..Point::at((at + i) as f64, *e) }
            })
            .collect();
        series.push(Series { name: format!("round {} ({})", r.round, r.verdict), colour: colour.into(), style: Style::Line, points });
        if let Some(a) = r.alpha {
            references.push(Reference { name: "1/alpha of its comparison (promotion line)".into(), y: 1.0 / a, colour: "#999".into(), span: Some((at as f64 - 0.4, (at + last) as f64 + 0.4)) });
        }
        at += last + 1;
    }
    let scale = Scale::log_over(paths.iter().flat_map(|r| r.e_values.iter().copied()).chain(references.iter().map(|r| r.y)).chain([1.0]));
    Some(Chart {
        title: "e-value paths across looks".into(),
        x: Axis::new("round.look (each look a fresh block of paired episodes)", Scale::Linear { min: -0.5, max: at as f64 - 0.5 }).labelled(labels),
        y: Axis::new("e-value (log scale)", scale),
        series,
        references,
    })
}

/// Each trained candidate's loss over its training steps (resumed training continues its
/// parent's curve), on a log axis; `None` when no round trained anything.
pub fn loss_chart(f: &Facts) -> Option<Chart> {
    let trained: Vec<&RoundRow> = f.rounds.iter().filter(|r| !r.loss_curve.is_empty()).collect();
    if trained.is_empty() {
        return None;
    }
    let series = trained
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let last = r.loss_curve.len() - 1;
            let points = r.loss_curve.iter().enumerate().map(|(i, &(step, loss))| Point { label: (i == last).then(|| significant(loss)), ..Point::at(step, loss) }).collect();
            Series { name: format!("round {} ({})", r.round, r.class), colour: PALETTE[k % PALETTE.len()].into(), style: Style::Curve, points }
        })
        .collect();
    let steps = trained.iter().flat_map(|r| r.loss_curve.iter().map(|p| p.0));
    Some(Chart {
        title: "training loss of each round's candidate".into(),
        x: Axis::new("training step", Scale::linear_over(steps)),
        y: Axis::new("behaviour-cloning loss (log scale)", Scale::log_over(trained.iter().flat_map(|r| r.loss_curve.iter().map(|p| p.1)))),
        series,
        references: Vec::new(),
    })
}

/// Tasks down, rounds across: each round's candidate success per task over its looks.
fn per_task_table(f: &Facts) -> Option<String> {
    let rounds: Vec<&RoundRow> = f.rounds.iter().filter(|r| !r.per_task.is_empty()).collect();
    if rounds.is_empty() {
        return None;
    }
    let mut tasks = f.tasks.clone();
    for r in &rounds {
        tasks.extend(r.per_task.keys().filter(|t| !f.tasks.contains(t)).cloned());
    }
    tasks.dedup();
    let columns: Vec<String> = rounds.iter().map(|r| format!("{}{}", r.round, if promoted(r) { " ★" } else { "" })).collect();
    let rows: Vec<HeatRow> = tasks.iter().map(|t| (t.clone(), rounds.iter().map(|r| r.per_task.get(t).copied()).collect())).collect();
    Some(heatmap("task \\ round", &columns, &rows, "success rate of the round's candidate over its looks (★: it became the champion):"))
}

fn table(head: &[&str], rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let mut s = String::from("<table><tr>");
    for h in head {
        let _ = write!(s, "<th>{}</th>", esc(h));
    }
    s.push_str("</tr>");
    for r in rows {
        s.push_str("<tr>");
        for c in r {
            // Cells already rendered as HTML start with '<'; everything else is text.
            if c.starts_with('<') {
                let _ = write!(s, "<td>{c}</td>");
            } else {
                let _ = write!(s, "<td>{}</td>", esc(&c));
            }
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>");
    s
}

/// The story in three sentences: where the champion started, where it ended, why the run stopped.
fn lead(f: &Facts) -> String {
    let first = f.rounds.iter().find(|r| r.verdict == "BASELINE");
    let champion = f.champion();
    let promotions = f.rounds.iter().filter(|r| r.verdict == "PROGRESS").count();
    let mut s = format!("{} round(s) on <code>{}</code> ({} task(s)). ", f.rounds.len(), esc(&f.suite), f.tasks.len());
    match (first, champion) {
        (Some(b), Some(c)) if b.round != c.round => {
            let _ = write!(
                s,
                "The baseline read {}; {promotions} gated promotion(s) later the champion is round {} (<code>{}</code>) at {}, {:+.3} over the baseline. ",
                with_interval(b),
                c.round,
                esc(&c.class),
                with_interval(c),
                c.value.zip(b.value).map_or(0.0, |(c, b)| c - b)
            );
        }
        (Some(b), _) => {
            let _ = write!(s, "The baseline read {} and no challenger beat it at the gate, so it is still the champion. ", with_interval(b));
        }
        _ => s.push_str("No baseline was measured. "),
    }
    // What each strategy class did for the champion: the campaign's lesson, class by class.
    let mut classes: std::collections::BTreeMap<&str, (u32, u32)> = std::collections::BTreeMap::new();
    for r in f.rounds.iter().filter(|r| r.verdict != "BASELINE" && !r.verdict.is_empty()) {
        let c = classes.entry(r.class.as_str()).or_default();
        c.0 += 1;
        c.1 += u32::from(r.verdict == "PROGRESS");
    }
    if !classes.is_empty() {
        let learned: Vec<String> = classes.iter().map(|(c, (tried, won))| format!("<code>{}</code> promoted {won} of {tried}", esc(c))).collect();
        let _ = write!(s, "What was learned: {}. ", learned.join(", "));
    }
    match &f.exit {
        Some(x) => {
            let _ = write!(s, "The run ended: <b>{}</b>.", esc(x));
        }
        None => s.push_str("The run has not exited (it is resumable)."),
    }
    s
}

/// Which read decided the exit, and the alpha the campaign spent to get there.
fn ending(f: &Facts) -> String {
    let mut s = String::from("<h2>How the run ended</h2>");
    let decided = match (f.exit_reason.as_deref(), f.acceptance.iter().rev().find(|(v, _)| v == "ACCEPTANCE_PASSED")) {
        (Some("EXIT_TARGET_MET"), Some((_, reading))) => format!("Decided by the exit read {}: a signed host read on episodes no selection used.", esc(reading)),
        (Some(_), _) => format!("Decided by the budget or stagnation rule: {}.", esc(f.exit.as_deref().unwrap_or_default())),
        (None, _) => "Not decided yet: the run is resumable.".into(),
    };
    let _ = write!(
        s,
        "<p>{decided}</p><p>Alpha: {} comparison(s) that could promote spent {} of the campaign's {} (the i-th may spend alpha &times; 6/(&pi;&sup2; i&sup2;), so the whole campaign's chance of any false promotion stays below {}).</p><p>{}</p>",
        f.comparisons,
        significant(f.alpha_spent),
        f.alpha,
        f.alpha,
        esc(&f.episodes_line())
    );
    if !f.acceptance.is_empty() {
        s.push_str("<p>Exit reads (one per champion whose selection reads met the target, on the acceptance holdout or a fresh block, with the exit criterion's bound):</p>");
        s.push_str(&table(&["verdict", "reading"], f.acceptance.iter().map(|(v, d)| vec![v.clone(), d.clone()])));
    }
    s
}

/// The champion: its reading per task, and where its checkpoint is and how to use it.
fn champion(f: &Facts) -> String {
    let Some(c) = f.champion() else {
        return "<h2>Champion</h2><p>None yet.</p>".into();
    };
    let mut s = format!("<h2>Champion: round {} ({})</h2><p>{} {} over its looks", c.round, esc(&c.class), esc(&f.metric), with_interval(c));
    let per_task: Vec<String> = c.per_task.iter().map(|(t, (k, n))| format!("{t} {:.2} ({k}/{n})", *k as f64 / (*n).max(1) as f64)).collect();
    if !per_task.is_empty() {
        let _ = write!(s, "; per task: {}", esc(&per_task.join(", ")));
    }
    s.push_str(".</p>");
    match &c.checkpoint {
        Some(path) => {
            let _ = write!(
                s,
                "<p>Checkpoint: <code>RUN/{p}</code> (content-addressed: its name is its sha256).</p><pre>agentic-robot measure RUN/{p} --run RUN      # the host's own evaluation of it\n# in Python (the backend venv .venv, with host/python on sys.path):\nfrom agentic_backend import checkpoint, policy, suite\narrays, config = checkpoint.load(\"RUN/{p}\")   # weights, normalisation, training config\nact = policy.load(\"RUN/{p}\", suite.of(\"{suite}\"))    # act(task)(state) -&gt; action</pre>",
                suite = esc(&f.suite),
                p = esc(path)
            );
        }
        None => {
            let _ = write!(s, "<p>Candidate artifact <code>{}</code> (this backend writes no checkpoint file).</p>", esc(c.candidate.as_deref().unwrap_or("-")));
        }
    }
    s
}

/// What a round's candidate was made from: `dataset 5 episode(s) per task; 3000 steps, loss 0.00334`.
fn made(r: &RoundRow) -> String {
    let m = &r.made;
    let mut parts = Vec::new();
    if let Some(per_task) = m["dataset"]["episodes_per_task"].as_object() {
        let total: u64 = per_task.values().filter_map(Value::as_u64).sum();
        parts.push(format!("dataset of {total} demo episode(s) ({})", readable(&m["dataset"]["episodes_per_task"])));
    }
    let t = &m["training"];
    if let Some(steps) = t["steps"].as_u64() {
        parts.push(format!("{steps} training steps, loss {}", t["loss"].as_f64().map_or("-".into(), significant)));
    }
    parts.join("; ")
}

/// The rounds table: one readable line per round, the rationale once where it repeats, and the
/// rest folded into each row's details.
fn rounds(f: &Facts) -> String {
    let mut s = String::from("<h2>Rounds</h2>");
    let rationales: std::collections::BTreeSet<&str> = f.rounds.iter().map(|r| r.rationale.as_str()).filter(|r| !r.is_empty()).collect();
    let shared = (rationales.len() == 1 && f.rounds.len() > 1).then(|| rationales.iter().next().copied()).flatten();
    if let Some(r) = shared {
        let _ = write!(s, "<p>Every round's rationale: <i>{}</i></p>", esc(r));
    }
    s.push_str(&table(
        &["round", "class (tool)", "candidate, 95% interval", "looks", "e-value", "verdict", "champion after", "details"],
        f.rounds.iter().map(|r| {
            let mut details = String::new();
            if shared.is_none() && !r.rationale.is_empty() {
                let _ = write!(details, "<p><b>why</b> {}</p>", esc(&r.rationale));
            }
            let summary = round_numbers_in(&r.summary);
            let _ = write!(details, "<p><b>did</b> {}</p>", esc(&summary));
            if !r.params.is_null() {
                let _ = write!(details, "<p><b>params</b> {}</p>", esc(&readable(&r.params)));
            }
            let made = made(r);
            if !made.is_empty() {
                let _ = write!(details, "<p><b>made</b> {}</p>", esc(&made));
            }
            if r.gate.as_object().is_some_and(|g| !g.is_empty()) {
                let _ = write!(details, "<p><b>gate</b> {}</p>", esc(&readable(&r.gate)));
            }
            let _ = write!(details, "<p><b>candidate</b> <code>{}</code>; chosen by {}</p>", esc(r.checkpoint.as_deref().or(r.candidate.as_deref()).unwrap_or("-")), esc(&r.controller_cost()));
            vec![
                r.round.to_string(),
                format!("{} ({})", r.class, if r.tool.is_empty() { "-" } else { &r.tool }),
                with_interval(r),
                r.looks.to_string(),
                r.e_value.map_or("-".into(), significant),
                r.verdict.clone(),
                r.champion.map_or("-".into(), |c| format!("{c:.3}")),
                format!("<details><summary>{}</summary>{details}</details>", if r.summary.is_empty() { "details".into() } else { esc(&shorten(&summary, 48)) }),
            ]
        }),
    ));
    s
}

fn shorten(s: &str, n: usize) -> String {
    if s.chars().count() <= n { s.to_string() } else { format!("{}…", s.chars().take(n).collect::<String>()) }
}

/// The run's housekeeping: tools, skills, calls, shards and where the time went.
fn housekeeping(f: &Facts) -> String {
    let mut s = String::from("<h2>Tool quality</h2>");
    if f.quality.is_empty() {
        s.push_str("<p>No tool was measured directly in this run (every tool stays unvalidated here).</p>");
    } else {
        s.push_str(&table(&["tool", "benchmark", "successes / trials", "measured in round"], f.quality.iter().map(|(t, b, k, n, r)| vec![t.clone(), b.clone(), format!("{k}/{n}"), r.to_string()])));
    }
    s.push_str("<h2>Skill lifecycle</h2>");
    s.push_str(&table(&["skill", "rounds", "improving", "lifecycle"], f.skills.iter().map(|(k, (r, i, l))| vec![k.clone(), r.to_string(), i.to_string(), l.clone()])));
    s.push_str("<h2>Calls per tool</h2>");
    s.push_str(&table(&["tool", "calls", "clean", "failed"], f.calls.iter().map(|(t, (n, ok))| vec![t.clone(), n.to_string(), ok.to_string(), (n - ok).to_string()])));
    if !f.shards.is_empty() {
        let _ = write!(
            s,
            "<h2>Where shards ran</h2><p>Every evaluation is split into shards evaluated at once; a shard counts only once the fence accepts it under its wait ({} partial(s) refused: stale, duplicate or for another evaluation).</p><details><summary>{} shard(s)</summary>",
            f.refused_partials,
            f.shards.len()
        );
        s.push_str(&table(
            &["round", "evaluation", "shard", "attempt", "ran on", "time"],
            f.shards.iter().map(|(r, subject, shard, attempt, on, ms)| vec![r.to_string(), subject.clone(), shard.to_string(), attempt.to_string(), on.clone(), duration(*ms as f64 / 1e3)]),
        ));
        s.push_str("</details>");
    }
    if f.phase_time.is_empty() {
        return s;
    }
    let total: f64 = f.phase_time.values().map(|t| t.1).sum();
    let mut phases: Vec<(&String, &(u64, f64))> = f.phase_time.iter().collect();
    phases.sort_by(|a, b| b.1.1.total_cmp(&a.1.1));
    let _ = write!(s, "<h2>Time per phase</h2><p>{} in all, longest first.</p>", duration(total));
    s.push_str(&table(
        &["phase", "count", "total", "mean", "share"],
        phases.iter().map(|(p, (n, t))| vec![(*p).clone(), n.to_string(), duration(*t), duration(t / *n as f64), format!("{:.0}%", 100.0 * t / total.max(f64::MIN_POSITIVE))]),
    ));
    s
}

/// The self-contained HTML page.
pub fn page(f: &Facts) -> String {
    let mut s = format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; style-src 'unsafe-inline'\"><meta name=\"viewport\" content=\"width=device-width\"><title>agentic-robotics report: {}</title><style>{STYLE}</style></head><body>",
        esc(&f.run_id)
    );
    let _ = write!(
        s,
        "<h1>Run {}</h1><p>Suite <code>{}</code>, metric <code>{}</code>, target {}, gate <code>{}</code> (alpha {}). Objective <code>{}</code>.</p><p class=\"lead\">{}</p>",
        esc(&f.run_id),
        esc(&f.suite),
        esc(&f.metric),
        significant(f.target),
        esc(&f.rule),
        f.alpha,
        esc(&f.objective_digest),
        lead(f)
    );
    s.push_str(&ending(f));
    s.push_str(&champion(f));
    let _ = write!(
        s,
        "<h2>{} per round</h2><p>Each round's candidate, pooled over its looks, with its 95% Wilson interval; the champion holds until a candidate is promoted by the gate.</p>{}",
        esc(&f.metric),
        metric_chart(f).svg()
    );
    if let Some(t) = per_task_table(f) {
        let _ = write!(s, "<h2>Per task</h2>{t}");
    }
    match evalue_chart(f) {
        Some(c) => {
            let _ = write!(
                s,
                "<h2>Evidence: e-values</h2><p>The anytime-valid evidence for each round's candidate over the champion, look by look; promotion needs the e-value to reach that comparison's 1/alpha (dashed), which rises as the campaign spends its alpha.</p>{}",
                c.svg()
            );
        }
        None => s.push_str("<h2>Evidence: e-values</h2><p>This run's gate is not anytime-valid (no e-values recorded).</p>"),
    }
    if let Some(c) = loss_chart(f) {
        let _ = write!(s, "<h2>Training</h2><p>The trainer's behaviour-cloning loss for each round's candidate (a resumed training continues its parent's curve).</p>{}", c.svg());
    }
    s.push_str(&rounds(f));
    s.push_str(&housekeeping(f));
    s.push_str("</body></html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_as_a_person_writes_them() {
        assert_eq!(significant(0.0033393355552107096), "0.003339");
        assert_eq!(significant(12.5), "12.5");
        assert_eq!(significant(3000.0), "3000");
        assert_eq!(significant(0.8), "0.8");
        assert_eq!(readable(&serde_json::json!({"loss": 0.0033393355552107096, "steps": 3000, "tasks": ["reach"], "none": null})), "loss=0.003339, steps=3000, tasks=[reach]");
        assert_eq!(round_numbers_in("trained 3000 steps (loss 0.0008148530614562333), 2.5 s."), "trained 3000 steps (loss 0.0008149), 2.5 s.");
        assert_eq!(round_numbers_in("v1.2.3 at 10.25"), "v1.2.3 at 10.25");
        assert_eq!(duration(0.012), "12 ms");
        assert_eq!(duration(3.44), "3.4 s");
        assert_eq!(duration(125.0), "2 min 5 s");
    }
}
