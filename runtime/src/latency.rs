//! Latency distributions, as every report of xneck gives them: one HDR histogram shape (1 ns to a
//! minute, 3 significant digits), its percentiles and its complementary CDF for plots.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Longest latency tracked (ns); longer ones are recorded as this.
const HIGHEST_TRACKED_NS: u64 = 60_000_000_000;

/// A nanosecond histogram from 1 ns to a minute at 3 significant digits.
pub fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, HIGHEST_TRACKED_NS, 3).expect("valid HDR bounds and precision")
}

/// Percentiles of one latency distribution (µs, to HDR precision: 3 significant digits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Values recorded (with coordinated-omission correction: including the synthetic ones).
    pub samples: u64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// 99.99th percentile.
    pub p9999_us: f64,
    /// Largest value.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
}

/// A distribution: its percentiles and its complementary CDF for plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distribution {
    /// The percentiles.
    pub percentiles: Percentiles,
    /// (latency µs, fraction of values above it), ascending latency; at most about 300 points
    /// (log-spaced in the fraction), the last one the maximum.
    pub ccdf: Vec<(f64, f64)>,
}

impl Distribution {
    /// The distribution of `h`, or `None` when it is empty.
    pub fn of(h: &Histogram<u64>) -> Option<Self> {
        if h.is_empty() {
            return None;
        }
        let us = |ns: u64| ns as f64 * 1e-3;
        let q = |quantile: f64| us(h.value_at_quantile(quantile));
        let percentiles = Percentiles {
            samples: h.len(),
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            p999_us: q(0.999),
            p9999_us: q(0.9999),
            max_us: us(h.max()),
            mean_us: h.mean() * 1e-3,
        };
        // Fractions above: 1 down to 1/len, 40 points per decade.
        let mut ccdf = Vec::new();
        let floor = 1.0 / h.len() as f64;
        let mut above = 1.0_f64;
        while above >= floor {
            ccdf.push((q(1.0 - above), above));
            above /= 10f64.powf(1.0 / 40.0);
        }
        ccdf.push((us(h.max()), floor));
        Some(Self { percentiles, ccdf })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distribution_of_known_values() {
        let mut h = histogram();
        for v in 1..=10_000u64 {
            h.record(v * 1000).unwrap();
        }
        let d = Distribution::of(&h).unwrap();
        assert_eq!(d.percentiles.samples, 10_000);
        assert!((d.percentiles.p50_us - 5000.0).abs() < 5.0, "{:?}", d.percentiles);
        assert!((d.percentiles.p9999_us - 9999.0).abs() < 10.0, "{:?}", d.percentiles);
        assert!(d.ccdf.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 >= w[1].1));
        assert_eq!(d.ccdf.last().unwrap().1, 1e-4);
        assert!(Distribution::of(&histogram()).is_none());
    }
}
