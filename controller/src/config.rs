//! Controller settings, read from TOML: output row, PID gains, tension limits and rate.

use crate::ControllerError;
use serde::{Deserialize, Serialize};
use xneck_common::params::first_broken_rule;
use xneck_common::{JointVector, Output};

/// Largest `rate_hz` of the control law (Hz).
pub const MAX_RATE_HZ: f64 = 100_000.0;

/// Typed controller configuration. Missing keys take their defaults, unknown keys are errors.
///
/// The default gains place the three closed-loop poles of the output error,
/// s³ + kd·s² + kp·s + ki = (s + 50)³, at −50 rad/s. Softer gains track a one-second move as
/// well with a perfect model, but with the controller's spring stiffness 10 % too high the
/// lightly damped zero dynamics of α₂ (≈ −4 ± 23i rad/s) starts to oscillate and grow below
/// about (s + 40)³ (docs/reproduction-ctc.md, model-error study).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Controlled output q = J·α: `alpha<i>`, `gamma` or `row:J1,...,JN`. Default `gamma`.
    #[serde(with = "output_text")]
    pub output: Output,
    /// kp: proportional gain on e = q_d − q (1/s²). Default 7500.
    pub kp_per_s2: f64,
    /// kd: derivative gain on ė (1/s). Default 150.
    pub kd_per_s: f64,
    /// ki: integral gain on ∫e dt (1/s³). Default 125000; the error loop is stable for
    /// ki < kp·kd (Routh).
    pub ki_per_s3: f64,
    /// f_min: smallest tension the distribution keeps in both tendons (N). Default 10, as in the
    /// paper's experiments.
    pub f_min_n: f64,
    /// f_max: saturation of each tendon tension (N), > f_min. Default 50.
    pub f_max_n: f64,
    /// Control rate (Hz): the tensions are held constant for 1/rate_hz. Default 1000;
    /// at most 100000.
    pub rate_hz: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            output: Output::Gamma,
            kp_per_s2: 7500.0,
            kd_per_s: 150.0,
            ki_per_s3: 125_000.0,
            f_min_n: 10.0,
            f_max_n: 50.0,
            rate_hz: 1000.0,
        }
    }
}

impl ControllerConfig {
    /// Parses and validates a TOML configuration.
    pub fn from_toml(text: &str) -> Result<Self, ControllerError> {
        let config: Self = toml::from_str(text).map_err(|e| ControllerError::Config(e.to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// The resolved configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("plain struct of numbers and an output name always serializes")
    }

    /// Checks every numeric rule; the error names the first field that breaks one. The output's
    /// row is checked by [`ControllerConfig::row`], which needs the joint count.
    pub fn validate(&self) -> Result<(), ControllerError> {
        let fields = [
            ("kp_per_s2", self.kp_per_s2),
            ("kd_per_s", self.kd_per_s),
            ("ki_per_s3", self.ki_per_s3),
            ("f_min_n", self.f_min_n),
            ("f_max_n", self.f_max_n),
            ("rate_hz", self.rate_hz),
        ];
        let rules = [
            (
                "f_max_n",
                self.f_max_n,
                self.f_max_n > self.f_min_n,
                "must be > f_min_n (no tension pair would fit between the limits)",
            ),
            ("rate_hz", self.rate_hz, self.rate_hz > 0.0, "must be > 0"),
            ("rate_hz", self.rate_hz, self.rate_hz <= MAX_RATE_HZ, "must be at most 100000"),
        ];
        match first_broken_rule(&fields, &rules) {
            Some((field, rule, value)) => Err(ControllerError::InvalidSetting { field, rule, value }),
            None => Ok(()),
        }
    }

    /// The row J of `output` for an N-joint arm: right length, finite, not all zeros.
    pub fn row<const N: usize>(&self) -> Result<JointVector<N>, ControllerError> {
        self.output.row::<N>().map_err(ControllerError::Output)
    }

    /// Control period 1/rate_hz (s).
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// `output` as its text (`alpha2`, `gamma`, `row:1,0.5`): [`Output`]'s `Display` and `FromStr`.
mod output_text {
    use serde::{Deserialize as _, Deserializer, Serializer, de::Error as _};
    use xneck_common::Output;

    pub fn serialize<S: Serializer>(output: &Output, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(output)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Output, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse().map_err(|e| D::Error::custom(format!("invalid controller setting `output`: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_reads_and_writes_as_its_text() {
        for (text, output) in [
            ("alpha1", Output::Joint(1)),
            ("gamma", Output::Gamma),
            ("row:1,0.5", Output::Row(vec![1.0, 0.5])),
        ] {
            let config = ControllerConfig::from_toml(&format!("output = \"{text}\"")).unwrap();
            assert_eq!(config.output, output);
            assert!(config.to_toml().contains(&format!("output = \"{text}\"")), "{}", config.to_toml());
            assert_eq!(ControllerConfig::from_toml(&config.to_toml()).unwrap(), config);
        }
    }

    #[test]
    fn an_unknown_output_is_refused_naming_the_field() {
        for text in ["beta", "alpha9", "row:1,x"] {
            let e = ControllerConfig::from_toml(&format!("output = \"{text}\"")).unwrap_err().to_string();
            assert!(e.contains("`output`") && e.contains(text), "{text}: {e}");
        }
    }
}
