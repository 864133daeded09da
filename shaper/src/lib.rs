//! Trajectory shaping for flexible loads (filled by the shaper issue).
#![warn(missing_docs)]
