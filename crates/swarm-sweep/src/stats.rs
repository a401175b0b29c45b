//! Intervals for a sweep's figures: the exact (Clopper–Pearson) interval of a success
//! rate and the distribution-free interval of a median (order statistics), both at 95 %,
//! from `statrs`'s beta and binomial distributions.

use statrs::distribution::{Beta, Binomial, ContinuousCDF, DiscreteCDF};

/// The confidence level of every interval a sweep reports.
pub const LEVEL: f64 = 0.95;

/// The Clopper–Pearson interval of a rate of `successes` out of `n` at [`LEVEL`]: the
/// rates for which what was seen is not in either tail of probability (1 − level) / 2.
/// It covers the true rate at least `level` of the time, whatever the rate (conservative).
/// None for no runs.
pub fn rate_interval(successes: usize, n: usize) -> Option<(f64, f64)> {
    if n == 0 || successes > n {
        return None;
    }
    let tail = (1.0 - LEVEL) / 2.0;
    let (x, n) = (successes as f64, n as f64);
    let low = if successes == 0 {
        0.0
    } else {
        Beta::new(x, n - x + 1.0).ok()?.inverse_cdf(tail)
    };
    let high = if successes as f64 == n {
        1.0
    } else {
        Beta::new(x + 1.0, n - x).ok()?.inverse_cdf(1.0 - tail)
    };
    Some((low, high))
}

/// The distribution-free interval of the median of `values` at [`LEVEL`]: the order
/// statistics x₍ⱼ₎ and x₍ₙ₋ⱼ₊₁₎ with the largest j for which each tail of Binomial(n, ½)
/// below j holds at most (1 − level) / 2 (n = 10: x₍₂₎ to x₍₉₎, 97.9 %). None for fewer
/// than 6 values (no such pair reaches 95 %).
pub fn median_interval(values: &[f64]) -> Option<(f64, f64)> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let tail = (1.0 - LEVEL) / 2.0;
    let b = Binomial::new(0.5, n as u64).ok()?;
    // j: order statistics 1-based; P(B ≤ j − 1) ≤ tail
    let mut j = 0usize;
    while j < n / 2 && b.cdf(j as u64) <= tail {
        j += 1;
    }
    if j == 0 {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    Some((sorted[j - 1], sorted[n - j]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: (f64, f64), b: (f64, f64)) -> bool {
        (a.0 - b.0).abs() < 5e-6 && (a.1 - b.1).abs() < 5e-6
    }

    #[test]
    fn the_rate_interval_is_the_published_clopper_pearson_one() {
        // R: binom.test(x, n)$conf.int
        for (x, n, want) in [
            (5, 10, (0.187_086_1, 0.812_913_9)),
            (0, 10, (0.0, 0.308_497_2)),
            (10, 10, (0.691_502_9, 1.0)),
            (9, 10, (0.554_983_9, 0.997_471_3)),
            (47, 50, (0.834_518_1, 0.987_451_4)),
        ] {
            let got = rate_interval(x, n).unwrap();
            assert!(close(got, want), "{x}/{n}: {got:?} against {want:?}");
        }
        assert_eq!(rate_interval(0, 0), None);
        assert_eq!(rate_interval(3, 2), None);
    }

    #[test]
    fn the_median_interval_takes_the_tabled_order_statistics() {
        let v: Vec<f64> = (1..=20).rev().map(f64::from).collect();
        // n = 10: x(2) to x(9); n = 20: x(6) to x(15); n = 6: x(1) to x(6)
        assert_eq!(median_interval(&v[10..]), Some((2.0, 9.0)));
        assert_eq!(median_interval(&v), Some((6.0, 15.0)));
        assert_eq!(median_interval(&v[14..]), Some((1.0, 6.0)));
        assert_eq!(median_interval(&v[15..]), None, "5 values reach no 95 %");
        assert_eq!(median_interval(&[]), None);
    }

    #[test]
    fn the_rate_interval_covers_the_true_rate_at_least_as_often_as_it_says() {
        // 2 000 draws of 20 runs at each of a few rates, from a fixed generator
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for p in [0.1, 0.5, 0.8, 0.95] {
            let trials = 2000;
            let covered = (0..trials)
                .filter(|_| {
                    let k = (0..20).filter(|_| uniform() < p).count();
                    let (lo, hi) = rate_interval(k, 20).unwrap();
                    lo <= p && p <= hi
                })
                .count();
            let coverage = covered as f64 / trials as f64;
            assert!(coverage >= 0.94, "rate {p}: covered {coverage}");
        }
    }
}
