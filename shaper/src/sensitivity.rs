//! Sensitivity curves (paper Figs. 5–6): residual vibration against the ratio of the actual to the
//! estimated frequency, from the closed form and by simulating the second-order mode, the 5%
//! insensitivity widths, and the deformation-compensation sensitivity of eq. 13.
//!
//! Throughout, `ratio` = ω_n/ω: the actual mode frequency over the estimate the shaper is designed for.

use crate::error::{ShaperError, in_range, positive};
use crate::filter::StageFilter;
use crate::stage::{ModeEstimate, ShaperKind, Stage};
use serde::Serialize;

/// Exact discrete-time stepping of x'' + 2ξωx' + ω²x = ω²u(t) (eq. 4 with u the rigid tip position and
/// x the tip), for an input u linear over each step: the particular solution of a ramp plus the
/// homogeneous transition matrix. No integration error.
#[derive(Debug, Clone, Copy)]
struct ModeStepper {
    omega: f64,
    sigma: f64,
    omega_d: f64,
    h: f64,
    /// e^(−σh)·cos(ω_d h), e^(−σh)·sin(ω_d h)/ω_d.
    c: f64,
    s: f64,
}

impl ModeStepper {
    fn new(mode: &ModeEstimate, h: f64) -> Self {
        let (omega, omega_d) = (mode.omega_rad_s(), mode.damped_omega_rad_s());
        let sigma = mode.damping * omega;
        let decay = (-sigma * h).exp();
        Self {
            omega,
            sigma,
            omega_d,
            h,
            c: decay * (omega_d * h).cos(),
            s: decay * (omega_d * h).sin() / omega_d,
        }
    }

    /// Advances `(x, ẋ)` over one step while u goes linearly from `u0` to `u1`.
    fn step(&self, state: (f64, f64), u0: f64, u1: f64) -> (f64, f64) {
        let r = (u1 - u0) / self.h;
        let offset = 2.0 * self.sigma / (self.omega * self.omega) * r;
        let (e, de) = (state.0 - u0 + offset, state.1 - r);
        let e1 = self.c * e + self.s * (de + self.sigma * e);
        let de1 = self.c * de - self.s * (self.omega * self.omega * e + self.sigma * de);
        (e1 + u1 - offset, de1 + r)
    }

    /// Amplitude of the free oscillation about the rest position `u` (input constant).
    fn amplitude(&self, state: (f64, f64), u: f64) -> f64 {
        let e = state.0 - u;
        e.hypot((state.1 + self.sigma * e) / self.omega_d)
    }
}

fn actual_mode(design: &ModeEstimate, ratio: f64, actual_damping: f64) -> Result<ModeEstimate, ShaperError> {
    positive("ratio", ratio)?;
    let m = ModeEstimate { freq_hz: design.freq_hz * ratio, damping: actual_damping };
    m.validate()?;
    Ok(m)
}

/// Closed-form residual vibration (fraction of the unshaped one) of `kind` designed for `design`, on
/// a mode at `ratio`·`design.freq_hz` with damping `actual_damping`.
pub fn residual_vibration(
    kind: ShaperKind,
    design: &ModeEstimate,
    ratio: f64,
    actual_damping: f64,
) -> Result<f64, ShaperError> {
    let stage = Stage::design(kind, design, 1, 0.05)?;
    Ok(stage.residual_vibration(&actual_mode(design, ratio, actual_damping)?))
}

/// The same quantity by simulation: a unit step, sampled at `samples_per_period` samples per period
/// of the faster of the design and actual modes, goes through the streaming filter, then drives the
/// mode; the amplitude left once the shaped input is at rest is divided by the amplitude the unshaped
/// step leaves, taken at the same time after its last change (the same normalisation as the closed form).
pub fn simulated_residual_vibration(
    kind: ShaperKind,
    design: &ModeEstimate,
    ratio: f64,
    actual_damping: f64,
    samples_per_period: u32,
) -> Result<f64, ShaperError> {
    let actual = actual_mode(design, ratio, actual_damping)?;
    positive("samples_per_period", f64::from(samples_per_period))?;
    let stage = Stage::design(kind, design, 1, 0.05)?;
    let h = 1.0 / (design.freq_hz.max(actual.freq_hz) * f64::from(samples_per_period));
    let stepper = ModeStepper::new(&actual, h);
    let mut filter = StageFilter::new(&stage, h, 0, [0.0; 3]);
    let steps = StageFilter::span(&stage, h) + 2;
    let (mut shaped, mut unshaped) = ((0.0, 0.0), (0.0, 0.0));
    let (mut u_shaped, mut u_raw) = (0.0, 0.0);
    for _ in 0..steps {
        let next = filter.push([1.0, 0.0, 0.0])[0];
        shaped = stepper.step(shaped, u_shaped, next);
        unshaped = stepper.step(unshaped, u_raw, 1.0);
        (u_shaped, u_raw) = (next, 1.0);
    }
    // Both inputs started their first change at the same sample; the shaped one finished changing
    // `duration` later, so its amplitude compares with the unshaped one's that much earlier.
    let reference = stepper.amplitude(unshaped, 1.0) * (stepper.sigma * stage.duration_s()).exp();
    Ok(stepper.amplitude(shaped, 1.0) / reference)
}

/// The range of ratios around 1 over which the residual vibration stays ≤ `threshold`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Insensitivity {
    /// Lowest ratio of the range.
    pub low: f64,
    /// Highest ratio of the range.
    pub high: f64,
    /// `high − low`: the insensitivity (width) in units of the design frequency.
    pub width: f64,
}

/// The contiguous range of ratios containing 1 where the closed-form vibration is ≤ `threshold`
/// (+10⁻⁹, so that EI humps designed to equal the threshold count as inside), located on a 10⁻³ grid
/// and refined by bisection. Empty (width 0) if V(1) exceeds the threshold.
pub fn insensitivity(
    kind: ShaperKind,
    design: &ModeEstimate,
    threshold: f64,
    actual_damping: f64,
) -> Result<Insensitivity, ShaperError> {
    in_range("threshold", threshold, 0.0, 1.0)?;
    let v = |r: f64| residual_vibration(kind, design, r, actual_damping);
    let threshold = threshold + 1e-9;
    if v(1.0)? > threshold {
        return Ok(Insensitivity { low: 1.0, high: 1.0, width: 0.0 });
    }
    let edge = |dir: f64| -> Result<f64, ShaperError> {
        let step = 1e-3;
        let (mut inside, mut outside) = (1.0, 1.0 + dir * step);
        while outside > step && outside < 10.0 && v(outside)? <= threshold {
            inside = outside;
            outside += dir * step;
        }
        for _ in 0..40 {
            let mid = 0.5 * (inside + outside);
            if v(mid)? <= threshold {
                inside = mid;
            } else {
                outside = mid;
            }
        }
        Ok(inside)
    };
    let (low, high) = (edge(-1.0)?, edge(1.0)?);
    Ok(Insensitivity { low, high, width: high - low })
}

/// Eq. 13: residual deformation fraction Δw/w_n = 1 − ratio² left by a compensation computed with a
/// frequency estimate off by `ratio` = ω_n/ω (damping neglected).
pub fn deformation_residual(ratio: f64) -> f64 {
    1.0 - ratio * ratio
}

/// Eq. 13 by simulation: a unit acceleration step, jerk-limited by the moving average tuned to the
/// estimate (1 Hz), moves the tool; the compensation (eq. 7, from the estimate, damping `damping`
/// assumed known) moves the rigid tip by (a + 2ξωv)/ω²; the mode at `ratio` Hz (eq. 4) gives the tip.
/// Returns the mean tip deformation (tip minus tool), over four whole periods of the actual mode once the
/// acceleration is constant, divided by the same mean without compensation.
pub fn simulated_deformation_residual(ratio: f64, damping: f64) -> Result<f64, ShaperError> {
    let estimate = ModeEstimate { freq_hz: 1.0, damping };
    let actual = actual_mode(&estimate, ratio, damping)?;
    let samples_per_period = 2000.0;
    let h = 1.0 / (estimate.freq_hz.max(actual.freq_hz) * samples_per_period);
    let stepper = ModeStepper::new(&actual, h);
    let stage = Stage::design(ShaperKind::Ma, &estimate, 1, 0.05)?;
    let mut filter = StageFilter::new(&stage, h, 0, [0.0; 3]);
    let w = estimate.omega_rad_s();
    let settle = stage.duration_s() + 2.0 / actual.freq_hz;
    let average = 4.0 / actual.freq_hz;
    let (mut comp, mut raw) = ((0.0, 0.0), (0.0, 0.0));
    let (mut r_prev, mut y_prev) = (0.0, 0.0);
    let (mut sum_comp, mut sum_raw, mut n) = (0.0, 0.0, 0u32);
    let mut t = 0.0;
    let mut k = 0u64;
    while t < settle + average {
        k += 1;
        t = k as f64 * h;
        let [y, v, a] = filter.push([0.5 * t * t, t, 1.0]);
        let r = y + (a + 2.0 * damping * w * v) / (w * w);
        comp = stepper.step(comp, r_prev, r);
        raw = stepper.step(raw, y_prev, y);
        (r_prev, y_prev) = (r, y);
        if t > settle {
            sum_comp += comp.0 - y;
            sum_raw += raw.0 - y;
            n += 1;
        }
    }
    debug_assert!(n > 0);
    Ok(sum_comp / sum_raw)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE_HZ: ModeEstimate = ModeEstimate { freq_hz: 1.0, damping: 0.0 };

    #[test]
    fn closed_form_and_simulation_agree_within_one_percent() {
        for kind in ShaperKind::ALL {
            for (design_xi, actual_xi) in [(0.0, 0.0), (0.05, 0.05), (0.0, 0.02)] {
                let design = ModeEstimate { freq_hz: 1.0, damping: design_xi };
                for i in 1..=40 {
                    let ratio = 0.05 * i as f64;
                    let c = residual_vibration(kind, &design, ratio, actual_xi).unwrap();
                    let s = simulated_residual_vibration(kind, &design, ratio, actual_xi, 400).unwrap();
                    assert!((c - s).abs() < 0.01, "{kind} ratio {ratio}: closed {c} simulated {s}");
                }
            }
        }
    }

    #[test]
    fn simulated_shapers_leave_no_vibration_at_the_design_frequency() {
        for kind in [ShaperKind::Ma, ShaperKind::Zv, ShaperKind::Zvd, ShaperKind::Mzv] {
            let v = simulated_residual_vibration(kind, &ONE_HZ, 1.0, 0.0, 400).unwrap();
            assert!(v < 1e-3, "{kind}: {v}");
        }
        for kind in [ShaperKind::Ei, ShaperKind::Ei2, ShaperKind::Ei3] {
            let v = simulated_residual_vibration(kind, &ONE_HZ, 1.0, 0.0, 400).unwrap();
            assert!(v <= 0.051, "{kind}: {v}");
        }
        let none = simulated_residual_vibration(ShaperKind::None, &ONE_HZ, 1.0, 0.0, 400).unwrap();
        assert!((none - 1.0).abs() < 1e-9);
    }

    #[test]
    fn five_percent_widths_match_the_published_values() {
        let w = |k| insensitivity(k, &ONE_HZ, 0.05, 0.0).unwrap().width;
        assert!((w(ShaperKind::Ma) - 0.100).abs() < 0.002, "{}", w(ShaperKind::Ma));
        assert!((w(ShaperKind::Zv) - 0.064).abs() < 0.001, "{}", w(ShaperKind::Zv));
        assert!((w(ShaperKind::Zvd) - 0.287).abs() < 0.002, "{}", w(ShaperKind::Zvd));
        assert!((w(ShaperKind::Ei) - 0.40).abs() < 0.02, "{}", w(ShaperKind::Ei));
        // Singhose's values for the 2- and 3-hump EI at 5%: 0.72 and 0.96.
        assert!((w(ShaperKind::Ei2) - 0.72).abs() < 0.01, "{}", w(ShaperKind::Ei2));
        assert!((w(ShaperKind::Ei3) - 0.96).abs() < 0.01, "{}", w(ShaperKind::Ei3));
    }

    #[test]
    fn deformation_compensation_follows_eq_13() {
        for ratio in [0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2] {
            let sim = simulated_deformation_residual(ratio, 0.0).unwrap();
            let eq13 = deformation_residual(ratio);
            assert!((sim - eq13).abs() < 2e-3, "ratio {ratio}: sim {sim} eq13 {eq13}");
        }
        // A 10% over-estimate of the frequency (ratio 1/1.1) still removes more than 80%.
        assert!(simulated_deformation_residual(1.0 / 1.1, 0.0).unwrap().abs() < 0.2);
    }

    #[test]
    fn analysis_inputs_are_checked() {
        assert!(residual_vibration(ShaperKind::Zv, &ONE_HZ, -1.0, 0.0).is_err());
        assert!(residual_vibration(ShaperKind::Zv, &ONE_HZ, 1.0, 1.5).is_err());
        assert!(simulated_residual_vibration(ShaperKind::Zv, &ONE_HZ, 1.0, 0.0, 0).is_err());
        assert!(insensitivity(ShaperKind::Zv, &ONE_HZ, 1.5, 0.0).is_err());
    }
}
