//! Flexible-load plant (filled by the shaper issue).
