//! What the link, the fake bus and an in-process reference compute the same way, so that a
//! lockstep run through the bus equals the reference bit for bit: tension ↔ current units, the
//! encoders' counts (in [`super::config::SensorConfig`]), the velocity estimate, the tension
//! loop, Goal Current's rounding ([`CurrentQuantizer`]). Nothing here allocates.

use super::config::{ActuatorConfig, CurrentRounding, TensionLoopConfig};

/// The largest Goal Current (units) of actuator `a`: its `current_limit_ma`, whole units.
fn limit_units(a: &ActuatorConfig) -> f64 {
    (a.current_limit_ma / a.current_unit_ma).floor()
}

/// The current (in units of `current_unit_ma`, not rounded, before `direction`) for tension `f`
/// (N): i = f·r_w/k_t.
fn wanted_units(a: &ActuatorConfig, f_n: f64) -> f64 {
    f_n * a.winch_radius_m / a.torque_constant_nm_per_a * 1e3 / a.current_unit_ma
}

/// Goal Current units (signed, saturated to ±`current_limit_ma`) for tension `f` (N):
/// i = f·r_w/k_t, in units of `current_unit_ma`, times `direction`, rounded to the nearest
/// unit on its own ([`CurrentRounding::Nearest`]; the fake bus's initial current).
pub fn tension_to_units(a: &ActuatorConfig, f_n: f64) -> i16 {
    CurrentQuantizer::new(CurrentRounding::Nearest).units(a, f_n)
}

/// Goal Current of one actuator, cycle by cycle, rounded to whole units as `rounding` says:
/// the one place the link and the in-process twin ([`super::twin::BusTwin`]) take it from.
///
/// Error feedback (first-order noise shaping): the cycle's wanted units w plus the carried
/// residual r, rounded to the nearest unit q = round(w + r), and r ← w + r − q (within ±½,
/// held to ±1 unit) carried on. So Σq = Σw + r₀ − rₙ: the applied units' running sum stays
/// within one unit of the wanted sum, and the rounding error q − w = r_{k−1} − r_k is the
/// difference of a bounded sequence (first-order high-pass: at 1 kHz it sits near 500 Hz, above
/// the arm's modes). The residual is cleared by [`Self::reset`] (activate, deactivate) and
/// whenever the current limit clamps (a residual the servo could not take is not owed later).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurrentQuantizer {
    rounding: CurrentRounding,
    carry: f64,
}

impl CurrentQuantizer {
    /// A quantizer with no residual.
    pub const fn new(rounding: CurrentRounding) -> Self {
        Self { rounding, carry: 0.0 }
    }

    /// Clears the residual (the next cycle rounds to the nearest unit).
    pub fn reset(&mut self) {
        self.carry = 0.0;
    }

    /// The residual carried to the next cycle (units, before `direction`).
    pub fn carry(&self) -> f64 {
        self.carry
    }

    /// This cycle's Goal Current units for tension `f` (N) (signed, saturated to
    /// ±`current_limit_ma`, times `direction`).
    pub fn units(&mut self, a: &ActuatorConfig, f_n: f64) -> i16 {
        let limit = limit_units(a);
        let wanted = match self.rounding {
            CurrentRounding::Nearest => wanted_units(a, f_n),
            CurrentRounding::ErrorFeedback => wanted_units(a, f_n) + self.carry,
        };
        let rounded = wanted.round();
        let units = if rounded.is_nan() {
            self.carry = 0.0;
            0.0
        } else if rounded.abs() > limit {
            self.carry = 0.0;
            rounded.clamp(-limit, limit)
        } else {
            if self.rounding == CurrentRounding::ErrorFeedback {
                self.carry = (wanted - rounded).clamp(-1.0, 1.0);
            }
            rounded
        };
        (units as i16) * i16::from(a.direction)
    }
}

/// The tension (N) that current `units` (as the servo reports it) pulls: k_t·i/r_w.
pub fn units_to_tension(a: &ActuatorConfig, units: i16) -> f64 {
    let i_a = f64::from(units) * f64::from(a.direction) * a.current_unit_ma * 1e-3;
    i_a * a.torque_constant_nm_per_a / a.winch_radius_m
}

/// What the bus does to a commanded tension: the tension the servo's quantized current pulls.
pub fn applied_tension(a: &ActuatorConfig, f_n: f64) -> f64 {
    units_to_tension(a, tension_to_units(a, f_n))
}

/// α̇ from successive angle samples: the finite difference, low-passed (first order) at
/// `cutoff_hz` if set. The first sample reads 0.
#[derive(Debug, Clone, Copy)]
pub struct VelocityFilter<const N: usize> {
    gain: f64,
    period_s: f64,
    last: Option<[f64; N]>,
    rate: [f64; N],
}

impl<const N: usize> VelocityFilter<N> {
    /// A filter sampled every `period_s`.
    pub fn new(period_s: f64, cutoff_hz: Option<f64>) -> Self {
        let gain = cutoff_hz.map_or(1.0, |hz| 1.0 - (-std::f64::consts::TAU * hz * period_s).exp());
        Self { gain, period_s, last: None, rate: [0.0; N] }
    }

    /// The estimate after sample `alpha` (only its first `N` entries are used).
    pub fn update(&mut self, alpha: &[f64]) -> [f64; N] {
        if let Some(last) = self.last {
            for j in 0..N {
                let difference = (alpha[j] - last[j]) / self.period_s;
                self.rate[j] += self.gain * (difference - self.rate[j]);
            }
        }
        let mut now = [0.0; N];
        now.copy_from_slice(&alpha[..N]);
        self.last = Some(now);
        self.rate
    }
}

/// The PI tension loop on one load cell, with anti-windup: the integral is held within
/// ±`max_correction_n` and frozen while the commanded current saturates.
#[derive(Debug, Clone, Copy, Default)]
pub struct TensionLoop {
    integral_n: f64,
}

impl TensionLoop {
    /// The tension to convert to current for command `f_cmd` (N) with `measured` (N), one
    /// period `dt_s` on; `saturated` reports whether the last output hit the current limit.
    pub fn step(
        &mut self,
        gains: &TensionLoopConfig,
        f_cmd: f64,
        measured: f64,
        dt_s: f64,
        saturated: bool,
    ) -> f64 {
        let error = f_cmd - measured;
        if !saturated {
            self.integral_n = (self.integral_n + gains.ki_per_s * error * dt_s)
                .clamp(-gains.max_correction_n, gains.max_correction_n);
        }
        f_cmd + gains.kp * error + self.integral_n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A winch that pulls 3 N less than its current says: the loop closes the gap, and its
    /// integral stays within its bound when the gap cannot be closed.
    #[test]
    fn the_tension_loop_removes_a_bias_and_its_integral_is_bounded() {
        let gains = TensionLoopConfig::default();
        let dt = 1e-3;
        let (mut pi, mut measured) = (TensionLoop::default(), 20.0);
        for _ in 0..2000 {
            let out = pi.step(&gains, 20.0, measured, dt, false);
            measured = out - 3.0;
        }
        assert!((measured - 20.0).abs() < 1e-6, "{measured}");
        let mut stuck = TensionLoop::default();
        for _ in 0..100_000 {
            stuck.step(&gains, 20.0, 0.0, dt, false);
        }
        assert_eq!(stuck.integral_n, gains.max_correction_n);
        let frozen = stuck.integral_n;
        stuck.step(&gains, 20.0, 40.0, dt, true);
        assert_eq!(stuck.integral_n, frozen, "frozen while the current saturates");
    }

    /// The rounding before [`CurrentQuantizer`] (each cycle to the nearest unit on its own),
    /// kept here to show that the nearest mode did not change.
    fn nearest_before(a: &ActuatorConfig, f_n: f64) -> i16 {
        let limit = (a.current_limit_ma / a.current_unit_ma).floor();
        let units = (f_n * a.winch_radius_m / a.torque_constant_nm_per_a * 1e3 / a.current_unit_ma).round();
        let units = if units.is_nan() { 0.0 } else { units.clamp(-limit, limit) };
        (units as i16) * i16::from(a.direction)
    }

    /// One unit of tension (N) of actuator `a`.
    fn unit_n(a: &ActuatorConfig) -> f64 {
        a.current_unit_ma * 1e-3 * a.torque_constant_nm_per_a / a.winch_radius_m
    }

    /// A tension a tenth of a unit above 10 units, held: to the nearest unit every cycle
    /// applies 10 units (the tenth never reaches the arm); error feedback applies 11 units one
    /// cycle in ten, so its mean is the wanted current, and its error alternates quickly.
    #[test]
    fn error_feedback_applies_the_wanted_mean_current_where_nearest_loses_it() {
        let a = ActuatorConfig::default();
        let f = 10.1 * unit_n(&a);
        let mut nearest = CurrentQuantizer::new(CurrentRounding::Nearest);
        let mut feedback = CurrentQuantizer::new(CurrentRounding::ErrorFeedback);
        let (mut sum_nearest, mut sum_feedback) = (0i64, 0i64);
        for k in 1..=1000 {
            let n = nearest.units(&a, f);
            assert_eq!(n, 10);
            assert_eq!(nearest.carry(), 0.0, "nearest carries nothing");
            sum_nearest += i64::from(n);
            let q = feedback.units(&a, f);
            assert!(q == 10 || q == 11, "{q}: the units next to the wanted 10.1");
            sum_feedback += i64::from(q);
            assert!((sum_feedback as f64 - 10.1 * k as f64).abs() <= 0.5 + 1e-9, "cycle {k}");
        }
        assert_eq!(sum_nearest, 10_000);
        assert_eq!(sum_feedback, 10_100);
    }

    /// The residual is cleared on reset and where the current limit clamps (not owed later),
    /// and a non-finite tension gives no current and clears it too.
    #[test]
    fn the_residual_is_cleared_by_reset_at_the_current_limit_and_on_nan() {
        let a = ActuatorConfig::default();
        let limit = (a.current_limit_ma / a.current_unit_ma).floor() as i16;
        let mut q = CurrentQuantizer::new(CurrentRounding::ErrorFeedback);
        q.units(&a, 10.3 * unit_n(&a));
        assert!((q.carry() - 0.3).abs() < 1e-9, "{}", q.carry());
        q.reset();
        assert_eq!(q.carry(), 0.0);
        q.units(&a, 10.3 * unit_n(&a));
        assert_eq!(q.units(&a, (f64::from(limit) + 0.7) * unit_n(&a)), limit, "clamped at the limit");
        assert_eq!(q.carry(), 0.0, "a clamped cycle carries nothing");
        assert_eq!(q.units(&a, -1e6), -limit);
        assert_eq!(q.carry(), 0.0);
        q.units(&a, 10.3 * unit_n(&a));
        assert_eq!(q.units(&a, f64::NAN), 0);
        assert_eq!(q.carry(), 0.0);
        // At the limit itself nothing clamps: the residual is carried.
        q.units(&a, (f64::from(limit) - 0.2) * unit_n(&a));
        assert!((q.carry() - -0.2).abs() < 1e-9, "{}", q.carry());
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() })]

        /// Over any run of tensions within the current limit, either direction and any unit
        /// size, error feedback's applied units sum to within one unit (in fact half a unit)
        /// of the wanted sum after every cycle, each cycle's units are next to the wanted value
        /// plus the residual, and the residual stays within ±½.
        #[test]
        fn error_feedback_keeps_the_running_sum_within_one_unit(
            tensions in proptest::collection::vec(-200.0f64..200.0, 1..2000),
            unit_ma in 0.3f64..10.0,
            reverse in proptest::bool::ANY,
        ) {
            let a = ActuatorConfig {
                current_unit_ma: unit_ma,
                direction: if reverse { -1 } else { 1 },
                current_limit_ma: 1e9f64.min(32767.0 * unit_ma),
                ..ActuatorConfig::default()
            };
            let mut q = CurrentQuantizer::new(CurrentRounding::ErrorFeedback);
            let (mut applied, mut wanted) = (0.0f64, 0.0f64);
            for (k, &f) in tensions.iter().enumerate() {
                let units = q.units(&a, f);
                applied += f64::from(units) * f64::from(a.direction);
                wanted += wanted_units(&a, f);
                proptest::prop_assert!((applied - wanted).abs() <= 1.0, "cycle {}: {} vs {}", k, applied, wanted);
                proptest::prop_assert!((applied - wanted).abs() <= 0.5 + 1e-6 * (k as f64 + 1.0));
                proptest::prop_assert!(q.carry().abs() <= 0.5);
            }
        }

        /// Nearest is the rounding before [`CurrentQuantizer`], bit for bit, whatever came
        /// before (it carries nothing), and [`tension_to_units`] is it.
        #[test]
        fn nearest_is_unchanged(
            tensions in proptest::collection::vec(-400.0f64..400.0, 1..200),
            unit_ma in 0.3f64..10.0,
            reverse in proptest::bool::ANY,
        ) {
            let a = ActuatorConfig {
                current_unit_ma: unit_ma,
                direction: if reverse { -1 } else { 1 },
                ..ActuatorConfig::default()
            };
            let mut q = CurrentQuantizer::new(CurrentRounding::Nearest);
            for &f in &tensions {
                proptest::prop_assert_eq!(q.units(&a, f), nearest_before(&a, f));
                proptest::prop_assert_eq!(tension_to_units(&a, f), nearest_before(&a, f));
                proptest::prop_assert_eq!(q.carry(), 0.0);
            }
        }
    }

    #[test]
    fn tension_and_current_units_round_trip_within_one_unit() {
        let a = ActuatorConfig::default();
        let unit_n = a.current_unit_ma * 1e-3 * a.torque_constant_nm_per_a / a.winch_radius_m;
        for f in [0.0, 10.0, 18.4, 100.0] {
            assert!((applied_tension(&a, f) - f).abs() <= unit_n / 2.0 + 1e-12, "{f}");
        }
        let reverse = ActuatorConfig { direction: -1, ..a.clone() };
        assert_eq!(tension_to_units(&reverse, 10.0), -tension_to_units(&a, 10.0));
        assert_eq!(units_to_tension(&reverse, tension_to_units(&reverse, 10.0)), applied_tension(&a, 10.0));
        let limit = (a.current_limit_ma / a.current_unit_ma).floor() as i16;
        assert_eq!(tension_to_units(&a, 1e6), limit, "saturated at the current limit");
        assert_eq!(tension_to_units(&a, f64::NAN), 0);
    }
}
