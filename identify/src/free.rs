//! The parameters a fit can free: the fields of [`ArmParams`], by name.

use crate::error::IdentifyError;
use serde::Serialize;
use xneck_common::ArmParams;

/// One field of [`ArmParams`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FreeParam {
    /// `pulley_radius_m` (r).
    PulleyRadius,
    /// `spring_stiffness_n_per_m` (k).
    SpringStiffness,
    /// `spring_free_length_m` (l0).
    SpringFreeLength,
    /// `top_bar_mass_kg`.
    TopBarMass,
    /// `diagonal_mass_kg`.
    DiagonalMass,
    /// `pivot_friction_nm_s_per_rad`.
    PivotFriction,
    /// `bar_length_m` (b), known by default.
    BarLength,
    /// `diagonal_length_m` (L), known by default.
    DiagonalLength,
}

impl FreeParam {
    /// Every parameter, in the order of the reports.
    pub const ALL: [Self; 8] = [
        Self::PulleyRadius,
        Self::SpringStiffness,
        Self::SpringFreeLength,
        Self::TopBarMass,
        Self::DiagonalMass,
        Self::PivotFriction,
        Self::BarLength,
        Self::DiagonalLength,
    ];
    /// What is fitted by default: all but the bar lengths (known).
    pub const DEFAULT: [Self; 6] = [
        Self::PulleyRadius,
        Self::SpringStiffness,
        Self::SpringFreeLength,
        Self::TopBarMass,
        Self::DiagonalMass,
        Self::PivotFriction,
    ];
    /// The names of [`FreeParam::ALL`].
    pub const NAMES: [&'static str; 8] = [
        "pulley_radius_m",
        "spring_stiffness_n_per_m",
        "spring_free_length_m",
        "top_bar_mass_kg",
        "diagonal_mass_kg",
        "pivot_friction_nm_s_per_rad",
        "bar_length_m",
        "diagonal_length_m",
    ];

    /// The field's name in a parameter file.
    pub fn name(self) -> &'static str {
        Self::NAMES[Self::ALL.iter().position(|p| *p == self).unwrap_or(0)]
    }

    /// The parameter named `name`.
    pub fn parse(name: &str) -> Result<Self, IdentifyError> {
        Self::NAMES.iter().position(|n| *n == name).map(|i| Self::ALL[i]).ok_or_else(|| {
            IdentifyError::UnknownParameter { name: name.to_string(), known: Self::NAMES.join(", ") }
        })
    }

    /// A comma-separated list of names (`--free`), duplicates dropped, in the given order.
    pub fn parse_list(list: &str) -> Result<Vec<Self>, IdentifyError> {
        let mut out = Vec::new();
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let p = Self::parse(name)?;
            if !out.contains(&p) {
                out.push(p);
            }
        }
        Ok(out)
    }

    /// Seen by the statics (r, k, l0 and the bar lengths): the rest segments constrain it.
    pub fn is_static(self) -> bool {
        !matches!(self, Self::TopBarMass | Self::DiagonalMass | Self::PivotFriction)
    }

    /// Its value in `p`.
    pub fn get(self, p: &ArmParams) -> f64 {
        match self {
            Self::PulleyRadius => p.pulley_radius_m,
            Self::SpringStiffness => p.spring_stiffness_n_per_m,
            Self::SpringFreeLength => p.spring_free_length_m,
            Self::TopBarMass => p.top_bar_mass_kg,
            Self::DiagonalMass => p.diagonal_mass_kg,
            Self::PivotFriction => p.pivot_friction_nm_s_per_rad,
            Self::BarLength => p.bar_length_m,
            Self::DiagonalLength => p.diagonal_length_m,
        }
    }

    /// Sets its value in `p`.
    pub fn set(self, p: &mut ArmParams, value: f64) {
        let field = match self {
            Self::PulleyRadius => &mut p.pulley_radius_m,
            Self::SpringStiffness => &mut p.spring_stiffness_n_per_m,
            Self::SpringFreeLength => &mut p.spring_free_length_m,
            Self::TopBarMass => &mut p.top_bar_mass_kg,
            Self::DiagonalMass => &mut p.diagonal_mass_kg,
            Self::PivotFriction => &mut p.pivot_friction_nm_s_per_rad,
            Self::BarLength => &mut p.bar_length_m,
            Self::DiagonalLength => &mut p.diagonal_length_m,
        };
        *field = value;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_the_fields_of_a_parameter_file() {
        let p = ArmParams::default();
        let text = p.to_toml();
        for param in FreeParam::ALL {
            assert!(text.contains(param.name()), "{}", param.name());
            assert_eq!(FreeParam::parse(param.name()).unwrap(), param);
            let mut q = p;
            param.set(&mut q, 2.0 * param.get(&p));
            assert_eq!(param.get(&q), 2.0 * param.get(&p));
        }
        let list = FreeParam::parse_list("top_bar_mass_kg, pulley_radius_m,top_bar_mass_kg").unwrap();
        assert_eq!(list, vec![FreeParam::TopBarMass, FreeParam::PulleyRadius]);
        let e = FreeParam::parse_list("mass").unwrap_err().to_string();
        assert!(e.contains("`mass`") && e.contains("diagonal_mass_kg"), "{e}");
    }
}
