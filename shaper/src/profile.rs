//! The rest-to-rest acceleration-limited (trapezoidal velocity) profile along a path of given length.

use crate::filter::Kin;

/// Acceleration-limited rest-to-rest profile of the path parameter s ∈ [0, distance].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    distance: f64,
    accel: f64,
    peak_velocity: f64,
    /// Duration of the acceleration (and of the deceleration) phase, s.
    accel_s: f64,
    /// Duration of the constant-velocity phase, s.
    cruise_s: f64,
}

impl Trapezoid {
    /// The fastest profile over `distance ≥ 0` with |v| ≤ `max_velocity` and |a| ≤ `max_acceleration`
    /// (both > 0, checked by the caller); a triangle when the distance is too short to reach the velocity.
    pub fn new(distance: f64, max_velocity: f64, max_acceleration: f64) -> Self {
        let peak_velocity = max_velocity.min((distance * max_acceleration).sqrt());
        let accel_s = peak_velocity / max_acceleration;
        let cruise_s = if peak_velocity > 0.0 { (distance / peak_velocity - accel_s).max(0.0) } else { 0.0 };
        Self { distance, accel: max_acceleration, peak_velocity, accel_s, cruise_s }
    }

    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        2.0 * self.accel_s + self.cruise_s
    }

    /// (s, ṡ, s̈) at time `t` (exactly (distance, 0, 0) from the end on).
    pub fn sample(&self, t: f64) -> Kin {
        let (ta, a, v) = (self.accel_s, self.accel, self.peak_velocity);
        let t_dec = ta + self.cruise_s;
        if t <= 0.0 {
            [0.0; 3]
        } else if t < ta {
            [0.5 * a * t * t, a * t, a]
        } else if t < t_dec {
            [0.5 * a * ta * ta + v * (t - ta), v, 0.0]
        } else if t < self.duration_s() {
            let r = self.duration_s() - t;
            [self.distance - 0.5 * a * r * r, a * r, -a]
        } else {
            [self.distance, 0.0, 0.0]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn continuous_within_limits_and_ends_at_rest(d in 0.0f64..5.0, v in 0.01f64..2.0, a in 0.01f64..10.0) {
            let p = Trapezoid::new(d, v, a);
            let n = 2000;
            let mut prev = p.sample(0.0);
            for k in 1..=n {
                let s = p.sample(p.duration_s() * k as f64 / n as f64);
                prop_assert!(s[1] <= v * (1.0 + 1e-12) && s[1] >= 0.0);
                prop_assert!(s[2].abs() <= a);
                prop_assert!((s[0] - prev[0]).abs() <= v * p.duration_s() / n as f64 * (1.0 + 1e-9) + 1e-12);
                prev = s;
            }
            prop_assert_eq!(p.sample(p.duration_s()), [d, 0.0, 0.0]);
            let mid = p.sample(p.duration_s() - 1e-9);
            prop_assert!((mid[0] - d).abs() < 1e-6);
        }
    }
}
