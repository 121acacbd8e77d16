//! Paired bootstrap confirmation for non-binary metrics (returns, times, distances).
//!
//! Episodes are resampled as pairs, so the per-episode correlation between champion and
//! challenger is kept. The improvement is confirmed only when the whole percentile interval of
//! the mean paired difference lies on the improving side of 0.

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use super::GateError;

/// The fewest resamples the gate accepts.
pub const MIN_RESAMPLES: usize = 10_000;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bootstrap {
    /// Mean of (challenger - champion), sign-adjusted so positive is an improvement.
    pub mean_delta: f64,
    pub lower: f64,
    pub upper: f64,
    pub resamples: usize,
    pub seed: u64,
    /// The interval excludes 0 on the improving side.
    pub confirmed: bool,
}

/// Percentile interval at `confidence` of the mean paired difference over `resamples` seeded
/// resamples. `sign` is +1 when larger is better.
pub fn paired(champion: &[f64], challenger: &[f64], sign: f64, confidence: f64, resamples: usize, seed: u64) -> Result<Bootstrap, GateError> {
    if champion.len() != challenger.len() {
        return Err(GateError::Unpaired { champion: champion.len(), challenger: challenger.len() });
    }
    if champion.is_empty() {
        return Err(GateError::Counts { arm: "paired outcomes", k: 0, n: 0 });
    }
    if !(confidence > 0.0 && confidence < 1.0) {
        return Err(GateError::Confidence(confidence));
    }
    if resamples < MIN_RESAMPLES {
        return Err(GateError::Resamples(resamples));
    }
    let d: Vec<f64> = champion.iter().zip(challenger).map(|(a, b)| sign * (b - a)).collect();
    let n = d.len();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples).map(|_| (0..n).map(|_| d[rng.random_range(0..n)]).sum::<f64>() / n as f64).collect();
    means.sort_by(f64::total_cmp);
    let tail = (1.0 - confidence) / 2.0;
    let at = |q: f64| means[((resamples - 1) as f64 * q).round() as usize];
    let (lower, upper) = (at(tail), at(1.0 - tail));
    Ok(Bootstrap { mean_delta: d.iter().sum::<f64>() / n as f64, lower, upper, resamples, seed, confirmed: lower > 0.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clear_shift_is_confirmed_and_noise_is_not() {
        let champ: Vec<f64> = (0..100).map(|i| (i % 10) as f64).collect();
        let better: Vec<f64> = champ.iter().map(|x| x + 1.0).collect();
        let b = paired(&champ, &better, 1.0, 0.95, MIN_RESAMPLES, 1).unwrap();
        assert_eq!((b.mean_delta, b.lower, b.upper, b.confirmed), (1.0, 1.0, 1.0, true));
        // Differences of +-1 in equal numbers: centred on 0, never confirmed.
        let noisy: Vec<f64> = champ.iter().enumerate().map(|(i, x)| x + if i % 2 == 0 { 1.0 } else { -1.0 }).collect();
        let b = paired(&champ, &noisy, 1.0, 0.95, MIN_RESAMPLES, 1).unwrap();
        assert!(b.lower < 0.0 && b.upper > 0.0 && !b.confirmed, "{b:?}");
        // The standard error of the mean of +-1 over 100 is 0.1: the 95% interval is about +-0.2.
        assert!((b.upper - 0.196).abs() < 0.03, "{b:?}");
        // Minimising reverses the direction.
        assert!(!paired(&champ, &better, -1.0, 0.95, MIN_RESAMPLES, 1).unwrap().confirmed);
    }

    #[test]
    fn seeded_and_checked() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [2.0, 2.0, 5.0, 4.0];
        assert_eq!(paired(&a, &b, 1.0, 0.9, MIN_RESAMPLES, 9), paired(&a, &b, 1.0, 0.9, MIN_RESAMPLES, 9));
        assert_eq!(paired(&a, &b, 1.0, 0.9, 100, 9), Err(GateError::Resamples(100)));
        assert_eq!(paired(&a, &b[..3], 1.0, 0.9, MIN_RESAMPLES, 9), Err(GateError::Unpaired { champion: 4, challenger: 3 }));
        assert_eq!(paired(&a, &b, 1.0, 1.5, MIN_RESAMPLES, 9), Err(GateError::Confidence(1.5)));
    }
}
