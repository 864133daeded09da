//! `xneck-watch --connect ENDPOINT`: the live loop figures of a running split experiment, from a
//! host that takes no part in it (`xneck_gateway::watch`, docs/distributed.md "Watching a run").

use anyhow::Context;
use clap::Parser;
use std::net::SocketAddr;
use xneck_gateway::watch::{WatchEnd, WatchOptions, watch};
use xneck_live::{DEFAULT_ADDR, LiveConfig, LiveView, MAX_RATE_HZ};
use xneck_runtime::ipc::StopFlag;

/// Command line of the watcher.
#[derive(Debug, Parser)]
#[command(
    name = "xneck-watch",
    about = "Print once per second what the loop of a running split experiment does (joins its Zenoh network read-only)"
)]
struct Args {
    /// Zenoh endpoint of a host of the run that listens (repeatable), e.g. tcp/10.0.0.2:7447.
    #[arg(long, required = true)]
    connect: Vec<String>,
    /// The run to watch (as `xneck run` printed it); default: the first run whose state arrives.
    #[arg(long)]
    run_id: Option<String>,
    /// Length of one printed window (s).
    #[arg(long, default_value_t = 1.0)]
    window_s: f64,
    /// Stop after this long since the first state (s); default: at the run's stop.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Give up when no state came within this long (s).
    #[arg(long, default_value_t = 60.0)]
    wait_s: f64,
    /// End (with an error) when no host of the run has been linked for this long, without its
    /// Stop (s): the hosts ended, died or became unreachable.
    #[arg(long, default_value_t = 5.0)]
    link_lost_s: f64,
    /// One JSON object per window instead of the human line.
    #[arg(long)]
    json: bool,
    /// Serve what is watched live to Foxglove over WebSocket at ADDR, on the channels of
    /// `xneck run --live` (default 127.0.0.1:8765; port 0: any free port; or --live=ADDR).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR)]
    live: Option<SocketAddr>,
    /// Messages per second of simulated time on each live channel, at most (Hz, > 0 and ≤ 200).
    #[arg(long, value_name = "HZ", default_value_t = MAX_RATE_HZ, requires = "live")]
    live_rate_hz: f64,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let _logging = xneck_runtime::logging::init(xneck_runtime::logging::verbose_from_env());
    let options = WatchOptions {
        connect: args.connect,
        run_id: args.run_id,
        window_s: args.window_s,
        duration_s: args.duration_s,
        wait_s: args.wait_s,
        link_lost_s: args.link_lost_s,
    };
    let mut live = match args.live {
        Some(addr) => {
            let config = LiveConfig { addr, rate_hz: args.live_rate_hz, ..LiveConfig::default() };
            let view = LiveView::start(&config).context("starting the live view")?;
            eprintln!(
                "live view: {} (open Foxglove → Open connection → Foxglove WebSocket; layout: \
                 docs/foxglove/xneck-default-layout.json)",
                view.handle().url()
            );
            Some(view)
        }
        None => None,
    };
    let stop = StopFlag::on_termination_signals().context("installing the signal handlers")?;
    let mut announced = false;
    let end = watch(&options, &stop, live.as_mut(), |line| {
        if args.json {
            println!("{}", serde_json::to_string(line).unwrap_or_default());
            return;
        }
        if !announced {
            println!("watching run {}", line.run_id);
            announced = true;
        }
        println!("{}", line.human());
    })?;
    let why = match end {
        WatchEnd::RunStopped => "the run's stop",
        WatchEnd::Duration => "--duration-s",
        WatchEnd::Interrupted => "interrupted",
        WatchEnd::LinkLost => {
            anyhow::bail!(
                "no host of the run linked for {} s and no Stop came (--link-lost-s): the hosts ended, died or became unreachable",
                args.link_lost_s
            );
        }
    };
    if !args.json {
        println!("watch ended: {why}");
    }
    Ok(())
}
