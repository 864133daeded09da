//! `xneck`: the command-line tool of the xneck workspace.

mod cmd;

// Subcommands reach the PNG helper as `crate::plot`.
use xneck_record::plot;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// What to try first, in order; the first screen of `xneck --help`.
const START_HERE: &str = "\
Start here, in order:
  xneck run                             the default experiment: plant, shaper and controller
                                        processes over shared memory, 1 kHz for 4 s
  xneck simulate open-loop              the paper's Fig. 2: the first joint starts the wrong way
  xneck simulate ctc --output alpha1    Fig. 7: computed-torque control of alpha1 diverges
  xneck simulate inversion              alpha1 moved anyway, by stable inversion with preview
  xneck stability --joints 2..6         which outputs are minimum-phase, for 2 to 6 joints
  xneck shaper table1                   the flexible-load paper's Table I
  xneck bench latency                   the loop's round trip and deadline misses
";

#[derive(Debug, Parser)]
#[command(
    name = "xneck",
    version,
    about = "Soft-real-time control experiments on tendon-driven arms and flexible loads",
    help_template = "{about}{after-help}\n{usage-heading} {usage}\n\n{all-args}",
    after_help = START_HERE
)]
struct Cli {
    /// Show every event of the launcher and its processes on the terminal, not only warnings
    /// and errors (they are always in `results/<run-id>/logs/`).
    #[arg(short, long, global = true)]
    verbose: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Launch the process set (plant, controller, shaper) for an experiment; the default one without a file.
    Run(cmd::run::RunArgs),
    /// Print the resolved arm parameter set as TOML.
    Params(cmd::model::ParamsArgs),
    /// Re-derive the pulley radius and spring free length from the paper's Fig. 2.
    Calibrate(cmd::model::CalibrateArgs),
    /// Static equilibrium under given tensions.
    Equilibrium(cmd::model::EquilibriumArgs),
    /// Poles and zeros of q/f_L and q/f_R at the equilibrium of given tensions.
    Zeros(cmd::model::ZerosArgs),
    /// Minimum-phase verdict of every output for a range of joint counts.
    Stability(cmd::model::StabilityArgs),
    /// Time-domain simulations (open loop, computed-torque control, stable inversion).
    #[command(subcommand)]
    Simulate(cmd::simulate::SimulateCmd),
    /// Trajectory shaping: sensitivity curves, Table I, identification.
    #[command(subcommand)]
    Shaper(cmd::shaper::ShaperCmd),
    /// Latency benchmarks: the bare transport ping-pong, the process set in real time.
    #[command(subcommand)]
    Bench(cmd::bench::BenchCmd),
    /// Fit the arm's parameters to a record (an excitation run or a CSV).
    #[command(subcommand)]
    Identify(cmd::identify::IdentifyCmd),
    /// Write more of an existing record: its ROS 2 bag.
    #[command(subcommand)]
    Record(cmd::record::RecordCmd),
    /// Watch a running split experiment from another machine (runs xneck-watch, built with the gateway).
    #[command(disable_help_flag = true)]
    Watch(cmd::watch::WatchArgs),
    /// The answering side of `xneck bench`'s ping-pong.
    #[command(name = "__bench-echo", hide = true)]
    BenchEcho(cmd::bench::EchoArgs),
    /// The plant process (started by `xneck run`).
    #[command(name = "__plant", hide = true)]
    PlantProcess(xneck_plant_node::cli::PlantArgs),
    /// The controller process (started by `xneck run`).
    #[command(name = "__controller", hide = true)]
    ControllerProcess(xneck_controller_node::cli::ControllerArgs),
    /// The bridge to a UDP device, playing the plant (started by `xneck run`).
    #[command(name = "__bridge", hide = true)]
    BridgeProcess(xneck_bridge::process_cli::BridgeArgs),
    /// The fake device behind the bridge (started by `xneck run`).
    #[command(name = "__fake-device", hide = true)]
    FakeDeviceProcess(xneck_bridge::fake_device_cli::FakeDeviceArgs),
    /// The bridge on a Dynamixel bus, playing the plant (started by `xneck run`).
    #[command(name = "__bridge-dynamixel", hide = true)]
    BridgeDynamixelProcess(xneck_bridge::process_cli::BridgeArgs),
    /// The fake Dynamixel bus behind the bridge (started by `xneck run`).
    #[command(name = "__fake-dynamixel", hide = true)]
    FakeDynamixelProcess(xneck_bridge::dynamixel::fake_cli::FakeDynamixelArgs),
    /// The shaper process (started by `xneck run`).
    #[command(name = "__shaper", hide = true)]
    ShaperProcess(xneck_shaper_node::cli::ShaperArgs),
}

fn main() -> anyhow::Result<ExitCode> {
    let Cli { verbose, command } = Cli::parse();
    let verbose = verbose || xneck_runtime::logging::verbose_from_env();
    if matches!(command, Command::BenchEcho(_)) {
        // Started by the bench's pinging thread: undo its SCHED_FIFO and CPU before the log
        // writer thread starts, or that thread keeps them (a SCHED_FIFO echo on the same CPU
        // then spins forever in the writer's shutdown handshake). A failure is reported by the
        // echo's own settings (`apply_own`).
        let _ = xneck_runtime::realtime::reset_inherited();
    }
    // A process of a run sets up its own logging (`run_process`); every other command logs to
    // stderr, and `xneck run` also to its run's `logs/launcher.jsonl` once the run has an id.
    let _logging = match command {
        Command::PlantProcess(_)
        | Command::ControllerProcess(_)
        | Command::ShaperProcess(_)
        | Command::BridgeProcess(_)
        | Command::FakeDeviceProcess(_)
        | Command::BridgeDynamixelProcess(_)
        | Command::FakeDynamixelProcess(_) => None,
        _ => xneck_runtime::logging::init(verbose),
    };
    let done = match command {
        Command::Params(a) => cmd::model::params(a),
        Command::Calibrate(a) => cmd::model::calibrate(a),
        Command::Equilibrium(a) => cmd::model::equilibrium(a),
        Command::Zeros(a) => cmd::model::zeros(a),
        Command::Stability(a) => cmd::model::stability(a),
        Command::Simulate(c) => cmd::simulate::run(c),
        Command::Shaper(c) => cmd::shaper::run(c),
        Command::Run(a) => cmd::run::run(a, verbose),
        Command::Bench(c) => cmd::bench::run(c),
        Command::Identify(c) => cmd::identify::run(c),
        Command::Record(c) => cmd::record::run(c),
        Command::Watch(a) => cmd::watch::watch(a),
        Command::BenchEcho(a) => cmd::bench::echo(a),
        Command::PlantProcess(a) => return Ok(xneck_plant_node::cli::main(a)),
        Command::ControllerProcess(a) => return Ok(xneck_controller_node::cli::main(a)),
        Command::ShaperProcess(a) => return Ok(xneck_shaper_node::cli::main(a)),
        Command::BridgeProcess(a) => return Ok(xneck_bridge::process_cli::main(a)),
        Command::FakeDeviceProcess(a) => return Ok(xneck_bridge::fake_device_cli::main(a)),
        Command::BridgeDynamixelProcess(a) => return Ok(xneck_bridge::dynamixel::process_cli::main(a)),
        Command::FakeDynamixelProcess(a) => return Ok(xneck_bridge::dynamixel::fake_cli::main(a)),
    };
    done.map(|()| ExitCode::SUCCESS)
}
