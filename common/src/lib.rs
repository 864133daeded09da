//! The pure numeric core of xneck: the n-X tendon arm model, its parameters, its analysis and
//! calibration, and the references of a controlled output. No IPC, no files, no clocks: the
//! process layer is `xneck-runtime`.
//!
//! The model is generic over the joint count `N` (fixed-size nalgebra types on the real-time
//! path); [`with_joints!`] turns a runtime count into the right instantiation.
#![warn(missing_docs)]

pub mod analysis;
pub mod arm;
pub mod calibration;
mod error;
pub mod inversion;
pub mod output;
pub mod params;
pub mod reference;
pub mod settings;
pub mod xjoint;

pub use arm::{Dynamics, JointMatrix, JointVector, TendonArm, TendonVector};
pub use error::ModelError;
pub use output::Output;
pub use params::ArmParams;

/// Largest supported joint count (the fixed size of every message array).
pub const MAX_JOINTS: usize = 8;

/// Runs `$body` with `$N` bound to the runtime joint count `$n` as a `const usize`
/// (1..=[`MAX_JOINTS`]); other counts evaluate to `Err(ModelError::JointCount(n).into())`.
#[macro_export]
macro_rules! with_joints {
    ($n:expr, $N:ident => $body:expr) => {
        match $n {
            1 => {
                const $N: usize = 1;
                $body
            }
            2 => {
                const $N: usize = 2;
                $body
            }
            3 => {
                const $N: usize = 3;
                $body
            }
            4 => {
                const $N: usize = 4;
                $body
            }
            5 => {
                const $N: usize = 5;
                $body
            }
            6 => {
                const $N: usize = 6;
                $body
            }
            7 => {
                const $N: usize = 7;
                $body
            }
            8 => {
                const $N: usize = 8;
                $body
            }
            n => Err($crate::ModelError::JointCount(n).into()),
        }
    };
}
