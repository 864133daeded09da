//! Offline experiments, in one process and deterministic: the place where the plant meets the
//! control law. `closed_loop` runs the arm plant under the computed-torque controller (what
//! `xneck simulate ctc` and the in-process twin of a computed-torque run use); `table1` runs a
//! tool move on the flexible load (Table I's cases). Neither the plant, the shaper nor the
//! bridge links the controller: only this crate and the launcher do.
#![warn(missing_docs)]

pub mod closed_loop;
pub mod compare;
pub mod experiment;
pub mod inversion;
pub mod table1;

pub use error::OfflineError;

mod error {
    use thiserror::Error;
    use xneck_common::ModelError;
    use xneck_controller::ControllerError;
    use xneck_plant::flexible::FlexibleError;
    use xneck_shaper::ShaperError;

    /// Why an offline experiment could not run.
    #[derive(Debug, Clone, PartialEq, Error)]
    pub enum OfflineError {
        /// The flexible load refused its settings or a step.
        #[error(transparent)]
        Flexible(#[from] FlexibleError),
        /// The tool move or the reference refused its settings.
        #[error(transparent)]
        Shaper(#[from] ShaperError),
        /// The arm model refused its parameters or found no equilibrium.
        #[error(transparent)]
        Model(#[from] ModelError),
        /// The controller refused its settings or failed a step.
        #[error(transparent)]
        Controller(#[from] ControllerError),
        /// Ruckig refused the move or found no profile.
        #[error("rsruckig: {0}")]
        Planner(String),
        /// The run is shorter than one period.
        #[error("the run has no tick: raise `plant.duration_s`")]
        NoTick,
    }
}
