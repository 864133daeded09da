//! The kinds of experiment.

use serde::{Deserialize, Serialize};

/// What kind of experiment, hence which processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ExperimentKind {
    /// Computed-torque control of one output: plant, controller, shaper.
    #[default]
    ComputedTorque,
    /// No control law: the plant alone applies a tension step (`plant.open_loop_tension_n`), or
    /// the controller role plays an `[excitation]`'s tensions.
    OpenLoop,
    /// A shaped tool move on the flexible load (Table I, `plant.model = "flexible-load"`,
    /// `[tool_move]`): the shaper in tool-pose mode and the flexible plant, no controller.
    FlexibleLoad,
}
