//! `xneck shaper ...`: sensitivity curves, Table I in simulation, planners compared on the
//! flexible load, mode identification and its mode file.
//! The numerics live in `xneck-shaper` and `xneck-plant`; this module runs, prints and plots them.

use crate::plot::{self, Panel, Series};
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use xneck_offline::compare::{
    COMPARE_DISTANCE_M, COMPARE_MAX_ACCEL_M_S2, COMPARE_MAX_VELOCITY_M_S, CompareReport, CompareSetup,
    compare,
};
use xneck_offline::table1::{CaseResult, Table1Setup, table1_report};
use xneck_plant::flexible::{BendingMode, FlexibleOutput, LoadModel, ServoConfig};
use xneck_shaper::identify::{IdentifiedMode, IdentifySettings, ModalFit, add_noise, identify_modes};
use xneck_shaper::sensitivity::{
    Insensitivity, deformation_residual, insensitivity, residual_vibration, simulated_deformation_residual,
    simulated_residual_vibration,
};
use xneck_shaper::tool_move::{TABLE1_MAX_ACCEL_M_S2, TABLE1_MAX_VELOCITY_M_S, TABLE1_PERIOD_S};
use xneck_shaper::{ModeEstimate, ShaperKind};

/// Trajectory-shaping analyses.
#[derive(Debug, Subcommand)]
pub enum ShaperCmd {
    /// Residual vibration V(ω_n/ω) per shaper (closed form and simulated), 5% widths, eq. 13.
    Sensitivity(SensitivityArgs),
    /// Table I of the paper in simulation: four cases on one 3-D move of a flexible load.
    Table1(Table1Args),
    /// One move planned by the acceleration-limited profile, xneck's FIR, Ruckig and Ruckig + ZV/ZVD,
    /// on the flexible load: duration, residual vibration, peak deformation.
    Compare(CompareArgs),
    /// Identify the vibration modes (frequency, damping, amplitude) of a recorded free vibration,
    /// with drift and noise; --write saves them for --mode-from.
    Identify(IdentifyArgs),
}

/// Runs one `xneck shaper` subcommand.
pub fn run(cmd: ShaperCmd) -> Result<()> {
    match cmd {
        ShaperCmd::Sensitivity(a) => sensitivity(&a),
        ShaperCmd::Table1(a) => table1(&a),
        ShaperCmd::Compare(a) => compare_cmd(&a),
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
    /// Use the dominant mode identified from this CSV (as written by --record-csv) instead of
    /// given estimates.
    #[arg(long, conflicts_with_all = ["freq_error", "mode_from"])]
    estimates_from: Option<PathBuf>,
    /// Use the `[mode]` of this mode file (as written by `xneck shaper identify --write`).
    #[arg(long, conflicts_with = "freq_error")]
    mode_from: Option<PathBuf>,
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

impl ServoArg {
    fn config(self) -> ServoConfig {
        match self {
            ServoArg::Ideal => ServoConfig::ideal(),
            ServoArg::Default => ServoConfig::default(),
        }
    }
}

impl LoadArg {
    fn model(self) -> LoadModel {
        match self {
            LoadArg::TipMass => LoadModel::TipMass,
            LoadArg::UniformBeam => LoadModel::UniformBeam,
        }
    }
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
    let truth = Table1Setup::new(args.servo.config(), args.load.model(), ModeEstimate::default()).true_mode();
    let (estimate, identified) = match (&args.estimates_from, &args.mode_from) {
        (Some(path), _) => {
            let fit = identify_csv(path, "t_s", "tip_error_y_m", &IdentifySettings::default())?;
            (fit.dominant().estimate(), Some(*fit.dominant()))
        }
        (None, Some(path)) => {
            let file = ModeFile::read(path)?;
            (file.mode, file.identified())
        }
        (None, None) => {
            (ModeEstimate { freq_hz: truth.freq_hz * (1.0 + args.freq_error / 100.0), ..truth }, None)
        }
    };
    let exp = Table1Setup {
        participation_estimate: args.participation_estimate,
        max_accel_m_s2: args.max_accel_m_s2,
        max_velocity_m_s: args.max_velocity_m_s,
        period_s: args.period_s,
        ..Table1Setup::new(args.servo.config(), args.load.model(), estimate)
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
// compare

/// Options of `xneck shaper compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Length of the move along y (the load's bending direction), m.
    #[arg(long, default_value_t = COMPARE_DISTANCE_M, allow_negative_numbers = true)]
    distance_m: f64,
    /// Velocity limit, m/s.
    #[arg(long, default_value_t = COMPARE_MAX_VELOCITY_M_S, allow_negative_numbers = true)]
    max_velocity_m_s: f64,
    /// Acceleration limit, m/s²; the jerk limit is this times the estimated frequency.
    #[arg(long, default_value_t = COMPARE_MAX_ACCEL_M_S2, allow_negative_numbers = true)]
    max_accel_m_s2: f64,
    /// Error of the frequency estimate, percent: estimate = true · (1 + PCT/100).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true, conflicts_with = "mode_from")]
    freq_error: f64,
    /// Design the FIR, the jerk limit and the shapers for the `[mode]` of this mode file.
    #[arg(long)]
    mode_from: Option<PathBuf>,
    /// Tool servo.
    #[arg(long, value_enum, default_value = "default")]
    servo: ServoArg,
    /// Load model.
    #[arg(long, value_enum, default_value = "tip-mass")]
    load: LoadArg,
    /// Damping ratio of the load's mode (the estimate's too, unless --mode-from).
    #[arg(long, default_value_t = BendingMode::default().damping)]
    load_damping: f64,
    /// Command and plant step period, s.
    #[arg(long, default_value_t = TABLE1_PERIOD_S)]
    period_s: f64,
    /// Print JSON to stdout instead of text.
    #[arg(long)]
    json: bool,
    /// Write the commanded positions and the tip errors over time to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
}

fn compare_report(args: &CompareArgs) -> Result<CompareReport> {
    let mut plant = Table1Setup::new(args.servo.config(), args.load.model(), ModeEstimate::default()).plant;
    plant.load.mode_y.damping = args.load_damping;
    plant.load.mode_z.damping = args.load_damping;
    let truth = plant.load.mode_y;
    let estimate = match &args.mode_from {
        Some(path) => ModeFile::read(path)?.mode,
        None => {
            ModeEstimate { freq_hz: truth.freq_hz * (1.0 + args.freq_error / 100.0), damping: truth.damping }
        }
    };
    let setup = CompareSetup {
        distance_m: args.distance_m,
        max_velocity_m_s: args.max_velocity_m_s,
        max_accel_m_s2: args.max_accel_m_s2,
        period_s: args.period_s,
        ..CompareSetup::new(plant, estimate)
    };
    Ok(compare(&setup)?)
}

fn compare_cmd(args: &CompareArgs) -> Result<()> {
    let report = compare_report(args)?;
    let s = &report.setup;
    if args.json {
        print_json(&report)?;
    } else {
        println!(
            "{} m along y, v <= {} m/s, a <= {} m/s², j <= {:.4} m/s³ (a·f of the {:.4} Hz estimate); load mode \
             {} Hz ξ={}, servo {:?}, load {:?}, T_e {} s",
            s.distance_m,
            s.max_velocity_m_s,
            s.max_accel_m_s2,
            report.max_jerk_m_s3,
            s.estimate.freq_hz,
            s.plant.load.mode_y.freq_hz,
            s.plant.load.mode_y.damping,
            args.servo,
            args.load,
            s.period_s
        );
        println!(
            "residual = peak-to-peak tip error after the move / (a_max/ω²) = 2·vibration/{:.3} mm; deformation = \
             peak tip error during it / (a_max/ω²)",
            report.static_deflection_mm
        );
        println!(
            "planner                duration[s]  residual  vibration[mm]  deformation  deformation[mm]  \
             peak v[m/s]  peak a[m/s²]"
        );
        for r in &report.runs {
            println!(
                "{:<22} {:>11.4}  {:>8.4}  {:>13.4}  {:>11.4}  {:>15.3}  {:>11.4}  {:>12.4}",
                r.planner.name(),
                r.duration_s,
                r.residual,
                r.vibration_mm,
                r.deformation,
                r.deformation_mm,
                r.peak_velocity_m_s,
                r.peak_accel_m_s2
            );
        }
    }
    if let Some(path) = &args.plot {
        // The moves and a few periods of what they leave; the table covers the whole settling time.
        let longest = report.runs.iter().map(|r| r.duration_s).fold(0.0, f64::max);
        let shown_s = longest + 4.0 / s.plant.load.mode_y.freq_hz;
        let series = |value: &dyn Fn(&FlexibleOutput, &[f64; 3]) -> f64| -> Vec<Series> {
            report
                .runs
                .iter()
                .map(|r| {
                    let shown = r.trace.iter().zip(&r.command).take_while(|(o, _)| o.time_s <= shown_s);
                    let pts = shown.map(|(o, c)| (o.time_s, value(o, c))).collect();
                    Series::new(r.planner.name(), pts)
                })
                .collect()
        };
        let positions = series(&|_, c| c[0]);
        let errors = series(&|o, _| 1e3 * o.tip_error_m[0]);
        let panels = [
            Panel {
                title: "Commanded tool position along y".into(),
                x_label: "time [s]".into(),
                y_label: "position [m]".into(),
                series: positions,
            },
            Panel {
                title: "Load tip error along y (deformation during the move, vibration after)".into(),
                x_label: "time [s]".into(),
                y_label: "tip error [mm]".into(),
                series: errors,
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
    /// CSV with a header row and evenly spaced times, e.g. from `xneck shaper table1 --record-csv`
    /// or a run's recorded stream.
    csv: PathBuf,
    /// Column holding the time, s.
    #[arg(long, default_value = "t_s")]
    time_column: String,
    /// Column holding the response.
    #[arg(long, default_value = "tip_error_y_m")]
    column: String,
    /// Refuse a fit that explains less than this fraction of the record's variance.
    #[arg(long, default_value_t = IdentifySettings::default().min_explained_variance)]
    min_explained: f64,
    /// Write the modes to this TOML mode file; its `[mode]` (the dominant mode) is what
    /// `--mode-from` reads and what an experiment's `[tool_move.shaping.mode]` takes.
    #[arg(long)]
    write: Option<PathBuf>,
    /// Print JSON to stdout instead of text.
    #[arg(long)]
    json: bool,
}

fn identify_csv(
    path: &Path,
    time_column: &str,
    column: &str,
    settings: &IdentifySettings,
) -> Result<ModalFit> {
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
    identify_modes(&t, &x, settings).with_context(|| format!("{} column '{column}'", path.display()))
}

/// How a mode file's modes were identified.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FitRecord {
    /// The record, as given on the command line.
    source: String,
    /// Its time column.
    time_column: String,
    /// Its response column.
    column: String,
    /// Samples used.
    samples: usize,
    /// Mean sampling step, s.
    sample_period_s: f64,
    /// Fraction of the record's variance the model explains.
    explained_variance: f64,
    /// RMS residual over the record's RMS about its mean.
    relative_rms_residual: f64,
    /// Fraction of the variance in the offset, linear trend and drift components.
    trend_share: f64,
}

/// A mode file: written by `xneck shaper identify --write`, read by `--mode-from`. Only `[mode]`
/// is required (a hand-written file may hold just it); `[[modes]]` and `[fit]` record where it
/// came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModeFile {
    /// The mode the shapers are designed for: the dominant identified mode.
    mode: ModeEstimate,
    /// Every identified mode, the dominant first.
    #[serde(default)]
    modes: Vec<IdentifiedMode>,
    /// How they were identified.
    #[serde(default)]
    fit: Option<FitRecord>,
}

impl ModeFile {
    fn new(fit: &ModalFit, args: &IdentifyArgs) -> Self {
        Self {
            mode: fit.dominant().estimate(),
            modes: fit.modes.clone(),
            fit: Some(FitRecord {
                source: args.csv.display().to_string(),
                time_column: args.time_column.clone(),
                column: args.column.clone(),
                samples: fit.samples,
                sample_period_s: fit.sample_period_s,
                explained_variance: fit.explained_variance,
                relative_rms_residual: fit.relative_rms_residual,
                trend_share: fit.trend_share,
            }),
        }
    }

    fn write(&self, path: &Path) -> Result<()> {
        let text = format!(
            "# Modes identified by `xneck shaper identify`; `--mode-from` reads [mode].\n{}",
            toml::to_string(self)?
        );
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
    }

    fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let file: Self =
            toml::from_str(&text).with_context(|| format!("{}: not a mode file", path.display()))?;
        file.mode.validate().with_context(|| format!("{}: [mode]", path.display()))?;
        Ok(file)
    }

    /// The identified mode `[mode]` was taken from, if the file records it.
    fn identified(&self) -> Option<IdentifiedMode> {
        self.modes.iter().find(|m| m.estimate() == self.mode).copied()
    }
}

fn identify(args: &IdentifyArgs) -> Result<()> {
    let settings = IdentifySettings { min_explained_variance: args.min_explained };
    let fit = identify_csv(&args.csv, &args.time_column, &args.column, &settings)?;
    if let Some(path) = &args.write {
        ModeFile::new(&fit, args).write(path)?;
    }
    if args.json {
        return print_json(&fit);
    }
    println!(
        "{}, column {}: {} samples every {:.3} ms; {} poles explain {:.3}% of the variance, rms residual \
         {:.3e} ({:.2}% of the record's rms); drift and offset: {:.2}% of the variance (trend components: {})",
        args.csv.display(),
        args.column,
        fit.samples,
        1e3 * fit.sample_period_s,
        fit.order,
        100.0 * fit.explained_variance,
        fit.rms_residual,
        100.0 * fit.relative_rms_residual,
        100.0 * fit.trend_share,
        fit.trend_components
    );
    println!("mode  freq[Hz]   damping    amplitude    variance share");
    for (i, m) in fit.modes.iter().enumerate() {
        println!(
            "{:<4}  {:>8.5}  {:>8.5}  {:>11.4e}  {:>8.2}%",
            i + 1,
            m.freq_hz,
            m.damping,
            m.amplitude,
            100.0 * m.variance_share
        );
    }
    if let Some(path) = &args.write {
        println!("wrote {} ([mode] = mode 1)", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_shaper::{Compensation, Shaping};

    fn report() -> xneck_offline::table1::Table1Report {
        table1_report(
            &Table1Setup::new(ServoConfig::default(), LoadModel::TipMass, ModeEstimate::default()),
            None,
        )
        .unwrap()
    }

    #[test]
    fn identification_from_case_1_with_one_percent_noise() {
        let dir = std::env::temp_dir().join(format!("xneck-identify-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("case1.csv");
        let r = report();
        write_record(&path, &r.cases[0], 1.0, 3).unwrap();
        let fit = identify_csv(&path, "t_s", "tip_error_y_m", &IdentifySettings::default()).unwrap();
        let m = fit.dominant();
        assert!((m.freq_hz / 2.2 - 1.0).abs() < 0.01, "identified {} Hz", m.freq_hz);
        // The mode file round-trips, and what --mode-from reads is the dominant mode.
        let args = IdentifyArgs {
            csv: path.clone(),
            time_column: "t_s".into(),
            column: "tip_error_y_m".into(),
            min_explained: 0.5,
            write: None,
            json: false,
        };
        let file = ModeFile::new(&fit, &args);
        let toml_path = dir.join("mode.toml");
        file.write(&toml_path).unwrap();
        let back = ModeFile::read(&toml_path).unwrap();
        assert_eq!(back, file);
        assert_eq!((back.mode, back.identified()), (m.estimate(), Some(*m)));
        std::fs::write(&toml_path, "[mode]\nfreq_hz = 0.0\n").unwrap();
        let e = format!("{:#}", ModeFile::read(&toml_path).unwrap_err());
        assert!(e.ends_with("mode.toml: [mode]: freq_hz must be > 0 (got 0)"), "{e}");
        std::fs::write(&toml_path, "[mode]\nfrequency = 2.0\n").unwrap();
        let e = format!("{:#}", ModeFile::read(&toml_path).unwrap_err());
        assert!(e.contains("unknown field `frequency`"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn configs_take_defaults_and_refuse_unknown_fields() {
        let s: Shaping = serde_json::from_str(r#"{"kind": "zvd", "mode": {"freq_hz": 3.0}}"#).unwrap();
        assert_eq!(s.kind, ShaperKind::Zvd);
        assert_eq!(s.mode.damping, 0.001);
        assert_eq!(s.fir_periods, 1);
        assert!(serde_json::from_str::<Shaping>(r#"{"kind": "zv", "freq": 3.0}"#).is_err());
        let c: xneck_plant::flexible::FlexibleConfig =
            serde_json::from_str(r#"{"servo": {"kind": "ideal"}}"#).unwrap();
        assert_eq!(c.servo.bandwidth_hz, 15.0);
        assert!(serde_json::from_str::<Compensation>(r#"{"length": 0.25}"#).is_err());
    }
}
