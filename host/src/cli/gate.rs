//! `agentic-robot gate ...`: the gate's formulas on the command line (JSON behind `--json`).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde_json::json;

use agentic_gate::sequential::{Rule, State};
use agentic_gate::study::{self, Noise};
use agentic_gate::{Counts, compare, mcnemar, wilson};
use agentic_measure::{self as measure, EpisodeId, EpisodeOutcome};
use agentic_objective::Comparison;

#[derive(clap::Subcommand, Debug)]
pub enum GateCommand {
    /// Fixed-margin comparison of two success counts.
    Compare {
        /// Champion successes/trials, e.g. 55/100.
        #[arg(long, value_parser = parse_counts)]
        champion: (u64, u64),
        /// Challenger successes/trials.
        #[arg(long, value_parser = parse_counts)]
        challenger: (u64, u64),
        /// The objective's direction: >= or > (higher is better), <= or < (lower is better).
        #[arg(long, default_value = ">=", value_parser = parse_comparison)]
        comparison: Comparison,
        /// Outright-promotion threshold replacing margin x half-width.
        #[arg(long)]
        min_delta: Option<f64>,
        /// Promotion needs a difference above this many Agresti-Caffo half-widths.
        #[arg(long, default_value_t = 1.5)]
        margin: f64,
    },
    /// McNemar's test on discordant counts (b = champion-only, c = challenger-only successes).
    Mcnemar {
        /// Pairs where only the champion succeeded.
        #[arg(long)]
        b: u64,
        /// Pairs where only the challenger succeeded.
        #[arg(long)]
        c: u64,
    },
    /// Wilson score interval of K/N.
    Wilson {
        /// Successes/trials, e.g. 46/100.
        #[arg(value_parser = parse_counts)]
        counts: (u64, u64),
        /// The interval's confidence level, in (0, 1).
        #[arg(long, default_value_t = 0.95)]
        confidence: f64,
    },
    /// Anytime-valid e-value path over paired per-episode outcomes (JSONL, one episode per line).
    Eprocess {
        /// champion.jsonl,challenger.jsonl; episodes pair by (task, seed).
        #[arg(long, value_delimiter = ',', required = true)]
        outcomes: Vec<PathBuf>,
        /// The test's level: it rejects when the e-value reaches 1/alpha.
        #[arg(long, default_value_t = 0.05)]
        alpha: f64,
        /// e-process (betting, design prior), agrapa (betting, no prior), or msprt.
        #[arg(long, default_value = "e-process")]
        rule: String,
        /// Episodes per look (the path has one point per look).
        #[arg(long, default_value_t = 100)]
        look: usize,
        /// The objective's direction: >= or > (higher is better), <= or < (lower is better).
        #[arg(long, default_value = ">=", value_parser = parse_comparison)]
        comparison: Comparison,
    },
    /// Monte-Carlo operating characteristics of every rule at the paper's setting.
    Study(StudyArgs),
}

#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct StudyArgs {
    #[command(subcommand)]
    kind: Option<StudyKind>,
    /// Monte-Carlo replicates (more: tighter estimates, longer run).
    #[arg(long, default_value_t = 200_000)]
    replicates: u64,
    /// The random seed (the same seed reproduces the same figures).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The episode model: independent arms, shared (fixed-seed episodes both arms read alike), or arm-drift (shared, plus per-look drift of each arm).
    #[arg(long, value_enum, default_value = "independent")]
    noise: Noise,
    /// The true improvement of the better challenger, in success-rate points (0.08 = 8 points).
    #[arg(long, default_value_t = 0.08)]
    effect: f64,
    /// The level every rule is held to.
    #[arg(long, default_value_t = 0.05)]
    alpha: f64,
}

#[derive(clap::Subcommand, Debug)]
enum StudyKind {
    /// The engine's own procedure over a campaign: false promotions with equal candidates,
    /// power and episodes by effect and comparison index, optimism, the task trade-off null.
    Campaign {
        /// Monte-Carlo replicates (more: tighter estimates, longer run).
        #[arg(long, default_value_t = 10_000)]
        replicates: u64,
        /// The random seed (the same seed reproduces the same figures).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The episode model: independent arms, shared (fixed-seed episodes both arms read alike), or arm-drift (shared, plus per-look drift of each arm).
        #[arg(long, value_enum, default_value = "independent")]
        noise: Noise,
        /// The campaign's alpha (spent across its comparisons).
        #[arg(long, default_value_t = 0.05)]
        alpha: f64,
        /// Equal challengers per campaign in the false-promotion count.
        #[arg(long, default_value_t = 27, value_parser = clap::value_parser!(u32).range(1..=10_000))]
        candidates: u32,
        /// Paired episodes per look.
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
        look: u32,
        /// Looks a sequential rule may take per challenger (the objective's gate.max_looks).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1000))]
        max_looks: Option<u32>,
    },
    /// The winner's curse: optimism of best-of-k reads and of margin rules at equal true rates.
    Selection {
        /// Candidates read per selection, 2 to 10,000.
        #[arg(long, default_value_t = 27, value_parser = clap::value_parser!(u32).range(2..=10_000))]
        k: u32,
        /// Monte-Carlo replicates (more: tighter estimates, longer run).
        #[arg(long, default_value_t = 200_000)]
        replicates: u64,
        /// The random seed (the same seed reproduces the same figures).
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn parse_counts(s: &str) -> Result<(u64, u64), String> {
    let (k, n) = s.split_once('/').ok_or_else(|| format!("{s:?} is not K/N (e.g. 55/100)"))?;
    let k: u64 = k.trim().parse().map_err(|_| format!("{s:?}: successes {k:?} is not a non-negative integer"))?;
    let n: u64 = n.trim().parse().map_err(|_| format!("{s:?}: trials {n:?} is not a non-negative integer"))?;
    if n == 0 || k > n {
        return Err(format!("{s:?}: expected 0 <= K <= N and N > 0"));
    }
    Ok((k, n))
}

fn parse_comparison(s: &str) -> Result<Comparison, String> {
    serde_json::from_value(json!(s)).map_err(|_| format!("{s:?} is not one of >=, >, <=, <"))
}

fn print(json: bool, value: serde_json::Value, text: impl FnOnce() -> String) {
    if json {
        println!("{value}");
    } else {
        println!("{}", text());
    }
}

/// Runs one gate command; `json` prints the result as one JSON document.
pub fn run(cmd: GateCommand, json: bool) -> Result<i32> {
    match cmd {
        GateCommand::Compare { champion, challenger, comparison, min_delta, margin } => {
            let a = Counts::new("--champion", champion.0, champion.1)?;
            let b = Counts::new("--challenger", challenger.0, challenger.1)?;
            let d = compare(a, b, comparison, margin, min_delta)?;
            print(json, serde_json::to_value(&d)?, || format!("half_width {:.6}  delta {:+.6}  threshold {:.6}  verdict {}", d.half_width, d.delta, d.threshold, d.verdict.as_str()));
        }
        GateCommand::Mcnemar { b, c } => {
            let m = mcnemar(b, c);
            print(json, serde_json::to_value(&m)?, || {
                let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.6}"));
                format!("method {}  statistic {}  p_value {}", serde_json::to_value(m.method).unwrap().as_str().unwrap(), f(m.statistic), f(m.p_value))
            });
        }
        GateCommand::Wilson { counts, confidence } => {
            let (lo, hi) = wilson(Counts::new("K/N", counts.0, counts.1)?, confidence)?;
            print(json, json!({ "lower": lo, "upper": hi, "confidence": confidence }), || format!("lower {lo:.4}  upper {hi:.4}  ({:.0}% Wilson)", confidence * 100.0));
        }
        GateCommand::Eprocess { outcomes, alpha, rule, look, comparison } => eprocess(&outcomes, alpha, &rule, look, comparison, json)?,
        GateCommand::Study(args) => study_cmd(args, json)?,
    }
    Ok(0)
}

fn read_outcomes(path: &PathBuf, expected: Option<&[EpisodeId]>) -> Result<Vec<EpisodeOutcome>> {
    let bytes = std::fs::read(path).with_context(|| format!("--outcomes: cannot read {}", path.display()))?;
    let ids: Vec<EpisodeId> = match expected {
        Some(ids) => ids.to_vec(),
        None => bytes.split(|&b| b == b'\n').filter(|l| !l.iter().all(u8::is_ascii_whitespace)).filter_map(|l| serde_json::from_slice::<EpisodeOutcome>(l).ok().map(|o| o.id())).collect(),
    };
    measure::parse_episodes(&bytes, &ids).with_context(|| format!("--outcomes: {}", path.display()))
}

fn eprocess(paths: &[PathBuf], alpha: f64, rule: &str, look: usize, comparison: Comparison, json: bool) -> Result<()> {
    let rule = match rule {
        "e-process" => Rule::E_PROCESS,
        "agrapa" => Rule::AGRAPA,
        "msprt" => Rule::MSPRT,
        other => bail!("--rule {other:?}: expected e-process, agrapa or msprt"),
    };
    if look == 0 {
        bail!("--look must be at least 1");
    }
    if paths.len() != 2 {
        bail!("--outcomes takes two files, champion.jsonl,challenger.jsonl; got {}", paths.len());
    }
    let champion = read_outcomes(&paths[0], None)?;
    if champion.is_empty() {
        bail!("--outcomes: {} has no episode lines; an e-value needs at least one paired episode", paths[0].display());
    }
    let ids: Vec<EpisodeId> = champion.iter().map(EpisodeOutcome::id).collect();
    let challenger = read_outcomes(&paths[1], Some(&ids))?;
    let a: Vec<bool> = champion.iter().map(|o| o.success).collect();
    let b: Vec<bool> = challenger.iter().map(|o| o.success).collect();
    let mut state = State::new(rule);
    let mut path = Vec::new();
    let mut decision = None;
    for (ca, cb) in a.chunks(look).zip(b.chunks(look)) {
        state.push_look(ca, cb, comparison.sign())?;
        let rejects = state.rejects(alpha)?;
        path.push(json!({ "episodes": state.episodes, "e_value": state.e_value(), "rejects": rejects }));
        if rejects && decision.is_none() {
            decision = Some(state.episodes);
        }
    }
    let verdict = if decision.is_some() { "PROGRESS" } else { "NO_PROGRESS" };
    print(json, json!({ "path": path, "decision": verdict, "rejected_at_episodes": decision, "state": state, "threshold": 1.0 / alpha }), || {
        let mut out: Vec<String> = path.iter().map(|p| format!("episodes {:>6}  e-value {:.4}", p["episodes"], p["e_value"].as_f64().unwrap_or(0.0))).collect();
        out.push(format!("decision {verdict} (threshold 1/alpha = {:.1}{})", 1.0 / alpha, decision.map_or(String::new(), |e| format!(", reached at {e} episodes"))));
        out.join("\n")
    });
    Ok(())
}

fn study_cmd(args: StudyArgs, json: bool) -> Result<()> {
    if let Some(StudyKind::Campaign { replicates, seed, noise, alpha, candidates, look, max_looks }) = args.kind {
        let c = study::campaign::Config { replicates, seed, noise, alpha, candidates, look, max_looks, ..study::campaign::Config::default() };
        let r = study::campaign::run(&c)?;
        print(json, serde_json::to_value(&r)?, || campaign_table(&r));
        return Ok(());
    }
    if let Some(StudyKind::Selection { k, replicates, seed }) = args.kind {
        let r = study::selection(k, replicates, seed)?;
        print(json, serde_json::to_value(&r)?, || {
            let mut out = vec![format!("winner's curse: {k} candidates at true {:.3}, {} episodes each, {} replicates ({:.1} s)", r.p0, r.episodes, r.replicates, r.seconds)];
            out.push(format!("{:<16} {:>18} {:>18} {:>16}", "rule", "optimism (points)", "paper", "false promotions"));
            for row in &r.rows {
                out.push(format!(
                    "{:<16} {:>12.2} ±{:.2} {:>18} {:>16.2}",
                    row.rule,
                    row.optimism * 100.0,
                    row.optimism_se * 100.0,
                    row.paper_optimism.map_or("-".into(), |p| format!("{:+.1}", p * 100.0)),
                    row.promotions
                ));
            }
            out.join("\n")
        });
        return Ok(());
    }
    let config = study::Config { replicates: args.replicates, seed: args.seed, noise: args.noise, effect: args.effect, alpha: args.alpha, ..study::Config::default() };
    let r = study::run(&config)?;
    print(json, serde_json::to_value(&r)?, || {
        let mut out = vec![format!(
            "operating characteristics: p0 {:.3}, effect {:+.3}, {} per look up to {}, alpha {}, noise {}, {} replicates ({:.1} s)",
            config.p0,
            config.effect,
            config.look,
            config.max_episodes,
            config.alpha,
            noise_name(config.noise),
            config.replicates,
            r.seconds
        )];
        out.push(format!("{:<18} {:>16} {:>16} {:>10}   {}", "rule", "Type-I (±se)", "power (±se)", "episodes", "paper (Type-I / power / episodes)"));
        for x in &r.rules {
            let p = x.paper.map_or("-".to_string(), |p| format!("{} / {} / {}", p.type1, p.power.map_or("-".into(), |v| v.to_string()), p.episodes.map_or("-".into(), |v| v.to_string())));
            out.push(format!("{:<18} {:>8.4} ±{:.4} {:>8.4} ±{:.4} {:>10.0}   {p}", x.rule, x.type1, x.type1_se, x.power, x.power_se, x.mean_episodes));
        }
        out.join("\n")
    });
    Ok(())
}

/// The noise model as `--noise` spells it (`arm-drift`), never its Rust name.
fn noise_name(noise: Noise) -> String {
    clap::ValueEnum::to_possible_value(&noise).map_or_else(String::new, |v| v.get_name().to_string())
}

fn campaign_table(r: &study::campaign::Report) -> String {
    let c = &r.config;
    let mut out = vec![format!(
        "campaign study (the engine's Procedure): p0 {:.3}, looks of {} paired episodes, campaign alpha {}, noise {}, {} replicates ({:.1} s)",
        c.p0,
        c.look,
        c.alpha,
        noise_name(c.noise),
        c.replicates,
        r.seconds
    )];
    out.push(format!("{:<10} {:>22} {:>10} {:>22} {:>14} {:>22}", "rule", format!("false promotions/{}", c.candidates), "any", "optimism sel / exit", "episodes (null)", "trade-off Type-I (±se)"));
    for x in &r.rules {
        out.push(format!(
            "{:<10} {:>14.4} ±{:.4} {:>10.4} {:>+10.2} / {:>+8.2} {:>14.0} {:>14.4} ±{:.4}",
            serde_json::to_value(x.rule).unwrap().as_str().unwrap_or("?"),
            x.false_promotions,
            x.false_promotions_se,
            x.any_false_promotion,
            x.optimism_selection * 100.0,
            x.optimism_exit * 100.0,
            x.mean_episodes_null,
            x.trade_off_type1,
            x.trade_off_type1_se
        ));
    }
    out.push(String::new());
    out.push("power (mean paired episodes) by effect and comparison index:".into());
    let indices: Vec<String> = study::campaign::INDICES.iter().map(|i| format!("{:>16}", format!("i={i}"))).collect();
    out.push(format!("{:<10} {:>7} {}", "rule", "effect", indices.join("")));
    for x in &r.rules {
        for effect in study::campaign::EFFECTS {
            let cells: Vec<String> = x.power.iter().filter(|p| p.effect == effect).map(|p| format!("{:>16}", format!("{:.3} ({:.0})", p.power, p.mean_episodes))).collect();
            out.push(format!("{:<10} {:>+7.2} {}", serde_json::to_value(x.rule).unwrap().as_str().unwrap_or("?"), effect, cells.join("")));
        }
    }
    out.join("\n")
}
