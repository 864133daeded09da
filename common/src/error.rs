//! Errors of the model library.

use thiserror::Error;

/// What can go wrong when building or analysing an arm model.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// A parameter breaks its rule; the message names both.
    #[error("invalid parameter `{field}`: {rule} (got {value})")]
    InvalidParameter {
        /// Field name as written in the TOML file.
        field: &'static str,
        /// The rule it must satisfy.
        rule: &'static str,
        /// The offending value.
        value: f64,
    },
    /// Joint counts are limited to what the fixed-size messages carry.
    #[error("invalid joint count {0}: the arm has 1 to {max} X-joints", max = crate::MAX_JOINTS)]
    JointCount(usize),
    /// The parameter file could not be read or parsed.
    #[error("parameter file: {0}")]
    Config(String),
    /// An output row has the wrong length or is all zeros.
    #[error("invalid output `{0}`: {1}")]
    InvalidOutput(String, &'static str),
    /// Tensions must be finite and non-negative (tendons only pull).
    #[error("invalid tension {0} N: tensions must be finite and >= 0")]
    InvalidTension(f64),
    /// Newton did not reach the requested residual.
    #[error("static equilibrium not found: residual {residual:.3e} N·m after {iterations} iterations")]
    NoEquilibrium {
        /// Iterations spent.
        iterations: usize,
        /// Final residual norm |g − Z·f| (N·m).
        residual: f64,
    },
    /// A matrix that must be invertible is not (e.g. J·M⁻¹·Z = 0).
    #[error("singular {0}")]
    Singular(&'static str),
}
