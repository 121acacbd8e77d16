//! `agentic-robot compare RUN RUN...`: champions side by side, their curves overlaid in an HTML
//! page, and McNemar's paired test where two champions were read on the same episodes.

use std::path::PathBuf;

use anyhow::{Context, Result};
use serde_json::json;

use agentic_engine::report::compare::{self, champion_figure, name, paired_figure};

#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// The run folders to compare (two or more, in the order to show them).
    #[arg(value_name = "RUN")]
    runs: Vec<PathBuf>,
    /// A run folder to compare, as a flag (repeatable; added after the first arguments).
    #[arg(long = "run", value_name = "RUN")]
    run_flags: Vec<PathBuf>,
    /// Where to write compare.html (default: the current folder).
    #[arg(long, default_value = ".")]
    out: PathBuf,
}

pub fn run(args: &CompareArgs, json: bool) -> Result<i32> {
    let runs: Vec<PathBuf> = args.runs.iter().chain(&args.run_flags).cloned().collect();
    if runs.len() < 2 {
        return Err(super::BadInput(format!("compare: give two or more runs (RUN RUN... or --run RUN --run RUN), got {}", runs.len())).into());
    }
    let c = compare::compare(&runs)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("--out {}: cannot make the folder", args.out.display()))?;
    let page = args.out.join("compare.html");
    agentic_core::artifacts::write_atomic(&page, compare::page(&c).as_bytes()).with_context(|| format!("--out {}: cannot write {}", args.out.display(), page.display()))?;
    if json {
        let paired: Vec<_> = c.paired.iter().map(|p| json!({ "a": c.runs[p.a].dir, "b": c.runs[p.b].dir, "detail": p })).collect();
        let unpaired: Vec<_> = c.unpaired.iter().map(|(a, b, why)| json!({ "a": c.runs[*a].dir, "b": c.runs[*b].dir, "why": why })).collect();
        println!("{}", serde_json::to_string_pretty(&json!({ "ok": true, "runs": c.runs, "paired": paired, "unpaired": unpaired, "page": page }))?);
        return Ok(super::code::OK);
    }
    println!("{:<24} {:<8} {:<40} ended", "run", "rounds", "champion (95% Wilson)");
    for r in &c.runs {
        let champion = format!("round {} {}", r.champion_round.map_or("-".into(), |x| x.to_string()), champion_figure(r));
        println!("{:<24} {:<8} {:<40} {}", name(r), r.rounds, champion, r.exit.as_deref().unwrap_or("not exited"));
    }
    for p in &c.paired {
        println!("paired: {}", paired_figure(&c, p));
    }
    for (a, b, why) in &c.unpaired {
        println!("unpaired: {} and {}: {why} (compare their intervals)", name(&c.runs[*a]), name(&c.runs[*b]));
    }
    println!("{}", page.display());
    Ok(super::code::OK)
}
