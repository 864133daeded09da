//! Deformation compensation (eq. 7 and eq. 10): the tool tilt that cancels the static deflection of the
//! load, computed from the shaper's own estimates of the modes.
//!
//! Tool frame: the load lies along the tool x axis; its two bending directions are the tool y and z
//! axes. A tilt `[θ_y, θ_z]` is the small rotation that moves the rigid load tip by `l·θ_y` along y and
//! `l·θ_z` along z (about z by θ_y, then about y by −θ_z).

use crate::error::{ShaperError, positive};
use crate::stage::ModeEstimate;
use serde::{Deserialize, Serialize};

/// Estimates the compensation is computed from (they may differ from the plant's true values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Compensation {
    /// Load length l, m. Default 0.25 (the paper's beam).
    pub length_m: f64,
    /// Estimate of the bending mode along tool y. Default 2.2 Hz, ξ = 0.001.
    pub mode_y: ModeEstimate,
    /// Estimate of the bending mode along tool z. Default 2.2 Hz, ξ = 0.001.
    pub mode_z: ModeEstimate,
    /// Estimated static tip deflection per unit root acceleration, in units of 1/ω² (1 for the paper's
    /// lumped model, eq. 4; about 1.566 for a uniform beam's first mode). Default 1.
    pub translation_participation: f64,
}

impl Default for Compensation {
    fn default() -> Self {
        Self {
            length_m: 0.25,
            mode_y: ModeEstimate::default(),
            mode_z: ModeEstimate::default(),
            translation_participation: 1.0,
        }
    }
}

impl Compensation {
    /// Checks the length, both modes and the participation factor.
    pub fn validate(&self) -> Result<(), ShaperError> {
        positive("length_m", self.length_m)?;
        self.mode_y.validate()?;
        self.mode_z.validate()?;
        positive("translation_participation", self.translation_participation)?;
        Ok(())
    }

    /// The compensating tilt for a tool moving with `velocity` and `acceleration` (tool frame, m/s and
    /// m/s²): minus the deflection angle of eq. 7, θ = −(2ξ/(lω))·ẏ − ÿ/(lω²), scaled by the
    /// participation estimate. The x components are ignored (no axial deformation).
    pub fn tilt_rad(&self, velocity: [f64; 3], acceleration: [f64; 3]) -> [f64; 2] {
        let one = |m: &ModeEstimate, v: f64, a: f64| {
            let w = m.omega_rad_s();
            self.translation_participation * (2.0 * m.damping * w * v + a) / (self.length_m * w * w)
        };
        [one(&self.mode_y, velocity[1], acceleration[1]), one(&self.mode_z, velocity[2], acceleration[2])]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilt_cancels_the_static_deflection_of_eq_7() {
        let c = Compensation::default();
        let w = c.mode_y.omega_rad_s();
        let tilt = c.tilt_rad([0.0, 0.0, 0.3], [5.0, 1.0, 0.0]);
        // l·θ_y equals the static deflection a/ω² it cancels; along z only the damping term remains.
        assert!((c.length_m * tilt[0] - 1.0 / (w * w)).abs() < 1e-15);
        assert!((c.length_m * tilt[1] - 2.0 * 0.001 * 0.3 / w).abs() < 1e-15);
        let bad = Compensation { length_m: 0.0, ..c };
        assert_eq!(bad.validate().unwrap_err().to_string(), "length_m must be > 0 (got 0)");
    }
}
