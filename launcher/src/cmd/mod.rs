//! One module per `xneck` subcommand family, plus the argument types they share.

pub mod bench;
pub mod ctc;
pub mod identify;
pub mod inversion;
pub mod model;
pub mod record;
pub mod run;
pub mod shaper;
pub mod simulate;
pub mod watch;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};
use xneck_common::{ArmParams, TendonVector};

/// Which arm: joint count and parameter file.
#[derive(Debug, Clone, Args)]
pub struct ArmArgs {
    /// Number of X-joints (1..=8).
    #[arg(long, default_value_t = 2)]
    pub joints: usize,
    /// TOML parameter file (keys as printed by `xneck params`); defaults otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
}

impl ArmArgs {
    /// The parameter set: the file's, validated, or the defaults.
    pub fn load(&self) -> Result<ArmParams> {
        load_params(self.params.as_deref())
    }
}

/// Reads and validates a parameter file, or returns the defaults.
pub fn load_params(path: Option<&Path>) -> Result<ArmParams> {
    match path {
        None => Ok(ArmParams::default()),
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            ArmParams::from_toml(&text).with_context(|| format!("in {}", path.display()))
        }
    }
}

/// Parses "FL,FR" (N).
pub fn parse_tensions(s: &str) -> Result<TendonVector, String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [l, r] = parts.as_slice() else {
        return Err(format!("expected FL,FR in newtons, got '{s}'"));
    };
    let parse = |v: &str| v.trim().parse::<f64>().map_err(|_| format!("'{v}' is not a number"));
    let f = TendonVector::new(parse(l)?, parse(r)?);
    xneck_common::analysis::check_tensions(&f).map_err(|e| e.to_string())?;
    Ok(f)
}

/// Writes one CSV file: a header, then one row of numbers per record.
pub fn write_csv(path: &Path, header: &[String], rows: impl IntoIterator<Item = Vec<f64>>) -> Result<()> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    w.write_record(header)?;
    for row in rows {
        w.write_record(row.iter().map(|v| v.to_string()))?;
    }
    w.flush()?;
    Ok(())
}

/// Writes `value` as pretty JSON to `path`.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("writing {}", path.display()))
}

/// Column names `prefix1suffix`..`prefixNsuffix`, one per joint.
pub fn joint_columns(joints: usize, prefix: &str, suffix: &str) -> impl Iterator<Item = String> {
    (1..=joints).map(move |i| format!("{prefix}{i}{suffix}"))
}

/// Radians to degrees, element by element.
pub fn degrees(v: impl IntoIterator<Item = f64>) -> Vec<f64> {
    v.into_iter().map(f64::to_degrees).collect()
}

/// Checks a simulated duration and step: both > 0 and finite, step ≤ duration.
pub fn check_duration(duration_s: f64, step_s: f64) -> Result<()> {
    anyhow::ensure!(duration_s > 0.0 && duration_s.is_finite(), "--duration must be > 0 s");
    anyhow::ensure!(step_s > 0.0 && step_s <= duration_s, "--dt must be > 0 and <= --duration");
    Ok(())
}

/// Prints `value` as pretty JSON when `json`, else the human text.
pub fn emit(json: bool, value: &impl Serialize, human: impl FnOnce() -> String) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(value)?);
    } else {
        println!("{}", human());
    }
    Ok(())
}

/// Parses a joint range "2..6" (inclusive) or a single count "3".
pub fn parse_joint_range(s: &str) -> Result<std::ops::RangeInclusive<usize>> {
    let (lo, hi) = match s.split_once("..") {
        Some((lo, hi)) => (lo.trim().parse()?, hi.trim_start_matches('=').trim().parse()?),
        None => {
            let n = s.trim().parse()?;
            (n, n)
        }
    };
    if lo == 0 || hi > xneck_common::MAX_JOINTS || lo > hi {
        bail!("--joints {s}: joint counts must satisfy 1 <= from <= to <= {}", xneck_common::MAX_JOINTS);
    }
    Ok(lo..=hi)
}
