//! Why an identification was refused or failed; every message names its cause.

use std::path::PathBuf;
use xneck_common::ModelError;

/// A refusal or a failure of [`crate::identify`] and [`crate::Record`].
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    /// The record file or directory could not be read.
    #[error("cannot read the record {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The CSV is malformed (a row of the wrong width, a field that is no number).
    #[error("malformed record {path}: {message}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        message: String,
    },
    /// A column the fit needs is not in the record.
    #[error("the record {path} has no column `{column}`")]
    MissingColumn {
        /// The column.
        column: String,
        /// The file.
        path: PathBuf,
    },
    /// The record is of another arm than the one asked for.
    #[error("the record has {found} joints (alpha_rad_1..{found}), but {expected} were asked for")]
    JointCount {
        /// Joints asked for.
        expected: usize,
        /// Joints in the record.
        found: usize,
    },
    /// Too few samples, or times that do not increase.
    #[error("the record is too short: {reason}")]
    TooShort {
        /// What is missing.
        reason: String,
    },
    /// No segment in which the arm rests: the statics (and the noise) cannot be read off.
    #[error(
        "the record has no rest segment (every angle constant within one encoder count for at least {min_s} s): \
         the statics and the noise cannot be read off it; hold a few tensions until the arm rests"
    )]
    NoRest {
        /// The shortest rest looked for (s).
        min_s: f64,
    },
    /// A `--free` name that is no parameter.
    #[error("`{name}` is no arm parameter (names: {known})")]
    UnknownParameter {
        /// The name given.
        name: String,
        /// The parameters' names, comma-separated.
        known: String,
    },
    /// A fit option that breaks its rule.
    #[error("invalid identification option `{field}`: {rule} (got {value})")]
    InvalidOption {
        /// The option.
        field: &'static str,
        /// The rule.
        rule: &'static str,
        /// Offending value.
        value: f64,
    },
    /// The record's tensions do not excite a parameter: its column of the Jacobian is within the
    /// noise, or its 95 % interval is wider than its value.
    #[error(
        "{name} not identifiable from this record: {detail}; fix it (leave it out of --free) or excite it"
    )]
    NotIdentifiable {
        /// The parameter.
        name: &'static str,
        /// The figures.
        detail: String,
    },
    /// Two parameters the record cannot tell apart.
    #[error(
        "{first} and {second} cannot be told apart from this record (correlation {correlation:.4}, \
         {detail}): fix one, e.g. {fix} (leave it out of --free)"
    )]
    Indistinguishable {
        /// One parameter.
        first: &'static str,
        /// The other.
        second: &'static str,
        /// Their correlation.
        correlation: f64,
        /// The one to fix: the less determined.
        fix: &'static str,
        /// The figures.
        detail: String,
    },
    /// The fitted model leaves residuals far above the record's noise.
    #[error(
        "the model does not explain the record: the residual RMS of alpha_rad_{joint} is {rms_rad:.3e} rad, \
         over 3x the noise its rest segments show ({noise_rad:.3e} rad)"
    )]
    Unexplained {
        /// The angle, from 1.
        joint: usize,
        /// Its residual RMS (rad).
        rms_rad: f64,
        /// The noise of the rest segments (rad).
        noise_rad: f64,
    },
    /// The model cannot be evaluated at some parameters (invalid set, no equilibrium).
    #[error("the model failed: {0}")]
    Model(#[from] ModelError),
    /// The solver stopped without a fit.
    #[error("the least-squares solver failed in the {stage} stage: {reason}")]
    Solver {
        /// statics, dynamics or joint.
        stage: &'static str,
        /// Its termination.
        reason: String,
    },
}
