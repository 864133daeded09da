//! What an identification found, serializable (`xneck identify arm --json`).

use serde::Serialize;
use xneck_common::ArmParams;

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParameterEstimate {
    /// Its field name in a parameter file.
    pub name: &'static str,
    /// Where the fit started.
    pub start: f64,
    /// The estimate.
    pub estimate: f64,
    /// Standard error, both noise sources.
    pub standard_error: f64,
    /// The part of it the encoder quantization accounts for.
    pub standard_error_quantization: f64,
    /// The part of it the tension noise accounts for.
    pub standard_error_tension: f64,
    /// 95 % interval: estimate ∓ 1.96 standard errors.
    pub ci95_low: f64,
    /// Upper end of the 95 % interval.
    pub ci95_high: f64,
    /// estimate / start − 1.
    pub relative_change: f64,
}

/// The noise the fit assumed, and where each figure came from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NoiseFigures {
    /// One encoder count (rad); none for exact angles.
    pub count_rad: Option<f64>,
    /// Counts per revolution.
    pub counts_per_rev: Option<f64>,
    /// "given", "inferred" (the smallest step between readings) or "exact".
    pub counts_source: &'static str,
    /// σ of the recorded tensions' noise (N).
    pub tension_noise_n: f64,
    /// "given" or "estimated" (the rests' tension scatter).
    pub tension_noise_source: &'static str,
    /// σ of one angle reading (rad): count/√12 (or the rests' scatter if larger).
    pub angle_noise_rad: f64,
    /// Rest segments found.
    pub rest_segments: usize,
    /// Held-tension segments found (their recorded tensions averaged before the fit).
    pub held_segments: usize,
    /// Share of the samples inside held segments.
    pub held_share: f64,
}

/// One stage of the fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageReport {
    /// statics, dynamics or joint.
    pub stage: &'static str,
    /// The parameters it freed.
    pub free: Vec<&'static str>,
    /// Residual evaluations.
    pub evaluations: usize,
    /// Why the solver stopped.
    pub termination: String,
    /// ½·Σ (weighted residual)² at its end.
    pub cost: f64,
}

/// The result of [`crate::identify`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Identification {
    /// Joints of the arm.
    pub joints: usize,
    /// Samples of the record.
    pub samples: usize,
    /// Its duration (s).
    pub duration_s: f64,
    /// The noise model.
    pub noise: NoiseFigures,
    /// Per free parameter, in the order of [`crate::FreeParam::ALL`].
    pub parameters: Vec<ParameterEstimate>,
    /// The names of the correlation matrix's rows and columns.
    pub correlation_names: Vec<&'static str>,
    /// Correlation of the estimates.
    pub correlation: Vec<Vec<f64>>,
    /// RMS of measured − simulated, per angle (rad).
    pub residual_rms_rad: Vec<f64>,
    /// The stages, in order.
    pub stages: Vec<StageReport>,
    /// What the fit noticed that did not refuse it (e.g. a high but resolved correlation).
    pub notes: Vec<String>,
    /// The fitted set (the start set with the estimates in); write it with [`ArmParams::to_toml`].
    pub fitted: ArmParams,
}
