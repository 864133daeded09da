//! The one error type of the shaper library.

use thiserror::Error;

/// Why an input, a set-up or an analysis request was rejected. Every message names the field and the rule.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ShaperError {
    /// A value that must be finite is NaN or infinite.
    #[error("{field} must be finite (got {value})")]
    NotFinite {
        /// Field name, as written in the input struct.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// A value that must be strictly positive is not.
    #[error("{field} must be > 0 (got {value})")]
    NotPositive {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// A value outside its allowed half-open interval `[min, max)`.
    #[error("{field} must be in [{min}, {max}) (got {value})")]
    OutOfRange {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
        /// Inclusive lower bound.
        min: f64,
        /// Exclusive upper bound.
        max: f64,
    },
    /// A value outside its allowed closed interval `[min, max]`.
    #[error("{field} must be within {min}..={max} (got {value})")]
    NotWithin {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
        /// Inclusive lower bound.
        min: f64,
        /// Inclusive upper bound.
        max: f64,
    },
    /// The filters need more history than the buffers allocated at set-up.
    #[error(
        "the shaping filters need {needed_s:.4} s of history but setup.max_filter_duration_s is \
         {capacity_s:.4} s; raise it"
    )]
    Capacity {
        /// Total filter duration the input asks for, s.
        needed_s: f64,
        /// Duration the set-up allocated for, s.
        capacity_s: f64,
    },
    /// The input changed while a move was being output; moves are rest-to-rest.
    #[error("the input changed while a move is in progress (rest-to-rest moves only; wait for Finished)")]
    MoveInProgress,
    /// An unknown shaper name.
    #[error("unknown shaper '{0}' (expected one of: none, ma, zv, zvd, mzv, ei, ei2, ei3)")]
    UnknownShaper(String),
    /// A recorded signal too short or too flat to identify a mode from.
    #[error("identification: {0}")]
    Identification(String),
}

impl ShaperError {
    /// The field a setting's rule is about, as written in its struct.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            ShaperError::NotFinite { field, .. }
            | ShaperError::NotPositive { field, .. }
            | ShaperError::OutOfRange { field, .. }
            | ShaperError::NotWithin { field, .. } => Some(field),
            _ => None,
        }
    }
}

/// Checks that `value` is finite.
pub(crate) fn finite(field: &'static str, value: f64) -> Result<f64, ShaperError> {
    if value.is_finite() { Ok(value) } else { Err(ShaperError::NotFinite { field, value }) }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(field: &'static str, value: f64) -> Result<f64, ShaperError> {
    if finite(field, value)? > 0.0 { Ok(value) } else { Err(ShaperError::NotPositive { field, value }) }
}

/// Checks that `value` is finite and in `[min, max)`.
pub(crate) fn in_range(field: &'static str, value: f64, min: f64, max: f64) -> Result<f64, ShaperError> {
    if (min..max).contains(&finite(field, value)?) {
        Ok(value)
    } else {
        Err(ShaperError::OutOfRange { field, value, min, max })
    }
}

/// Checks that `value` is finite and in `[min, max]`.
pub(crate) fn within(field: &'static str, value: f64, min: f64, max: f64) -> Result<f64, ShaperError> {
    if (min..=max).contains(&finite(field, value)?) {
        Ok(value)
    } else {
        Err(ShaperError::NotWithin { field, value, min, max })
    }
}
