//! The gate as campaigns run it, through the engine: real ledgers, fresh blocks, the champion
//! re-read every look, campaign-level alpha spending. A backend with known true rates stands in
//! for the robot so the right answer is known: a class truly 8 points better is promoted in most
//! campaigns, and equal challengers are (almost) never promoted.

use crate::common;

use std::path::Path;

use agentic_engine::fanout::ShardJob;
use agentic_engine::replay::{self, Snapshot};
use agentic_engine::round::{ActOutput, ActionSet, Backend, Controller, Engine, Evaluation, RoundContext, Score};
use agentic_gate::Verdict;
use agentic_ledger::Ledger;
use sha2::{Digest, Sha256};

/// True success rates: the baseline and `equal` at 56.5% (the paper's champion), `better` +8.
fn rate(class: &str) -> f64 {
    match class {
        "better" => 0.645,
        _ => 0.565,
    }
}

/// A backend whose candidate is its class name and round; an episode succeeds when a hash of
/// (campaign seed, candidate, task, seed) falls below the class's rate, so arms are independent
/// and every outcome is a pure function of its inputs (a re-run after a crash reproduces it).
struct KnownRates {
    seed: u64,
}

impl Backend for KnownRates {
    fn act(&mut self, round: u64, _champion: Option<&[u8]>, actions: &ActionSet, _scratch: &Path) -> anyhow::Result<ActOutput> {
        let artifact = format!("{}:{round}", actions.strategy_class).into_bytes();
        Ok(ActOutput { artifact, summary: actions.strategy_class.clone(), measures_tool: None, made: serde_json::Value::Null })
    }

    fn evaluate(&self, job: &ShardJob<'_>) -> anyhow::Result<Evaluation> {
        let (candidate, episodes) = (job.candidate, job.episodes);
        let text = String::from_utf8(candidate.to_vec())?;
        let class = text.split(':').next().unwrap_or_default();
        let mut out = String::new();
        for e in episodes {
            let mut h = Sha256::new();
            h.update(self.seed.to_le_bytes());
            h.update(candidate);
            h.update(e.task.as_bytes());
            h.update(e.seed.to_le_bytes());
            let u = u64::from_le_bytes(h.finalize()[..8].try_into().unwrap()) as f64 / u64::MAX as f64;
            out.push_str(&format!("{{\"task\":\"{}\",\"seed\":{},\"success\":{}}}\n", e.task, e.seed, u < rate(class)));
        }
        Ok(Evaluation { raw: out.into_bytes(), evaluator: agentic_engine::scripted::evaluator_provenance(), ran_on: "test".into() })
    }
}

/// Proposes the baseline, then `class` every round.
struct Fixed(&'static str);

impl Controller for Fixed {
    fn name(&self) -> String {
        "test".into()
    }
    fn analyze(&mut self, ctx: &RoundContext<'_>) -> anyhow::Result<ActionSet> {
        let class = if ctx.state.champion.is_none() { "baseline" } else { self.0 };
        Ok(ActionSet { actions: Vec::new(), strategy_class: class.into(), rationale: "test".into() })
    }
}

/// Runs a campaign of `rounds` rounds proposing `class` after the baseline, with the shipped
/// quick objective's gate (the default e-process, alpha 0.05); returns each round's verdict.
fn campaign(seed: u64, class: &'static str, rounds: u64) -> Vec<Verdict> {
    let dir = tempfile::tempdir().unwrap();
    let obj = common::objective(dir.path(), rounds);
    let text = std::fs::read_to_string(&obj).unwrap().replace("target: 0.8", "target: 0.99");
    std::fs::write(&obj, text).unwrap();
    let (ledger, loaded) = agentic_robotics::campaign::create(&obj, None).unwrap();
    let run = loaded.run_dir.clone();
    let (mut controller, mut backend) = (Fixed(class), KnownRates { seed });
    let mut engine = Engine::start(ledger, loaded, &mut controller, &mut backend).unwrap();
    engine.run(None, |_, _| {}).unwrap();
    drop(engine);
    let ledger = Ledger::open_read_only(&run).unwrap();
    replay::check(&Snapshot::read(&ledger).unwrap()).unwrap_or_else(|v| panic!("seed {seed}: {v}"));
    let mut scores: Vec<(u64, Score)> =
        ledger.receipts().unwrap().into_iter().filter(|r| r.phase == agentic_engine::round::Phase::Score).map(|r| (r.round, serde_json::from_value(r.effect["score"].clone()).unwrap())).collect();
    scores.sort_by_key(|s| s.0);
    scores.into_iter().map(|(_, s)| s.verdict).collect()
}

#[test]
fn a_class_truly_eight_points_better_is_promoted_in_most_campaigns() {
    // In the campaign study the default rule finds +8 in the first comparison with power 0.88.
    let runs = 20;
    let promoted = (0..runs).filter(|&seed| campaign(seed, "better", 2)[1] == Verdict::Progress).count();
    eprintln!("+8 points: promoted in {promoted} of {runs} campaigns");
    assert!(promoted >= 14, "{promoted} of {runs} campaigns promoted the better class");
}

#[test]
fn equal_challengers_are_almost_never_promoted() {
    // Five equal challengers per campaign: the campaign's alpha (0.05) bounds the chance of any
    // false promotion; the study's rate is about 0.01 per campaign.
    let runs = 20;
    let verdicts: Vec<Vec<Verdict>> = (100..100 + runs).map(|seed| campaign(seed, "equal", 6)).collect();
    let false_promotions = verdicts.iter().flat_map(|v| &v[1..]).filter(|v| **v == Verdict::Progress).count();
    eprintln!("equal challengers: {false_promotions} false promotions in {runs} campaigns of 5 comparisons");
    assert!(false_promotions <= 1, "{false_promotions} false promotions in {runs} campaigns: {verdicts:?}");
    assert!(verdicts.iter().all(|v| v[0] == Verdict::Baseline && v.len() == 6));
}
