//! The campaign study: the engine's own decision code, [`Procedure::look`] with campaign-level
//! alpha spending, run on simulated paired looks with known true rates.
//!
//! # What is simulated, and what is the engine's
//! A comparison is what MEASURE does: build `Procedure::new(gate, comparison, index)` for the
//! campaign's `index`-th comparison, then call `look` on fresh blocks of `look` paired episodes
//! until it decides. Only the episodes are simulated (the study's noise models: `independent`,
//! independent arms; `shared`, fixed-seed episodes that both arms read with probability
//! `RHO_SHARED`), and a look's order is a uniform shuffle from the replicate's stream where the
//! engine uses `measure::look_order` (the same distribution, without a hash per swap).
//!
//! # What is reported, per rule
//! - **False promotions**: a campaign of `candidates` (27) challengers, each equal to the
//!   champion (true `p0`): promotions per campaign (every one false) and the share of
//!   campaigns with any. Campaign-level control bounds both by `alpha`.
//! - **Optimism**: the final champion's selection read minus its true rate, and its exit read
//!   (a fresh block) minus its true rate, over the same campaigns.
//! - **Power and episodes**: one challenger `effect` above the champion at comparison index
//!   `i` (1, 2, 5, 10): the share promoted and the mean paired episodes it used. Later indices
//!   get less alpha; this is the price of the guarantee.
//! - **Task trade-off null**: two tasks, the challenger 10 points better on one and 10 worse on
//!   the other (equal mean); task-balanced looks in random order, monitored every look at the
//!   full `alpha`: Type-I with its Monte-Carlo SE.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

use super::{CHUNK, Noise, PAPER_P0, PairDraw, RHO_SHARED, below, threshold};
use crate::config::{Comparison, GateConfig, GateRule};
use crate::procedure::Procedure;
use crate::{GateError, Verdict, check_alpha};

/// The rules the study compares, with the objective's defaults for everything else.
pub const RULES: [GateRule; 3] = [GateRule::Fixed, GateRule::EProcess, GateRule::Msprt];
/// The comparison indices power is reported at.
pub const INDICES: [u64; 4] = [1, 2, 5, 10];
/// The effects power is reported at (rate units).
pub const EFFECTS: [f64; 3] = [0.04, 0.08, 0.12];
/// Half the trade-off: the challenger is this much better on one task and worse on the other.
pub const TRADE_OFF: f64 = 0.10;

#[derive(Debug, Clone, Serialize)]
pub struct Config {
    pub replicates: u64,
    pub seed: u64,
    pub noise: Noise,
    pub p0: f64,
    /// Paired episodes per look (the objective's `episodes`).
    pub look: u32,
    pub alpha: f64,
    pub candidates: u32,
    pub max_looks: Option<u32>,
}

impl Default for Config {
    fn default() -> Self {
        Config { replicates: 10_000, seed: 1, noise: Noise::Independent, p0: PAPER_P0, look: 100, alpha: 0.05, candidates: 27, max_looks: None }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct PowerCell {
    pub effect: f64,
    pub index: u64,
    /// This comparison's share of alpha.
    pub alpha: f64,
    pub power: f64,
    pub power_se: f64,
    /// Mean paired episodes per challenger (each look also re-reads the champion).
    pub mean_episodes: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct RuleRow {
    pub rule: GateRule,
    pub false_promotions: f64,
    pub false_promotions_se: f64,
    pub any_false_promotion: f64,
    /// Final champion's selection read minus its truth; its exit read minus its truth.
    pub optimism_selection: f64,
    pub optimism_exit: f64,
    pub mean_episodes_null: f64,
    pub power: Vec<PowerCell>,
    pub trade_off_type1: f64,
    pub trade_off_type1_se: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub config: Config,
    pub rules: Vec<RuleRow>,
    pub seconds: f64,
}

/// How one arm's episodes are drawn in a look: a rate per task (tasks alternate in equal shares).
struct Arms<'a> {
    champion: &'a [f64],
    challenger: &'a [f64],
}

/// One simulated comparison through the engine's procedure: (verdict, paired episodes,
/// challenger's pooled successes).
fn compare(procedure: &Procedure, arms: &Arms<'_>, c: &Config, rng: &mut Xoshiro256PlusPlus, buf: &mut (Vec<bool>, Vec<bool>)) -> Result<(Verdict, u64, u64), GateError> {
    let mut progress = procedure.start();
    let rho = match c.noise {
        Noise::Independent => 0.0,
        _ => RHO_SHARED,
    };
    let draws: Vec<PairDraw> = arms.champion.iter().zip(arms.challenger).map(|(&p0, &p1)| PairDraw::new(p0, p1, rho)).collect();
    let (champ, chall) = buf;
    let mut successes = 0;
    loop {
        champ.clear();
        chall.clear();
        for i in 0..c.look as usize {
            let (x, y) = draws[i % draws.len()].draw(rng);
            champ.push(x);
            chall.push(y);
        }
        // The committed random order (uniform, as `measure::look_order`); with one task the
        // episodes are exchangeable already, so shuffling would not change the distribution.
        if draws.len() > 1 {
            for i in (1..champ.len()).rev() {
                let j = rng.random_range(0..=i);
                champ.swap(i, j);
                chall.swap(i, j);
            }
        }
        successes += chall.iter().filter(|&&s| s).count() as u64;
        progress = procedure.look(&progress, champ, chall)?;
        if let Some(v) = progress.decision {
            return Ok((v, progress.episodes, successes));
        }
    }
}

fn procedure(rule: GateRule, c: &Config, index: u64) -> Result<Procedure, GateError> {
    Procedure::new(&GateConfig { rule, alpha: c.alpha, max_looks: c.max_looks, ..GateConfig::default() }, Comparison::Ge, index)
}

/// Sums over a chunk of replicates, merged across chunks.
#[derive(Debug, Clone, Default)]
struct Sums {
    promotions: f64,
    promotions_sq: f64,
    any: f64,
    opt_sel: f64,
    opt_exit: f64,
    null_episodes: f64,
    power: Vec<(f64, f64)>,
    trade_off: f64,
}

impl Sums {
    fn add(mut self, o: Sums) -> Sums {
        self.promotions += o.promotions;
        self.promotions_sq += o.promotions_sq;
        self.any += o.any;
        self.opt_sel += o.opt_sel;
        self.opt_exit += o.opt_exit;
        self.null_episodes += o.null_episodes;
        if self.power.is_empty() {
            self.power = o.power;
        } else {
            for (a, b) in self.power.iter_mut().zip(o.power) {
                a.0 += b.0;
                a.1 += b.1;
            }
        }
        self.trade_off += o.trade_off;
        self
    }
}

/// Runs the campaign study. Errors on a configuration no comparison could run under.
pub fn run(c: &Config) -> Result<Report, GateError> {
    check_alpha(c.alpha)?;
    if c.replicates == 0 || c.look == 0 || c.candidates == 0 || c.max_looks == Some(0) {
        return Err(GateError::Counts { arm: "campaign study replicates/look/candidates", k: u64::from(c.look), n: c.replicates });
    }
    let top = c.p0 + EFFECTS[EFFECTS.len() - 1];
    if !(c.p0 - TRADE_OFF > 0.0 && top < 1.0 && c.p0 + TRADE_OFF < 1.0) {
        return Err(GateError::Counts { arm: "campaign study p0", k: 0, n: 0 });
    }
    let started = std::time::Instant::now();
    let mut rows = Vec::new();
    for (r, &rule) in RULES.iter().enumerate() {
        let chunks = c.replicates.div_ceil(CHUNK);
        let sums = (0..chunks)
            .into_par_iter()
            .map(|chunk| -> Result<Sums, GateError> {
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(c.seed ^ ((r as u64 + 7) << 40) ^ chunk.wrapping_mul(0x9E37_79B9_7F4A_7C15));
                let mut buf = (Vec::with_capacity(c.look as usize), Vec::with_capacity(c.look as usize));
                let mut s = Sums { power: vec![(0.0, 0.0); EFFECTS.len() * INDICES.len()], ..Sums::default() };
                let equal = [c.p0];
                let null = Arms { champion: &equal, challenger: &equal };
                for _ in 0..CHUNK.min(c.replicates - chunk * CHUNK) {
                    // 27 equal challengers in turn; the champion's selection read is the pooled
                    // reads of the round that promoted it (the baseline's one block at first).
                    let mut champion_read = (0..c.look).filter(|_| below(&mut rng, threshold(c.p0))).count() as f64 / f64::from(c.look);
                    let mut promotions = 0.0;
                    for index in 1..=u64::from(c.candidates) {
                        let (v, episodes, k) = compare(&procedure(rule, c, index)?, &null, c, &mut rng, &mut buf)?;
                        s.null_episodes += episodes as f64;
                        if v.promotes() {
                            promotions += 1.0;
                            champion_read = k as f64 / episodes as f64;
                        }
                    }
                    let exit_read = (0..c.look).filter(|_| below(&mut rng, threshold(c.p0))).count() as f64 / f64::from(c.look);
                    s.promotions += promotions;
                    s.promotions_sq += promotions * promotions;
                    s.any += f64::from(u8::from(promotions > 0.0));
                    s.opt_sel += champion_read - c.p0;
                    s.opt_exit += exit_read - c.p0;
                    for (e, &effect) in EFFECTS.iter().enumerate() {
                        let better = [c.p0 + effect];
                        for (i, &index) in INDICES.iter().enumerate() {
                            let (v, episodes, _) = compare(&procedure(rule, c, index)?, &Arms { champion: &equal, challenger: &better }, c, &mut rng, &mut buf)?;
                            let cell = &mut s.power[e * INDICES.len() + i];
                            cell.0 += f64::from(u8::from(v == Verdict::Progress));
                            cell.1 += episodes as f64;
                        }
                    }
                    let mut trade = procedure(rule, c, 1)?;
                    trade.alpha = c.alpha;
                    let (v, _, _) = compare(&trade, &Arms { champion: &[c.p0, c.p0], challenger: &[c.p0 + TRADE_OFF, c.p0 - TRADE_OFF] }, c, &mut rng, &mut buf)?;
                    s.trade_off += f64::from(u8::from(v == Verdict::Progress));
                }
                Ok(s)
            })
            .try_reduce(Sums::default, |a, b| Ok(a.add(b)))?;
        let m = c.replicates as f64;
        let rate_se = |p: f64| (p * (1.0 - p) / m).sqrt();
        let mean = sums.promotions / m;
        let power = EFFECTS
            .iter()
            .flat_map(|&effect| INDICES.iter().map(move |&index| (effect, index)))
            .zip(&sums.power)
            .map(|((effect, index), &(promoted, episodes))| {
                let power = promoted / m;
                PowerCell { effect, index, alpha: crate::procedure::spending(c.alpha, index), power, power_se: rate_se(power), mean_episodes: episodes / m }
            })
            .collect();
        let trade = sums.trade_off / m;
        rows.push(RuleRow {
            rule,
            false_promotions: mean,
            false_promotions_se: ((sums.promotions_sq / m - mean * mean).max(0.0) / m).sqrt(),
            any_false_promotion: sums.any / m,
            optimism_selection: sums.opt_sel / m,
            optimism_exit: sums.opt_exit / m,
            mean_episodes_null: sums.null_episodes / (m * f64::from(c.candidates)),
            power,
            trade_off_type1: trade,
            trade_off_type1_se: rate_se(trade),
        });
    }
    Ok(Report { config: c.clone(), rules: rows, seconds: started.elapsed().as_secs_f64() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(r: &Report, rule: GateRule) -> &RuleRow {
        r.rules.iter().find(|x| x.rule == rule).unwrap()
    }

    fn cell(r: &RuleRow, effect: f64, index: u64) -> &PowerCell {
        r.power.iter().find(|c| c.effect == effect && c.index == index).unwrap()
    }

    /// The properties the guarantee promises, at a size the suite can afford.
    #[test]
    fn campaign_level_control_holds_and_the_default_rule_has_power() {
        let r = run(&Config { replicates: 1_000, seed: 3, ..Config::default() }).unwrap();
        for x in &r.rules {
            assert!(x.false_promotions <= 0.05 + 3.0 * x.false_promotions_se, "{:?}: {} false promotions per campaign", x.rule, x.false_promotions);
            assert!(x.trade_off_type1 <= 0.05 + 3.0 * x.trade_off_type1_se, "{:?}: trade-off Type-I {}", x.rule, x.trade_off_type1);
            // Power falls with the comparison index (less alpha) and rises with the effect.
            assert!(cell(x, 0.12, 1).power >= cell(x, 0.12, 10).power && cell(x, 0.12, 1).power >= cell(x, 0.04, 1).power, "{:?}", x.rule);
        }
        let e = row(&r, GateRule::EProcess);
        let first = cell(e, 0.08, 1);
        assert!(first.power >= 0.80 - 3.0 * first.power_se, "e-process at +8 in round 1: {first:?}");
        // The exit read is fresh: no winner's curse in it.
        assert!(e.optimism_exit.abs() < 0.01, "{}", e.optimism_exit);
    }

    #[test]
    fn results_depend_on_the_seed_only() {
        let c = Config { replicates: 200, seed: 9, ..Config::default() };
        let a = run(&c).unwrap();
        let b = run(&c).unwrap();
        assert_eq!(serde_json::to_value(&a.rules).unwrap(), serde_json::to_value(&b.rules).unwrap());
        assert!(run(&Config { candidates: 0, ..c.clone() }).is_err());
        assert!(run(&Config { alpha: 0.0, ..c }).is_err());
    }
}
