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
