//! Geometry of one X-joint (anti-parallelogram) as a function of its angle, with exact first and
//! second derivatives.
//!
//! Frame: the joint's base bar, origin at its centre, x along it (from the left pivot A to the
//! right pivot B). With s = sin(α/2), c = cos(α/2) and S = √(L² − b²c²):
//! - the top bar is rotated by α and its centre sits at S·u, u = (−s, c);
//! - the left side A→D has length l_L = S − b·s, the right side B→E has l_R = S + b·s, both along u;
//! - the crossed bars are A→E and B→D (length L each); their midpoints are l_R·u/2 and l_L·u/2.
//!
//! Positive α shortens the left side, so the left tendon drives α positive.

use nalgebra::Vector2;

/// A scalar or vector quantity with its first and second derivative with respect to α.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet<T> {
    /// Value.
    pub v: T,
    /// First derivative d/dα.
    pub d1: T,
    /// Second derivative d²/dα².
    pub d2: T,
}

impl Jet<f64> {
    /// A quantity that equals `k`·self for every α.
    pub fn scaled(self, k: f64) -> Self {
        Self { v: k * self.v, d1: k * self.d1, d2: k * self.d2 }
    }
}

/// Everything the dynamics needs from one X-joint at angle α, as scalars: every body of the
/// joint lies on the ray from the base-bar centre along u = (−s, c), so a distance along u and an
/// angle fix each one (vector forms below, for kinematics and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct XJoint {
    /// s = sin(α/2), c = cos(α/2).
    pub half_sin_cos: (f64, f64),
    /// S: distance of the top-bar centre from the base-bar centre along u (m).
    pub centre: Jet<f64>,
    /// Left side length l_L (m).
    pub left: Jet<f64>,
    /// Right side length l_R (m).
    pub right: Jet<f64>,
    /// φ' and φ'' of crossed bar A→E's angle φ (v = 0: the dynamics never needs φ itself, see
    /// [`Self::cross_ae_angle`]).
    pub cross_ae_rates: Jet<f64>,
    /// Like `cross_ae_rates` for bar B→D's angle (ψ = π − that angle, so ψ' = −d1).
    pub cross_bd_rates: Jet<f64>,
    /// Base- and top-bar length b (m).
    pub bar_length: f64,
}

impl XJoint {
    /// Evaluates the joint of bar length `b` and crossed-bar length `l` (l > b) at angle `alpha`.
    #[inline]
    pub fn at(alpha: f64, b: f64, l: f64) -> Self {
        let (s, c) = (0.5 * alpha).sin_cos();
        let sq = (l * l - b * b * c * c).sqrt();
        let inv_sq = 1.0 / sq;
        // S·S' = b²·sin(α)/4, differentiated once more: S'² + S·S'' = b²·cos(α)/4.
        let sq1 = 0.5 * b * b * s * c * inv_sq;
        let sq2 = (0.25 * b * b * (c * c - s * s) - sq1 * sq1) * inv_sq;
        let left = Jet { v: sq - b * s, d1: sq1 - 0.5 * b * c, d2: sq2 + 0.25 * b * s };
        let right = Jet { v: sq + b * s, d1: sq1 + 0.5 * b * c, d2: sq2 - 0.25 * b * s };
        // φ' = ½ + δ and the B→D angle's rate is ½ − δ, δ = (b·c·S' + b·s·S/2)/L²: the two
        // crossed bars turn, on average, at half the top bar's rate.
        let inv_l2 = 1.0 / (l * l);
        let delta = (b * c * sq1 + 0.5 * b * s * sq) * inv_l2;
        let delta1 = b * c * (sq2 + 0.25 * sq) * inv_l2;
        Self {
            half_sin_cos: (s, c),
            centre: Jet { v: sq, d1: sq1, d2: sq2 },
            left,
            right,
            cross_ae_rates: Jet { v: 0.0, d1: 0.5 + delta, d2: delta1 },
            cross_bd_rates: Jet { v: 0.0, d1: 0.5 - delta, d2: -delta1 },
            bar_length: b,
        }
    }

    /// Top-bar centre in the base frame (m).
    pub fn top_centre(&self) -> Jet<Vector2<f64>> {
        self.along(self.centre)
    }

    /// Midpoint of crossed bar A→E (m).
    pub fn cross_ae_mid(&self) -> Jet<Vector2<f64>> {
        self.along(self.right.scaled(0.5))
    }

    /// Midpoint of crossed bar B→D (m).
    pub fn cross_bd_mid(&self) -> Jet<Vector2<f64>> {
        self.along(self.left.scaled(0.5))
    }

    /// Crossed bar A→E as a vector (length L) from A = (−b/2, 0).
    pub fn cross_ae_dir(&self) -> Jet<Vector2<f64>> {
        let dir = self.along(self.right);
        Jet { v: dir.v + Vector2::new(self.bar_length, 0.0), ..dir }
    }

    /// Crossed bar B→D as a vector (length L) from B = (b/2, 0).
    pub fn cross_bd_dir(&self) -> Jet<Vector2<f64>> {
        let dir = self.along(self.left);
        Jet { v: dir.v - Vector2::new(self.bar_length, 0.0), ..dir }
    }

    /// Angle of crossed bar A→E in the base frame (rad) with its derivatives; d1 is φ'.
    pub fn cross_ae_angle(&self) -> Jet<f64> {
        let dir = self.cross_ae_dir().v;
        Jet { v: dir.y.atan2(dir.x), ..self.cross_ae_rates }
    }

    /// Angle of crossed bar B→D in the base frame (rad) with its derivatives; ψ' = −d1.
    pub fn cross_bd_angle(&self) -> Jet<f64> {
        let dir = self.cross_bd_dir().v;
        Jet { v: dir.y.atan2(dir.x), ..self.cross_bd_rates }
    }

    /// The point at distance `len` along u, with u' = perp(u)/2 and u'' = −u/4.
    fn along(&self, len: Jet<f64>) -> Jet<Vector2<f64>> {
        let (s, c) = self.half_sin_cos;
        let (u, u1) = (Vector2::new(-s, c), Vector2::new(-0.5 * c, -0.5 * s));
        Jet {
            v: u * len.v,
            d1: u * len.d1 + u1 * len.v,
            d2: u * (len.d2 - 0.25 * len.v) + u1 * (2.0 * len.d1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const B: f64 = 0.05;
    const L: f64 = 0.1;

    type ScalarOf = fn(&XJoint) -> f64;
    type VectorOf = fn(&XJoint) -> Vector2<f64>;

    fn fd<F: Fn(f64) -> f64>(f: F, a: f64) -> (f64, f64) {
        let h = 1e-4;
        ((f(a + h) - f(a - h)) / (2.0 * h), (f(a + h) - 2.0 * f(a) + f(a - h)) / (h * h))
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for &a in &[-1.2, -0.4, 0.0, 0.3, 1.1] {
            let j = XJoint::at(a, B, L);
            let scalars: [(&str, Jet<f64>, ScalarOf); 4] = [
                ("left", j.left, |x| x.left.v),
                ("right", j.right, |x| x.right.v),
                ("ae", j.cross_ae_angle(), |x| x.cross_ae_angle().v),
                ("bd", j.cross_bd_angle(), |x| x.cross_bd_angle().v),
            ];
            for (name, jet, get) in scalars {
                let (d1, d2) = fd(|t| get(&XJoint::at(t, B, L)), a);
                assert!((jet.d1 - d1).abs() < 1e-7, "{name} d1 at {a}: {} vs {d1}", jet.d1);
                assert!((jet.d2 - d2).abs() < 1e-5, "{name} d2 at {a}: {} vs {d2}", jet.d2);
            }
            let vectors: [(Jet<Vector2<f64>>, VectorOf); 3] = [
                (j.top_centre(), |x| x.top_centre().v),
                (j.cross_ae_mid(), |x| x.cross_ae_mid().v),
                (j.cross_bd_mid(), |x| x.cross_bd_mid().v),
            ];
            for (jet, get) in vectors {
                for k in 0..2 {
                    let (d1, d2) = fd(|t| get(&XJoint::at(t, B, L))[k], a);
                    assert!((jet.d1[k] - d1).abs() < 1e-7);
                    assert!((jet.d2[k] - d2).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn crossed_bars_keep_their_length_and_sides_their_formula() {
        for &a in &[-1.0, 0.0, 0.7] {
            let j = XJoint::at(a, B, L);
            // Pivots rebuilt from the documented frame: A, B on the base bar, D, E on the top bar.
            let (pa, pb) = (Vector2::new(-B / 2.0, 0.0), Vector2::new(B / 2.0, 0.0));
            let top_dir = Vector2::new(a.cos(), a.sin());
            let centre = j.top_centre().v;
            let (pd, pe) = (centre - top_dir * (B / 2.0), centre + top_dir * (B / 2.0));
            assert!(((pe - pa).norm() - L).abs() < 1e-12);
            assert!(((pd - pb).norm() - L).abs() < 1e-12);
            assert!(((pd - pa).norm() - j.left.v).abs() < 1e-12);
            assert!(((pe - pb).norm() - j.right.v).abs() < 1e-12);
            assert!((((pa + pe) / 2.0) - j.cross_ae_mid().v).norm() < 1e-12);
            assert!((((pb + pd) / 2.0) - j.cross_bd_mid().v).norm() < 1e-12);
            // The top pivots repeat the base angles (D: φ, E: ψ), so friction counts each rate twice.
            let angle = |at: Vector2<f64>, p: Vector2<f64>, q: Vector2<f64>| {
                let (u, v) = (p - at, q - at);
                (u.x * v.y - u.y * v.x).atan2(u.dot(&v)).abs()
            };
            assert!((angle(pa, pb, pe) - angle(pd, pe, pb)).abs() < 1e-12);
            assert!((angle(pb, pd, pa) - angle(pe, pa, pd)).abs() < 1e-12);
        }
    }
}
