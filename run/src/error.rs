//! Why an experiment is refused.

use std::fmt::Display;
use xneck_bridge::config::ConfigError;
use xneck_common::ModelError;
use xneck_controller::ControllerError;
use xneck_offline::OfflineError;
use xneck_plant::flexible::FlexibleError;
use xneck_shaper::ShaperError;
use xneck_shaper_node::reference::ShaperProcessError;

/// Why an experiment file (or its `[hosts]`, [`crate::hosts`]) is refused, or its run in this
/// process failed. A broken rule names the key as written in the experiment file and the rule.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The file is not TOML or not an experiment (an unknown key, a wrong type).
    #[error(transparent)]
    Parse(#[from] toml::de::Error),
    /// A key breaks its rule; the value as given.
    #[error("invalid `{key}`: {rule} (got {value})")]
    Setting {
        /// The key in the experiment file, e.g. `plant.rate_hz`.
        key: String,
        /// The rule it must satisfy.
        rule: String,
        /// The offending value.
        value: String,
    },
    /// A key's value breaks a rule that names other keys (`ready_timeout_ms`, the
    /// `controller.rate_hz` of the loop, a host's endpoint).
    #[error("invalid `{key}` {value}: {rule}")]
    Value {
        /// The key in the experiment file.
        key: String,
        /// The offending value (strings quoted).
        value: String,
        /// The rule it must satisfy.
        rule: String,
    },
    /// A key or section breaks a rule about its contents (a host's `roles`, `[hosts]`).
    #[error("invalid `{key}`: {rule}")]
    Rule {
        /// The key or section in the experiment file, e.g. `hosts.robot.roles`.
        key: String,
        /// The rule.
        rule: String,
    },
    /// Two settings that go together, one without the other.
    #[error("`{first}` and `{second}` go together: set both or neither")]
    Together {
        /// The first, e.g. `kind = "open-loop"`.
        first: &'static str,
        /// The second.
        second: &'static str,
    },
    /// A setting that only a computed-torque experiment has.
    #[error("`{setting}` needs `kind = \"computed-torque\"`{why}")]
    NeedsComputedTorque {
        /// The setting or section, e.g. `[inversion]`.
        setting: &'static str,
        /// Why, in parentheses with a leading space, or empty.
        why: &'static str,
    },
    /// A `[hosts.<name>]` whose name is no iceoryx2 domain name.
    #[error("invalid host name `{name}`: use characters from [A-Za-z0-9_-]")]
    HostName {
        /// The name.
        name: String,
    },
    /// `[controller]` is refused beyond its own keys (its model).
    #[error("in [controller]: {0}")]
    Controller(#[source] ControllerError),
    /// The shaper's settings (its move, its inversion) are refused.
    #[error("in [{section}]: {source}")]
    Shaper {
        /// The section of the move: `reference` or `tool_move`.
        section: &'static str,
        /// What the shaper process's settings check said.
        source: ShaperProcessError,
    },
    /// A key of the move breaks its rule (the shaper's message names the rule).
    #[error("invalid `{key}`: {source}")]
    Move {
        /// The key, e.g. `reference.move_time_s`.
        key: String,
        /// The move's rule.
        source: ShaperError,
    },
    /// `plant.flexible` is refused.
    #[error("in `plant.flexible`: {0}")]
    Flexible(#[source] FlexibleError),
    /// `[bridge]` has no usable device address.
    #[error("in [bridge]: {0}")]
    Bridge(#[source] ConfigError),
    /// `[inversion]` is refused.
    #[error("in [inversion]: {0}")]
    Inversion(#[source] ModelError),
    /// A role's parameter file (`plant.params`, `model.params`) cannot be read or is refused.
    #[error("invalid `{key}` {}: {detail}", path.display())]
    Params {
        /// The key: `plant.params` or `model.params`.
        key: &'static str,
        /// The file as read (relative paths start at the experiment file's directory).
        path: std::path::PathBuf,
        /// Why: the system's error, or the parameter file's broken rule.
        detail: String,
    },
    /// A process's settings could not be written as TOML (a bug).
    #[error("writing a process's settings as TOML: {0}")]
    Settings(#[from] toml::ser::Error),
    /// The experiment in this process failed ([`Experiment::offline`]).
    #[error(transparent)]
    Offline(#[from] OfflineError),
}

impl ExperimentError {
    /// `key` breaks `rule`; `value` as given.
    pub(crate) fn setting(key: impl Into<String>, rule: impl Into<String>, value: impl Display) -> Self {
        Self::Setting { key: key.into(), rule: rule.into(), value: value.to_string() }
    }

    /// `key`'s `value` breaks `rule`.
    pub(crate) fn value(key: impl Into<String>, value: impl Display, rule: impl Into<String>) -> Self {
        Self::Value { key: key.into(), value: value.to_string(), rule: rule.into() }
    }

    /// `key` breaks `rule`.
    pub(crate) fn rule(key: impl Into<String>, rule: impl Into<String>) -> Self {
        Self::Rule { key: key.into(), rule: rule.into() }
    }
}
