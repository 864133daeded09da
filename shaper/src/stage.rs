//! Shaper definitions: the impulse sequences (ZV, ZVD, MZV, EI, 2- and 3-hump EI) and the moving-average
//! (jerk-limiting) FIR of eq. 8–9, each designed for one mode estimate, and their closed-form residual
//! vibration.

use crate::error::{ShaperError, in_range, positive};
use nalgebra::Complex;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_1_SQRT_2, PI, SQRT_2};
use std::fmt;
use std::str::FromStr;

/// Largest number of impulses of any shaper here (3-hump EI).
pub const MAX_IMPULSES: usize = 5;

/// Which shaping filter a stage applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShaperKind {
    /// No shaping: the acceleration-limited profile as is.
    #[default]
    None,
    /// Moving-average FIR of duration `fir_periods · 2π/ω` (eq. 8–9): the jerk-limited profile.
    Ma,
    /// Zero vibration, 2 impulses.
    Zv,
    /// Zero vibration and derivative, 3 impulses.
    Zvd,
    /// Modified ZV (3 impulses over 3/4 of a damped period).
    Mzv,
    /// Extra-insensitive, 3 impulses: vibration `ei_tolerance` at the design frequency, ≤ it around.
    Ei,
    /// 2-hump extra-insensitive, 4 impulses: two humps of height `ei_tolerance`.
    Ei2,
    /// 3-hump extra-insensitive, 5 impulses: three humps of height `ei_tolerance`.
    Ei3,
}

impl ShaperKind {
    /// Every kind, in the order of the tables.
    pub const ALL: [ShaperKind; 8] = [
        ShaperKind::None,
        ShaperKind::Ma,
        ShaperKind::Zv,
        ShaperKind::Zvd,
        ShaperKind::Mzv,
        ShaperKind::Ei,
        ShaperKind::Ei2,
        ShaperKind::Ei3,
    ];

    /// Short name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            ShaperKind::None => "none",
            ShaperKind::Ma => "ma",
            ShaperKind::Zv => "zv",
            ShaperKind::Zvd => "zvd",
            ShaperKind::Mzv => "mzv",
            ShaperKind::Ei => "ei",
            ShaperKind::Ei2 => "ei2",
            ShaperKind::Ei3 => "ei3",
        }
    }

    /// Whether the kind is designed from a mode estimate (every kind but `None`).
    pub fn needs_mode(self) -> bool {
        self != ShaperKind::None
    }
}

impl fmt::Display for ShaperKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ShaperKind {
    type Err = ShaperError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        ShaperKind::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| ShaperError::UnknownShaper(s.to_owned()))
    }
}

/// An estimate (or the true value) of one vibration mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModeEstimate {
    /// Natural frequency, Hz. Default 2.2 (the paper's beam).
    pub freq_hz: f64,
    /// Damping ratio, in [0, 1). Default 0.001 (the paper's beam).
    pub damping: f64,
}

impl Default for ModeEstimate {
    fn default() -> Self {
        Self { freq_hz: 2.2, damping: 0.001 }
    }
}

impl ModeEstimate {
    /// Checks `freq_hz > 0` and `damping` in [0, 1).
    pub fn validate(&self) -> Result<(), ShaperError> {
        positive("freq_hz", self.freq_hz)?;
        in_range("damping", self.damping, 0.0, 1.0)?;
        Ok(())
    }

    /// Natural angular frequency ω, rad/s.
    pub fn omega_rad_s(&self) -> f64 {
        2.0 * PI * self.freq_hz
    }

    /// Damped angular frequency ω·sqrt(1 − ξ²), rad/s.
    pub fn damped_omega_rad_s(&self) -> f64 {
        self.omega_rad_s() * (1.0 - self.damping * self.damping).sqrt()
    }
}

/// A finite impulse sequence: amplitudes (summing to 1) at increasing times starting at 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impulses {
    amplitudes: [f64; MAX_IMPULSES],
    times_s: [f64; MAX_IMPULSES],
    len: usize,
}

impl Impulses {
    /// Builds a sequence from relative amplitudes (normalised here to sum to 1) and times.
    fn normalised(amplitudes: &[f64], times_s: &[f64]) -> Self {
        let sum: f64 = amplitudes.iter().sum();
        let mut out =
            Self { amplitudes: [0.0; MAX_IMPULSES], times_s: [0.0; MAX_IMPULSES], len: amplitudes.len() };
        for (i, (a, t)) in amplitudes.iter().zip(times_s).enumerate() {
            out.amplitudes[i] = a / sum;
            out.times_s[i] = *t;
        }
        out
    }

    /// Amplitudes, summing to 1.
    pub fn amplitudes(&self) -> &[f64] {
        &self.amplitudes[..self.len]
    }

    /// Impulse times, s; the first is 0.
    pub fn times_s(&self) -> &[f64] {
        &self.times_s[..self.len]
    }

    /// Time of the last impulse, s: the delay the shaper adds to a move.
    pub fn duration_s(&self) -> f64 {
        self.times_s[self.len - 1]
    }
}

impl Impulses {
    /// Designs the impulse shaper `kind` for `mode`; `ei_tolerance` is the hump height of the EI shapers.
    ///
    /// `ShaperKind::None` yields the identity (one unit impulse); `ShaperKind::Ma` is not an impulse
    /// shaper and yields `None`.
    pub fn design(
        kind: ShaperKind,
        mode: &ModeEstimate,
        ei_tolerance: f64,
    ) -> Result<Option<Self>, ShaperError> {
        mode.validate()?;
        in_range("ei_tolerance", ei_tolerance, 0.0, 0.5)?;
        let xi = mode.damping;
        let df = (1.0 - xi * xi).sqrt();
        // Damped period t_d; the impulse times of the exact shapers are fractions of it.
        let td = 1.0 / (mode.freq_hz * df);
        // Amplitude decay over half a damped period.
        let k = (-xi * PI / df).exp();
        // Impulse times at multiples of half a damped period.
        let half: [f64; MAX_IMPULSES] = std::array::from_fn(|i| 0.5 * td * i as f64);
        Ok(Some(match kind {
            ShaperKind::Ma => return Ok(None),
            ShaperKind::None => Self::normalised(&[1.0], &[0.0]),
            ShaperKind::Zv => Self::normalised(&[1.0, k], &[0.0, 0.5 * td]),
            ShaperKind::Zvd => Self::normalised(&[1.0, 2.0 * k, k * k], &[0.0, 0.5 * td, td]),
            ShaperKind::Mzv => {
                // Zeros at f and 5f/3; the 3 impulses span 3/4 of t_d, so each step decays by k^(3/4).
                let km = (-0.75 * xi * PI / df).exp();
                let (a1, a2) = (1.0 - FRAC_1_SQRT_2, SQRT_2 - 1.0);
                Self::normalised(&[a1, a2 * km, a1 * km * km], &[0.0, 0.375 * td, 0.75 * td])
            }
            // Extra-insensitive family (Singhose et al.): exact undamped amplitudes for the tolerance V,
            // at multiples of half a damped period, impulse i scaled by K^i so that the design mode is
            // cancelled to the same level with damping.
            ShaperKind::Ei => {
                let v = ei_tolerance;
                Self::normalised(
                    &[0.25 * (1.0 + v), 0.5 * (1.0 - v) * k, 0.25 * (1.0 + v) * k * k],
                    &half[..3],
                )
            }
            ShaperKind::Ei2 => {
                let v2 = ei_tolerance * ei_tolerance;
                let x = (v2 * ((1.0 - v2).sqrt() + 1.0)).cbrt();
                let a1 = (3.0 * x * x + 2.0 * x + 3.0 * v2) / (16.0 * x);
                let a2 = 0.5 - a1;
                Self::normalised(&[a1, a2 * k, a2 * k * k, a1 * k.powi(3)], &half[..4])
            }
            ShaperKind::Ei3 => {
                let v = ei_tolerance;
                let a1 = (1.0 + 3.0 * v + 2.0 * (2.0 * (v + 1.0) * v).sqrt()) / 16.0;
                let a2 = 0.25 * (1.0 - v);
                let a3 = 0.5 * (1.0 + v) - 2.0 * a1;
                Self::normalised(&[a1, a2 * k, a3 * k * k, a2 * k.powi(3), a1 * k.powi(4)], &half[..5])
            }
        }))
    }
}

/// One designed shaping stage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stage {
    /// Moving average over `duration_s` (eq. 8 with A1 = −A2 = 1/T_j).
    MovingAverage {
        /// T_j, s.
        duration_s: f64,
    },
    /// Convolution with an impulse sequence (the identity for `ShaperKind::None`).
    Impulses(Impulses),
}

impl Stage {
    /// Designs the stage `kind` for `mode`; `fir_periods` is k of eq. 9 (T_j = k·2π/ω).
    pub fn design(
        kind: ShaperKind,
        mode: &ModeEstimate,
        fir_periods: u32,
        ei_tolerance: f64,
    ) -> Result<Self, ShaperError> {
        if fir_periods == 0 {
            return Err(ShaperError::NotPositive { field: "fir_periods", value: 0.0 });
        }
        Ok(match Impulses::design(kind, mode, ei_tolerance)? {
            Some(imp) => Stage::Impulses(imp),
            None => Stage::MovingAverage { duration_s: f64::from(fir_periods) / mode.freq_hz },
        })
    }

    /// The delay the stage adds to a move, s.
    pub fn duration_s(&self) -> f64 {
        match self {
            Stage::MovingAverage { duration_s } => *duration_s,
            Stage::Impulses(imp) => imp.duration_s(),
        }
    }

    /// Closed-form residual vibration of a rest-to-rest command shaped by this stage, relative to the
    /// unshaped command, for the actual mode `actual`: V = e^(−ξω·T)·|H(p)| with H the stage's transfer
    /// function, T its duration and p = −ξω + iω_d the mode's pole (Singhose's V for impulses; for the
    /// moving average H(s) = (1 − e^(−sT))/(sT)).
    pub fn residual_vibration(&self, actual: &ModeEstimate) -> f64 {
        let (w, xi, wd) = (actual.omega_rad_s(), actual.damping, actual.damped_omega_rad_s());
        let t_end = self.duration_s();
        match self {
            Stage::MovingAverage { duration_s } => {
                let num =
                    Complex::new((-xi * w * t_end).exp(), 0.0) - Complex::from_polar(1.0, -wd * duration_s);
                num.norm() / (w * duration_s)
            }
            Stage::Impulses(imp) => imp
                .amplitudes()
                .iter()
                .zip(imp.times_s())
                .map(|(a, t)| Complex::from_polar(a * (-xi * w * (t_end - t)).exp(), -wd * t))
                .sum::<Complex<f64>>()
                .norm(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mode(freq_hz: f64, damping: f64) -> ModeEstimate {
        ModeEstimate { freq_hz, damping }
    }

    proptest! {
        #[test]
        fn amplitudes_sum_to_one_and_times_increase(f in 0.1f64..50.0, xi in 0.0f64..0.2, k in 2usize..8) {
            let imp = Impulses::design(ShaperKind::ALL[k], &mode(f, xi), 0.05).unwrap().unwrap();
            prop_assert!((imp.amplitudes().iter().sum::<f64>() - 1.0).abs() < 1e-12);
            prop_assert!(imp.amplitudes().iter().all(|a| *a > 0.0));
            prop_assert!(imp.times_s().windows(2).all(|w| w[1] > w[0]));
            prop_assert_eq!(imp.times_s()[0], 0.0);
        }
    }

    #[test]
    fn zero_vibration_shapers_cancel_the_design_mode_with_damping() {
        for kind in [ShaperKind::Ma, ShaperKind::Zv, ShaperKind::Zvd, ShaperKind::Mzv] {
            for xi in [0.0, 0.001, 0.05, 0.2] {
                let m = mode(2.2, xi);
                let v = Stage::design(kind, &m, 1, 0.05).unwrap().residual_vibration(&m);
                // The moving average is exact only for ξ = 0 (eq. 9); with damping it leaves V ≈ ξ.
                let tol = if kind == ShaperKind::Ma { 1.6 * xi + 1e-12 } else { 1e-9 };
                assert!(v < tol, "{kind} xi={xi}: V={v}");
            }
        }
    }

    #[test]
    fn ei_shapers_hold_the_tolerance_at_the_design_mode() {
        for kind in [ShaperKind::Ei, ShaperKind::Ei2, ShaperKind::Ei3] {
            for xi in [0.0, 0.001, 0.1] {
                let m = mode(2.2, xi);
                let v = Stage::design(kind, &m, 1, 0.05).unwrap().residual_vibration(&m);
                assert!(v <= 0.052, "{kind} xi={xi}: V={v}");
            }
        }
    }

    #[test]
    fn bad_modes_are_rejected_with_the_field_and_rule() {
        let err = Impulses::design(ShaperKind::Zv, &mode(-1.0, 0.0), 0.05).unwrap_err();
        assert_eq!(err.to_string(), "freq_hz must be > 0 (got -1)");
        let err = Impulses::design(ShaperKind::Zv, &mode(2.0, 1.0), 0.05).unwrap_err();
        assert_eq!(err.to_string(), "damping must be in [0, 1) (got 1)");
        let err = Impulses::design(ShaperKind::Zv, &mode(f64::NAN, 0.0), 0.05).unwrap_err();
        assert_eq!(err.to_string(), "freq_hz must be finite (got NaN)");
        assert!(Stage::design(ShaperKind::Ma, &mode(2.0, 0.0), 0, 0.05).is_err());
        assert!("zz".parse::<ShaperKind>().is_err());
        assert_eq!("ZVD".parse::<ShaperKind>().unwrap(), ShaperKind::Zvd);
    }
}
