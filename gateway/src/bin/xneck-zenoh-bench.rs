//! `xneck-zenoh-bench`: the Zenoh peer-to-peer rows of `xneck bench transport`, which starts it
//! (`ping`: one variant's pinging side, printing its result; `ping` starts `echo`, the answering
//! side). Not meant to be run by hand.

use anyhow::Context;
use clap::{Parser, Subcommand};
use xneck_gateway::bench::{ZenohLink, answer_key, ping_key, pong};
use xneck_pingpong::transport::{
    EchoProcess, EchoSpec, Transport, TransportPlan, VariantResult, message_sizes, ping_over, serve_echo,
};
use xneck_runtime::ipc::StopFlag;

/// Command line of the Zenoh bench.
#[derive(Debug, Parser)]
#[command(name = "xneck-zenoh-bench", about = "Zenoh peer-to-peer ping-pong of `xneck bench transport`")]
struct Args {
    #[command(subcommand)]
    side: Side,
}

#[derive(Debug, Subcommand)]
enum Side {
    /// Measures one variant (the plan's first mode and size) and prints its result as JSON.
    Ping {
        /// The bench's run id (the keys live under `xneck/<run-id>/bench/`).
        #[arg(long)]
        run_id: String,
        /// The plan (JSON, as `xneck bench transport` writes it).
        #[arg(long)]
        plan: String,
    },
    /// Answers the pings until the stop ping; prints its report as JSON.
    Echo {
        /// The echo's spec (JSON).
        #[arg(long)]
        spec: String,
    },
}

fn main() -> anyhow::Result<()> {
    // The gateway's layout of Zenoh's threads: the bare rows measure the same Zenoh.
    xneck_gateway::one_zenoh_worker_unless_set();
    // Started by the bench's pinging thread: its SCHED_FIFO and CPU must not pass to the log
    // writer thread (`xneck __bench-echo` does the same; a failure is reported by `apply_own`).
    let _ = xneck_runtime::realtime::reset_inherited();
    let _logging = xneck_runtime::logging::init(xneck_runtime::logging::verbose_from_env());
    match Args::parse().side {
        Side::Ping { run_id, plan } => ping(&run_id, &plan),
        Side::Echo { spec } => Ok(serve_echo(&spec, |spec, stop| {
            let out_len = message_sizes(spec.size).1;
            pong(spec.peer.clone(), ping_key(&spec.run_id), answer_key(&spec.run_id), out_len, stop)
        })?),
    }
}

fn ping(run_id: &str, plan: &str) -> anyhow::Result<()> {
    let plan: TransportPlan = serde_json::from_str(plan).context("the plan")?;
    plan.validate()?;
    let (Some(&mode), Some(&size)) = (plan.modes.first(), plan.sizes.first()) else {
        anyhow::bail!("the plan has no mode or size");
    };
    let stop = StopFlag::on_termination_signals()?;
    // Started by the bench's pinging thread: drop its scheduling, then take the plan's.
    let granted = xneck_runtime::realtime::apply_own(&plan.ping_realtime);
    let endpoint = xneck_runtime::gateway::free_loopback_endpoint()?;
    let sizes = message_sizes(size);
    let mut link =
        ZenohLink::open(vec![endpoint.clone()], Vec::new(), ping_key(run_id), answer_key(run_id), sizes.0)?;
    let spec = EchoSpec {
        transport: Transport::Zenoh,
        size,
        run_id: run_id.into(),
        peer: endpoint,
        own: String::new(),
        domain: None,
        realtime: plan.echo_realtime,
    };
    let echo = EchoProcess::start(&std::env::current_exe()?, &["echo"], &spec)?;
    let mut result = VariantResult::planned(Transport::Zenoh, mode, size, granted);
    let measured = ping_over(&mut link, echo, &plan, &mut result, &stop);
    link.close()?;
    measured?;
    println!("{}", serde_json::to_string(&result)?);
    Ok(())
}
