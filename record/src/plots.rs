//! The run's PNG figures: joint angles, tensions, the target's tracking, the latency
//! CCDFs, the plant's tick jitter, and on the flexible load the tip error and the tool's tilt.
//!
//! Curves are kept in memory decimated (at most [`TRACE_POINTS`] points, every k-th sample with
//! k doubling as the run grows), so a long 10 kHz run costs bounded memory.

use super::RecorderError;
use crate::plot::{Curve, LogPanel, save_log_png};
use crate::plot::{Panel, PlotError, Series, save_png};
use crate::tracking::{TargetSample, TrackedTarget};
use hdrhistogram::Histogram;
use std::path::Path;
use xneck_common::MAX_JOINTS;
use xneck_plant::flexible::FlexibleOutput;
use xneck_runtime::latency::Distribution;
use xneck_runtime::messages::{JointState, TensionCommand};

/// Points kept per curve.
pub const TRACE_POINTS: usize = 4096;

/// A time series decimated to at most [`TRACE_POINTS`] evenly spaced samples.
#[derive(Debug)]
pub struct Decimated<P> {
    points: Vec<(f64, P)>,
    stride: u64,
    seen: u64,
}

impl<P> Default for Decimated<P> {
    fn default() -> Self {
        Self { points: Vec::new(), stride: 1, seen: 0 }
    }
}

impl<P> Decimated<P> {
    /// Offers the sample at `time`; `point` is called only if it is kept.
    pub fn push(&mut self, time: f64, point: impl FnOnce() -> P) {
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
                self.points.push((time, point()));
            }
        }
        self.seen += 1;
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    fn series(&self, name: impl Into<String>, value: impl Fn(&P) -> f64) -> Series {
        Series::new(name, self.points.iter().map(|(t, p)| (*t, value(p))).collect())
    }
}

/// A decimated time series of joint states: α (deg) per joint, [f_L, f_R] (N).
#[derive(Debug, Default)]
pub struct StateTrace {
    trace: Decimated<([f64; MAX_JOINTS], [f64; 2])>,
    joints: usize,
}

impl StateTrace {
    /// Adds a state if it falls on the current stride.
    pub fn push(&mut self, state: &JointState) {
        if self.trace.seen == 0 {
            self.joints = (state.joints as usize).min(MAX_JOINTS);
        }
        self.trace.push(state.sim_time_s, || (state.alpha_rad.map(f64::to_degrees), state.tension_n));
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.trace.len()
    }

    /// `angles.png`: α_i over simulated time.
    pub fn save_angles(&self, path: &Path) -> Result<(), RecorderError> {
        let series =
            (0..self.joints).map(|i| self.trace.series(format!("alpha_{}", i + 1), |(a, _)| a[i])).collect();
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
            ["f_L", "f_R"].iter().enumerate().map(|(i, name)| self.trace.series(*name, |(_, f)| f[i]));
        let panel = Panel {
            title: "Applied tensions".into(),
            x_label: "simulated time (s)".into(),
            y_label: "tension (N)".into(),
            series: series.collect(),
        };
        save(path, &[panel])
    }
}

/// Decimated time series of a computed-torque run's tracking (deg): the controlled output q and
/// its reference q_d from the commands, and a target moved through a stand-in row, y and y_d.
#[derive(Debug, Default)]
pub struct TrackingTrace {
    controlled: Decimated<[f64; 2]>,
    target: Decimated<[f64; 2]>,
}

impl TrackingTrace {
    /// Adds a command answering the state of simulated time `time_s`.
    pub fn push(&mut self, command: &TensionCommand, time_s: f64) {
        self.controlled.push(time_s, || [command.q_rad.to_degrees(), command.q_d_rad.to_degrees()]);
    }

    /// Adds a sample of a target moved through a stand-in row.
    pub fn push_target(&mut self, sample: &TargetSample) {
        self.target.push(sample.time_s, || [sample.y.to_degrees(), sample.y_d.to_degrees()]);
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.controlled.len()
    }

    /// `tracking.png`: the target with its desired value above, the error below (the plot
    /// helper has no twin axis, and the error is orders of magnitude smaller than the move);
    /// with a stand-in row, the row q with q_d and its error after them.
    pub fn save(&self, path: &Path, target: &TrackedTarget) -> Result<(), RecorderError> {
        // `what` and its desired value, then its error.
        let pair = |trace: &Decimated<[f64; 2]>, what: String, value: &str, desired: &str| {
            let error = format!("{desired} - {value}");
            [
                Panel {
                    title: format!("{what} and its desired value {desired}"),
                    x_label: "simulated time (s)".into(),
                    y_label: format!("{value} (deg)"),
                    series: vec![
                        trace.series(value, |p| p[0]),
                        Series::reference(desired, trace.series("", |p| p[1]).points),
                    ],
                },
                Panel {
                    title: format!("{what}: tracking error"),
                    x_label: "simulated time (s)".into(),
                    y_label: format!("{error} (deg)"),
                    series: vec![trace.series(error, |p| p[1] - p[0])],
                },
            ]
        };
        let panels: Vec<Panel> = match target {
            TrackedTarget::Controlled { name } => {
                pair(&self.controlled, format!("Controlled output {name}"), "q", "q_d").into()
            }
            TrackedTarget::ByRow { name, controlled, .. } => {
                let target = pair(&self.target, format!("Target {name}"), "y", "y_d");
                let row = pair(&self.controlled, format!("Controlled row {controlled}"), "q", "q_d");
                target.into_iter().chain(row).collect()
            }
            TrackedTarget::Untracked => return Ok(()),
        };
        save(path, &panels)
    }
}

/// A decimated time series of the plant's tick intervals' deviation from the nominal period (µs).
#[derive(Debug, Default)]
pub struct JitterTrace(Decimated<f64>);

impl JitterTrace {
    /// Adds the deviation of the tick ending at simulated time `time_s`.
    pub fn push(&mut self, time_s: f64, deviation_us: f64) {
        self.0.push(time_s, || deviation_us);
    }

    /// Points kept.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// `jitter.png`: |interval − period| of the plant's ticks over simulated time, log y.
    pub fn save(&self, path: &Path) -> Result<(), RecorderError> {
        let panel = LogPanel {
            title: "Plant tick jitter: |interval - nominal period|".into(),
            x_label: "simulated time (s)".into(),
            y_label: "deviation (us)".into(),
            log_x: false,
            curves: vec![Curve {
                name: "tick".into(),
                points: self.0.points.iter().map(|&(t, d)| (t, d)).collect(),
                dots: true,
            }],
        };
        save_log(path, &[panel])
    }
}

/// Decimated time series of a flexible-load run: the plant's tip error and actual tool tilt, and
/// the commanded tilt (mm and mrad).
#[derive(Debug, Default)]
pub struct FlexibleTrace {
    /// Per state: tip error along y and z (mm), actual tilt θ_y, θ_z (mrad).
    states: Decimated<[f64; 4]>,
    /// Per pose: commanded tilt θ_y, θ_z (mrad), at the time the pose is for.
    commanded: Decimated<[f64; 2]>,
}

impl FlexibleTrace {
    /// Adds the plant's output of a state.
    pub fn push_output(&mut self, o: &FlexibleOutput) {
        let ([e_y, e_z], [t_y, t_z]) = (o.tip_error_m, o.tool.tilt_rad);
        self.states.push(o.time_s, || [1e3 * e_y, 1e3 * e_z, 1e3 * t_y, 1e3 * t_z]);
    }

    /// Adds a commanded tilt `[θ_y, θ_z]` (rad) for time `time_s`.
    pub fn push_command(&mut self, time_s: f64, tilt_rad: [f64; 2]) {
        self.commanded.push(time_s, || tilt_rad.map(|t| 1e3 * t));
    }

    /// `tip_error.png`: the tip's distance from the tool's straight extension above, its y and z
    /// components below; `motion_end_s` (when the motion ended) splits deformation from vibration.
    pub fn save_tip_error(&self, path: &Path, motion_end_s: Option<f64>) -> Result<(), RecorderError> {
        let title = match motion_end_s {
            Some(end) => {
                format!("Load tip error (motion ends at {end:.3} s: deformation before, vibration after)")
            }
            None => "Load tip error (the motion did not end within the run)".into(),
        };
        let norm = Panel {
            title,
            x_label: "simulated time (s)".into(),
            y_label: "|tip error| (mm)".into(),
            series: vec![self.states.series("|e|", |p| p[0].hypot(p[1]))],
        };
        let parts = Panel {
            title: "Tip error components".into(),
            x_label: "simulated time (s)".into(),
            y_label: "tip error (mm)".into(),
            series: vec![self.states.series("e_y", |p| p[0]), self.states.series("e_z", |p| p[1])],
        };
        save(path, &[norm, parts])
    }

    /// `tilt.png`: the actual tool tilt (after the servo) with the commanded tilt (the deformation
    /// compensation; zero without it).
    pub fn save_tilt(&self, path: &Path) -> Result<(), RecorderError> {
        let panel = Panel {
            title: "Tool tilt: actual and commanded".into(),
            x_label: "simulated time (s)".into(),
            y_label: "tilt (mrad)".into(),
            series: vec![
                self.states.series("theta_y", |p| p[2]),
                self.states.series("theta_z", |p| p[3]),
                Series::reference("theta_y commanded", self.commanded.series("", |p| p[0]).points),
                Series::reference("theta_z commanded", self.commanded.series("", |p| p[1]).points),
            ],
        };
        save(path, &[panel])
    }
}

/// Draws `panels` into one PNG; the plot helper's error becomes the recorder's, naming the file.
fn save(path: &Path, panels: &[Panel]) -> Result<(), RecorderError> {
    save_png(path, 960, panels).map_err(plot_error(path))
}

/// [`save`] for log-axis panels (the bench's plot helper).
fn save_log(path: &Path, panels: &[LogPanel]) -> Result<(), RecorderError> {
    save_log_png(path, 960, panels).map_err(plot_error(path))
}

/// The plot helper's error as the recorder's [`RecorderError::Plot`] for `path`.
fn plot_error(path: &Path) -> impl FnOnce(PlotError) -> RecorderError + '_ {
    |e| RecorderError::Plot { path: path.to_path_buf(), detail: e.to_string() }
}

/// `latency.png`: the CCDF of each non-empty histogram on log axes, as the bench draws them
/// (the tail is what matters, and the record lag sits far to the right of the loop's latencies).
pub fn save_latency(path: &Path, histograms: &[(&str, &Histogram<u64>)]) -> Result<(), RecorderError> {
    let curves = histograms
        .iter()
        .filter_map(|(title, h)| {
            Distribution::of(h).map(|d| Curve { name: title.to_string(), points: d.ccdf, dots: false })
        })
        .collect();
    let panel = LogPanel {
        title: "Latency CCDF".into(),
        x_label: "latency (us)".into(),
        y_label: "fraction of samples above".into(),
        log_x: true,
        curves,
    };
    save_log(path, &[panel])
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
        let points = &trace.trace.points;
        assert!(points.len() <= TRACE_POINTS && points.len() > TRACE_POINTS / 2, "{}", points.len());
        let step = points[1].0 - points[0].0;
        assert!(points.windows(2).all(|w| w[1].0 - w[0].0 == step), "uneven spacing");
        assert_eq!(step, trace.trace.stride as f64);
    }
}
