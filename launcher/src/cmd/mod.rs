//! One module per `xneck` subcommand family.

pub mod shaper;
