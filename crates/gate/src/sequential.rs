//! Anytime-valid sequential rules over paired episode outcomes.
//!
//! Both rules produce an e-process `E_t` for the null "the challenger is no better than the
//! champion" that is a nonnegative supermartingale under every null distribution, so by Ville's
//! inequality `P(sup_t E_t >= 1/alpha) <= alpha`: peeking after every batch and stopping whenever
//! is legitimate. A decision rejects the null when `E_t >= 1/alpha`.
//!
//! The data are paired episodes `(champion success, challenger success)`. Concordant pairs carry
//! no information about the difference, so both rules work on the discordant pairs: `s = +1`
//! when only the improving side succeeded, `s = -1` when only the other did. Under the null,
//! `q = P(s = +1 | discordant) <= 1/2`.
//!
//! - **e-process** (testing by betting): wealth `W_t = prod (1 + lambda_i s_i)` with a predictable
//!   bet `lambda_i in [0, LAMBDA_MAX]` chosen before seeing `s_i`. Each factor is at least
//!   `1 - LAMBDA_MAX > 0`, and `E[1 + lambda s] = 1 + lambda (2q - 1) <= 1` under the null. The
//!   bet is the Kelly fraction `2 q_hat - 1` of a running estimate of `q` (the limit of aGRAPA's
//!   `mu / (sigma^2 + mu^2)` on `d in {-1, 0, 1}`), shrunk toward a design prior: `q_hat =
//!   (n_plus + a) / (n + a + b)`. With `a = b = 0` this is plain aGRAPA. The default design prior
//!   (`a = 58.3, b = 41.7`: `q = 0.583`, the share of discordant pairs a +8-point improvement
//!   over 56.5% wins with independent arms, `0.645 * 0.435 / (0.645 * 0.435 + 0.565 * 0.355)`;
//!   it is 0.654 when both arms share 55% of their episodes' noise) carries the weight of 100
//!   pairs, so the bet stays near the Kelly fraction for the effect the gate is tuned to detect
//!   for the first few looks and follows the data after. The weight was chosen with
//!   `gate study campaign` (power at +8 in a campaign's first comparison: weight 20, 0.847 at
//!   703 episodes; 50, 0.860 at 693; 100, 0.887 at 657). The prior changes only power, never
//!   validity: any predictable bet in `[0, LAMBDA_MAX]` keeps the wealth a test supermartingale.
//! - **msprt** (mixture SPRT): the likelihood ratio of `q` against `q = 1/2`, mixed over a
//!   `Beta(a, b)` prior restricted to `q in [1/2, 1]`: `E_n = 2^n B_[1/2,1](a + n_plus, b + n_minus)
//!   / B_[1/2,1](a, b)`. Each component `prod (2q)^{s+} (2(1-q))^{s-}` has expectation `<= 1`
//!   under any `q0 <= 1/2` when `q >= 1/2`, so the mixture is valid for the composite null.
//!
//! The state is a small serializable record persisted with each measurement; a resumed run
//! continues the same process from it instead of restarting.

use serde::{Deserialize, Serialize};
use statrs::function::beta::ln_beta;

use super::{GateError, check_alpha};

/// The largest bet: every wealth factor stays at least 1 - LAMBDA_MAX = 0.5.
pub const LAMBDA_MAX: f64 = 0.5;

/// Which sequential rule a state belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule", rename_all = "kebab-case")]
pub enum Rule {
    /// Testing by betting with prior pseudo-counts `(a, b)` on `q`.
    EProcess { a: f64, b: f64 },
    /// Mixture SPRT with a `Beta(a, b)` prior on `q`, restricted to `[1/2, 1]`.
    Msprt { a: f64, b: f64 },
}

impl Rule {
    /// The betting e-process with the design prior (the gate's default sequential rule).
    pub const E_PROCESS: Rule = Rule::EProcess { a: 58.3, b: 41.7 };
    /// Plain aGRAPA-style betting, no prior (for comparison in the study).
    pub const AGRAPA: Rule = Rule::EProcess { a: 0.0, b: 0.0 };
    /// The mixture SPRT with a uniform prior over improvements.
    pub const MSPRT: Rule = Rule::Msprt { a: 1.0, b: 1.0 };
}

/// The durable state of one sequential comparison (one champion against one challenger).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    pub rule: Rule,
    /// Paired episodes seen.
    pub episodes: u64,
    /// Batches (looks) folded in.
    pub looks: u64,
    /// Discordant pairs won by the improving side / by the other side.
    pub n_plus: u64,
    pub n_minus: u64,
    /// ln of the betting wealth (e-process only; the mSPRT's value is a function of the counts).
    pub log_wealth: f64,
}

impl State {
    pub fn new(rule: Rule) -> Self {
        State { rule, episodes: 0, looks: 0, n_plus: 0, n_minus: 0, log_wealth: 0.0 }
    }

    /// The current bet (e-process) on the next discordant pair.
    pub fn bet(&self) -> f64 {
        match self.rule {
            Rule::EProcess { a, b } => {
                let n = (self.n_plus + self.n_minus) as f64;
                if n + a + b == 0.0 {
                    return 0.0;
                }
                let q = (self.n_plus as f64 + a) / (n + a + b);
                (2.0 * q - 1.0).clamp(0.0, LAMBDA_MAX)
            }
            Rule::Msprt { .. } => 0.0,
        }
    }

    /// Folds in one discordant pair (`improved` = the improving side won it).
    pub fn push_discordant(&mut self, improved: bool) {
        self.push_discordants([improved]);
    }

    /// Folds in discordant pairs in order. The wealth is the same product of factors as pushing
    /// them one by one, taken with one logarithm per `BATCH` pairs instead of one per pair (each
    /// factor lies in `[0.5, 1.5]`, so a batch's product stays far inside f64's range).
    pub fn push_discordants(&mut self, pairs: impl IntoIterator<Item = bool>) {
        const BATCH: u32 = 256;
        let betting = matches!(self.rule, Rule::EProcess { .. });
        let (mut product, mut pending) = (1.0f64, 0);
        for improved in pairs {
            if betting {
                let lambda = self.bet();
                product *= if improved { 1.0 + lambda } else { 1.0 - lambda };
                pending += 1;
                if pending == BATCH {
                    self.log_wealth += product.ln();
                    (product, pending) = (1.0, 0);
                }
            }
            *if improved { &mut self.n_plus } else { &mut self.n_minus } += 1;
        }
        if pending > 0 {
            self.log_wealth += product.ln();
        }
    }

    /// Folds in one look of paired outcomes, in episode order. `sign` is +1 when larger is
    /// better (success is good), -1 when minimising.
    pub fn push_look(&mut self, champion: &[bool], challenger: &[bool], sign: f64) -> Result<(), GateError> {
        if champion.len() != challenger.len() {
            return Err(GateError::Unpaired { champion: champion.len(), challenger: challenger.len() });
        }
        let up = sign > 0.0;
        self.push_discordants(champion.iter().zip(challenger).filter(|(x, y)| x != y).map(|(&x, &y)| (y && !x) == up));
        self.episodes += champion.len() as u64;
        self.looks += 1;
        Ok(())
    }

    /// ln of the current e-value.
    pub fn log_e_value(&self) -> f64 {
        match self.rule {
            Rule::EProcess { .. } => self.log_wealth,
            Rule::Msprt { a, b } => {
                let n = (self.n_plus + self.n_minus) as f64;
                n * std::f64::consts::LN_2 + ln_upper_half_beta(a + self.n_plus as f64, b + self.n_minus as f64) - ln_upper_half_beta(a, b)
            }
        }
    }

    pub fn e_value(&self) -> f64 {
        self.log_e_value().exp()
    }

    /// Whether the null is rejected at `alpha` (the e-value reached `1/alpha`).
    pub fn rejects(&self, alpha: f64) -> Result<bool, GateError> {
        check_alpha(alpha)?;
        Ok(self.log_e_value() >= -alpha.ln())
    }
}

/// ln of `B_[1/2,1](x, y) = integral over q in [1/2, 1] of q^(x-1) (1-q)^(y-1)`, computed as
/// `B(x, y) * I_{1/2}(y, x)` (the symmetry `1 - I_{1/2}(x, y) = I_{1/2}(y, x)` avoids cancellation).
fn ln_upper_half_beta(x: f64, y: f64) -> f64 {
    ln_beta(x, y) + ln_beta_reg(y, x, 0.5)
}

/// ln of the regularized incomplete beta `I_x(a, b)`, in log space throughout: `I` itself
/// underflows f64 long before its logarithm does (0 of 1,100 discordant pairs gives
/// `I = 2^-1101`), and clamping it to the smallest positive f64 once turned that into an
/// e-value of 5.5e20. Continued fraction (modified Lentz) where it converges fast, else the
/// symmetry `I_x(a, b) = 1 - I_{1-x}(b, a)`.
fn ln_beta_reg(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if x >= 1.0 {
        return 0.0;
    }
    let ln_direct = |a: f64, b: f64, x: f64| a * x.ln() + b * (1.0 - x).ln() - ln_beta(a, b) + beta_continued_fraction(a, b, x).ln() - a.ln();
    if x < (a + 1.0) / (a + b + 2.0) { ln_direct(a, b, x) } else { (-ln_direct(b, a, 1.0 - x).exp()).ln_1p() }
}

/// The continued fraction of `I_x(a, b)` (Numerical Recipes' `betacf`), for `x < (a+1)/(a+b+2)`.
fn beta_continued_fraction(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    const EPS: f64 = 1e-15;
    let nonzero = |v: f64| if v.abs() < TINY { TINY } else { v };
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 / nonzero(1.0 - qab * x / qap);
    let mut h = d;
    for m in 1..100_000 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        let even = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 / nonzero(1.0 + even * d);
        c = nonzero(1.0 + even / c);
        h *= d * c;
        let odd = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 / nonzero(1.0 + odd * d);
        c = nonzero(1.0 + odd / c);
        let step = d * c;
        h *= step;
        if (step - 1.0).abs() < EPS {
            break;
        }
    }
    h
}

/// Bonferroni split for several challengers against one champion in a round: each is tested at
/// `alpha / k`, so the chance of any false promotion is at most `alpha`. This is what the gate
/// uses (promotion is a family-wise decision: one false champion is one too many).
pub fn bonferroni(e_values: &[f64], alpha: f64) -> Result<Vec<bool>, GateError> {
    check_alpha(alpha)?;
    let k = e_values.len() as f64;
    Ok(e_values.iter().map(|&e| e >= k / alpha).collect())
}

/// e-BH (Wang & Ramdas 2022): rejects the `k*` largest e-values, `k* = max { k : e_(k) >= K / (alpha k) }`.
/// Controls the false discovery rate at `alpha` under arbitrary dependence; offered for screening
/// many candidates where a share of false positives is acceptable.
pub fn e_bh(e_values: &[f64], alpha: f64) -> Result<Vec<bool>, GateError> {
    check_alpha(alpha)?;
    let k_total = e_values.len();
    let mut order: Vec<usize> = (0..k_total).collect();
    order.sort_by(|&i, &j| e_values[j].total_cmp(&e_values[i]));
    let k_star = (1..=k_total).rev().find(|&k| e_values[order[k - 1]] >= k_total as f64 / (alpha * k as f64)).unwrap_or(0);
    let mut out = vec![false; k_total];
    for &i in &order[..k_star] {
        out[i] = true;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn betting_wealth_by_hand() {
        // Prior a=12, b=8: first bet 2*0.6-1 = 0.2. Win -> W = 1.2; next q = 13/21, bet 5/21.
        let mut s = State::new(Rule::EProcess { a: 12.0, b: 8.0 });
        assert!((s.bet() - 0.2).abs() < 1e-12);
        s.push_discordant(true);
        assert!((s.e_value() - 1.2).abs() < 1e-12);
        assert!((s.bet() - 5.0 / 21.0).abs() < 1e-12);
        s.push_discordant(false);
        assert!((s.e_value() - 1.2 * (1.0 - 5.0 / 21.0)).abs() < 1e-12);
        // The default prior: first bet 2 * 0.583 - 1 = 0.166; after a win q = 59.3/101.
        let mut d = State::new(Rule::E_PROCESS);
        assert!((d.bet() - 0.166).abs() < 1e-12);
        d.push_discordant(true);
        assert!((d.bet() - (2.0 * 59.3 / 101.0 - 1.0)).abs() < 1e-12);
        // aGRAPA with no data does not bet.
        let mut g = State::new(Rule::AGRAPA);
        g.push_discordant(true);
        assert_eq!(g.e_value(), 1.0);
        assert_eq!(g.bet(), LAMBDA_MAX);
    }

    #[test]
    fn msprt_matches_the_closed_form() {
        // Uniform prior on [1/2, 1]: E = 2^n * int_{1/2}^1 q^k (1-q)^(n-k) dq / (1/2).
        let mut s = State::new(Rule::MSPRT);
        for improved in [true, true, true, false] {
            s.push_discordant(improved);
        }
        // int_{1/2}^1 q^3 (1-q) dq = [q^4/4 - q^5/5]_{1/2}^1 = (1/4 - 1/5) - (1/64 - 1/160) = 0.040625
        let expected = 16.0 * 0.040625 / 0.5;
        assert!((s.e_value() - expected).abs() < 1e-9, "{} vs {expected}", s.e_value());
        assert_eq!(State::new(Rule::MSPRT).e_value(), 1.0);
    }

    /// 0 of 1,100 discordant pairs won: `E = 2^1100 * B_[1/2,1](1, 1101) / B_[1/2,1](1, 1)
    /// = 2^1100 * (2^-1101 / 1101) / (1/2) = 1/1101`. The clamped version said 5.5e20 (PROGRESS).
    #[test]
    fn msprt_stays_exact_where_the_incomplete_beta_underflows() {
        let mut s = State::new(Rule::MSPRT);
        s.n_minus = 1100;
        assert!((s.log_e_value() + 1101f64.ln()).abs() < 1e-9, "{}", s.log_e_value());
        assert!(!s.rejects(0.05).unwrap());
        // And the mirror: 1,100 of 1,100 won, E = 2^1100 * (1 - 2^-1101) / 1101 * 2.
        let mut s = State::new(Rule::MSPRT);
        s.n_plus = 1100;
        let expected = 1101.0 * std::f64::consts::LN_2 - 1101f64.ln();
        assert!((s.log_e_value() - expected).abs() < 1e-9, "{} vs {expected}", s.log_e_value());
    }

    #[test]
    fn log_incomplete_beta_matches_known_values() {
        // I_x(a, 1) = x^a and I_x(1, b) = 1 - (1-x)^b.
        assert!((ln_beta_reg(3.0, 1.0, 0.5) - 3.0 * 0.5f64.ln()).abs() < 1e-12);
        assert!((ln_beta_reg(1.0, 4.0, 0.5) - (1.0 - 0.0625f64).ln()).abs() < 1e-12);
        // I_{1/2}(a, a) = 1/2 by symmetry.
        assert!((ln_beta_reg(7.5, 7.5, 0.5) - 0.5f64.ln()).abs() < 1e-12);
        // Against statrs where it does not underflow.
        for (a, b, x) in [(2.0, 5.0, 0.3), (13.0, 9.0, 0.5), (40.0, 60.0, 0.5), (0.5, 0.5, 0.2)] {
            let reference = statrs::function::beta::beta_reg(a, b, x).ln();
            assert!((ln_beta_reg(a, b, x) - reference).abs() < 1e-10, "I_{x}({a}, {b}): {} vs {reference}", ln_beta_reg(a, b, x));
        }
    }

    #[test]
    fn looks_pair_by_index_and_respect_direction() {
        let champ = [true, false, false, true, true];
        let chall = [true, true, true, false, true];
        let mut up = State::new(Rule::MSPRT);
        up.push_look(&champ, &chall, 1.0).unwrap();
        assert_eq!((up.n_plus, up.n_minus, up.episodes, up.looks), (2, 1, 5, 1));
        let mut down = State::new(Rule::MSPRT);
        down.push_look(&champ, &chall, -1.0).unwrap();
        assert_eq!((down.n_plus, down.n_minus), (1, 2));
        assert_eq!(up.push_look(&champ, &chall[..2], 1.0), Err(GateError::Unpaired { champion: 5, challenger: 2 }));
        assert_eq!(up.rejects(0.0), Err(GateError::Alpha(0.0)));
    }

    #[test]
    fn batched_pairs_give_the_same_wealth_as_pairs_one_by_one() {
        let pairs: Vec<bool> = (0..1000).map(|i| (i * 7919) % 7 < 4).collect();
        let mut one = State::new(Rule::E_PROCESS);
        let mut by_hand = 0.0;
        for &p in &pairs {
            let lambda = one.bet();
            by_hand += if p { 1.0 + lambda } else { 1.0 - lambda }.ln();
            one.push_discordant(p);
        }
        let mut batched = State::new(Rule::E_PROCESS);
        batched.push_discordants(pairs.iter().copied());
        assert_eq!((batched.n_plus, batched.n_minus), (one.n_plus, one.n_minus));
        assert!((batched.log_wealth - by_hand).abs() < 1e-9 && (one.log_wealth - by_hand).abs() < 1e-12, "{} {} {by_hand}", batched.log_wealth, one.log_wealth);
    }

    #[test]
    fn a_resumed_state_continues_the_same_path() {
        let outcomes: Vec<bool> = (0..200).map(|i| (i * 7919) % 5 < 3).collect();
        let mut straight = State::new(Rule::E_PROCESS);
        let mut resumed = State::new(Rule::E_PROCESS);
        for (i, &o) in outcomes.iter().enumerate() {
            straight.push_discordant(o);
            resumed.push_discordant(o);
            if i == 99 {
                let bytes = serde_json::to_vec(&resumed).unwrap();
                resumed = serde_json::from_slice(&bytes).unwrap();
            }
        }
        assert_eq!(straight, resumed);
    }

    #[test]
    fn multiplicity_corrections() {
        assert_eq!(bonferroni(&[45.0, 39.0, 100.0], 0.05).unwrap(), vec![false, false, true]);
        // e-BH, K=4, alpha=0.1: thresholds 40 (k=1), 20, 13.3, 10. Sorted 50, 25, 12, 1 -> k*=2.
        assert_eq!(e_bh(&[12.0, 50.0, 1.0, 25.0], 0.1).unwrap(), vec![false, true, false, true]);
        assert_eq!(e_bh(&[1.0, 2.0], 0.1).unwrap(), vec![false, false]);
    }

    proptest! {
        #[test]
        fn wealth_factors_stay_positive(outcomes in proptest::collection::vec(any::<bool>(), 0..400), a in 0.0f64..20.0, b in 0.0f64..20.0) {
            let mut s = State::new(Rule::EProcess { a, b });
            for o in outcomes {
                let before = s.log_wealth;
                let lambda = s.bet();
                prop_assert!((0.0..=LAMBDA_MAX).contains(&lambda));
                s.push_discordant(o);
                prop_assert!(s.log_wealth.is_finite());
                prop_assert!(s.log_wealth - before >= (1.0 - LAMBDA_MAX).ln() - 1e-12);
            }
            prop_assert!(s.e_value() > 0.0);
        }

        #[test]
        fn msprt_is_finite_and_positive(k in 0u64..600, m in 0u64..600) {
            let mut s = State::new(Rule::MSPRT);
            s.n_plus = k;
            s.n_minus = m;
            prop_assert!(s.log_e_value().is_finite());
        }
    }
}
