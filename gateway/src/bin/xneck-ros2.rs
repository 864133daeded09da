//! `xneck-ros2 --run-id ID`: a running run's streams on ROS 2 over rmw_zenoh, and its target input
//! `/xneck/target` (`xneck_gateway::ros2`, docs/ros2.md "A running run on rmw_zenoh"). Prints its
//! report as one JSON line on stdout when the run ends.

use anyhow::Context;
use clap::Parser;
use xneck_gateway::ros2::Ros2Config;
use xneck_runtime::ipc::StopFlag;

/// Command line of the export.
#[derive(Debug, Parser)]
#[command(
    name = "xneck-ros2",
    about = "Publish a running run on ROS 2 over rmw_zenoh (attaches to its iceoryx2 services on this host)"
)]
struct Args {
    /// The run (as `xneck run` printed it; `xneck run EXP --run-id ID` names it beforehand).
    #[arg(long)]
    run_id: String,
    /// The run's iceoryx2 domain on this host (a host's name in a run over [hosts]).
    #[arg(long)]
    ipc_domain: Option<String>,
    /// ROS_DOMAIN_ID (default: the environment's ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    ros_domain_id: Option<u32>,
    /// The ROS 2 node's name.
    #[arg(long, default_value = "xneck")]
    node_name: String,
    /// Messages per topic per second of the run's time, at most (Hz, > 0 and ≤ 1000).
    #[arg(long, default_value_t = 100.0)]
    ros2_rate_hz: f64,
    /// Zenoh endpoint to connect to, repeatable (default: rmw_zenoh's router, tcp/localhost:7447).
    #[arg(long)]
    connect: Vec<String>,
    /// Zenoh endpoint to listen on, repeatable (default: none).
    #[arg(long)]
    listen: Vec<String>,
    /// How long to wait for the run's plant (s).
    #[arg(long, default_value_t = 30.0)]
    wait_for_run_s: f64,
    /// Take no target on /xneck/target.
    #[arg(long)]
    no_targets: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let _logging = xneck_runtime::logging::init(xneck_runtime::logging::verbose_from_env());
    let defaults = Ros2Config::default();
    let ros_domain_id = match (args.ros_domain_id, std::env::var("ROS_DOMAIN_ID")) {
        (Some(id), _) => id,
        (None, Ok(text)) if !text.is_empty() => {
            text.parse().with_context(|| format!("ROS_DOMAIN_ID must be a number 0..=232 (got {text:?})"))?
        }
        _ => 0,
    };
    let config = Ros2Config {
        run_id: args.run_id,
        ipc_domain: args.ipc_domain,
        ros_domain_id,
        node_name: args.node_name,
        ros2_rate_hz: args.ros2_rate_hz,
        connect: if args.connect.is_empty() { defaults.connect } else { args.connect },
        listen: args.listen,
        wait_for_run_s: args.wait_for_run_s,
        targets: !args.no_targets,
    };
    let stop = StopFlag::on_termination_signals().context("installing the signal handlers")?;
    let report = xneck_gateway::ros2::run(&config, &stop).context("xneck-ros2")?;
    println!("{}", serde_json::to_string(&report).context("the report")?);
    Ok(())
}
