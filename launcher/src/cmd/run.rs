//! `xneck run [EXPERIMENT.toml]`: parses the options, runs the experiment through the run
//! supervisor ([`xneck_run::supervisor`]) or in process (`--offline`), and prints a short
//! summary for a person (`--json`: `summary.json`); `--print-schema` prints the JSON Schema of
//! `summary.json`; `--live` serves the run to Foxglove while it runs.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;
use xneck_live::{DEFAULT_ADDR, LiveConfig, MAX_RATE_HZ};
use xneck_run::experiment::{DEFAULT_EXPERIMENT, Experiment};
use xneck_run::supervisor::{RunOptions, execute, summary_schema_json};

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
    /// Serve the run live to Foxglove over WebSocket at ADDR (default 127.0.0.1:8765; port 0:
    /// any free port); the full-rate data still go to run.mcap. Put the experiment file before
    /// it, or write --live=ADDR.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR,
          conflicts_with_all = ["offline", "print_schema"])]
    live: Option<SocketAddr>,
    /// Messages per second of simulated time on each live channel, at most (Hz, > 0 and ≤ 200).
    #[arg(long, value_name = "HZ", default_value_t = MAX_RATE_HZ, requires = "live")]
    live_rate_hz: f64,
    /// Start the run only once a Foxglove client has subscribed to a live channel.
    #[arg(long, requires = "live")]
    live_wait_client: bool,
    /// Run only this host's part of an experiment with `[hosts]` (its gateway and roles);
    /// without it every host's part runs here, each in its own iceoryx2 domain.
    #[arg(long, value_name = "NAME", conflicts_with_all = ["offline", "print_schema"])]
    host: Option<String>,
    /// The run id to join (a host other than the plant's: the id the plant's host printed).
    #[arg(long, value_name = "ID", conflicts_with_all = ["offline", "print_schema"])]
    run_id: Option<String>,
    /// The gateway executable of a run over `[hosts]` (default: xneck-gateway beside xneck).
    #[arg(long, value_name = "PATH", conflicts_with_all = ["offline", "print_schema"])]
    gateway: Option<PathBuf>,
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
    let live = args
        .live
        .map(|addr| {
            let live =
                LiveConfig { addr, rate_hz: args.live_rate_hz, wait_for_client: args.live_wait_client };
            live.validate().map(|()| live).context("in --live-rate-hz")
        })
        .transpose()?;
    let experiment = Experiment::from_toml(&text).with_context(|| format!("in experiment {source}"))?;
    if args.offline {
        let outcome = experiment.offline(xneck_common::ArmParams::default())?;
        println!("{}", serde_json::to_string_pretty(&outcome)?);
        return Ok(());
    }
    let options = RunOptions { live, host: args.host, run_id: args.run_id, gateway: args.gateway };
    let (out, summary) = execute(experiment, &source, &args.results, options)?;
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
