//! `xneck shaper ...`: sensitivity curves, Table I in simulation, mode identification.
//! The numerics live in `xneck-shaper` and `xneck-plant`; this module runs, prints and plots them.

use crate::plot::{self, Panel, Series};
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;
use std::path::{Path, PathBuf};
use xneck_offline::table1::{self, RunLength};
use xneck_plant::flexible::{
    BendingMode, FlexibleConfig, FlexibleOutput, LoadConfig, LoadModel, ServoConfig,
};
use xneck_shaper::identify::{IdentifiedMode, add_noise, identify_mode};
use xneck_shaper::sensitivity::{
    Insensitivity, deformation_residual, insensitivity, residual_vibration, simulated_deformation_residual,
    simulated_residual_vibration,
};
use xneck_shaper::tool_move::{
    TABLE1_CASES, TABLE1_MAX_ACCEL_M_S2, TABLE1_MAX_VELOCITY_M_S, TABLE1_PERIOD_S, TABLE1_TARGET_M,
    Table1Case, ToolMoveConfig,
};
use xneck_shaper::{ModeEstimate, ShaperKind};

/// Trajectory-shaping analyses.
#[derive(Debug, Subcommand)]
pub enum ShaperCmd {
    /// Residual vibration V(ω_n/ω) per shaper (closed form and simulated), 5% widths, eq. 13.
    Sensitivity(SensitivityArgs),
    /// Table I of the paper in simulation: four cases on one 3-D move of a flexible load.
    Table1(Table1Args),
    /// Estimate the dominant mode (frequency, damping) from a recorded free vibration.
    Identify(IdentifyArgs),
}

/// Runs one `xneck shaper` subcommand.
pub fn run(cmd: ShaperCmd) -> Result<()> {
    match cmd {
        ShaperCmd::Sensitivity(a) => sensitivity(&a),
        ShaperCmd::Table1(a) => table1(&a),
        ShaperCmd::Identify(a) => identify(&a),
    }
}

fn print_json(value: &impl Serialize) -> Result<()> {
    println!("{}", serde_json::to_string_pretty(value)?);
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// sensitivity

/// Options of `xneck shaper sensitivity`.
#[derive(Debug, Args)]
pub struct SensitivityArgs {
    /// Shapers to analyse (none, ma, zv, zvd, mzv, ei, ei2, ei3).
    #[arg(long, value_delimiter = ',', default_value = "ma,zv,zvd,mzv,ei,ei2,ei3")]
    shapers: Vec<ShaperKind>,
    /// Damping ratio of the mode, used both for the design and for the actual mode.
    #[arg(long, default_value_t = 0.0)]
    damping: f64,
    /// Vibration threshold of the insensitivity width (fraction).
    #[arg(long, default_value_t = 0.05)]
    threshold: f64,
    /// Print JSON to stdout instead of text.
    #[arg(long)]
    json: bool,
    /// Write the curves to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct ShaperCurve {
    shaper: ShaperKind,
    /// Delay the shaper adds, in periods of the design mode.
    duration_periods: f64,
    insensitivity: Insensitivity,
    /// Largest |closed form − simulated| over the curve (fraction of the unshaped vibration).
    max_abs_difference: f64,
    /// (ω_n/ω, closed form, simulated).
    points: Vec<(f64, f64, f64)>,
}

#[derive(Debug, Serialize)]
struct SensitivityReport {
    damping: f64,
    threshold: f64,
    shapers: Vec<ShaperCurve>,
    /// (ω_n/ω, eq. 13, simulated) for the deformation compensation.
    deformation: Vec<(f64, f64, f64)>,
    deformation_max_abs_difference: f64,
}

fn sensitivity_report(args: &SensitivityArgs) -> Result<SensitivityReport> {
    let design = ModeEstimate { freq_hz: 1.0, damping: args.damping };
    let ratios: Vec<f64> = (5..=200).map(|i| i as f64 / 100.0).collect();
    let mut shapers = Vec::new();
    for &kind in &args.shapers {
        let mut points = Vec::with_capacity(ratios.len());
        for &r in &ratios {
            let closed = residual_vibration(kind, &design, r, args.damping)?;
            let sim = simulated_residual_vibration(kind, &design, r, args.damping, 400)?;
            points.push((r, closed, sim));
        }
        let max_abs_difference = points.iter().map(|p| (p.1 - p.2).abs()).fold(0.0, f64::max);
        let stage = xneck_shaper::Stage::design(kind, &design, 1, 0.05)?;
        shapers.push(ShaperCurve {
            shaper: kind,
            duration_periods: stage.duration_s() * design.freq_hz,
            insensitivity: insensitivity(kind, &design, args.threshold, args.damping)?,
            max_abs_difference,
            points,
        });
    }
    let mut deformation = Vec::new();
    for i in 0..=24 {
        let r = 0.7 + 0.025 * i as f64;
        deformation.push((r, deformation_residual(r), simulated_deformation_residual(r, 0.0)?));
    }
    let deformation_max_abs_difference = deformation.iter().map(|p| (p.1 - p.2).abs()).fold(0.0, f64::max);
    Ok(SensitivityReport {
        damping: args.damping,
        threshold: args.threshold,
        shapers,
        deformation,
        deformation_max_abs_difference,
    })
}

fn sensitivity(args: &SensitivityArgs) -> Result<()> {
    let report = sensitivity_report(args)?;
    if args.json {
        print_json(&report)?;
    } else {
        println!(
            "residual vibration sensitivity, damping {}, {:.0}% widths (ratio = actual/estimated frequency)",
            report.damping,
            100.0 * report.threshold
        );
        println!("shaper  duration[periods]  low      high     width    max|closed-sim|");
        for s in &report.shapers {
            let i = &s.insensitivity;
            println!(
                "{:<6}  {:>17.3}  {:.4}  {:.4}  {:.4}   {:.2e}",
                s.shaper.name(),
                s.duration_periods,
                i.low,
                i.high,
                i.width,
                s.max_abs_difference
            );
        }
        println!("deformation compensation (eq. 13): ratio, 1-ratio^2, simulated");
        for (r, c, s) in report.deformation.iter().step_by(4) {
            println!("  {r:.3}  {c:+.4}  {s:+.4}");
        }
        println!("max |eq.13 - simulated| = {:.2e}", report.deformation_max_abs_difference);
    }
    if let Some(path) = &args.plot {
        let mut vib: Vec<Series> = report
            .shapers
            .iter()
            .map(|s| Series::new(s.shaper.name(), s.points.iter().map(|p| (p.0, 100.0 * p.1)).collect()))
            .collect();
        vib.push(Series::reference(
            format!("{:.0}%", 100.0 * report.threshold),
            vec![(0.05, 100.0 * report.threshold), (2.0, 100.0 * report.threshold)],
        ));
        let pct =
            |f: fn(&(f64, f64, f64)) -> f64| report.deformation.iter().map(|p| (p.0, 100.0 * f(p))).collect();
        let panels = [
            Panel {
                title: "Residual vibration (closed form)".into(),
                x_label: "actual / estimated frequency".into(),
                y_label: "residual vibration [%]".into(),
                series: vib,
            },
            Panel {
                title: "Deformation compensation: residual deformation (eq. 13)".into(),
                x_label: "actual / estimated frequency".into(),
                y_label: "residual deformation [%]".into(),
                series: vec![
                    Series::new("1 - ratio^2", pct(|p| p.1)),
                    Series::reference("simulated", pct(|p| p.2)),
                ],
            },
        ];
        plot::save_png(path, 1000, &panels)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// table1

/// Tool servo choice on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum ServoArg {
    /// The tool follows the command exactly.
    Ideal,
    /// Second-order lag, 15 Hz, ζ = 0.7.
    Default,
}

/// Load mass distribution on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum LoadArg {
    /// Mass at the tip: the paper's eq. 4 (participation 1).
    TipMass,
    /// Uniform beam, first mode (translation participation 1.566).
    UniformBeam,
}

/// Options of `xneck shaper table1`.
#[derive(Debug, Args)]
pub struct Table1Args {
    /// Error of the frequency estimate, percent: estimate = true · (1 + PCT/100).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    freq_error: f64,
    /// Tool servo.
    #[arg(long, value_enum, default_value = "default")]
    servo: ServoArg,
    /// Load model.
    #[arg(long, value_enum, default_value = "tip-mass")]
    load: LoadArg,
    /// The compensation's estimate of the translation participation factor (1: eq. 7 as published).
    #[arg(long, default_value_t = 1.0)]
    participation_estimate: f64,
    /// Use the mode identified from this CSV (as written by --record-csv) instead of given estimates.
    #[arg(long)]
    estimates_from: Option<PathBuf>,
    /// Write case 1's residual vibration (after the motion) to this CSV.
    #[arg(long)]
    record_csv: Option<PathBuf>,
    /// Gaussian noise added to the recorded CSV, percent of its peak.
    #[arg(long, default_value_t = 0.0)]
    noise_pct: f64,
    /// Seed of that noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Path acceleration limit of the move, m/s².
    #[arg(long, default_value_t = TABLE1_MAX_ACCEL_M_S2, allow_negative_numbers = true)]
    max_accel_m_s2: f64,
    /// Path velocity limit of the move, m/s.
    #[arg(long, default_value_t = TABLE1_MAX_VELOCITY_M_S, allow_negative_numbers = true)]
    max_velocity_m_s: f64,
    /// Controller (shaper and plant step) period, s.
    #[arg(long, default_value_t = TABLE1_PERIOD_S)]
    period_s: f64,
    /// Print JSON to stdout instead of text.
    #[arg(long)]
    json: bool,
    /// Write the tip errors of the four cases to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// Simulated time after the commanded motion ends, s (≈ 13 periods of the 2.2 Hz mode).
const SETTLE_S: f64 = 6.0;

/// Everything a Table I run depends on.
#[derive(Debug, Clone, Copy, Serialize)]
struct Experiment {
    plant: FlexibleConfig,
    /// The shaper's and the compensation's mode estimate (both directions).
    estimate: ModeEstimate,
    participation_estimate: f64,
    target_m: [f64; 3],
    max_velocity_m_s: f64,
    max_accel_m_s2: f64,
    period_s: f64,
    settle_s: f64,
}

impl Experiment {
    fn new(servo: ServoArg, load: LoadArg, estimate: ModeEstimate) -> Self {
        Self {
            plant: FlexibleConfig {
                servo: match servo {
                    ServoArg::Ideal => ServoConfig::ideal(),
                    ServoArg::Default => ServoConfig::default(),
                },
                load: LoadConfig {
                    model: match load {
                        LoadArg::TipMass => LoadModel::TipMass,
                        LoadArg::UniformBeam => LoadModel::UniformBeam,
                    },
                    ..Default::default()
                },
            },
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
    fn true_mode(&self) -> ModeEstimate {
        let BendingMode { freq_hz, damping } = self.plant.load.mode_y;
        ModeEstimate { freq_hz, damping }
    }
}

/// Figures of one case.
#[derive(Debug, Clone, Serialize)]
struct CaseResult {
    case: Table1Case,
    /// Largest tip error, mm.
    w_max_mm: f64,
    /// Largest tip error after the commanded motion ends, mm.
    vibration_mm: f64,
    /// Largest tip error during the commanded motion, mm.
    deformation_mm: f64,
    /// Against case 1, %.
    vibration_pct: f64,
    /// Against case 1, %.
    deformation_pct: f64,
    /// Largest elastic deflection |w| (relative to the actual, possibly tilted, tool), mm.
    elastic_max_mm: f64,
    /// Largest commanded tilt, mrad.
    tilt_max_mrad: f64,
    /// End of the commanded motion, s.
    motion_end_s: f64,
    #[serde(skip)]
    trace: Vec<FlexibleOutput>,
}

fn run_case(exp: &Experiment, case: Table1Case) -> Result<CaseResult> {
    let tool_move = ToolMoveConfig {
        target_m: exp.target_m,
        max_velocity_m_s: exp.max_velocity_m_s,
        max_accel_m_s2: exp.max_accel_m_s2,
        ..case.tool_move(exp.estimate, exp.plant.load.length_m, exp.participation_estimate)
    };
    let run =
        table1::simulate(&exp.plant, &tool_move, exp.period_s, RunLength::SettleAfterMotion(exp.settle_s))?;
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
#[derive(Debug, Serialize)]
struct Prediction {
    /// True over estimated frequency, ω_n/ω.
    ratio: f64,
    /// Residual vibration of case 3 against case 1: the moving average's V(ratio), %.
    case3_vibration_pct: f64,
    /// Case 4 against case 1: V(ratio)·|1 − ratio²| (the compensation's own residual at the mode), %.
    case4_vibration_pct: f64,
    /// Eq. 13: deformation left by the compensation, 1 − ratio², %.
    eq13_residual_deformation_pct: f64,
}

#[derive(Debug, Serialize)]
struct Table1Report {
    experiment: Experiment,
    identified: Option<IdentifiedMode>,
    cases: Vec<CaseResult>,
    /// Case 4's deformation against case 3's (same shaping, without compensation), %: the quantity
    /// eq. 13 predicts.
    case4_deformation_vs_case3_pct: f64,
    prediction: Prediction,
}

fn table1_report(exp: &Experiment, identified: Option<IdentifiedMode>) -> Result<Table1Report> {
    let mut cases = TABLE1_CASES.iter().map(|c| run_case(exp, *c)).collect::<Result<Vec<_>>>()?;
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

const RECORD_HEADER: [&str; 3] = ["t_s", "tip_error_y_m", "tip_error_z_m"];

/// Writes case 1's residual vibration (after the motion), with optional noise, as CSV.
fn write_record(path: &Path, case1: &CaseResult, noise_pct: f64, seed: u64) -> Result<()> {
    let after: Vec<&FlexibleOutput> = case1.trace.iter().filter(|o| o.time_s > case1.motion_end_s).collect();
    let mut y: Vec<f64> = after.iter().map(|o| o.tip_error_m[0]).collect();
    let mut z: Vec<f64> = after.iter().map(|o| o.tip_error_m[1]).collect();
    add_noise(&mut y, noise_pct / 100.0, seed);
    add_noise(&mut z, noise_pct / 100.0, seed.wrapping_add(1));
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    w.write_record(RECORD_HEADER)?;
    for ((o, y), z) in after.iter().zip(&y).zip(&z) {
        w.write_record([o.time_s.to_string(), y.to_string(), z.to_string()])?;
    }
    w.flush()?;
    Ok(())
}

fn table1(args: &Table1Args) -> Result<()> {
    let truth = Experiment::new(args.servo, args.load, ModeEstimate::default()).true_mode();
    let (estimate, identified) = match &args.estimates_from {
        Some(path) => {
            let m = identify_csv(path, "t_s", "tip_error_y_m")?;
            (ModeEstimate { freq_hz: m.freq_hz, damping: m.damping }, Some(m))
        }
        None => (ModeEstimate { freq_hz: truth.freq_hz * (1.0 + args.freq_error / 100.0), ..truth }, None),
    };
    let exp = Experiment {
        participation_estimate: args.participation_estimate,
        max_accel_m_s2: args.max_accel_m_s2,
        max_velocity_m_s: args.max_velocity_m_s,
        period_s: args.period_s,
        ..Experiment::new(args.servo, args.load, estimate)
    };
    let report = table1_report(&exp, identified)?;
    if let Some(path) = &args.record_csv {
        write_record(path, &report.cases[0], args.noise_pct, args.seed)?;
    }
    if args.json {
        print_json(&report)?;
    } else {
        println!(
            "Table I (simulated): servo {:?}, load {:?}, true mode {:.4} Hz ξ={}, estimate {:.4} Hz ξ={:.4}",
            args.servo, args.load, truth.freq_hz, truth.damping, estimate.freq_hz, estimate.damping
        );
        println!("case                      w_max[mm]  vibration      deformation    elastic|w|max[mm]");
        for c in &report.cases {
            println!(
                "{} {:<22} {:>8.2}  {:>6.2} mm {:>5.1}%  {:>6.2} mm {:>5.1}%  {:>8.2}",
                c.case.number,
                c.case.name,
                c.w_max_mm,
                c.vibration_mm,
                c.vibration_pct,
                c.deformation_mm,
                c.deformation_pct,
                c.elastic_max_mm
            );
        }
        let p = &report.prediction;
        println!(
            "case 4 deformation vs case 3: {:.1}% (eq. 13: {:+.1}%); predicted vibration case 3 {:.2}%, case 4 {:.2}%",
            report.case4_deformation_vs_case3_pct,
            p.eq13_residual_deformation_pct,
            p.case3_vibration_pct,
            p.case4_vibration_pct
        );
    }
    if let Some(path) = &args.plot {
        let series = report
            .cases
            .iter()
            .map(|c| {
                let pts = c.trace.iter().map(|o| (o.time_s, 1e3 * o.tip_error_norm_m())).collect();
                Series::new(format!("case {} {}", c.case.number, c.case.name), pts)
            })
            .collect();
        let tilt = report
            .cases
            .iter()
            .filter(|c| c.case.compensation)
            .map(|c| {
                let pts = c.trace.iter().map(|o| (o.time_s, 1e3 * o.tool.tilt_rad[0])).collect();
                Series::new(format!("case {} tilt y", c.case.number), pts)
            })
            .collect();
        let panels = [
            Panel {
                title: "Load tip error (distance from the tool's straight extension)".into(),
                x_label: "time [s]".into(),
                y_label: "tip error [mm]".into(),
                series,
            },
            Panel {
                title: "Actual tool tilt (compensation)".into(),
                x_label: "time [s]".into(),
                y_label: "tilt y [mrad]".into(),
                series: tilt,
            },
        ];
        plot::save_png(path, 1100, &panels)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// identify

/// Options of `xneck shaper identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// CSV with a header row, e.g. from `xneck shaper table1 --record-csv`.
    #[arg(long)]
    csv: PathBuf,
    /// Column holding the time, s.
    #[arg(long, default_value = "t_s")]
    time_column: String,
    /// Column holding the response.
    #[arg(long, default_value = "tip_error_y_m")]
    column: String,
    /// Print JSON to stdout instead of text.
    #[arg(long)]
    json: bool,
}

fn identify_csv(path: &Path, time_column: &str, column: &str) -> Result<IdentifiedMode> {
    let mut r = csv::Reader::from_path(path).with_context(|| format!("opening {}", path.display()))?;
    let headers = r.headers()?.clone();
    let index = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no column '{name}' (columns: {headers:?})", path.display()))
    };
    let (ti, xi) = (index(time_column)?, index(column)?);
    let (mut t, mut x) = (Vec::new(), Vec::new());
    for (line, rec) in r.records().enumerate() {
        let rec = rec?;
        let num = |i: usize| -> Result<f64> {
            let s = rec.get(i).unwrap_or("");
            s.trim().parse().with_context(|| format!("{} row {}: bad number '{s}'", path.display(), line + 2))
        };
        t.push(num(ti)?);
        x.push(num(xi)?);
    }
    if t.is_empty() {
        bail!("{}: no data rows", path.display());
    }
    Ok(identify_mode(&t, &x)?)
}

fn identify(args: &IdentifyArgs) -> Result<()> {
    let m = identify_csv(&args.csv, &args.time_column, &args.column)?;
    if args.json {
        print_json(&m)?;
    } else {
        println!(
            "dominant mode: {:.5} Hz, damping {:.5}, amplitude {:.4e}, rms residual {:.3e} ({} samples)",
            m.freq_hz, m.damping, m.amplitude, m.rms_residual, m.samples
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_shaper::{Compensation, Shaping};

    fn report(servo: ServoArg, freq_error_pct: f64) -> Table1Report {
        let truth = ModeEstimate::default();
        let estimate = ModeEstimate { freq_hz: truth.freq_hz * (1.0 + freq_error_pct / 100.0), ..truth };
        table1_report(&Experiment::new(servo, LoadArg::TipMass, estimate), None).unwrap()
    }

    #[test]
    fn table1_must_hold_with_the_default_servo() {
        let r = report(ServoArg::Default, 0.0);
        let w1 = r.cases[0].w_max_mm;
        assert!((10.0..14.0).contains(&w1), "case 1 w_max {w1} mm");
        assert!(r.cases[2].vibration_pct <= 5.0, "case 3 vibration {}", r.cases[2].vibration_pct);
        assert!(r.cases[3].vibration_pct <= 5.0, "case 4 vibration {}", r.cases[3].vibration_pct);
        assert!(r.cases[3].deformation_pct <= 20.0, "case 4 deformation {}", r.cases[3].deformation_pct);
    }

    #[test]
    fn table1_ideal_servo_exact_estimates() {
        let r = report(ServoArg::Ideal, 0.0);
        assert!(r.cases[3].deformation_pct < 3.0, "case 4 deformation {}", r.cases[3].deformation_pct);
        assert!(r.cases[3].vibration_pct < 1.0, "case 4 vibration {}", r.cases[3].vibration_pct);
    }

    #[test]
    fn table1_ten_percent_frequency_error() {
        for err in [10.0, -10.0] {
            let r = report(ServoArg::Default, err);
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

    #[test]
    fn identification_from_case_1_with_one_percent_noise() {
        let dir = std::env::temp_dir().join(format!("xneck-identify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("case1.csv");
        let r = report(ServoArg::Default, 0.0);
        write_record(&path, &r.cases[0], 1.0, 3).unwrap();
        let m = identify_csv(&path, "t_s", "tip_error_y_m").unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!((m.freq_hz / 2.2 - 1.0).abs() < 0.01, "identified {} Hz", m.freq_hz);
    }

    #[test]
    fn configs_take_defaults_and_refuse_unknown_fields() {
        let s: Shaping = serde_json::from_str(r#"{"kind": "zvd", "mode": {"freq_hz": 3.0}}"#).unwrap();
        assert_eq!(s.kind, ShaperKind::Zvd);
        assert_eq!(s.mode.damping, 0.001);
        assert_eq!(s.fir_periods, 1);
        assert!(serde_json::from_str::<Shaping>(r#"{"kind": "zv", "freq": 3.0}"#).is_err());
        let c: FlexibleConfig = serde_json::from_str(r#"{"servo": {"kind": "ideal"}}"#).unwrap();
        assert_eq!(c.servo.bandwidth_hz, 15.0);
        assert!(serde_json::from_str::<Compensation>(r#"{"length": 0.25}"#).is_err());
    }
}
