//! `xneck run [EXPERIMENT.toml]`: parses the options, runs the experiment through the run
//! supervisor ([`xneck_run::supervisor`]) or in process (`--offline`), and prints a short
//! summary for a person (`--json`: `summary.json`); `--print-schema` prints the JSON Schema of
//! `summary.json`; `--live` serves the run to Foxglove while it runs.

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal as _;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use xneck_live::{DEFAULT_ADDR, LiveConfig, MAX_RATE_HZ};
use xneck_run::experiment::{DEFAULT_EXPERIMENT, Experiment};
use xneck_run::supervisor::{
    InjectedFault, RunObserver, RunOptions, RunOutcome, RunProgress, RunStarted, execute, summary_schema_json,
};

/// Options of `xneck run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Experiment file (see experiments/); the embedded default experiment otherwise.
    experiment: Option<PathBuf>,
    /// Parent directory of the run's results.
    #[arg(long, default_value = "results")]
    results: PathBuf,
    /// The world's parameter file (the simulated plant, the fake device), in place of the
    /// experiment's `plant.params`.
    #[arg(long, value_name = "FILE")]
    plant_params: Option<PathBuf>,
    /// The model's parameter file (the controller, the shaper's inversion; e.g. a fitted one),
    /// in place of the experiment's `model.params`.
    #[arg(long, value_name = "FILE")]
    model_params: Option<PathBuf>,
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
    /// Fail the launcher at this stage, to check that the run still cleans up (tests).
    #[arg(long, value_name = "STAGE", hide = true)]
    inject_fault: Option<InjectedFault>,
}

/// Runs one experiment; `verbose`: the processes print every event, not only warnings.
pub fn run(args: RunArgs, verbose: bool) -> Result<()> {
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
    let mut experiment = Experiment::from_toml(&text).with_context(|| format!("in experiment {source}"))?;
    // The command line's files are relative to here, the experiment's to its own directory.
    for (file, key) in [
        (&args.plant_params, &mut experiment.plant.params),
        (&args.model_params, &mut experiment.model.params),
    ] {
        if let Some(file) = file {
            *key = Some(std::path::absolute(file).with_context(|| format!("resolving {}", file.display()))?);
        }
    }
    let experiment_dir = args.experiment.as_deref().and_then(Path::parent).map(Path::to_path_buf);
    if args.offline {
        let dir = experiment_dir.as_deref().unwrap_or(Path::new("."));
        let outcome = experiment.offline(&experiment.role_params(dir)?.sets())?;
        println!("{}", serde_json::to_string_pretty(&outcome)?);
        return Ok(());
    }
    let options = RunOptions {
        experiment_dir,
        live,
        host: args.host,
        run_id: args.run_id,
        gateway: args.gateway,
        inject: args.inject_fault,
        verbose,
    };
    let (out, summary) = execute(experiment, &source, &args.results, options, &mut Terminal::new())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", summary.human(&out));
    }
    match (summary.outcome, summary.failed_process) {
        (RunOutcome::Failed, Some(name)) => bail!("process '{name}' failed; see {}", out.display()),
        (RunOutcome::Failed, None) => bail!("the run failed; see {}", out.display()),
        _ => Ok(()),
    }
}

/// What a person sees while a run goes: its header, then on a terminal a progress bar redrawn
/// in place (elapsed time, simulated time, states, deadline misses), elsewhere (CI, a pipe) one
/// line a second.
struct Terminal {
    bar: Option<ProgressBar>,
    last_line: Instant,
}

impl Terminal {
    fn new() -> Self {
        Self { bar: None, last_line: Instant::now() }
    }
}

/// Simulated milliseconds: the bar's unit.
fn sim_ms(s: f64) -> u64 {
    (s * 1e3).round().max(0.0) as u64
}

impl RunObserver for Terminal {
    fn started(&mut self, run: &RunStarted) {
        eprintln!("run {}: {}", run.run_id, run.description);
        if let Some(url) = &run.live_url {
            eprintln!(
                "live view: {url} (open Foxglove → Open connection → Foxglove WebSocket; layout: \
                 docs/foxglove/xneck-default-layout.json)"
            );
        }
        if run.waits_for_live_client {
            eprintln!("waiting for a Foxglove client to subscribe before starting the run (Ctrl-C stops)");
        }
        if std::io::stderr().is_terminal() {
            let bar =
                ProgressBar::with_draw_target(Some(sim_ms(run.duration_s)), ProgressDrawTarget::stderr());
            let style = ProgressStyle::with_template("  {elapsed:>4} [{bar:30}] t = {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
            bar.set_style(style);
            bar.enable_steady_tick(Duration::from_millis(200));
            self.bar = Some(bar);
        }
    }

    fn progress(&mut self, p: &RunProgress) {
        let line = format!(
            "{:6.2} / {:.2} s   states {:>7}   deadline misses {}",
            p.sim_time_s, p.duration_s, p.states, p.deadline_misses
        );
        match &self.bar {
            Some(bar) => {
                bar.set_position(sim_ms(p.sim_time_s));
                bar.set_message(line);
            }
            None if self.last_line.elapsed() >= Duration::from_secs(1) => {
                self.last_line = Instant::now();
                eprintln!("  t = {line}");
            }
            None => {}
        }
    }

    fn ended(&mut self) {
        if let Some(bar) = self.bar.take() {
            bar.finish();
        }
    }
}
