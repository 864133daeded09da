//! `xneck identify arm`: fits the arm's parameters to a record (`xneck-identify`) and writes the
//! fitted set as a parameter file every `--params` takes.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use xneck_identify::{FitOptions, FreeParam, Identification, Record, identify};

/// The fitted file's name beside the record when `--out` is not given.
pub const DEFAULT_OUT: &str = "fitted_params.toml";

/// What to identify.
#[derive(Debug, Subcommand)]
pub enum IdentifyCmd {
    /// The arm's physical parameters from a record of it (a run directory or a CSV).
    Arm(ArmIdentifyArgs),
}

/// Options of `xneck identify arm`.
#[derive(Debug, Args)]
pub struct ArmIdentifyArgs {
    /// A run directory (its joint_state.csv) or a CSV with time_s, alpha_rad_1..N, tension_n_l, tension_n_r.
    record: PathBuf,
    /// Start parameters (TOML, as `xneck params` prints); defaults otherwise.
    #[arg(long)]
    params: Option<PathBuf>,
    /// Parameters to fit, comma-separated field names (default: all but the bar lengths).
    #[arg(long)]
    free: Option<String>,
    /// Where to write the fitted set (default: fitted_params.toml beside the record).
    #[arg(long)]
    out: Option<PathBuf>,
    /// JSON report on stdout.
    #[arg(long)]
    json: bool,
    /// Encoder counts per revolution of α (default: inferred from the record).
    #[arg(long)]
    counts_per_rev: Option<u32>,
    /// σ of the recorded tensions' noise (N) (default: the rests' tension scatter).
    #[arg(long)]
    tension_noise_n: Option<f64>,
    /// The joint count the record must have (default: its own).
    #[arg(long)]
    joints: Option<usize>,
}

/// Runs an `xneck identify` command.
pub fn run(cmd: IdentifyCmd) -> Result<()> {
    match cmd {
        IdentifyCmd::Arm(a) => arm(a),
    }
}

fn arm(args: ArmIdentifyArgs) -> Result<()> {
    let start = super::load_params(args.params.as_deref())?;
    let record = Record::from_path(&args.record)?;
    let mut options = FitOptions {
        counts_per_rev: args.counts_per_rev,
        tension_noise_n: args.tension_noise_n,
        joints: args.joints,
        ..FitOptions::default()
    };
    if let Some(list) = &args.free {
        options.free = FreeParam::parse_list(list)?;
    }
    let fit = identify(&record, &start, &options)
        .with_context(|| format!("identifying the arm from {}", Record::file_of(&args.record).display()))?;
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.record));
    std::fs::write(&out, fit.fitted.to_toml()).with_context(|| format!("writing {}", out.display()))?;
    super::emit(args.json, &Report { out: &out, fit: &fit }, || human(&fit, &out))
}

/// fitted_params.toml in the run directory, or beside the CSV file.
fn default_out(record: &Path) -> PathBuf {
    let dir = if record.is_dir() { record } else { record.parent().unwrap_or(Path::new(".")) };
    dir.join(DEFAULT_OUT)
}

#[derive(serde::Serialize)]
struct Report<'a> {
    /// Where the fitted set went.
    out: &'a Path,
    #[serde(flatten)]
    fit: &'a Identification,
}

fn human(fit: &Identification, out: &Path) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "identified {} joints from {} samples over {:.2} s",
        fit.joints, fit.samples, fit.duration_s
    );
    let _ = writeln!(
        s,
        "{:<29} {:>13} {:>13} {:>11} {:>29} {:>9}",
        "parameter", "start", "estimate", "SE", "95 % interval", "change"
    );
    for p in &fit.parameters {
        let _ = writeln!(
            s,
            "{:<29} {:>13.6e} {:>13.6e} {:>11.3e} [{:>12.6e}, {:>12.6e}] {:>+8.3}%",
            p.name,
            p.start,
            p.estimate,
            p.standard_error,
            p.ci95_low,
            p.ci95_high,
            100.0 * p.relative_change
        );
    }
    let _ = writeln!(s, "correlation:");
    for (name, row) in fit.correlation_names.iter().zip(&fit.correlation) {
        let cells: Vec<String> = row.iter().map(|c| format!("{c:>7.3}")).collect();
        let _ = writeln!(s, "  {name:<29} {}", cells.join(" "));
    }
    let rms: Vec<String> = fit.residual_rms_rad.iter().map(|r| format!("{r:.3e}")).collect();
    let _ = writeln!(s, "residual RMS per angle (rad): {}", rms.join(", "));
    let n = &fit.noise;
    let counts = n.counts_per_rev.map_or("exact angles".to_string(), |c| format!("{c:.0} counts/rev"));
    let _ = writeln!(
        s,
        "noise: encoder {counts} ({}), angle sigma {:.3e} rad; tension sigma {:.3} N ({}); {} rest segments, \
         {} held-tension segments ({:.0} % of the samples)",
        n.counts_source,
        n.angle_noise_rad,
        n.tension_noise_n,
        n.tension_noise_source,
        n.rest_segments,
        n.held_segments,
        100.0 * n.held_share
    );
    for note in &fit.notes {
        let _ = writeln!(s, "note: {note}");
    }
    let _ = write!(s, "fitted parameters written to {} (use it with --params)", out.display());
    s
}
