//! Minimum-tension distribution (eq. 8): f = (JB)⁺·w_c + λ·N_JB, then saturation at f_max.
//!
//! JB is a 1×2 row, so (JB)⁺ = (JB)ᵀ/|JB|² and the null space is the line spanned by the unit
//! vector N_JB ⊥ JB. N_JB is oriented so that N_L + N_R ≥ 0: raising λ never lowers the total
//! tension, hence the smallest admissible λ is also the least total tension.
//!
//! - N_JB ≥ 0 componentwise (JB's entries of opposite signs, the case of every α_i and γ of the
//!   paper's arm): raising λ raises both tensions, and λ = max_i (f_min − p_i)/N_i over N_i > 0
//!   (closed form) puts the lower tension exactly at f_min. Always reachable.
//! - N_JB of mixed signs (JB's entries of the same sign: both tendons push q the same way):
//!   raising λ trades one tension for the other, the admissible λ form an interval, and it is
//!   empty when w_c lies beyond JB·[f_min, f_min]. Then no tension pair ≥ f_min gives w_c, and the
//!   closest pair that does respect the floor is f = [f_min, f_min] ([`TensionStatus::HeldAtMin`]).
//!
//! Saturation clamps each tension to f_max; it only happens when no admissible pair fits below
//! f_max, because the smallest λ lowers every tension as far as the floor allows.

use xneck_common::TendonVector;

/// |JB| below this (per unit of the largest tension scale) counts as zero: q is not driven.
const SINGULAR_GAIN: f64 = 1e-12;

/// The tension limits (N).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TensionRange {
    /// f_min: both tensions stay at or above it.
    pub min_n: f64,
    /// f_max: each tension is clamped to it.
    pub max_n: f64,
}

/// How the commanded tensions relate to the requested w_c.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TensionStatus {
    /// JB·f = w_c with f_min ≤ f ≤ f_max.
    Exact,
    /// A tension was clamped to f_max: JB·f falls short of w_c.
    CappedAtMax,
    /// No pair ≥ f_min gives w_c (or JB = 0): f = [f_min, f_min], the closest that keeps the floor.
    HeldAtMin,
}

/// Result of one distribution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TensionDistribution {
    /// Commanded tensions [f_L, f_R] (N), within the limits.
    pub tensions: TendonVector,
    /// λ of eq. 8 (N), along the unit null vector.
    pub lambda: f64,
    /// N_JB: unit vector with JB·N_JB = 0 and N_L + N_R ≥ 0.
    pub null_direction: TendonVector,
    /// Whether the limits changed the exact solution.
    pub status: TensionStatus,
}

impl TensionDistribution {
    /// A limit changed the tensions, so JB·f ≠ w_c.
    pub fn saturated(&self) -> bool {
        self.status != TensionStatus::Exact
    }
}

/// Distributes the requested output acceleration `w_c` (JB·f = w_c) over the two tendons.
/// `jb` holds the row JB = J·M⁻¹·Z as [JB_L, JB_R]. Allocates nothing.
pub fn distribute(jb: &TendonVector, w_c: f64, limits: &TensionRange) -> TensionDistribution {
    let floor = TendonVector::from_element(limits.min_n);
    let gain_sq = jb.norm_squared();
    let mut null = TendonVector::new(-jb[1], jb[0]);
    if null.sum() < 0.0 {
        null = -null;
    }
    let held = |null_direction| TensionDistribution {
        tensions: floor,
        lambda: f64::NAN,
        null_direction,
        status: TensionStatus::HeldAtMin,
    };
    if !(gain_sq.is_finite() && w_c.is_finite()) || gain_sq.sqrt() <= SINGULAR_GAIN {
        return held(TendonVector::zeros());
    }
    let null = null / gain_sq.sqrt();
    let particular = jb * (w_c / gain_sq);
    // Admissible λ: particular + λ·null ≥ f_min, i.e. λ ≥ (f_min − p_i)/N_i where N_i > 0 and
    // λ ≤ (f_min − p_i)/N_i where N_i < 0. A zero N_i pins p_i, which must already be ≥ f_min.
    let (mut lowest, mut highest) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..2 {
        let bound = (limits.min_n - particular[i]) / null[i];
        if null[i] > 0.0 {
            lowest = lowest.max(bound);
        } else if null[i] < 0.0 {
            highest = highest.min(bound);
        } else if particular[i] < limits.min_n {
            return held(null);
        }
    }
    if lowest > highest {
        return held(null);
    }
    // With N_L + N_R ≥ 0 and one N_i ≠ 0 at least, the interval is bounded below.
    let lambda = lowest;
    let exact = particular + null * lambda;
    let tensions = exact.map(|f| f.min(limits.max_n));
    let status = if tensions == exact { TensionStatus::Exact } else { TensionStatus::CappedAtMax };
    TensionDistribution { tensions, lambda, null_direction: null, status }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const LIMITS: TensionRange = TensionRange { min_n: 10.0, max_n: 60.0 };

    /// The paper's α₁ row at the Fig. 2 point: B_1L < 0 < B_1R.
    #[test]
    fn opposite_signs_put_the_lower_tension_at_the_floor() {
        let jb = TendonVector::new(-3.0, 2.0);
        let d = distribute(&jb, 40.0, &LIMITS);
        assert_eq!(d.status, TensionStatus::Exact);
        assert!((jb.dot(&d.tensions) - 40.0).abs() < 1e-12);
        assert!((d.tensions.min() - 10.0).abs() < 1e-12);
        assert!(d.null_direction.iter().all(|n| *n > 0.0));
    }

    #[test]
    fn same_signs_beyond_reach_hold_both_at_the_floor() {
        // Both tendons push q up: nothing ≥ 10 N gives less than 10·(1 + 2) = 30.
        let jb = TendonVector::new(1.0, 2.0);
        let d = distribute(&jb, 20.0, &LIMITS);
        assert_eq!(d.status, TensionStatus::HeldAtMin);
        assert_eq!(d.tensions, TendonVector::new(10.0, 10.0));
        // Within reach: exact, and one tension at the floor.
        let d = distribute(&jb, 50.0, &LIMITS);
        assert_eq!(d.status, TensionStatus::Exact);
        assert!((jb.dot(&d.tensions) - 50.0).abs() < 1e-12);
        assert!((d.tensions.min() - 10.0).abs() < 1e-12);
    }

    #[test]
    fn zero_or_nan_gain_holds_the_floor() {
        for (jb, w_c) in [
            (TendonVector::zeros(), 1.0),
            (TendonVector::new(f64::NAN, 1.0), 1.0),
            (TendonVector::new(1.0, -1.0), f64::INFINITY),
        ] {
            let d = distribute(&jb, w_c, &LIMITS);
            assert_eq!(d.status, TensionStatus::HeldAtMin);
            assert_eq!(d.tensions, TendonVector::new(10.0, 10.0));
        }
    }

    #[test]
    fn large_requests_are_capped_at_max() {
        let jb = TendonVector::new(-1.0, 1.0);
        let d = distribute(&jb, 100.0, &LIMITS);
        assert_eq!(d.status, TensionStatus::CappedAtMax);
        assert_eq!(d.tensions, TendonVector::new(10.0, 60.0));
    }

    fn gain() -> impl Strategy<Value = f64> {
        // Magnitudes as JB has on the arm (≈ 10..1000 rad/(s²·N)), both signs, and exact zeros.
        prop_oneof![
            8 => (-3.0..3.0f64).prop_map(|e| 10f64.powf(e.abs()) * e.signum()),
            1 => Just(0.0),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        #[test]
        fn distribution_is_exact_floored_and_minimal(
            jb_l in gain(), jb_r in gain(), w_c in -5.0e4..5.0e4f64
        ) {
            let jb = TendonVector::new(jb_l, jb_r);
            let d = distribute(&jb, w_c, &LIMITS);
            let tolerance = 1e-9 * (1.0 + w_c.abs());
            prop_assert!(d.tensions.iter().all(|f| *f >= LIMITS.min_n - 1e-9 && *f <= LIMITS.max_n));
            match d.status {
                TensionStatus::Exact => {
                    prop_assert!((jb.dot(&d.tensions) - w_c).abs() <= tolerance);
                    prop_assert!(jb.dot(&d.null_direction).abs() <= 1e-12 * jb.norm());
                    // Minimal: a tension that λ raises (N_i > 0) sits at the floor, so any
                    // smaller λ breaks it.
                    let binding = (0..2).any(|i| {
                        d.null_direction[i] > 0.0 && (d.tensions[i] - LIMITS.min_n).abs() <= 1e-6
                    });
                    prop_assert!(binding, "λ not minimal: f = {}, N = {}", d.tensions, d.null_direction);
                }
                TensionStatus::CappedAtMax => {
                    prop_assert!(d.tensions.max() == LIMITS.max_n);
                    // Capping only happens when every admissible pair exceeds f_max: the
                    // uncapped minimal solution does.
                    let uncapped = jb * (w_c / jb.norm_squared()) + d.null_direction * d.lambda;
                    prop_assert!(uncapped.max() > LIMITS.max_n);
                    prop_assert!((uncapped.min() - LIMITS.min_n).abs() <= 1e-6);
                }
                TensionStatus::HeldAtMin => {
                    prop_assert_eq!(d.tensions, TendonVector::from_element(LIMITS.min_n));
                    // Truly out of reach: no pair on a fine grid of the admissible quadrant
                    // gives w_c, i.e. w_c lies beyond the vertex value on the side JB cannot go.
                    let vertex = jb.dot(&d.tensions);
                    let reach_up = jb_l >= 0.0 && jb_r >= 0.0;
                    let reach_down = jb_l <= 0.0 && jb_r <= 0.0;
                    prop_assert!(
                        (reach_up && w_c < vertex) || (reach_down && w_c > vertex),
                        "held at the floor although reachable: jb = {jb}, w_c = {w_c}"
                    );
                }
            }
        }
    }
}
