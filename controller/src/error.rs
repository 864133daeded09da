//! Errors of the controller library.

use thiserror::Error;
use xneck_common::ModelError;

/// What can go wrong when configuring a controller. Control steps themselves never fail.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ControllerError {
    /// A setting breaks its rule; the message names both.
    #[error("invalid controller setting `{field}`: {rule} (got {value})")]
    InvalidSetting {
        /// Field name as written in the TOML file.
        field: &'static str,
        /// The rule it must satisfy.
        rule: &'static str,
        /// The offending value.
        value: f64,
    },
    /// The `output` setting does not name a valid row J for this arm.
    #[error("invalid controller setting `output`: {0}")]
    Output(#[source] ModelError),
    /// The controller's model parameters are invalid.
    #[error("controller model: {0}")]
    Model(#[from] ModelError),
    /// The configuration file could not be parsed.
    #[error("controller config: {0}")]
    Config(String),
}
