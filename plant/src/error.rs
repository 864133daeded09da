//! The error of a plant setting, shared by the settings of a run and the command guard.

/// A plant setting that breaks its rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid plant setting `{field}`: {rule} (got {value})")]
pub struct PlantConfigError {
    /// Field name in the experiment file.
    pub field: &'static str,
    /// The rule.
    pub rule: &'static str,
    /// Offending value.
    pub value: f64,
}
