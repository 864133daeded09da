//! Table I in one process: a tool move ([`xneck_shaper::tool_move`]) stepping the flexible load
//! ([`xneck_plant::flexible`]) one period per sample, and the case figures. `xneck shaper table1`
//! and the in-process twin of the flexible-load experiments ([`crate::experiment`]) both run this,
//! and a lockstep run of the shaper and plant processes reproduces its trace bit for bit.

use crate::OfflineError;
use serde::Serialize;
use xneck_plant::flexible::{FlexibleConfig, FlexibleLoad, FlexibleOutput, ToolPose};
use xneck_shaper::tool_move::{ToolMove, ToolMoveConfig};

/// When the simulation ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunLength {
    /// This long (s) after the commanded motion ends (`xneck shaper table1`).
    SettleAfterMotion(f64),
    /// After this many periods (an experiment's `plant.duration_s · plant.rate_hz`).
    Ticks(u64),
}

/// The figures of one case (Table I's columns and a few more).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CaseFigures {
    /// Largest tip error, mm.
    pub w_max_mm: f64,
    /// Largest tip error after the commanded motion ends, mm.
    pub vibration_mm: f64,
    /// Largest tip error during the commanded motion, mm.
    pub deformation_mm: f64,
    /// Largest elastic deflection |w| (relative to the actual, possibly tilted, tool), mm.
    pub elastic_max_mm: f64,
    /// Largest commanded tilt, mrad.
    pub tilt_max_mrad: f64,
    /// End of the commanded motion, s (0 if it did not end within the run).
    pub motion_end_s: f64,
}

/// One simulated case.
#[derive(Debug, Clone)]
pub struct CaseRun {
    /// Its figures.
    pub figures: CaseFigures,
    /// The plant's outputs after every period (state 1 on; state 0 is the rest at the origin).
    pub trace: Vec<FlexibleOutput>,
}

/// Runs `tool_move` on the flexible load `plant` (at rest at the origin) with period `period_s`.
/// The tip error during the motion is the deformation, after it the vibration.
pub fn simulate(
    plant: &FlexibleConfig,
    tool_move: &ToolMoveConfig,
    period_s: f64,
    length: RunLength,
) -> Result<CaseRun, OfflineError> {
    let mut plant = FlexibleLoad::new(*plant, ToolPose::default())?;
    let mut motion = ToolMove::new(tool_move, plant.output().tool.position_m, period_s)?;
    let mut trace = Vec::new();
    let mut motion_end_s = None;
    let mut tilt_max: f64 = 0.0;
    let done = |trace: &Vec<FlexibleOutput>, end: Option<f64>| match length {
        RunLength::Ticks(n) => trace.len() as u64 >= n,
        RunLength::SettleAfterMotion(settle_s) => {
            end.is_some_and(|end| trace.last().is_some_and(|o| o.time_s >= end + settle_s))
        }
    };
    while !done(&trace, motion_end_s) {
        let sample = motion.next_sample()?;
        tilt_max = tilt_max.max(sample.tilt_rad[0].hypot(sample.tilt_rad[1]));
        plant.step(&ToolPose { position_m: sample.position_m, tilt_rad: sample.tilt_rad }, period_s)?;
        let now = plant.output();
        trace.push(now);
        // The move's clock stops at Finished; the plant's goes on.
        if sample.finished && motion_end_s.is_none() {
            motion_end_s = Some(now.time_s);
        }
    }
    let end = motion_end_s.unwrap_or(f64::INFINITY);
    let max_mm = |during: bool| {
        trace
            .iter()
            .filter(|o| (o.time_s <= end) == during)
            .map(|o| 1e3 * o.tip_error_norm_m())
            .fold(0.0, f64::max)
    };
    let elastic = trace.iter().map(|o| 1e3 * o.deflection_m[0].hypot(o.deflection_m[1])).fold(0.0, f64::max);
    let (deformation_mm, vibration_mm) = (max_mm(true), max_mm(false));
    Ok(CaseRun {
        figures: CaseFigures {
            w_max_mm: deformation_mm.max(vibration_mm),
            vibration_mm,
            deformation_mm,
            elastic_max_mm: elastic,
            tilt_max_mrad: 1e3 * tilt_max,
            motion_end_s: motion_end_s.unwrap_or_default(),
        },
        trace,
    })
}
