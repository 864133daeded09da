//! What stands between the arm and its controller: what the controller is given of the arm's
//! state, and what tension the arm gets for a command. An in-process run through a device's
//! [`SignalPath`] reproduces a run through that device (a Dynamixel bus's encoder counts,
//! velocity estimate and Goal Current's rounding to whole current units, whose error-feedback
//! residual is carried from period to period: `xneck-bridge`'s `dynamixel::twin`); [`Direct`]
//! passes everything exactly, as the simulated plant does.

/// A device between the arm and the controller, period by period.
pub trait SignalPath {
    /// The angles the controller is given for the true angles `alpha` (into `out`); no state
    /// changes (the reference's start is planned from them).
    fn angles(&self, alpha: &[f64], out: &mut [f64]);
    /// One period's measurement of the true state: the angles and rates the controller is given
    /// (into `out_alpha`, `out_rate`); a rate estimator moves on.
    fn measure(&mut self, alpha: &[f64], alpha_dot: &[f64], out_alpha: &mut [f64], out_rate: &mut [f64]);
    /// The tensions (N) the arm gets over the period for the commanded `f`: called once per
    /// period, in order, so a path may carry state from one period to the next (a quantizer's
    /// residual, as a device carries it from one command to the next).
    fn apply(&mut self, f: [f64; 2]) -> [f64; 2];
}

/// Nothing between: the controller sees the arm's state, the arm gets the command.
#[derive(Debug, Clone, Copy, Default)]
pub struct Direct;

impl SignalPath for Direct {
    fn angles(&self, alpha: &[f64], out: &mut [f64]) {
        out.copy_from_slice(alpha);
    }

    fn measure(&mut self, alpha: &[f64], alpha_dot: &[f64], out_alpha: &mut [f64], out_rate: &mut [f64]) {
        out_alpha.copy_from_slice(alpha);
        out_rate.copy_from_slice(alpha_dot);
    }

    fn apply(&mut self, f: [f64; 2]) -> [f64; 2] {
        f
    }
}
