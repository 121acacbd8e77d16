//! The promotion gate: the statistics that decide whether a candidate replaces the champion.
//!
//! Everything here is a pure function of counts or paired outcomes, so every verdict can be
//! re-derived from the ledger. Bad inputs (k > n, n = 0, alpha outside (0, 1), unpaired vectors)
//! are errors, never a silent verdict.

pub mod bootstrap;
pub mod config;
pub mod procedure;
pub mod sequential;
pub mod study;

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

use config::Comparison;

/// The z used by the Agresti–Caffo margin (1.96, as in the paper's Table 2 and docs/gate.md).
pub const Z95: f64 = 1.96;

/// Slack for comparing differences of rates against thresholds (far below 1/n for any real n).
const RATE_EPSILON: f64 = 1e-9;

/// What the gate concluded about a candidate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Verdict {
    /// The first measured candidate of a run: it becomes the champion without comparison.
    Baseline,
    Progress,
    /// Inside the margin band: needs a confirmation evaluation on paired episodes.
    Confirm,
    NoProgress,
    Regression,
    /// The measurement or the comparison failed; nothing about the candidate is concluded.
    Error,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Baseline => "BASELINE",
            Verdict::Progress => "PROGRESS",
            Verdict::Confirm => "CONFIRM",
            Verdict::NoProgress => "NO_PROGRESS",
            Verdict::Regression => "REGRESSION",
            Verdict::Error => "ERROR",
        }
    }

    /// Whether the candidate becomes the champion.
    pub fn promotes(self) -> bool {
        matches!(self, Verdict::Baseline | Verdict::Progress)
    }

    /// The stagnation counter after this verdict: reset on promotion, +1 on non-improvement,
    /// untouched by an error.
    pub fn next_stagnation(self, current: u32) -> u32 {
        match self {
            Verdict::Baseline | Verdict::Progress => 0,
            Verdict::Error => current,
            Verdict::Confirm | Verdict::NoProgress | Verdict::Regression => current + 1,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GateError {
    #[error("{arm}: {k} successes out of {n} trials; expected 0 <= k <= n and n > 0")]
    Counts { arm: &'static str, k: u64, n: u64 },
    #[error("alpha = {0}; expected a number in (0, 1)")]
    Alpha(f64),
    #[error("confidence = {0}; expected a number in (0, 1)")]
    Confidence(f64),
    #[error("margin = {0}; expected a positive number")]
    Margin(f64),
    #[error("min_delta = {0}; expected a positive number")]
    MinDelta(f64),
    #[error("paired outcomes have different lengths: champion {champion}, challenger {challenger}")]
    Unpaired { champion: usize, challenger: usize },
    #[error("resamples = {0}; the paired bootstrap needs at least {min}", min = bootstrap::MIN_RESAMPLES)]
    Resamples(usize),
    #[error("the comparison is already decided; a decided challenger takes no further look")]
    Decided,
    #[error("a look needs at least one paired episode")]
    EmptyLook,
}

/// Successes out of trials for one arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub k: u64,
    pub n: u64,
}

impl Counts {
    pub fn new(arm: &'static str, k: u64, n: u64) -> Result<Counts, GateError> {
        if n == 0 || k > n {
            return Err(GateError::Counts { arm, k, n });
        }
        Ok(Counts { k, n })
    }

    pub fn rate(self) -> f64 {
        self.k as f64 / self.n as f64
    }

    /// The Agresti–Caffo adjusted rate (k+1)/(n+2).
    fn adjusted(self) -> f64 {
        (self.k as f64 + 1.0) / (self.n as f64 + 2.0)
    }
}

/// Agresti–Caffo two-sample half-width: `1.96 * sqrt(sum p~(1-p~)/(n+2))` with `p~ = (k+1)/(n+2)`.
pub fn agresti_caffo_half_width(a: Counts, b: Counts) -> f64 {
    let term = |c: Counts| {
        let p = c.adjusted();
        p * (1.0 - p) / (c.n as f64 + 2.0)
    };
    Z95 * (term(a) + term(b)).sqrt()
}

/// The outcome of the fixed-margin comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarginDecision {
    pub half_width: f64,
    /// Improvement in the objective's direction (challenger - champion, sign-reversed when minimising).
    pub delta: f64,
    pub threshold: f64,
    pub verdict: Verdict,
}

/// Fixed-margin rule: PROGRESS at `delta >= threshold` where the threshold is `min_delta` if given,
/// else `margin * w`; REGRESSION at `delta <= -threshold`; CONFIRM for `0 < delta < threshold`;
/// NO_PROGRESS otherwise.
pub fn compare(champion: Counts, challenger: Counts, comparison: Comparison, margin: f64, min_delta: Option<f64>) -> Result<MarginDecision, GateError> {
    if !(margin > 0.0 && margin.is_finite()) {
        return Err(GateError::Margin(margin));
    }
    if let Some(d) = min_delta
        && !(d > 0.0 && d.is_finite())
    {
        return Err(GateError::MinDelta(d));
    }
    let half_width = agresti_caffo_half_width(champion, challenger);
    let delta = comparison.sign() * (challenger.rate() - champion.rate());
    let threshold = min_delta.unwrap_or(margin * half_width);
    // Rates are ratios of integers, so a delta that equals the threshold in exact arithmetic may
    // land a few ulps below it in f64 (0.63 - 0.55 < 0.08); compare with that slack.
    let verdict = if delta >= threshold - RATE_EPSILON {
        Verdict::Progress
    } else if delta <= -threshold + RATE_EPSILON {
        Verdict::Regression
    } else if delta > 0.0 {
        Verdict::Confirm
    } else {
        Verdict::NoProgress
    };
    Ok(MarginDecision { half_width, delta, threshold, verdict })
}

/// How McNemar's test was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum McNemarMethod {
    /// Fewer than 6 discordant pairs: no test is run.
    Inconclusive,
    /// Exact two-sided binomial (b + c < 25).
    Exact,
    /// Chi-square with continuity correction (b + c >= 25).
    Chi2,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct McNemar {
    pub method: McNemarMethod,
    /// The chi-square statistic (chi2), or the smaller discordant count (exact); absent when inconclusive.
    pub statistic: Option<f64>,
    pub p_value: Option<f64>,
}

/// McNemar's test on discordant counts: `b` = champion-only successes, `c` = challenger-only.
pub fn mcnemar(b: u64, c: u64) -> McNemar {
    // u128: `b + c` of two u64 counts cannot overflow (a u64 sum silently wrapped to a tiny n).
    let n = u128::from(b) + u128::from(c);
    if n < 6 {
        return McNemar { method: McNemarMethod::Inconclusive, statistic: None, p_value: None };
    }
    if n < 25 {
        let tail = binomial_half_cdf(b.min(c), n as u64);
        return McNemar { method: McNemarMethod::Exact, statistic: Some(b.min(c) as f64), p_value: Some((2.0 * tail).min(1.0)) };
    }
    let diff = b.abs_diff(c) as f64 - 1.0;
    let stat = diff.max(0.0).powi(2) / n as f64;
    let chi = ChiSquared::new(1.0).expect("1 degree of freedom");
    McNemar { method: McNemarMethod::Chi2, statistic: Some(stat), p_value: Some(chi.sf(stat)) }
}

/// P(X <= k) for X ~ Binomial(n, 1/2), summed exactly in f64 (n < 1030 keeps 2^-n representable).
fn binomial_half_cdf(k: u64, n: u64) -> f64 {
    let mut term = 0.5f64.powi(n as i32); // C(n, 0) / 2^n
    let mut sum = term;
    for i in 1..=k {
        term *= (n - i + 1) as f64 / i as f64;
        sum += term;
    }
    sum.min(1.0)
}

/// Discordant counts of paired binary outcomes: (b = champion-only, c = challenger-only).
pub fn discordant(champion: &[bool], challenger: &[bool]) -> Result<(u64, u64), GateError> {
    if champion.len() != challenger.len() {
        return Err(GateError::Unpaired { champion: champion.len(), challenger: challenger.len() });
    }
    Ok(champion.iter().zip(challenger).fold((0, 0), |(b, c), (&x, &y)| (b + u64::from(x && !y), c + u64::from(!x && y))))
}

/// Resolves a CONFIRM on paired episodes: PROGRESS only if McNemar rejects at `alpha` in the
/// improving direction; without paired outcomes it is NO_PROGRESS, never PROGRESS.
pub fn confirm(champion: Option<&[bool]>, challenger: Option<&[bool]>, comparison: Comparison, alpha: f64) -> Result<(Verdict, Option<McNemar>), GateError> {
    check_alpha(alpha)?;
    let (Some(champ), Some(chall)) = (champion, challenger) else {
        return Ok((Verdict::NoProgress, None));
    };
    let (b, c) = discordant(champ, chall)?;
    // For a minimising objective "success" is the bad outcome, so the improving side swaps.
    let (worse, better) = if comparison.sign() > 0.0 { (b, c) } else { (c, b) };
    let test = mcnemar(worse, better);
    let verdict = match test.p_value {
        Some(p) if p <= alpha && better > worse => Verdict::Progress,
        _ => Verdict::NoProgress,
    };
    Ok((verdict, Some(test)))
}

pub fn check_alpha(alpha: f64) -> Result<(), GateError> {
    if alpha > 0.0 && alpha < 1.0 { Ok(()) } else { Err(GateError::Alpha(alpha)) }
}

/// Two-sided standard-normal quantile for a confidence level (0.95 -> 1.959964).
pub fn z_for(confidence: f64) -> Result<f64, GateError> {
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(GateError::Confidence(confidence));
    }
    let normal = Normal::standard();
    Ok(normal.inverse_cdf(1.0 - (1.0 - confidence) / 2.0))
}

/// Wilson score interval (lower, upper) for k/n at a confidence level.
pub fn wilson(c: Counts, confidence: f64) -> Result<(f64, f64), GateError> {
    let z = z_for(confidence)?;
    let n = c.n as f64;
    let p = c.rate();
    let z2 = z * z;
    let centre = p + z2 / (2.0 * n);
    let spread = z * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    let denom = 1.0 + z2 / n;
    Ok((((centre - spread) / denom).max(0.0), ((centre + spread) / denom).min(1.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(k: u64, n: u64) -> Counts {
        Counts::new("test", k, n).unwrap()
    }
    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b}");
    }

    #[test]
    fn agresti_caffo_matches_the_paper() {
        let r = compare(c(55, 100), c(63, 100), Comparison::Ge, 1.5, None).unwrap();
        close(r.half_width, 0.134644, 5e-7);
        close(r.threshold, 0.201966, 5e-7);
        close(r.delta, 0.08, 1e-12);
        assert_eq!(r.verdict, Verdict::Confirm);
        let r = compare(c(55, 100), c(75, 100), Comparison::Ge, 1.5, None).unwrap();
        close(r.half_width, 0.128368, 5e-7);
        assert_eq!(r.verdict, Verdict::Progress);
    }

    #[test]
    fn min_delta_and_direction() {
        let r = compare(c(55, 100), c(63, 100), Comparison::Ge, 1.5, Some(0.08)).unwrap();
        assert_eq!(r.verdict, Verdict::Progress);
        // Minimising: a higher rate is worse.
        let r = compare(c(55, 100), c(75, 100), Comparison::Le, 1.5, None).unwrap();
        assert_eq!(r.verdict, Verdict::Regression);
        close(r.delta, -0.20, 1e-12);
        let r = compare(c(55, 100), c(50, 100), Comparison::Ge, 1.5, None).unwrap();
        assert_eq!(r.verdict, Verdict::NoProgress);
        assert_eq!(compare(c(1, 2), c(1, 2), Comparison::Ge, 0.0, None), Err(GateError::Margin(0.0)));
        assert_eq!(compare(c(1, 2), c(1, 2), Comparison::Ge, 1.5, Some(-1.0)), Err(GateError::MinDelta(-1.0)));
    }

    #[test]
    fn mcnemar_matches_known_values() {
        let m = mcnemar(3, 15);
        assert_eq!(m.method, McNemarMethod::Exact);
        close(m.p_value.unwrap(), 0.007538, 5e-7);
        // Exact tail by hand: (1 + 18 + 153 + 816) / 2^18, doubled.
        close(m.p_value.unwrap(), 2.0 * 988.0 / 262144.0, 1e-15);
        let m = mcnemar(10, 25);
        assert_eq!(m.method, McNemarMethod::Chi2);
        close(m.statistic.unwrap(), 5.6, 1e-12);
        close(m.p_value.unwrap(), 0.01796, 5e-6);
        assert_eq!(mcnemar(2, 3).method, McNemarMethod::Inconclusive);
        assert_eq!(mcnemar(12, 12).p_value, Some(1.0));
    }

    /// `b + c` used to wrap around in u64: 2^64 - 4 and 10 summed to 5 and read "inconclusive"
    /// or p = 1.0. The chi-square on these counts is astronomically significant.
    #[test]
    fn mcnemar_does_not_overflow_on_huge_counts() {
        let m = mcnemar(u64::MAX - 3, 10);
        assert_eq!(m.method, McNemarMethod::Chi2);
        assert!(m.p_value.unwrap() < 1e-300, "{m:?}");
        let m = mcnemar(u64::MAX, u64::MAX);
        assert_eq!(m.p_value, Some(1.0));
    }

    #[test]
    fn wilson_matches_known_values() {
        close(wilson(c(2, 2), 0.95).unwrap().0, 0.3424, 5e-5);
        close(wilson(c(46, 100), 0.95).unwrap().0, 0.3656, 5e-5);
        assert!(wilson(c(46, 100), 0.95).unwrap().0 < wilson(c(2, 2), 0.95).unwrap().1);
        assert_eq!(wilson(c(1, 2), 1.0), Err(GateError::Confidence(1.0)));
    }

    #[test]
    fn bad_counts_and_alpha_are_errors() {
        assert_eq!(Counts::new("champion", 5, 4), Err(GateError::Counts { arm: "champion", k: 5, n: 4 }));
        assert!(Counts::new("champion", 0, 0).is_err());
        assert_eq!(check_alpha(0.0), Err(GateError::Alpha(0.0)));
        assert_eq!(check_alpha(1.0), Err(GateError::Alpha(1.0)));
        assert_eq!(discordant(&[true], &[true, false]), Err(GateError::Unpaired { champion: 1, challenger: 2 }));
    }

    #[test]
    fn confirmation_needs_paired_evidence_in_the_improving_direction() {
        let champ: Vec<bool> = (0..40).map(|i| i < 10).collect();
        let chall: Vec<bool> = (0..40).map(|i| i < 25).collect(); // b = 0, c = 15
        assert_eq!(confirm(Some(&champ), Some(&chall), Comparison::Ge, 0.05).unwrap().0, Verdict::Progress);
        assert_eq!(confirm(Some(&chall), Some(&champ), Comparison::Ge, 0.05).unwrap().0, Verdict::NoProgress);
        assert_eq!(confirm(Some(&chall), Some(&champ), Comparison::Le, 0.05).unwrap().0, Verdict::Progress);
        assert_eq!(confirm(None, Some(&chall), Comparison::Ge, 0.05).unwrap(), (Verdict::NoProgress, None));
    }

    proptest::proptest! {
        #[test]
        fn wilson_brackets_the_point_estimate(n in 1u64..2000, frac in 0.0f64..=1.0, conf in 0.5f64..0.999) {
            let k = ((n as f64) * frac).floor() as u64;
            let (lo, hi) = wilson(c(k, n), conf).unwrap();
            let p = k as f64 / n as f64;
            proptest::prop_assert!(lo <= p + 1e-12 && p <= hi + 1e-12 && (0.0..=1.0).contains(&lo) && hi <= 1.0);
        }

        #[test]
        fn half_width_shrinks_with_more_episodes_at_the_same_rate(k in 0u64..=50, m in 2u64..10) {
            let small = agresti_caffo_half_width(c(k, 50), c(k, 50));
            let big = agresti_caffo_half_width(c(k * m, 50 * m), c(k * m, 50 * m));
            proptest::prop_assert!(big < small);
        }
    }

    #[test]
    fn stagnation_counter_rules() {
        assert_eq!(Verdict::NoProgress.next_stagnation(1), 2);
        assert_eq!(Verdict::Progress.next_stagnation(5), 0);
        assert_eq!(Verdict::Error.next_stagnation(3), 3);
    }
}
