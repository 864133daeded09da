//! `xneck shaper ...`: sensitivity curves, Table I in simulation, mode identification.
//! The numerics live in `xneck-shaper` and `xneck-plant`; this module runs, prints and plots them.

use crate::plot::{self, Panel, Series};
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;
use std::path::{Path, PathBuf};
use xneck_offline::table1::{CaseResult, Table1Setup, table1_report};
use xneck_plant::flexible::{FlexibleOutput, LoadModel, ServoConfig};
use xneck_shaper::identify::{IdentifiedMode, add_noise, identify_mode};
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
    let (estimate, identified) = match &args.estimates_from {
        Some(path) => {
            let m = identify_csv(path, "t_s", "tip_error_y_m")?;
            (ModeEstimate { freq_hz: m.freq_hz, damping: m.damping }, Some(m))
        }
        None => (ModeEstimate { freq_hz: truth.freq_hz * (1.0 + args.freq_error / 100.0), ..truth }, None),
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
        let c: xneck_plant::flexible::FlexibleConfig =
            serde_json::from_str(r#"{"servo": {"kind": "ideal"}}"#).unwrap();
        assert_eq!(c.servo.bandwidth_hz, 15.0);
        assert!(serde_json::from_str::<Compensation>(r#"{"length": 0.25}"#).is_err());
    }
}
