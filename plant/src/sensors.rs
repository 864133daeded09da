//! What the arm's sensors do to what they measure, seeded and deterministic: encoders that round
//! each joint angle to the nearest count, and white Gaussian noise on the recorded tensions.
//!
//! The rounding is a function of the true angle: while the arm rests its error is a constant
//! bias (uniform within ±½ count over equilibria), not white noise. Where the encoder's zero
//! falls between two counts (its phase) is a setting, so a study can draw it like any other
//! unknown of a real sensor. Nothing here allocates per
//! call.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use xneck_common::{JointVector, TendonVector};

/// Most encoder counts per revolution: 2³⁰ (a 30-bit encoder).
pub const MAX_COUNTS_PER_REV: u32 = 1 << 30;
/// Largest tension noise (N).
pub const MAX_TENSION_NOISE_N: f64 = 1_000.0;

/// The sensors of a simulated arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Encoder counts per revolution of each joint angle α; 0 = exact angles. Default 0.
    pub encoder_counts_per_rev: u32,
    /// σ of the white Gaussian noise on the recorded tensions (N), ≥ 0; 0 = exact. Default 0.
    pub tension_noise_n: f64,
    /// Where the encoder's count boundaries lie relative to α = 0, in counts within [−½, ½]: it reads
    /// round(α/q + phase) − phase counts. A mounted encoder's zero is a whole count away from the
    /// joint's true zero plus such a fraction. Default 0 (a count centred on α = 0).
    pub encoder_phase_counts: f64,
    /// Seed of the tension noise. Default 0.
    pub seed: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self { encoder_counts_per_rev: 0, tension_noise_n: 0.0, encoder_phase_counts: 0.0, seed: 0 }
    }
}

/// A sensor setting that breaks its rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid sensor setting `{field}`: {rule} (got {value})")]
pub struct SensorConfigError {
    /// Field name in the experiment file.
    pub field: &'static str,
    /// The rule.
    pub rule: &'static str,
    /// Offending value.
    pub value: f64,
}

impl SensorConfig {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<(), SensorConfigError> {
        if self.encoder_counts_per_rev > MAX_COUNTS_PER_REV {
            return Err(SensorConfigError {
                field: "encoder_counts_per_rev",
                rule: "must be at most 2^30",
                value: f64::from(self.encoder_counts_per_rev),
            });
        }
        if !(self.tension_noise_n.is_finite() && (0.0..=MAX_TENSION_NOISE_N).contains(&self.tension_noise_n))
        {
            return Err(SensorConfigError {
                field: "tension_noise_n",
                rule: "must be finite, >= 0 and at most 1000",
                value: self.tension_noise_n,
            });
        }
        if !(-0.5..=0.5).contains(&self.encoder_phase_counts) {
            return Err(SensorConfigError {
                field: "encoder_phase_counts",
                rule: "must lie within [-0.5, 0.5] counts",
                value: self.encoder_phase_counts,
            });
        }
        Ok(())
    }

    /// The angle of one encoder count (rad), `None` for exact angles.
    pub fn count_rad(&self) -> Option<f64> {
        (self.encoder_counts_per_rev > 0).then(|| TAU / f64::from(self.encoder_counts_per_rev))
    }
}

/// The sensors: a validated [`SensorConfig`] and the noise generator's state.
#[derive(Debug, Clone)]
pub struct Sensors {
    count_rad: Option<f64>,
    phase_counts: f64,
    tension_noise_n: f64,
    rng: Xoshiro256PlusPlus,
}

impl Sensors {
    /// Sensors after validating `config`.
    pub fn new(config: &SensorConfig) -> Result<Self, SensorConfigError> {
        config.validate()?;
        Ok(Self {
            count_rad: config.count_rad(),
            phase_counts: config.encoder_phase_counts,
            tension_noise_n: config.tension_noise_n,
            rng: Xoshiro256PlusPlus::seed_from_u64(config.seed),
        })
    }

    /// The encoders' reading of `true_alpha`: each angle rounded to the nearest count.
    pub fn alpha<const N: usize>(&self, true_alpha: &JointVector<N>) -> JointVector<N> {
        match self.count_rad {
            Some(q) => true_alpha.map(|a| ((a / q + self.phase_counts).round() - self.phase_counts) * q),
            None => *true_alpha,
        }
    }

    /// The recorded tensions: `applied` plus the noise (one draw per tendon and call).
    pub fn tensions(&mut self, applied: &TendonVector) -> TendonVector {
        if self.tension_noise_n == 0.0 {
            return *applied;
        }
        let mut noise = || -> f64 { StandardNormal.sample(&mut self.rng) };
        let (left, right) = (noise(), noise());
        applied + TendonVector::new(left, right) * self.tension_noise_n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensors(counts: u32, noise_n: f64, seed: u64) -> Sensors {
        Sensors::new(&SensorConfig {
            encoder_counts_per_rev: counts,
            tension_noise_n: noise_n,
            seed,
            ..SensorConfig::default()
        })
        .unwrap()
    }

    #[test]
    fn encoders_round_to_the_nearest_count() {
        let s = sensors(4096, 0.0, 0);
        let q = TAU / 4096.0;
        for i in 0..2000 {
            let a = JointVector::<3>::new(-0.9 + 1e-3 * i as f64, 0.3 * (i as f64).sin(), 1e-5 * i as f64);
            let read = s.alpha(&a);
            for (r, t) in read.iter().zip(a.iter()) {
                assert!((r - t).abs() <= 0.5 * q + 1e-15, "{r} vs {t}");
                assert!(((r / q) - (r / q).round()).abs() < 1e-9, "a whole number of counts");
            }
        }
        // At rest the reading is constant: the error is a bias, not noise.
        let rest = JointVector::<2>::new(0.2443, -0.1);
        assert_eq!(s.alpha(&rest), s.alpha(&rest));
        assert_eq!(sensors(0, 0.0, 0).alpha(&rest), rest);
    }

    #[test]
    fn the_phase_moves_the_count_boundaries_and_keeps_the_error_within_half_a_count() {
        let q = TAU / 4096.0;
        let phased = Sensors::new(&SensorConfig {
            encoder_counts_per_rev: 4096,
            encoder_phase_counts: 0.3,
            ..SensorConfig::default()
        })
        .unwrap();
        // A boundary at α = 0.2 counts (where round(α/q + 0.3) steps), not at 0.5 counts.
        let below = JointVector::<1>::new(0.19 * q);
        let above = JointVector::<1>::new(0.21 * q);
        assert!((phased.alpha(&below)[0] - (-0.3 * q)).abs() < 1e-15);
        assert!((phased.alpha(&above)[0] - 0.7 * q).abs() < 1e-15);
        assert_eq!(sensors(4096, 0.0, 0).alpha(&above)[0], 0.0, "no phase: the count centred on 0");
        for i in 0..2000 {
            let a = JointVector::<1>::new(-0.9 + 1e-3 * i as f64);
            assert!((phased.alpha(&a)[0] - a[0]).abs() <= 0.5 * q + 1e-15);
        }
        let bad = SensorConfig { encoder_phase_counts: 0.6, ..SensorConfig::default() };
        assert_eq!(bad.validate().unwrap_err().field, "encoder_phase_counts");
    }

    #[test]
    fn tension_noise_is_seeded_white_and_of_its_sigma() {
        let applied = TendonVector::new(20.0, 10.0);
        assert_eq!(sensors(0, 0.0, 3).tensions(&applied), applied);
        let (mut a, mut b, mut c) = (sensors(0, 0.1, 7), sensors(0, 0.1, 7), sensors(0, 0.1, 8));
        let n = 20_000;
        let (mut sum, mut sq, mut lag) = (TendonVector::zeros(), TendonVector::zeros(), 0.0);
        let mut previous = TendonVector::zeros();
        for _ in 0..n {
            let f = a.tensions(&applied);
            assert_eq!(f, b.tensions(&applied), "same seed, same draws");
            assert_ne!(f, c.tensions(&applied));
            let e = f - applied;
            sum += e;
            sq += e.component_mul(&e);
            lag += e[0] * previous[0];
            previous = e;
        }
        let mean = sum / n as f64;
        let sigma = (sq / n as f64).map(f64::sqrt);
        assert!(mean.amax() < 0.005, "mean {mean}");
        assert!(sigma.iter().all(|s| (s - 0.1).abs() < 0.003), "sigma {sigma}");
        assert!((lag / n as f64 / 0.01).abs() < 0.03, "white: lag-1 correlation");
    }

    #[test]
    fn validation_names_the_field() {
        let bad = SensorConfig { tension_noise_n: -0.1, ..SensorConfig::default() };
        assert!(Sensors::new(&bad).unwrap_err().to_string().contains("tension_noise_n"));
        let bad = SensorConfig { encoder_counts_per_rev: u32::MAX, ..SensorConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("encoder_counts_per_rev"));
        let e = toml::from_str::<SensorConfig>("counts = 3").unwrap_err().to_string();
        assert!(e.contains("unknown field"), "{e}");
    }

    #[test]
    fn no_allocation_per_call() {
        let mut s = sensors(4096, 0.1, 1);
        let mut sum = 0.0;
        let count = allocation_counter::measure(|| {
            for i in 0..10_000 {
                sum += s.alpha(&JointVector::<2>::repeat(1e-4 * i as f64)).sum();
                sum += s.tensions(&TendonVector::new(20.0, 10.0)).sum();
            }
        })
        .count_total;
        assert_eq!(count, 0);
        assert!(sum.is_finite());
    }
}
