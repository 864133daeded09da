//! Physical parameters of the n-X tendon arm, read from TOML.
//!
//! Every joint of the stack is identical. Defaults are the prototype of Testard et al. (2023);
//! the pulley radius and spring free length are not in the paper and come from the calibration in
//! [`crate::calibration`] (static equilibrium [14.0°, 12.4°] under f = [20, 10] N).

use crate::ModelError;
use serde::{Deserialize, Serialize};

/// Calibrated pulley radius r (m); re-derived by `xneck calibrate` and the `calibration` tests.
pub const CALIBRATED_PULLEY_RADIUS_M: f64 = 0.007_302_401_671_591;
/// Calibrated spring free length l0 (m); re-derived like [`CALIBRATED_PULLEY_RADIUS_M`].
pub const CALIBRATED_SPRING_FREE_LENGTH_M: f64 = 0.044_963_408_672_448;

/// Geometry, inertia, springs, tendon routing and friction of one X-joint (all joints alike).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmParams {
    /// b: length of the base and top bars (m). Default 0.05.
    pub bar_length_m: f64,
    /// L: length of the two crossed bars (m), L > b. Default 0.1.
    pub diagonal_length_m: f64,
    /// Mass of each top bar (kg), a uniform rod. Default 0.162.
    pub top_bar_mass_kg: f64,
    /// Mass of each crossed bar (kg), a uniform rod. Default 0.026.
    pub diagonal_mass_kg: f64,
    /// k: stiffness of each side spring (N/m). Default 600.
    pub spring_stiffness_n_per_m: f64,
    /// l0: free length of each side spring (m). Default: calibrated, ≈ 0.04496.
    pub spring_free_length_m: f64,
    /// r: radius of the tendon pulleys (m). Default: calibrated, ≈ 0.007302.
    pub pulley_radius_m: f64,
    /// f_v: viscous friction of each of the four pivots (N·m/(rad/s)). Default 0.02.
    pub pivot_friction_nm_s_per_rad: f64,
}

impl Default for ArmParams {
    fn default() -> Self {
        Self {
            bar_length_m: 0.05,
            diagonal_length_m: 0.1,
            top_bar_mass_kg: 0.162,
            diagonal_mass_kg: 0.026,
            spring_stiffness_n_per_m: 600.0,
            spring_free_length_m: CALIBRATED_SPRING_FREE_LENGTH_M,
            pulley_radius_m: CALIBRATED_PULLEY_RADIUS_M,
            pivot_friction_nm_s_per_rad: 0.02,
        }
    }
}

impl ArmParams {
    /// Parses a TOML parameter set; missing keys take their defaults, unknown keys are errors.
    pub fn from_toml(text: &str) -> Result<Self, ModelError> {
        let params: Self = toml::from_str(text).map_err(|e| ModelError::Config(e.to_string()))?;
        params.validate()?;
        Ok(params)
    }

    /// The resolved set as TOML (what `xneck params` prints).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("plain numeric struct always serializes")
    }

    /// Checks every rule; the error names the first field that breaks one.
    pub fn validate(&self) -> Result<(), ModelError> {
        let fields = [
            ("bar_length_m", self.bar_length_m),
            ("diagonal_length_m", self.diagonal_length_m),
            ("top_bar_mass_kg", self.top_bar_mass_kg),
            ("diagonal_mass_kg", self.diagonal_mass_kg),
            ("spring_stiffness_n_per_m", self.spring_stiffness_n_per_m),
            ("spring_free_length_m", self.spring_free_length_m),
            ("pulley_radius_m", self.pulley_radius_m),
            ("pivot_friction_nm_s_per_rad", self.pivot_friction_nm_s_per_rad),
        ];
        let rules = [
            ("bar_length_m", self.bar_length_m, self.bar_length_m > 0.0, "must be > 0"),
            (
                "diagonal_length_m",
                self.diagonal_length_m,
                self.diagonal_length_m > self.bar_length_m,
                "must be > bar_length_m (L > b, or the X-joint cannot cross)",
            ),
            (
                "top_bar_mass_kg",
                self.top_bar_mass_kg,
                self.top_bar_mass_kg > 0.0,
                "must be > 0 (the mass matrix must be positive definite)",
            ),
        ];
        match first_broken_rule(&fields, &rules) {
            Some((field, rule, value)) => Err(ModelError::InvalidParameter { field, rule, value }),
            None => Ok(()),
        }
    }
}

/// A broken rule: the field's name as written in its TOML file, the rule, the offending value.
pub type BrokenRule = (&'static str, &'static str, f64);

/// The first broken rule of a validated config: every one of `fields` must be finite and ≥ 0,
/// then every `(field, value, holds, rule)` of `rules` must hold.
pub fn first_broken_rule(
    fields: &[(&'static str, f64)],
    rules: &[(&'static str, f64, bool, &'static str)],
) -> Option<BrokenRule> {
    let basic = fields.iter().find_map(|&(field, value)| {
        if !value.is_finite() {
            Some((field, "must be finite", value))
        } else if value < 0.0 {
            Some((field, "must be >= 0", value))
        } else {
            None
        }
    });
    basic.or_else(|| rules.iter().find(|r| !r.2).map(|&(field, value, _, rule)| (field, rule, value)))
}

/// Checks a joint count against the supported range 1..=[`crate::MAX_JOINTS`].
pub fn check_joint_count(n: usize) -> Result<usize, ModelError> {
    if (1..=crate::MAX_JOINTS).contains(&n) { Ok(n) } else { Err(ModelError::JointCount(n)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error_of(text: &str) -> String {
        ArmParams::from_toml(text).unwrap_err().to_string()
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let p = ArmParams::default();
        assert_eq!(ArmParams::from_toml(&p.to_toml()).unwrap(), p);
        assert_eq!(ArmParams::from_toml("").unwrap(), p);
    }

    #[test]
    fn each_rule_names_its_field() {
        let cases = [
            ("diagonal_length_m = 0.05", "diagonal_length_m", "L > b"),
            ("diagonal_length_m = 0.04", "diagonal_length_m", "L > b"),
            ("bar_length_m = 0.0", "bar_length_m", "> 0"),
            ("top_bar_mass_kg = -0.1", "top_bar_mass_kg", ">= 0"),
            ("top_bar_mass_kg = 0.0", "top_bar_mass_kg", "positive definite"),
            ("diagonal_mass_kg = -1.0", "diagonal_mass_kg", ">= 0"),
            ("spring_stiffness_n_per_m = -600.0", "spring_stiffness_n_per_m", ">= 0"),
            ("pulley_radius_m = nan", "pulley_radius_m", "finite"),
            ("spring_free_length_m = inf", "spring_free_length_m", "finite"),
            ("pivot_friction_nm_s_per_rad = -0.02", "pivot_friction_nm_s_per_rad", ">= 0"),
        ];
        for (text, field, rule) in cases {
            let e = error_of(text);
            assert!(e.contains(field) && e.contains(rule), "{text}: {e}");
        }
    }

    #[test]
    fn unknown_keys_and_bad_types_are_errors() {
        assert!(error_of("bar_lenght_m = 0.05").contains("unknown field"));
        assert!(error_of("bar_length_m = \"long\"").contains("bar_length_m"));
    }

    #[test]
    fn joint_count_is_checked() {
        assert!(check_joint_count(0).is_err());
        assert!(check_joint_count(9).unwrap_err().to_string().contains("1 to 8"));
        assert_eq!(check_joint_count(8), Ok(8));
        assert!(crate::TendonArm::<9>::new(ArmParams::default()).is_err());
    }
}
