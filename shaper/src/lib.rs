//! Trajectory shaping for flexible loads (Rahmouni et al., IECON 2019): acceleration-limited
//! rest-to-rest profiles, the streaming moving-average FIR that makes them jerk-limited (eq. 8–9),
//! impulse shapers with damping (ZV, ZVD, MZV, EI, 2- and 3-hump EI), deformation compensation
//! (eq. 7, 10), sensitivity analysis (Figs. 5–6, eq. 13) and mode identification.
//!
//! Pure numerics (the processes that publish them are `xneck-shaper-node`): no I/O, no clock, no
//! allocation per sample once a [`Shaper`] is built. See `docs/shaping.md` for the model, definitions and measured figures.
#![warn(missing_docs)]

pub mod compensation;
pub mod error;
pub mod filter;
pub mod generator;
pub mod identify;
pub mod profile;
pub mod reference;
pub mod sensitivity;
pub mod stage;
pub mod tool_move;

pub use compensation::Compensation;
pub use error::ShaperError;
pub use generator::{MAX_MODES, Shaper, ShaperInput, ShaperOutput, ShaperSetup, Shaping, Status};
pub use stage::{ModeEstimate, ShaperKind, Stage};
