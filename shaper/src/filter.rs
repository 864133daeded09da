//! Streaming implementations of the stages: fed one sample per period, O(1) (moving average) or
//! O(impulses) work per sample, no allocation after construction.
//!
//! Each sample is a [`Kin`] triple (position, velocity, acceleration) filtered channel by channel with
//! the same linear filter, so the output triple stays consistent (the filters commute with d/dt).
//!
//! Between samples the input is taken as the straight line joining them (linear interpolation). On that
//! piecewise-linear signal both filters are exact for any duration or impulse time, multiple of the
//! period or not:
//! - an impulse delayed by (m + f)·T_e reads the input interpolated between the samples m and m+1 back;
//! - the moving average over T_j = (m + f)·T_e is the integral of the interpolated input over the window
//!   divided by T_j: a running sum of the m whole trapezoids (one added, one dropped per sample) plus the
//!   fractional end piece, the trapezoid over the last f·T_e of the interval before them.

use crate::stage::{MAX_IMPULSES, Stage};

/// Position, velocity, acceleration of one axis (or of the path parameter).
pub type Kin = [f64; 3];

fn add(a: Kin, b: Kin) -> Kin {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale(a: Kin, s: f64) -> Kin {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// `a + (b − a)·f`.
fn lerp(a: Kin, b: Kin, f: f64) -> Kin {
    add(a, scale(add(b, scale(a, -1.0)), f))
}

/// A ring buffer of the last samples, allocated once.
#[derive(Debug, Clone)]
struct History {
    buf: Vec<Kin>,
    newest: usize,
}

impl History {
    fn new(len: usize, fill: Kin) -> Self {
        Self { buf: vec![fill; len.max(1)], newest: 0 }
    }

    fn fill(&mut self, x: Kin) {
        self.buf.iter_mut().for_each(|s| *s = x);
    }

    fn push(&mut self, x: Kin) {
        // Branch instead of `%`: an integer division per access would dominate the per-sample cost.
        self.newest = if self.newest + 1 == self.buf.len() { 0 } else { self.newest + 1 };
        self.buf[self.newest] = x;
    }

    /// The sample `k` periods back (k = 0: the newest); `k < len`.
    fn back(&self, k: usize) -> Kin {
        let i = if k <= self.newest { self.newest - k } else { self.newest + self.buf.len() - k };
        self.buf[i]
    }
}

/// How a stage turns the history into an output.
#[derive(Debug, Clone)]
enum Kernel {
    /// `taps[i] = (amplitude, whole periods of delay, fraction of a period)` for `i < len`.
    Impulses { taps: [(f64, usize, f64); MAX_IMPULSES], len: usize },
    /// T_j = (whole + frac)·T_e; `sum` is the sum of (x_j + x_{j−1}) over the `whole` newest intervals.
    MovingAverage { whole: usize, frac: f64, sum: Kin, period_s: f64, duration_s: f64 },
}

/// One stage running on a sampled signal.
#[derive(Debug, Clone)]
pub struct StageFilter {
    kernel: Kernel,
    history: History,
    /// Consecutive pushes equal to the previous sample; once it covers the window the output is the input.
    steady: usize,
    /// Samples of history the output depends on.
    span: usize,
}

impl StageFilter {
    /// Samples of history `stage` needs at `period_s`.
    pub fn span(stage: &Stage, period_s: f64) -> usize {
        (stage.duration_s() / period_s).floor() as usize + 2
    }

    /// Allocates a filter able to run any stage of duration ≤ `capacity` samples; loads `stage`.
    pub fn new(stage: &Stage, period_s: f64, capacity: usize, rest: Kin) -> Self {
        let mut f = Self {
            kernel: Kernel::Impulses { taps: [(0.0, 0, 0.0); MAX_IMPULSES], len: 0 },
            history: History::new(capacity.max(Self::span(stage, period_s)), rest),
            steady: 0,
            span: 0,
        };
        f.load(stage, period_s, rest);
        f
    }

    /// Samples of history this filter can hold.
    pub fn capacity(&self) -> usize {
        self.history.buf.len()
    }

    /// Replaces the stage (no allocation when it fits the capacity) and sets the filter at rest at `rest`.
    pub fn load(&mut self, stage: &Stage, period_s: f64, rest: Kin) {
        self.history.fill(rest);
        self.span = Self::span(stage, period_s);
        debug_assert!(self.span <= self.capacity(), "callers check the capacity first");
        self.steady = self.span;
        match stage {
            Stage::Impulses(imp) => {
                let mut taps = [(0.0, 0, 0.0); MAX_IMPULSES];
                for (tap, (a, t)) in taps.iter_mut().zip(imp.amplitudes().iter().zip(imp.times_s())) {
                    let d = t / period_s;
                    *tap = (*a, d.floor() as usize, d - d.floor());
                }
                self.kernel = Kernel::Impulses { taps, len: imp.amplitudes().len() };
            }
            Stage::MovingAverage { duration_s } => {
                let d = duration_s / period_s;
                let whole = d.floor() as usize;
                self.kernel = Kernel::MovingAverage {
                    whole,
                    frac: d - d.floor(),
                    sum: scale(rest, 2.0 * whole as f64),
                    period_s,
                    duration_s: *duration_s,
                };
            }
        }
    }

    /// Whether the last `span` inputs were equal, so the output equals the input exactly.
    pub fn settled(&self) -> bool {
        self.steady >= self.span
    }

    /// Feeds one sample, returns the filtered one.
    pub fn push(&mut self, x: Kin) -> Kin {
        self.steady = if x == self.history.back(0) { self.steady + 1 } else { 0 };
        self.history.push(x);
        let settled = self.settled();
        let h = &self.history;
        match &mut self.kernel {
            Kernel::Impulses { taps, len } => {
                if settled {
                    return x;
                }
                taps[..*len]
                    .iter()
                    .fold([0.0; 3], |acc, &(a, m, f)| add(acc, scale(lerp(h.back(m), h.back(m + 1), f), a)))
            }
            Kernel::MovingAverage { whole, frac, sum, period_s, duration_s } => {
                let m = *whole;
                if settled {
                    // Re-anchor the running sum so rounding never accumulates across moves.
                    *sum = scale(x, 2.0 * m as f64);
                    return x;
                }
                if m > 0 {
                    *sum = add(*sum, add(add(x, h.back(1)), scale(add(h.back(m), h.back(m + 1)), -1.0)));
                }
                // Trapezoid over the last `frac` of the interval from sample m+1 to sample m back.
                let edge = lerp(h.back(m), h.back(m + 1), *frac);
                let end_piece = scale(add(h.back(m), edge), 0.5 * *frac);
                scale(add(scale(*sum, 0.5), end_piece), *period_s / *duration_s)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage::{ModeEstimate, ShaperKind};

    /// The moving average of a ramp x = t that started long ago is t − T/2, for any T.
    #[test]
    fn moving_average_is_exact_on_ramps_for_fractional_windows() {
        let period = 0.004;
        for duration in [0.004, 0.0101, 0.4545, 0.5] {
            let stage = Stage::MovingAverage { duration_s: duration };
            let mut f = StageFilter::new(&stage, period, 0, [0.0; 3]);
            let mut y = [0.0; 3];
            for k in 1..=400 {
                let t = k as f64 * period;
                y = f.push([t, 1.0, 0.0]);
            }
            let t = 400.0 * period;
            assert!((y[0] - (t - duration / 2.0)).abs() < 1e-12, "T={duration}: {y:?}");
            assert!((y[1] - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn impulse_taps_interpolate_fractional_delays() {
        let m = ModeEstimate { freq_hz: 2.3, damping: 0.0 };
        let Stage::Impulses(imp) = Stage::design(ShaperKind::Zv, &m, 1, 0.05).unwrap() else {
            panic!("ZV is an impulse shaper")
        };
        let period = 0.004;
        let mut f = StageFilter::new(&Stage::Impulses(imp), period, 0, [0.0; 3]);
        let mut y = [0.0; 3];
        for k in 1..=300 {
            y = f.push([k as f64 * period, 0.0, 0.0]);
        }
        // Half ZV delay on a unit ramp: output lags by A2·t2.
        let expect = 300.0 * period - imp.amplitudes()[1] * imp.times_s()[1];
        assert!((y[0] - expect).abs() < 1e-12);
    }

    #[test]
    fn outputs_the_input_exactly_once_settled() {
        let stage = Stage::MovingAverage { duration_s: 0.0517 };
        let mut f = StageFilter::new(&stage, 0.004, 0, [0.0; 3]);
        for k in 0..100 {
            f.push([0.1 * k as f64, 0.3, 0.0]);
        }
        let mut y = [0.0; 3];
        for _ in 0..20 {
            y = f.push([0.7, 0.0, 0.0]);
        }
        assert!(f.settled());
        assert_eq!(y, [0.7, 0.0, 0.0]);
    }
}
