//! What the link, the fake bus and an in-process reference compute the same way, so that a
//! lockstep run through the bus equals the reference bit for bit: tension ↔ current units, the
//! encoders' counts (in [`super::config::SensorConfig`]), the velocity estimate, the tension
//! loop. Nothing here allocates.

use super::config::{ActuatorConfig, TensionLoopConfig};

/// Goal Current units (signed, saturated to ±`current_limit_ma`) for tension `f` (N):
/// i = f·r_w/k_t, in units of `current_unit_ma`, times `direction`.
pub fn tension_to_units(a: &ActuatorConfig, f_n: f64) -> i16 {
    let limit = (a.current_limit_ma / a.current_unit_ma).floor();
    let units = (f_n * a.winch_radius_m / a.torque_constant_nm_per_a * 1e3 / a.current_unit_ma).round();
    let units = if units.is_nan() { 0.0 } else { units.clamp(-limit, limit) };
    (units as i16) * i16::from(a.direction)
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
