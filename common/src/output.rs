//! The controlled (or analysed) output q = J·α.

use crate::{JointVector, MAX_JOINTS, ModelError};
use std::fmt;
use std::str::FromStr;

/// Which combination of joint angles is the output.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// α_i, 1-based as in the paper (`alpha1`, `alpha2`, ...).
    Joint(usize),
    /// γ = Σ α_i, the orientation of the last bar (`gamma`).
    Gamma,
    /// Any row J given by the user (`row:1,0.5`).
    Row(Vec<f64>),
}

impl Output {
    /// Every named output of an N-joint arm: alpha1..alphaN, then gamma.
    pub fn all_named(n: usize) -> Vec<Output> {
        (1..=n).map(Output::Joint).chain(std::iter::once(Output::Gamma)).collect()
    }

    /// The row J for an N-joint arm, checked: right length, finite, not all zeros.
    pub fn row<const N: usize>(&self) -> Result<JointVector<N>, ModelError> {
        let row: JointVector<N> = match self {
            Output::Joint(i) if (1..=N).contains(i) => JointVector::from_fn(|k, _| f64::from(k + 1 == *i)),
            Output::Joint(_) => {
                return Err(ModelError::InvalidOutput(self.to_string(), "joint index must be 1..=joints"));
            }
            Output::Gamma => JointVector::from_element(1.0),
            Output::Row(values) => {
                if values.len() != N {
                    return Err(ModelError::InvalidOutput(self.to_string(), "row length must equal joints"));
                }
                JointVector::from_column_slice(values)
            }
        };
        if row.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::InvalidOutput(self.to_string(), "row entries must be finite"));
        }
        if row.iter().all(|v| *v == 0.0) {
            return Err(ModelError::InvalidOutput(self.to_string(), "row must not be all zeros"));
        }
        Ok(row)
    }
}

impl Output {
    /// q = J·α for the joint angles `alpha` (any supported joint count), computed as the
    /// controller computes it (same operations, same bits).
    pub fn value(&self, alpha: &[f64]) -> Result<f64, ModelError> {
        crate::with_joints!(alpha.len(), N => self.row::<N>().map(|row| row.dot(&JointVector::<N>::from_column_slice(alpha))))
    }
}

impl fmt::Display for Output {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Output::Joint(i) => write!(f, "alpha{i}"),
            Output::Gamma => write!(f, "gamma"),
            Output::Row(v) => {
                let parts: Vec<String> = v.iter().map(|x| x.to_string()).collect();
                write!(f, "row:{}", parts.join(","))
            }
        }
    }
}

impl FromStr for Output {
    type Err = ModelError;

    /// `alpha1`..`alpha8`, `gamma`, or `row:J1,J2,...`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |rule| ModelError::InvalidOutput(s.to_string(), rule);
        if s == "gamma" {
            return Ok(Output::Gamma);
        }
        if let Some(index) = s.strip_prefix("alpha") {
            let i: usize = index.parse().map_err(|_| bad("expected alpha<1..8>"))?;
            return if (1..=MAX_JOINTS).contains(&i) {
                Ok(Output::Joint(i))
            } else {
                Err(bad("expected alpha<1..8>"))
            };
        }
        if let Some(values) = s.strip_prefix("row:") {
            let row: Result<Vec<f64>, _> = values.split(',').map(|v| v.trim().parse::<f64>()).collect();
            return row.map(Output::Row).map_err(|_| bad("row entries must be numbers"));
        }
        Err(bad("expected alpha<i>, gamma or row:J1,J2,..."))
    }
}
