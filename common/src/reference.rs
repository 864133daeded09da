//! Desired trajectories q_d(t) of the controlled output, behind one small trait so that other
//! profiles (the shaper's jerk-limited and shaped references) plug into the same closed loop.

/// q_d and its first two derivatives at one instant, in the output's units (rad, rad/s, rad/s²).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceSample {
    /// q_d.
    pub position: f64,
    /// q̇_d.
    pub velocity: f64,
    /// q̈_d (the feed-forward of eq. 7).
    pub acceleration: f64,
}

/// A desired trajectory of the output, sampled at any time.
pub trait ReferenceProfile {
    /// The sample at `time_s` (s from the start of the run); constant outside the motion.
    fn sample(&self, time_s: f64) -> ReferenceSample;
    /// When the reference comes to rest for good (s).
    fn settle_time_s(&self) -> f64;
}

/// Rest-to-rest quintic: position, velocity and acceleration continuous, zero velocity and
/// acceleration at both ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quintic {
    /// Start position (rad).
    pub from: f64,
    /// End position (rad).
    pub to: f64,
    /// Start of the motion (s).
    pub start_s: f64,
    /// Length of the motion (s), > 0.
    pub duration_s: f64,
}

impl ReferenceProfile for Quintic {
    fn sample(&self, time_s: f64) -> ReferenceSample {
        let tau = ((time_s - self.start_s) / self.duration_s).clamp(0.0, 1.0);
        let span = self.to - self.from;
        // s(τ) = 10τ³ − 15τ⁴ + 6τ⁵; s' = 30τ²(1 − τ)²; s'' = 60τ(1 − τ)(1 − 2τ).
        let s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau);
        let dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau);
        ReferenceSample {
            // Weighted form: exactly `from` and `to` at the ends.
            position: self.from * (1.0 - s) + self.to * s,
            velocity: span * ds / self.duration_s,
            acceleration: span * dds / (self.duration_s * self.duration_s),
        }
    }

    fn settle_time_s(&self) -> f64 {
        self.start_s + self.duration_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quintic_is_rest_to_rest_and_its_derivatives_are_consistent() {
        let q = Quintic { from: 0.1, to: -0.3, start_s: 0.5, duration_s: 2.0 };
        for t in [0.0, 0.5] {
            assert_eq!(q.sample(t), ReferenceSample { position: 0.1, ..Default::default() });
        }
        let end = q.sample(2.5);
        assert!((end.position + 0.3).abs() < 1e-15 && end.velocity == 0.0 && end.acceleration.abs() < 1e-15);
        assert_eq!(q.sample(9.0).position, -0.3);
        let h = 1e-6;
        for t in [0.7, 1.5, 2.2] {
            let (a, b, m) = (q.sample(t - h), q.sample(t + h), q.sample(t));
            assert!(((b.position - a.position) / (2.0 * h) - m.velocity).abs() < 1e-7);
            assert!(((b.velocity - a.velocity) / (2.0 * h) - m.acceleration).abs() < 1e-6);
        }
    }
}
