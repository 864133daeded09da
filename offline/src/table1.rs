//! Table I in one process: a tool move ([`xneck_shaper::tool_move`]) stepping the flexible load
//! ([`xneck_plant::flexible`]) one period per sample, and the case figures. `xneck shaper table1`
//! and the in-process twin of the flexible-load experiments ([`crate::experiment`]) both run this,
//! and a lockstep run of the shaper and plant processes reproduces its trace bit for bit.

use crate::OfflineError;
use serde::{Deserialize, Serialize};
use xneck_plant::flexible::{
    BendingMode, FlexibleConfig, FlexibleLoad, FlexibleOutput, LoadConfig, LoadModel, ServoConfig, ToolPose,
};
use xneck_shaper::identify::IdentifiedMode;
use xneck_shaper::sensitivity::{deformation_residual, residual_vibration};
use xneck_shaper::tool_move::{
    TABLE1_CASES, TABLE1_MAX_ACCEL_M_S2, TABLE1_MAX_VELOCITY_M_S, TABLE1_PERIOD_S, TABLE1_TARGET_M,
    Table1Case, ToolMove, ToolMoveConfig,
};
use xneck_shaper::{ModeEstimate, ShaperKind};

/// When the simulation ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunLength {
    /// This long (s) after the commanded motion ends (`xneck shaper table1`).
    SettleAfterMotion(f64),
    /// After this many periods (an experiment's `plant.duration_s · plant.rate_hz`).
    Ticks(u64),
}

/// The figures of one case (Table I's columns and a few more); also the `flexible` section of a
/// flexible-load run's `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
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

/// The case figures accumulated period by period, in bounded memory: [`simulate`] feeds it the
/// in-process run, the recorder of `xneck run` the recorded flexible-load states and tool poses,
/// so both report the same figures for the same trace.
///
/// The motion is the commanded one: every output up to and including the one the move's first
/// finished pose produced (the target at rest, [`xneck_shaper::tool_move::ToolSample::finished`])
/// is deformation, every later one vibration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CaseMeter {
    motion_end_s: Option<f64>,
    deformation_m: f64,
    vibration_m: f64,
    elastic_m: f64,
    tilt_rad: f64,
}

impl CaseMeter {
    /// A commanded tool tilt `[θ_y, θ_z]` (rad).
    pub fn command(&mut self, tilt_rad: [f64; 2]) {
        self.tilt_rad = self.tilt_rad.max(tilt_rad[0].hypot(tilt_rad[1]));
    }

    /// The plant's output after a period; `ends_motion`: the pose it applied was the move's first
    /// finished one (later flags are ignored: the motion ends once).
    pub fn output(&mut self, output: &FlexibleOutput, ends_motion: bool) {
        let error = output.tip_error_norm_m();
        if self.motion_end_s.is_some() {
            self.vibration_m = self.vibration_m.max(error);
        } else {
            self.deformation_m = self.deformation_m.max(error);
            if ends_motion {
                self.motion_end_s = Some(output.time_s);
            }
        }
        self.elastic_m = self.elastic_m.max(output.deflection_m[0].hypot(output.deflection_m[1]));
    }

    /// The commanded motion ended within the outputs seen so far.
    pub fn motion_ended(&self) -> bool {
        self.motion_end_s.is_some()
    }

    /// The figures of the outputs and commands seen so far.
    pub fn figures(&self) -> CaseFigures {
        let (deformation_mm, vibration_mm) = (1e3 * self.deformation_m, 1e3 * self.vibration_m);
        CaseFigures {
            w_max_mm: deformation_mm.max(vibration_mm),
            vibration_mm,
            deformation_mm,
            elastic_max_mm: 1e3 * self.elastic_m,
            tilt_max_mrad: 1e3 * self.tilt_rad,
            motion_end_s: self.motion_end_s.unwrap_or_default(),
        }
    }
}

/// The figures of a trace: `trace[i]` is the plant's output after applying the commanded tilt
/// `tilt_rad[i]`; `motion_end` is the index of the output the move's first finished pose produced
/// (`None`: the motion did not end within the trace, every output is deformation).
pub fn case_figures(
    trace: &[FlexibleOutput],
    tilt_rad: &[[f64; 2]],
    motion_end: Option<usize>,
) -> CaseFigures {
    let mut meter = CaseMeter::default();
    tilt_rad.iter().for_each(|t| meter.command(*t));
    for (i, output) in trace.iter().enumerate() {
        meter.output(output, Some(i) == motion_end);
    }
    meter.figures()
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
/// The tip error during the motion is the deformation, after it the vibration ([`CaseMeter`]).
pub fn simulate(
    plant: &FlexibleConfig,
    tool_move: &ToolMoveConfig,
    period_s: f64,
    length: RunLength,
) -> Result<CaseRun, OfflineError> {
    let mut plant = FlexibleLoad::new(*plant, ToolPose::default())?;
    let mut motion = ToolMove::new(tool_move, plant.output().tool.position_m, period_s)?;
    let mut trace = Vec::new();
    let mut tilt_rad = Vec::new();
    let mut motion_end = None;
    let done = |trace: &Vec<FlexibleOutput>, end: Option<usize>| match length {
        RunLength::Ticks(n) => trace.len() as u64 >= n,
        RunLength::SettleAfterMotion(settle_s) => {
            end.is_some_and(|end| trace.last().is_some_and(|o| o.time_s >= trace[end].time_s + settle_s))
        }
    };
    while !done(&trace, motion_end) {
        let sample = motion.next_sample()?;
        plant.step(&ToolPose { position_m: sample.position_m, tilt_rad: sample.tilt_rad }, period_s)?;
        // The move's clock stops at Finished; the plant's goes on.
        if sample.finished && motion_end.is_none() {
            motion_end = Some(trace.len());
        }
        trace.push(plant.output());
        tilt_rad.push(sample.tilt_rad);
    }
    Ok(CaseRun { figures: case_figures(&trace, &tilt_rad, motion_end), trace })
}

/// Simulated time after the commanded motion ends, s (≈ 13 periods of the 2.2 Hz mode).
pub const SETTLE_S: f64 = 6.0;

/// Everything a Table I run depends on.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Table1Setup {
    /// The flexible load and its tool servo.
    pub plant: FlexibleConfig,
    /// The shaper's and the compensation's mode estimate (both directions).
    pub estimate: ModeEstimate,
    /// The compensation's estimate of the translation participation factor (1: eq. 7 as published).
    pub participation_estimate: f64,
    /// End of the move (m).
    pub target_m: [f64; 3],
    /// Path velocity limit (m/s).
    pub max_velocity_m_s: f64,
    /// Path acceleration limit (m/s²).
    pub max_accel_m_s2: f64,
    /// Shaper and plant step period (s).
    pub period_s: f64,
    /// Simulated time after the commanded motion ends (s).
    pub settle_s: f64,
}

impl Table1Setup {
    /// Table I's move and limits on the load `load` behind the servo `servo`, shaped and
    /// compensated with the mode `estimate`.
    pub fn new(servo: ServoConfig, load: LoadModel, estimate: ModeEstimate) -> Self {
        Self {
            plant: FlexibleConfig { servo, load: LoadConfig { model: load, ..Default::default() } },
            estimate,
            participation_estimate: 1.0,
            target_m: TABLE1_TARGET_M,
            max_velocity_m_s: TABLE1_MAX_VELOCITY_M_S,
            max_accel_m_s2: TABLE1_MAX_ACCEL_M_S2,
            period_s: TABLE1_PERIOD_S,
            settle_s: SETTLE_S,
        }
    }

    /// The plant's true y mode, as a shaper-side mode.
    pub fn true_mode(&self) -> ModeEstimate {
        let BendingMode { freq_hz, damping } = self.plant.load.mode_y;
        ModeEstimate { freq_hz, damping }
    }
}

/// Figures of one case.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// Which case.
    pub case: Table1Case,
    /// Largest tip error, mm.
    pub w_max_mm: f64,
    /// Largest tip error after the commanded motion ends, mm.
    pub vibration_mm: f64,
    /// Largest tip error during the commanded motion, mm.
    pub deformation_mm: f64,
    /// Against case 1, %.
    pub vibration_pct: f64,
    /// Against case 1, %.
    pub deformation_pct: f64,
    /// Largest elastic deflection |w| (relative to the actual, possibly tilted, tool), mm.
    pub elastic_max_mm: f64,
    /// Largest commanded tilt, mrad.
    pub tilt_max_mrad: f64,
    /// End of the commanded motion, s.
    pub motion_end_s: f64,
    /// The plant's outputs after every period.
    #[serde(skip)]
    pub trace: Vec<FlexibleOutput>,
}

fn run_case(exp: &Table1Setup, case: Table1Case) -> Result<CaseResult, OfflineError> {
    let tool_move = ToolMoveConfig {
        target_m: exp.target_m,
        max_velocity_m_s: exp.max_velocity_m_s,
        max_accel_m_s2: exp.max_accel_m_s2,
        ..case.tool_move(exp.estimate, exp.plant.load.length_m, exp.participation_estimate)
    };
    let run = simulate(&exp.plant, &tool_move, exp.period_s, RunLength::SettleAfterMotion(exp.settle_s))?;
    let f = run.figures;
    Ok(CaseResult {
        case,
        w_max_mm: f.w_max_mm,
        vibration_mm: f.vibration_mm,
        deformation_mm: f.deformation_mm,
        vibration_pct: 100.0,
        deformation_pct: 100.0,
        elastic_max_mm: f.elastic_max_mm,
        tilt_max_mrad: f.tilt_max_mrad,
        motion_end_s: f.motion_end_s,
        trace: run.trace,
    })
}

/// What the sensitivity analysis predicts for this estimate.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Prediction {
    /// True over estimated frequency, ω_n/ω.
    pub ratio: f64,
    /// Residual vibration of case 3 against case 1: the moving average's V(ratio), %.
    pub case3_vibration_pct: f64,
    /// Case 4 against case 1: V(ratio)·|1 − ratio²| (the compensation's own residual at the mode), %.
    pub case4_vibration_pct: f64,
    /// Eq. 13: deformation left by the compensation, 1 − ratio², %.
    pub eq13_residual_deformation_pct: f64,
}

/// Table I: the four cases of one setup, against case 1, with what the sensitivity analysis
/// predicts.
#[derive(Debug, Clone, Serialize)]
pub struct Table1Report {
    /// What was run.
    pub experiment: Table1Setup,
    /// The mode identified from a record, when the estimate came from one.
    pub identified: Option<IdentifiedMode>,
    /// Cases 1 to 4.
    pub cases: Vec<CaseResult>,
    /// Case 4's deformation against case 3's (same shaping, without compensation), %: the quantity
    /// eq. 13 predicts.
    pub case4_deformation_vs_case3_pct: f64,
    /// The sensitivity analysis's figures for this estimate.
    pub prediction: Prediction,
}

/// Runs Table I's four cases of `exp`; `identified` is recorded in the report as the estimate's source.
pub fn table1_report(
    exp: &Table1Setup,
    identified: Option<IdentifiedMode>,
) -> Result<Table1Report, OfflineError> {
    let mut cases = TABLE1_CASES.iter().map(|c| run_case(exp, *c)).collect::<Result<Vec<_>, _>>()?;
    let (v1, d1) = (cases[0].vibration_mm, cases[0].deformation_mm);
    for c in &mut cases {
        c.vibration_pct = 100.0 * c.vibration_mm / v1;
        c.deformation_pct = 100.0 * c.deformation_mm / d1;
    }
    let truth = exp.true_mode();
    let ratio = truth.freq_hz / exp.estimate.freq_hz;
    let v_ma = residual_vibration(ShaperKind::Ma, &exp.estimate, ratio, truth.damping)?;
    Ok(Table1Report {
        experiment: *exp,
        identified,
        case4_deformation_vs_case3_pct: 100.0 * cases[3].deformation_mm / cases[2].deformation_mm,
        cases,
        prediction: Prediction {
            ratio,
            case3_vibration_pct: 100.0 * v_ma,
            case4_vibration_pct: 100.0 * v_ma * deformation_residual(ratio).abs(),
            eq13_residual_deformation_pct: 100.0 * deformation_residual(ratio),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(servo: ServoConfig, freq_error_pct: f64) -> Table1Report {
        let truth = ModeEstimate::default();
        let estimate = ModeEstimate { freq_hz: truth.freq_hz * (1.0 + freq_error_pct / 100.0), ..truth };
        table1_report(&Table1Setup::new(servo, LoadModel::TipMass, estimate), None).unwrap()
    }

    /// What a recorder can see of the move (the poses, not the `finished` flag) tells where the
    /// motion ends: the first finished sample is the first one at the target with no tilt.
    #[test]
    fn the_motion_ends_at_the_first_pose_on_the_target_at_rest() {
        let exp = Table1Setup::new(ServoConfig::default(), LoadModel::TipMass, ModeEstimate::default());
        for case in TABLE1_CASES {
            let config = case.tool_move(exp.estimate, exp.plant.load.length_m, 1.0);
            let mut motion = ToolMove::new(&config, [0.0; 3], exp.period_s).unwrap();
            let samples: Vec<_> = (0..2000).map(|_| motion.next_sample().unwrap()).collect();
            let finished = samples.iter().position(|s| s.finished).unwrap();
            let on_target =
                samples.iter().position(|s| s.position_m == config.target_m && s.tilt_rad == [0.0; 2]);
            assert_eq!(on_target, Some(finished), "case {}", case.number);
        }
    }

    #[test]
    fn the_figures_split_the_trace_at_the_motion_end() {
        let output = |time_s: f64, error_m: f64| FlexibleOutput {
            time_s,
            tool: ToolPose::default(),
            tip_m: [0.0; 3],
            deflection_m: [0.0, -2.0 * error_m],
            tip_error_m: [0.0, error_m],
        };
        let trace = [output(1.0, 0.003), output(2.0, 0.005), output(3.0, 0.004), output(4.0, -0.001)];
        let f = case_figures(&trace, &[[0.0, 0.0], [3e-3, 4e-3]], Some(1));
        assert_eq!((f.deformation_mm, f.vibration_mm, f.w_max_mm), (5.0, 4.0, 5.0));
        assert_eq!((f.elastic_max_mm, f.tilt_max_mrad, f.motion_end_s), (10.0, 5.0, 2.0));
        let f = case_figures(&trace, &[], None);
        assert_eq!((f.deformation_mm, f.vibration_mm, f.motion_end_s), (5.0, 0.0, 0.0));
    }

    #[test]
    fn table1_must_hold_with_the_default_servo() {
        let r = report(ServoConfig::default(), 0.0);
        let w1 = r.cases[0].w_max_mm;
        assert!((10.0..14.0).contains(&w1), "case 1 w_max {w1} mm");
        assert!(r.cases[2].vibration_pct <= 5.0, "case 3 vibration {}", r.cases[2].vibration_pct);
        assert!(r.cases[3].vibration_pct <= 5.0, "case 4 vibration {}", r.cases[3].vibration_pct);
        assert!(r.cases[3].deformation_pct <= 20.0, "case 4 deformation {}", r.cases[3].deformation_pct);
    }

    #[test]
    fn table1_ideal_servo_exact_estimates() {
        let r = report(ServoConfig::ideal(), 0.0);
        assert!(r.cases[3].deformation_pct < 3.0, "case 4 deformation {}", r.cases[3].deformation_pct);
        assert!(r.cases[3].vibration_pct < 1.0, "case 4 vibration {}", r.cases[3].vibration_pct);
    }

    #[test]
    fn table1_ten_percent_frequency_error() {
        for err in [10.0, -10.0] {
            let r = report(ServoConfig::default(), err);
            let p = &r.prediction;
            // Case 3's residual vibration follows the moving average's sensitivity curve.
            assert!(
                (r.cases[2].vibration_pct - p.case3_vibration_pct).abs() < 1.0,
                "{err}%: case 3 {} vs curve {}",
                r.cases[2].vibration_pct,
                p.case3_vibration_pct
            );
            assert!(r.cases[3].vibration_pct < p.case4_vibration_pct + 1.0);
            // Deformation left by the compensation follows eq. 13 (against case 3).
            let left = r.case4_deformation_vs_case3_pct;
            assert!((left - p.eq13_residual_deformation_pct.abs()).abs() < 5.0, "{err}%: {left} vs eq. 13");
            if err > 0.0 {
                assert!(left <= 20.0, "an over-estimate by 10% removes ≥ 80%: left {left}%");
            }
        }
    }
}
