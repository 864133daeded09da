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
    use crate::params::{CALIBRATED_PULLEY_RADIUS_M, CALIBRATED_SPRING_FREE_LENGTH_M};

    #[test]
    fn defaults_are_the_calibrated_values() {
        let (r, l0) = calibrate(&ArmParams::default(), FIG2_TENSIONS_N, FIG2_EQUILIBRIUM_DEG).unwrap();
        assert!((r - CALIBRATED_PULLEY_RADIUS_M).abs() < 1e-12, "r = {r:.15}, l0 = {l0:.15}");
        assert!((l0 - CALIBRATED_SPRING_FREE_LENGTH_M).abs() < 1e-12, "r = {r:.15}, l0 = {l0:.15}");
        // The expectation for this model: r ≈ 7.3 mm, l0 ≈ 45 mm.
        assert!((r - 0.0073).abs() < 0.0001 && (l0 - 0.045).abs() < 0.0005);
    }

    #[test]
    fn default_equilibrium_is_fig2() {
        let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
        let eq = equilibrium(&arm, &TendonVector::from(FIG2_TENSIONS_N), &JointVector::zeros()).unwrap();
        for (got, want) in eq.alpha.iter().zip(FIG2_EQUILIBRIUM_DEG) {
            assert!((got.to_degrees() - want).abs() < 1e-4, "{} vs {want}", got.to_degrees());
        }
    }
}
