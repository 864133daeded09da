//! `xneck run [EXPERIMENT.toml]`: parses the options, runs the experiment through the run
//! supervisor ([`xneck_launcher::supervisor`]) or in process (`--offline`), and prints a short
//! summary for a person (`--json`: `summary.json`); `--print-schema` prints the JSON Schema of
//! `summary.json`.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use xneck_launcher::experiment::{DEFAULT_EXPERIMENT, Experiment};
use xneck_launcher::supervisor::{execute, summary_schema_json};

/// Options of `xneck run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Experiment file (see experiments/); the embedded default experiment otherwise.
    experiment: Option<PathBuf>,
    /// Parent directory of the run's results.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// Run the experiment in this process instead (no IPC, no wall clock; what a lockstep run
    /// of the process set reproduces bit for bit) and print its outcome as JSON.
    #[arg(long)]
    offline: bool,
    /// Print `summary.json` instead of the short summary.
    #[arg(long)]
    json: bool,
    /// Print the JSON Schema of `summary.json` (docs/summary.schema.json) and exit.
    #[arg(long, conflicts_with_all = ["experiment", "offline"])]
    print_schema: bool,
}

/// Runs one experiment.
pub fn run(args: RunArgs) -> Result<()> {
    if args.print_schema {
        print!("{}", summary_schema_json());
        return Ok(());
    }
    let (text, source) = match &args.experiment {
        None => (DEFAULT_EXPERIMENT.to_string(), "embedded default".to_string()),
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.display().to_string(),
        ),
    };
    let experiment = Experiment::from_toml(&text).with_context(|| format!("in experiment {source}"))?;
    if args.offline {
        let outcome = experiment.offline(xneck_common::ArmParams::default())?;
        println!("{}", serde_json::to_string_pretty(&outcome)?);
        return Ok(());
    }
    let (out, summary) = execute(experiment, &source, &args.results)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", summary.human(&out));
    }
    if let Some(name) = summary.failed_process {
        bail!("process '{name}' failed; see {}", out.display());
    }
    Ok(())
}
