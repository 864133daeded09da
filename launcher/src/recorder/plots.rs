//! The run's PNG figures: joint angles, tensions and the round-trip latency histogram.
//!
//! Curves are kept in memory decimated (at most [`TRACE_POINTS`] points, every k-th sample with
//! k doubling as the run grows), so a long 10 kHz run costs bounded memory.

use super::RecorderError;
use crate::plot::{Panel, Series, save_png};
use hdrhistogram::Histogram;
use std::path::Path;
use xneck_common::MAX_JOINTS;
use xneck_runtime::messages::JointState;

/// Points kept per curve.
pub const TRACE_POINTS: usize = 4096;

/// Bars of the latency histogram.
const HISTOGRAM_BINS: u64 = 80;

/// A decimated time series of joint states: sim time, α (deg) per joint, [f_L, f_R] (N).
#[derive(Debug, Default)]
pub struct StateTrace {
    points: Vec<(f64, [f64; MAX_JOINTS], [f64; 2])>,
    stride: u64,
    seen: u64,
    joints: usize,
}

impl StateTrace {
    /// Adds a state if it falls on the current stride.
    pub fn push(&mut self, state: &JointState) {
        if self.seen == 0 {
            self.stride = 1;
            self.joints = (state.joints as usize).min(MAX_JOINTS);
        }
        if self.seen.is_multiple_of(self.stride) {
            if self.points.len() == TRACE_POINTS {
                // Halve the resolution: keep every other point, take every 2k-th sample from now.
                let mut keep = false;
                self.points.retain(|_| {
                    keep = !keep;
                    keep
                });
                self.stride *= 2;
            }
            if self.seen.is_multiple_of(self.stride) {
                self.points.push((state.sim_time_s, state.alpha_rad.map(f64::to_degrees), state.tension_n));
            }
        }
        self.seen += 1;
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    fn series(&self, name: String, value: impl Fn(&([f64; MAX_JOINTS], [f64; 2])) -> f64) -> Series {
        Series::new(name, self.points.iter().map(|(t, a, f)| (*t, value(&(*a, *f)))).collect())
    }

    /// `angles.png`: α_i over simulated time.
    pub fn save_angles(&self, path: &Path) -> Result<(), RecorderError> {
        let series =
            (0..self.joints).map(|i| self.series(format!("alpha_{}", i + 1), |(a, _)| a[i])).collect();
        let panel = Panel {
            title: "Joint angles".into(),
            x_label: "simulated time (s)".into(),
            y_label: "alpha (deg)".into(),
            series,
        };
        save(path, &[panel])
    }

    /// `tensions.png`: the applied tensions over simulated time.
    pub fn save_tensions(&self, path: &Path) -> Result<(), RecorderError> {
        let series =
            ["f_L", "f_R"].iter().enumerate().map(|(i, name)| self.series(name.to_string(), |(_, f)| f[i]));
        let panel = Panel {
            title: "Applied tensions".into(),
            x_label: "simulated time (s)".into(),
            y_label: "tension (N)".into(),
            series: series.collect(),
        };
        save(path, &[panel])
    }
}

/// Draws `panels` into one PNG; the plot helper's error becomes the recorder's, naming the file.
fn save(path: &Path, panels: &[Panel]) -> Result<(), RecorderError> {
    save_png(path, 960, panels)
        .map_err(|e| RecorderError::Plot { path: path.to_path_buf(), detail: format!("{e:#}") })
}

/// A histogram panel: counts over latency (µs) as a step curve on [`HISTOGRAM_BINS`] bins.
fn histogram_panel(title: &str, histogram: &Histogram<u64>) -> Panel {
    let bin_ns = histogram.max().div_ceil(HISTOGRAM_BINS).max(1);
    let mut points = Vec::new();
    let mut low_us = 0.0;
    for bin in histogram.iter_linear(bin_ns) {
        let high_us = bin.value_iterated_to() as f64 * 1e-3;
        let count = bin.count_since_last_iteration() as f64;
        points.extend([(low_us, count), (high_us, count)]);
        low_us = high_us;
    }
    Panel {
        title: title.into(),
        x_label: "latency (us)".into(),
        y_label: "commands per bin".into(),
        series: vec![Series::new("commands", points)],
    }
}

/// `latency.png`: one panel per non-empty histogram, each on its own scale (the record lag is
/// about the recorder's poll interval, far to the right of the loop's latencies).
pub fn save_latency(path: &Path, histograms: &[(&str, &Histogram<u64>)]) -> Result<(), RecorderError> {
    let panels: Vec<Panel> = histograms
        .iter()
        .filter(|(_, h)| !h.is_empty())
        .map(|(title, h)| histogram_panel(title, h))
        .collect();
    save(path, &panels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trace_stays_bounded_and_evenly_spaced() {
        let mut trace = StateTrace::default();
        for seq in 0..100_000u64 {
            trace.push(&JointState::new(seq, seq as f64, &[0.0], &[0.0], [0.0; 2]));
        }
        assert!(trace.len() <= TRACE_POINTS && trace.len() > TRACE_POINTS / 2, "{}", trace.len());
        let step = trace.points[1].0 - trace.points[0].0;
        assert!(trace.points.windows(2).all(|w| w[1].0 - w[0].0 == step), "uneven spacing");
        assert_eq!(step, trace.stride as f64);
    }
}
