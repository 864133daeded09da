//! Runs of xneck: experiment files and their in-process twin ([`experiment`]), the placement of
//! a run over hosts ([`hosts`]), the parameter sets of its roles ([`params`]), the supervisor
//! that launches, supervises, records and cleans up a run ([`supervisor`]), and the
//! hypervisor's steal time over a run ([`steal`]).
#![warn(missing_docs)]

mod error;
pub mod experiment;
pub mod hosts;
mod kind;
pub mod params;
pub mod steal;
pub mod supervisor;
