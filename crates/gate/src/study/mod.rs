//! The operating-characteristics study: Monte-Carlo Type-I error, power and episodes to decision
//! of every promotion rule at the paper's setting, and the winner's-curse (selection) study.
//!
//! # Simulation model
//! A replicate compares a champion with true success probability `p0` (0.565, the pooled rate of
//! the paper's champion) against a challenger with `p1 = p0` (null) or `p1 = p0 + effect`
//! (alternative). Episodes come in looks of `look` paired episodes (100), up to `max_episodes`
//! (1,200) per arm. Episode `i` of a look yields `(x_i, y_i)`, champion and challenger success:
//! - `independent`: independent draws, `x ~ Bernoulli(p0)`, `y ~ Bernoulli(p1)`. This is the
//!   model the paper's fixed-rule figures correspond to, and the default.
//! - `shared`: with probability `rho = 0.55` both arms read one uniform `u` (`x = u < p0`,
//!   `y = u < p1`), otherwise independent uniforms. The marginals stay exactly `p0` and `p1`;
//!   `rho` is calibrated so that re-evaluating one policy flips `2 p (1 - p) (1 - rho) = 22%` of
//!   episodes at `p = 0.565`, the paper's serial-control observation for fixed-seed episodes.
//! - `arm-drift`: `shared`, and in every look each arm's probability drifts independently,
//!   `p_arm,look = clamp(p_arm + N(0, 0.04^2), 0.01, 0.99)` (evaluation-to-evaluation drift that
//!   differs between arms: the paper's arm-specific drift).
//!
//! # Rules
//! - `fixed-ac-1.5`: one look; PROGRESS outright at `delta >= 1.5 w` (Agresti–Caffo).
//! - `fixed-12pt`: one look; `delta >= 0.12`.
//! - `mcnemar-peeking`: McNemar on the cumulative discordant counts after every look, rejecting at
//!   the first `p <= alpha` in the improving direction (invalid under optional stopping: shown
//!   for its inflation). `mcnemar-peeking-2s` counts a significant look in either direction, which
//!   is how the paper's 0.161 reads.
//! - `e-process-agrapa`, `e-process` (design prior), `msprt`: the sequential rules of
//!   `sequential.rs`, checked after every look, rejecting at `E >= 1/alpha`.
//!
//! Type-I is the rejection rate under the null, power under the alternative; episodes to
//! decision are per arm under the alternative (a run that never rejects costs `max_episodes`).
//! Replicates are split in chunks of fixed size, each with its own seeded Xoshiro256++ stream,
//! so the result depends on the seed only, not on the number of threads.

pub mod campaign;

use rand::rngs::Xoshiro256PlusPlus;
use rand::{Rng, RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::sequential::{Rule, State};
use super::{Counts, GateError, agresti_caffo_half_width, check_alpha, mcnemar};

/// The paper's null success rate (its champion's pooled rate over 1,200 episodes).
pub const PAPER_P0: f64 = 0.565;
pub(crate) const RHO_SHARED: f64 = 0.55;
const DRIFT_SD: f64 = 0.04;
pub(crate) const CHUNK: u64 = 2_000;

/// How the two arms' episode outcomes are drawn (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Noise {
    /// Fixed-seed episodes: both arms read one uniform with probability `RHO_SHARED`.
    Shared,
    /// Independent arms (the model the paper's fixed-rule figures correspond to).
    Independent,
    /// `shared`, plus each arm's rate drifting per look independently: the paper's
    /// arm-specific drift.
    ArmDrift,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Config {
    pub replicates: u64,
    pub seed: u64,
    pub noise: Noise,
    pub effect: f64,
    pub p0: f64,
    pub look: u32,
    pub max_episodes: u32,
    pub alpha: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config { replicates: 200_000, seed: 1, noise: Noise::Independent, effect: 0.08, p0: PAPER_P0, look: 100, max_episodes: 1_200, alpha: 0.05 }
    }
}

/// The paper's published figures for a rule (Type-I; power; mean episodes).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Paper {
    pub type1: f64,
    pub power: Option<f64>,
    pub episodes: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RuleResult {
    pub rule: &'static str,
    pub type1: f64,
    /// One Monte-Carlo standard error of `type1`.
    pub type1_se: f64,
    pub power: f64,
    pub power_se: f64,
    pub mean_episodes: f64,
    pub paper: Option<Paper>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub config: Config,
    pub rules: Vec<RuleResult>,
    pub seconds: f64,
}

const N_RULES: usize = 7;
const RULES: [&str; N_RULES] = ["fixed-ac-1.5", "fixed-12pt", "mcnemar-peeking", "mcnemar-peeking-2s", "e-process-agrapa", "e-process", "msprt"];
const SEQUENTIAL: [(usize, Rule); 3] = [(4, Rule::AGRAPA), (5, Rule::E_PROCESS), (6, Rule::MSPRT)];

fn paper(rule: &str) -> Option<Paper> {
    match rule {
        "fixed-ac-1.5" => Some(Paper { type1: 0.002, power: None, episodes: None }),
        "fixed-12pt" => Some(Paper { type1: 0.049, power: Some(0.31), episodes: None }),
        "mcnemar-peeking-2s" => Some(Paper { type1: 0.161, power: None, episodes: None }),
        "e-process" => Some(Paper { type1: 0.003, power: Some(0.61), episodes: Some(920.0) }),
        "msprt" => Some(Paper { type1: 0.007, power: Some(0.86), episodes: Some(700.0) }),
        _ => None,
    }
}

/// Rejections and episode totals per rule over a set of replicates.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    rejected: [u64; N_RULES],
    episodes: [u64; N_RULES],
}

impl Tally {
    fn add(mut self, o: Tally) -> Tally {
        for i in 0..N_RULES {
            self.rejected[i] += o.rejected[i];
            self.episodes[i] += o.episodes[i];
        }
        self
    }
}

/// Runs the study. Errors on a configuration no rule could be evaluated under.
pub fn run(config: &Config) -> Result<Report, GateError> {
    check_alpha(config.alpha)?;
    if config.replicates == 0 || config.look == 0 || config.max_episodes < config.look {
        return Err(GateError::Counts { arm: "study replicates/looks", k: u64::from(config.look), n: config.replicates });
    }
    if !(config.p0 > 0.0 && config.p0 + config.effect < 1.0 && config.effect >= 0.0) {
        return Err(GateError::Counts { arm: "study p0 + effect", k: 0, n: 0 });
    }
    let started = std::time::Instant::now();
    let chunks = config.replicates.div_ceil(CHUNK);
    let max_pairs = u64::from(config.max_episodes);
    let tables = Tables { mcnemar: McNemarTable::new(config.alpha, max_pairs), msprt: SEQUENTIAL.map(|(_, rule)| MsprtTable::new(rule, config.alpha, max_pairs)) };
    let simulate = |effect: f64, stream: u64| {
        (0..chunks)
            .into_par_iter()
            .map(|c| {
                let n = CHUNK.min(config.replicates - c * CHUNK);
                let mut rng = Xoshiro256PlusPlus::seed_from_u64(config.seed ^ (stream << 40) ^ c.wrapping_mul(0x9E37_79B9_7F4A_7C15));
                let mut signs = Vec::with_capacity(config.look as usize);
                (0..n).fold(Tally::default(), |t, _| t.add(replicate(config, &tables, effect, &mut rng, &mut signs)))
            })
            .reduce(Tally::default, Tally::add)
    };
    let null = simulate(0.0, 1);
    let alt = simulate(config.effect, 2);
    let m = config.replicates as f64;
    let se = |p: f64| (p * (1.0 - p) / m).sqrt();
    let rules = RULES
        .iter()
        .enumerate()
        .map(|(i, &rule)| {
            let type1 = null.rejected[i] as f64 / m;
            let power = alt.rejected[i] as f64 / m;
            RuleResult { rule, type1, type1_se: se(type1), power, power_se: se(power), mean_episodes: alt.episodes[i] as f64 / m, paper: paper(rule) }
        })
        .collect();
    Ok(Report { config: config.clone(), rules, seconds: started.elapsed().as_secs_f64() })
}

/// `true` with probability `p`, using one 64-bit draw.
#[inline]
pub(crate) fn below(rng: &mut Xoshiro256PlusPlus, threshold: u64) -> bool {
    rng.next_u64() < threshold
}

pub(crate) fn threshold(p: f64) -> u64 {
    (p.clamp(0.0, 1.0) * 18_446_744_073_709_551_615.0) as u64
}

/// The rules' decisions as lookup tables, built once per study from the same functions the gate
/// uses, so a replicate decides each look in O(1) exactly as `mcnemar` and `State::rejects` would.
struct Tables {
    mcnemar: McNemarTable,
    /// Per sequential rule: for the mixture SPRT, its table; betting rules compare wealth directly.
    msprt: [MsprtTable; 3],
}

/// McNemar at `alpha` by discordant count `n = b + c`: the smallest `|b - c|` that rejects.
struct McNemarTable(Vec<u64>);

impl McNemarTable {
    fn new(alpha: f64, max_n: u64) -> McNemarTable {
        let rejects = |n: u64, d: u64| mcnemar((n - d) / 2, (n + d) / 2).p_value.is_some_and(|p| p <= alpha);
        // For fixed n the p-value falls as |b - c| grows (b + c = n, so d and n share parity).
        McNemarTable((0..=max_n).map(|n| (n % 2..=n).step_by(2).find(|&d| rejects(n, d)).unwrap_or(u64::MAX)).collect())
    }

    fn significant(&self, b: u64, c: u64) -> bool {
        self.0.get((b + c) as usize).is_some_and(|&d| b.abs_diff(c) >= d)
    }
}

/// The mixture SPRT at `alpha` by discordant count `n`: the fewest pairs won by the improving
/// side at which `E >= 1/alpha` (at fixed `n`, `E` grows with `n_plus`). Empty for betting rules.
struct MsprtTable(Vec<u64>);

impl MsprtTable {
    fn new(rule: Rule, alpha: f64, max_n: u64) -> MsprtTable {
        if !matches!(rule, Rule::Msprt { .. }) {
            return MsprtTable(Vec::new());
        }
        let rejects = |k: u64, n: u64| State { n_plus: k, n_minus: n - k, ..State::new(rule) }.rejects(alpha).unwrap_or(false);
        // Binary search for the first k in 0..=n that rejects; n + 1 means none does.
        let first = |n: u64| {
            let (mut lo, mut hi) = (0, n + 1);
            while lo < hi {
                let mid = (lo + hi) / 2;
                if rejects(mid, n) { hi = mid } else { lo = mid + 1 }
            }
            lo
        };
        MsprtTable((0..=max_n).map(first).collect())
    }

    fn rejects(&self, state: &State) -> bool {
        let n = state.n_plus + state.n_minus;
        self.0.get(n as usize).is_some_and(|&k| state.n_plus >= k)
    }
}

/// One paired episode `(champion, challenger)` from a single 64-bit draw: the four outcomes'
/// probabilities under the noise model (with probability `rho` both arms read one uniform,
/// else independent draws), laid out as cumulative thresholds. The same distribution as drawing
/// the sharing coin and the arms separately, at a third of the draws.
pub(crate) struct PairDraw {
    /// Cumulative thresholds of (1, 1), (1, 0), (0, 1); the rest is (0, 0).
    both: u64,
    champion_only: u64,
    challenger_only: u64,
}

impl PairDraw {
    pub(crate) fn new(p0: f64, p1: f64, rho: f64) -> PairDraw {
        let shared = |a: f64, b: f64| rho * a + (1.0 - rho) * b;
        let p11 = shared(p0.min(p1), p0 * p1);
        let p10 = shared((p0 - p1).max(0.0), p0 * (1.0 - p1));
        let p01 = shared((p1 - p0).max(0.0), (1.0 - p0) * p1);
        PairDraw { both: threshold(p11), champion_only: threshold(p11 + p10), challenger_only: threshold(p11 + p10 + p01) }
    }

    /// Branch-free: the outcome is a coin flip per episode, which no branch predictor guesses.
    #[inline]
    pub(crate) fn draw(&self, rng: &mut Xoshiro256PlusPlus) -> (bool, bool) {
        let u = rng.next_u64();
        (u < self.champion_only, (u < self.both) | ((u >= self.champion_only) & (u < self.challenger_only)))
    }
}

fn replicate(c: &Config, tables: &Tables, effect: f64, rng: &mut Xoshiro256PlusPlus, signs: &mut Vec<bool>) -> Tally {
    let mut t = Tally::default();
    let rho = match c.noise {
        Noise::Independent => 0.0,
        Noise::Shared | Noise::ArmDrift => RHO_SHARED,
    };
    let mut states = SEQUENTIAL.map(|(_, rule)| State::new(rule));
    let mut decided = [false; N_RULES];
    let (mut b, mut cc) = (0u64, 0u64);
    let looks = c.max_episodes / c.look;
    let threshold_e = -c.alpha.ln();
    for look in 0..looks {
        let (p0, p1) = match c.noise {
            Noise::ArmDrift => (drift(c.p0, rng), drift(c.p0 + effect, rng)),
            _ => (c.p0, c.p0 + effect),
        };
        let pair = PairDraw::new(p0, p1, rho);
        let (mut k0, mut k1) = (0u64, 0u64);
        // `signs` holds the look's discordant pairs, written without branching on each episode.
        signs.clear();
        signs.resize(c.look as usize, false);
        let mut discordant = 0;
        for _ in 0..c.look {
            let (x, y) = pair.draw(rng);
            k0 += u64::from(x);
            k1 += u64::from(y);
            b += u64::from(x & !y);
            cc += u64::from(y & !x);
            signs[discordant] = y;
            discordant += usize::from(x != y);
        }
        signs.truncate(discordant);
        for (j, (slot, _)) in SEQUENTIAL.iter().enumerate() {
            if !decided[*slot] {
                states[j].push_discordants(signs.iter().copied());
            }
        }
        let episodes = u64::from((look + 1) * c.look);
        if look == 0 {
            let n = u64::from(c.look);
            let delta = (k1 as f64 - k0 as f64) / n as f64;
            let w = agresti_caffo_half_width(Counts { k: k0, n }, Counts { k: k1, n });
            t.rejected[0] += u64::from(delta >= 1.5 * w - 1e-9);
            t.rejected[1] += u64::from(delta >= 0.12 - 1e-9);
            t.episodes[0] += n;
            t.episodes[1] += n;
        }
        let significant = tables.mcnemar.significant(b, cc);
        for (slot, direction_ok) in [(2, cc > b), (3, true)] {
            if !decided[slot] && significant && direction_ok {
                decided[slot] = true;
                t.rejected[slot] += 1;
                t.episodes[slot] += episodes;
            }
        }
        for (j, (slot, rule)) in SEQUENTIAL.iter().enumerate() {
            let rejects = match rule {
                Rule::Msprt { .. } => tables.msprt[j].rejects(&states[j]),
                Rule::EProcess { .. } => states[j].log_e_value() >= threshold_e,
            };
            if !decided[*slot] && rejects {
                decided[*slot] = true;
                t.rejected[*slot] += 1;
                t.episodes[*slot] += episodes;
            }
        }
        // Once every rule that looks again has decided, further looks change nothing.
        if decided[2..].iter().all(|&d| d) {
            break;
        }
    }
    for (episodes, _) in t.episodes.iter_mut().zip(decided).skip(2).filter(|(_, d)| !d) {
        *episodes += u64::from(looks * c.look);
    }
    t
}

fn drift(p: f64, rng: &mut Xoshiro256PlusPlus) -> f64 {
    // Box–Muller from two uniforms.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (p + DRIFT_SD * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()).clamp(0.01, 0.99)
}

/// Winner's curse: `k` candidates of equal true rate `p0`, each read once with `episodes`
/// episodes. Reports the optimism (recorded champion's read minus the truth) of each selection
/// rule and how often it promoted at all (every promotion is false: all candidates are equal).
#[derive(Debug, Clone, Serialize)]
pub struct SelectionRow {
    pub rule: String,
    /// Mean (champion's recorded read - p0), in rate units.
    pub optimism: f64,
    pub optimism_se: f64,
    /// Mean number of (false) promotions per campaign after the first read.
    pub promotions: f64,
    pub paper_optimism: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SelectionReport {
    pub k: u32,
    pub p0: f64,
    pub episodes: u32,
    pub replicates: u64,
    pub seed: u64,
    pub rows: Vec<SelectionRow>,
    pub seconds: f64,
}

/// Runs the selection study: a campaign reads `k` candidates in turn, and a read replaces the
/// champion when it beats the champion's read: by anything (best-of-k, the running maximum), by 8
/// or 12 points (with 100 episodes, 8 or 12 successes), or by 1.5x the Agresti–Caffo half-width.
pub fn selection(k: u32, replicates: u64, seed: u64) -> Result<SelectionReport, GateError> {
    if k < 2 || replicates == 0 {
        return Err(GateError::Counts { arm: "selection k/replicates", k: u64::from(k), n: replicates });
    }
    let (p0, n) = (PAPER_P0, 100u32);
    let started = std::time::Instant::now();
    const RULES: usize = 4;
    let chunks = replicates.div_ceil(CHUNK);
    let sums = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ (3 << 40) ^ c.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let t0 = threshold(p0);
            let mut acc = [[0f64; 3]; RULES]; // sum optimism, sum optimism^2, promotions
            for _ in 0..CHUNK.min(replicates - c * CHUNK) {
                let reads: Vec<u64> = (0..k).map(|_| (0..n).filter(|_| below(&mut rng, t0)).count() as u64).collect();
                let mut outcomes = [(0.0, 0.0); RULES];
                for (rule, out) in outcomes.iter_mut().enumerate() {
                    let mut champ = reads[0];
                    let mut promotions = 0.0;
                    for &r in &reads[1..] {
                        let beats = match rule {
                            0 => r > champ, // best-of-k: the running maximum
                            1 => r >= champ + 8,
                            2 => r >= champ + 12,
                            _ => {
                                let w = agresti_caffo_half_width(Counts { k: champ, n: u64::from(n) }, Counts { k: r, n: u64::from(n) });
                                (r as f64 - champ as f64) / f64::from(n) >= 1.5 * w - 1e-9
                            }
                        };
                        if beats {
                            champ = r;
                            promotions += 1.0;
                        }
                    }
                    *out = (champ as f64 / f64::from(n), promotions);
                }
                for (a, (read, promotions)) in acc.iter_mut().zip(outcomes) {
                    let o = read - p0;
                    a[0] += o;
                    a[1] += o * o;
                    a[2] += promotions;
                }
            }
            acc
        })
        .reduce(
            || [[0f64; 3]; RULES],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    for (u, v) in x.iter_mut().zip(y) {
                        *u += v;
                    }
                }
                a
            },
        );
    let m = replicates as f64;
    let names = [format!("best-of-{k}"), "margin-8pt".into(), "margin-12pt".into(), "margin-ac-1.5".into()];
    let paper = [(k == 27).then_some(0.098), None, (k == 27).then_some(0.052), None];
    let rows = names
        .into_iter()
        .zip(sums)
        .zip(paper)
        .map(|((rule, s), paper_optimism)| {
            let mean = s[0] / m;
            let var = (s[1] / m - mean * mean).max(0.0);
            SelectionRow { rule, optimism: mean, optimism_se: (var / m).sqrt(), promotions: s[2] / m, paper_optimism }
        })
        .collect();
    Ok(SelectionReport { k, p0, episodes: n, replicates, seed, rows, seconds: started.elapsed().as_secs_f64() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(noise: Noise) -> Report {
        run(&Config { replicates: 20_000, seed: 11, noise, ..Config::default() }).unwrap()
    }

    fn rule<'a>(r: &'a Report, name: &str) -> &'a RuleResult {
        r.rules.iter().find(|x| x.rule == name).unwrap()
    }

    #[test]
    fn anytime_valid_rules_hold_alpha_and_peeking_inflates() {
        for noise in [Noise::Independent, Noise::Shared] {
            let r = small(noise);
            for name in ["e-process-agrapa", "e-process", "msprt"] {
                let x = rule(&r, name);
                assert!(x.type1 <= 0.05 + 3.0 * x.type1_se, "{noise:?} {name}: Type-I {} (se {})", x.type1, x.type1_se);
            }
            let peek = rule(&r, "mcnemar-peeking");
            assert!(peek.type1 > 0.08, "{noise:?}: peeking McNemar should inflate, got {}", peek.type1);
        }
    }

    /// Documented limitation: drift that differs between the arms of each look is a real
    /// difference within that look, so no episode-level rule keeps its level.
    #[test]
    fn arm_specific_drift_breaks_episode_level_validity() {
        let r = small(Noise::ArmDrift);
        assert!(rule(&r, "e-process").type1 > 0.05);
        assert!(rule(&r, "mcnemar-peeking").type1 > rule(&r, "e-process").type1);
    }

    #[test]
    fn our_bet_beats_the_papers_mixture_sprt() {
        let r = small(Noise::Independent);
        let ours = rule(&r, "e-process");
        assert!(ours.power > 0.86 - 2.0 * ours.power_se && ours.mean_episodes < 700.0, "{ours:?}");
        assert!(ours.power > rule(&r, "e-process-agrapa").power && ours.power > rule(&r, "msprt").power);
    }

    #[test]
    fn fixed_rules_match_the_papers_figures_under_independent_arms() {
        let r = small(Noise::Independent);
        let ac = rule(&r, "fixed-ac-1.5");
        assert!((ac.type1 - 0.002).abs() < 0.002, "{}", ac.type1);
        let m12 = rule(&r, "fixed-12pt");
        assert!((m12.type1 - 0.049).abs() < 0.01, "{}", m12.type1);
        assert!((m12.power - 0.31).abs() < 0.03, "{}", m12.power);
        assert_eq!(ac.mean_episodes, 100.0);
    }

    #[test]
    fn lookup_tables_decide_exactly_as_the_gate_functions() {
        let alpha = 0.05;
        let m = McNemarTable::new(alpha, 300);
        for b in 0..150 {
            for c in 0..150 {
                assert_eq!(m.significant(b, c), mcnemar(b, c).p_value.is_some_and(|p| p <= alpha), "McNemar b = {b}, c = {c}");
            }
        }
        let t = MsprtTable::new(Rule::MSPRT, alpha, 300);
        for n in 0..=300 {
            for k in 0..=n {
                let s = State { n_plus: k, n_minus: n - k, ..State::new(Rule::MSPRT) };
                assert_eq!(t.rejects(&s), s.rejects(alpha).unwrap(), "mSPRT {k} of {n}");
            }
        }
    }

    #[test]
    fn results_depend_on_the_seed_only() {
        let a = run(&Config { replicates: 3_000, seed: 5, ..Config::default() }).unwrap();
        let b = run(&Config { replicates: 3_000, seed: 5, ..Config::default() }).unwrap();
        assert_eq!(a.rules.iter().map(|r| r.power).collect::<Vec<_>>(), b.rules.iter().map(|r| r.power).collect::<Vec<_>>());
    }

    #[test]
    fn winners_curse_matches_the_paper() {
        let s = selection(27, 20_000, 3).unwrap();
        let best = &s.rows[0];
        assert!((best.optimism - 0.098).abs() < 0.005, "best-of-27 optimism {}", best.optimism);
        let m12 = s.rows.iter().find(|r| r.rule == "margin-12pt").unwrap();
        assert!((m12.optimism - 0.052).abs() < 0.005, "12-point optimism {}", m12.optimism);
    }

    #[test]
    fn bad_configs_are_errors() {
        assert!(run(&Config { alpha: 1.0, ..Config::default() }).is_err());
        assert!(run(&Config { replicates: 0, ..Config::default() }).is_err());
        assert!(run(&Config { effect: 0.5, ..Config::default() }).is_err());
        assert!(selection(1, 10, 1).is_err());
    }
}
