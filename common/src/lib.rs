//! Shared pieces of xneck: robot models, their parameters and analysis.
#![warn(missing_docs)]
