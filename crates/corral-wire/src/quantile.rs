//! The one percentile rule every corral figure uses — latency percentiles in summaries and
//! benchmarks, the audit's medians and box plots, the quantiles of a LeRobot export's
//! `stats.json`: linear interpolation between the closest ranks (Hyndman & Fan's definition 7,
//! numpy's default `linear` method). For sorted values `x[0..n]` the `q`-quantile is
//! `x[⌊h⌋] + (h − ⌊h⌋)·(x[⌊h⌋+1] − x[⌊h⌋])` with `h = q·(n − 1)`; `q` is clamped to `[0, 1]`,
//! and an empty sample has none.
//!
//! ```
//! use corral_wire::quantile::quantile_sorted;
//! // np.quantile([1, 2, 3, 4, 10], 0.9) == 7.6
//! let q = quantile_sorted(&[1.0, 2.0, 3.0, 4.0, 10.0], 0.9).unwrap();
//! assert!((q - 7.6).abs() < 1e-12);
//! ```

use std::time::Duration;

/// Where the `q`-quantile of `n` sorted values falls: the lower rank and the fraction of the
/// way to the next one (`None` for no values).
fn position(n: usize, q: f64) -> Option<(usize, usize, f64)> {
    let last = n.checked_sub(1)?;
    // Ranks are far below 2^53, so the conversions are exact; `h` is in [0, last].
    #[allow(
        clippy::cast_precision_loss,
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss
    )]
    {
        let h = q.clamp(0.0, 1.0) * last as f64;
        let below = h.floor() as usize;
        Some((below, (below + 1).min(last), h - below as f64))
    }
}

/// The `q`-quantile (`q` in `[0, 1]`) of values sorted in ascending order; `None` when empty.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let (below, above, fraction) = position(sorted.len(), q)?;
    Some(sorted[below] + (sorted[above] - sorted[below]) * fraction)
}

/// The median of values in any order (the mean of the middle two for an even count); `None`
/// when empty. NaNs sort last (`f64::total_cmp`).
pub fn median(values: &[f64]) -> Option<f64> {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    quantile_sorted(&sorted, 0.5)
}

/// The `q`-quantile of durations sorted in ascending order; `None` when empty.
pub fn duration_quantile(sorted: &[Duration], q: f64) -> Option<Duration> {
    let (below, above, fraction) = position(sorted.len(), q)?;
    Some(sorted[below] + (sorted[above] - sorted[below]).mul_f64(fraction))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0, 10.0];
        assert_eq!(quantile_sorted(&v, 0.5), Some(3.0));
        // np.quantile([1, 2, 3, 4, 10], 0.9) = 4 + 0.6 * 6 = 7.6
        assert!((quantile_sorted(&v, 0.9).unwrap() - 7.6).abs() < 1e-12);
        assert_eq!(quantile_sorted(&v, 0.0), Some(1.0));
        assert_eq!(quantile_sorted(&v, 1.0), Some(10.0));
        assert_eq!(quantile_sorted(&v, 7.0), Some(10.0), "q is clamped");
        assert_eq!(quantile_sorted(&[], 0.5), None);
        assert_eq!(quantile_sorted(&[2.5], 0.99), Some(2.5));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[]), None);
    }

    #[test]
    fn durations_follow_the_same_rule() {
        let v: Vec<Duration> = (1..=100).map(Duration::from_micros).collect();
        // np.quantile(range(1, 101), [0.5, 0.99]) = [50.5, 99.01]
        assert_eq!(
            duration_quantile(&v, 0.5),
            Some(Duration::from_nanos(50_500))
        );
        assert_eq!(
            duration_quantile(&v, 0.99),
            Some(Duration::from_nanos(99_010))
        );
        assert_eq!(duration_quantile(&v, 1.0), Some(Duration::from_micros(100)));
        assert_eq!(
            duration_quantile(&v[..1], 0.99),
            Some(Duration::from_micros(1))
        );
        assert_eq!(duration_quantile(&[], 0.5), None);
    }
}
