//! Re-derives the two parameters the paper leaves out, the pulley radius r and the spring free
//! length l0, from its Fig. 2: the 2-X arm rests at [14.0°, 12.4°] under f = [20, 10] N.
//!
//! At fixed angles the static residual g(α) − Z(α)·f is affine in (r, l0) (g is affine in l0, Z in
//! r), so one exact 2×2 solve gives both; [`crate::analysis::equilibrium`] then confirms it.

use crate::{ArmParams, JointVector, ModelError, TendonArm, TendonVector};
use nalgebra::{Matrix2, Vector2};

/// The paper's Fig. 2 operating point: tensions (N) and the equilibrium they hold (deg).
pub const FIG2_TENSIONS_N: [f64; 2] = [20.0, 10.0];
/// Equilibrium angles of Fig. 2 (deg).
pub const FIG2_EQUILIBRIUM_DEG: [f64; 2] = [14.0, 12.4];

/// r and l0 (m) that make `target_deg` the 2-X equilibrium under `tensions`, other parameters
/// taken from `base`.
pub fn calibrate(
    base: &ArmParams,
    tensions: [f64; 2],
    target_deg: [f64; 2],
) -> Result<(f64, f64), ModelError> {
    let alpha = JointVector::<2>::new(target_deg[0].to_radians(), target_deg[1].to_radians());
    let f = TendonVector::from(tensions);
    let residual_at = |r: f64, l0: f64| -> Result<Vector2<f64>, ModelError> {
        let params = ArmParams { pulley_radius_m: r, spring_free_length_m: l0, ..*base };
        Ok(TendonArm::<2>::new(params)?.static_terms(&alpha, &f).0)
    };
    // Affine: residual(r, l0) = c + A·[r, l0]; unit probes recover A exactly up to rounding.
    let c = residual_at(0.0, 0.0)?;
    let a = Matrix2::from_columns(&[residual_at(1.0, 0.0)? - c, residual_at(0.0, 1.0)? - c]);
    let x = a.lu().solve(&(-c)).ok_or(ModelError::Singular("calibration system"))?;
    Ok((x[0], x[1]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::equilibrium;

    /// Testard et al. 2023, Sec. 3 (Fig. 2): from rest at f = [10, 10] N, the step to f = [20, 10] N
    /// brings the 2-X arm to the stable configuration α = [14.0°, 12.4°]. Written here from the
    /// paper, not from the code's constants.
    const PAPER_STEP_TENSIONS_N: [f64; 2] = [20.0, 10.0];
    const PAPER_STEP_EQUILIBRIUM_DEG: [f64; 2] = [14.0, 12.4];
    /// The paper's precision: angles to one decimal, so half a unit of the last digit.
    const PAPER_PRECISION_DEG: f64 = 0.05;

    /// (r, l0) calibrated on the paper's step.
    fn calibrated() -> (f64, f64) {
        calibrate(&ArmParams::default(), PAPER_STEP_TENSIONS_N, PAPER_STEP_EQUILIBRIUM_DEG).unwrap()
    }

    fn arm(r: f64, l0: f64) -> TendonArm<2> {
        TendonArm::new(ArmParams { pulley_radius_m: r, spring_free_length_m: l0, ..ArmParams::default() })
            .unwrap()
    }

    /// The equilibrium (deg) the arm reaches from rest (α = 0) under `tensions`.
    fn equilibrium_deg(arm: &TendonArm<2>, tensions: [f64; 2]) -> [f64; 2] {
        let eq = equilibrium(arm, &TendonVector::from(tensions), &JointVector::zeros()).unwrap();
        [eq.alpha[0].to_degrees(), eq.alpha[1].to_degrees()]
    }

    fn within_paper_precision(got: [f64; 2], want: [f64; 2]) -> bool {
        got.iter().zip(want).all(|(g, w)| (g - w).abs() <= PAPER_PRECISION_DEG)
    }

    #[test]
    fn the_paper_constants_are_the_ones_calibrated_against() {
        assert_eq!(FIG2_TENSIONS_N, PAPER_STEP_TENSIONS_N);
        assert_eq!(FIG2_EQUILIBRIUM_DEG, PAPER_STEP_EQUILIBRIUM_DEG);
    }

    #[test]
    fn the_calibrated_model_reproduces_the_papers_equilibria() {
        let (r, l0) = calibrated();
        let arm = arm(r, l0);
        let step = equilibrium_deg(&arm, PAPER_STEP_TENSIONS_N);
        assert!(within_paper_precision(step, PAPER_STEP_EQUILIBRIUM_DEG), "{step:?} (r = {r}, l0 = {l0})");
        // The paper's rest configuration: identical springs hold α = [0, 0] under equal tensions.
        let rest = equilibrium_deg(&arm, [10.0, 10.0]);
        assert!(within_paper_precision(rest, [0.0, 0.0]), "{rest:?}");
    }

    #[test]
    fn the_default_parameters_are_that_calibration() {
        let (r, l0) = calibrated();
        let calibrated = equilibrium_deg(&arm(r, l0), PAPER_STEP_TENSIONS_N);
        let default = equilibrium_deg(&TendonArm::new(ArmParams::default()).unwrap(), PAPER_STEP_TENSIONS_N);
        assert!(within_paper_precision(default, PAPER_STEP_EQUILIBRIUM_DEG), "{default:?}");
        // The defaults are the calibration's result written out, not a nearby fit.
        for (d, c) in default.iter().zip(calibrated) {
            assert!((d - c).abs() < 1e-6, "defaults: {default:?}, calibration: {calibrated:?}");
        }
    }

    #[test]
    fn the_papers_precision_pins_both_parameters() {
        // The comparison above discriminates: 2 % off in either parameter breaks it.
        let (r, l0) = calibrated();
        for (r, l0) in [(r * 1.02, l0), (r * 0.98, l0), (r, l0 * 1.02), (r, l0 * 0.98)] {
            let step = equilibrium_deg(&arm(r, l0), PAPER_STEP_TENSIONS_N);
            assert!(
                !within_paper_precision(step, PAPER_STEP_EQUILIBRIUM_DEG),
                "r = {r}, l0 = {l0}: {step:?}"
            );
        }
    }
}
