//! Identification of the n-X tendon arm's physical parameters from a record: an output-error fit
//! of the project's exact model (`xneck-common`), simulated with the plant's integrator
//! (`xneck-plant`, RK4 at 0.1 ms), to the recorded angles under the recorded tensions.
//!
//! [`Record`] reads a run's `joint_state.csv` or a plain CSV; [`identify`] fits the statics (rest
//! segments: r, k, l0), then the dynamics (masses, pivot friction), then all free parameters
//! together, and gives each estimate its standard error and 95 % interval under the sensors' noise
//! model ([`noise`]), or refuses with the cause ([`IdentifyError`]). [`synthetic`] makes records of
//! a simulated arm for tests and studies.
#![warn(missing_docs)]

mod error;
pub mod fit;
pub mod free;
pub mod noise;
pub mod record;
pub mod report;
pub mod synthetic;

pub use error::IdentifyError;
pub use fit::{FitOptions, identify};
pub use free::FreeParam;
pub use record::Record;
pub use report::Identification;
