//! `xneck simulate ...`: time-domain experiments, written to a results directory.

use super::{ArmArgs, check_duration, degrees, emit, joint_columns, parse_tensions, write_csv, write_json};
use crate::plot::{Panel, Series, save_png};
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use serde::Serialize;
use std::path::{Path, PathBuf};
use xneck_common::{TendonArm, TendonVector, with_joints};
use xneck_plant::arm::DEFAULT_STEP_S;
use xneck_plant::open_loop::{StepResponse, tension_step};

/// Simulation experiments.
#[derive(Debug, Subcommand)]
pub enum SimulateCmd {
    /// Tension step in open loop (the paper's Fig. 2).
    OpenLoop(OpenLoopArgs),
    /// Computed-torque control of one output (the paper's Figs. 6–8).
    Ctc(super::ctc::CtcArgs),
    /// A non-minimum-phase output (α1) moved by stable inversion with preview, beside its
    /// direct computed-torque control.
    Inversion(super::inversion::InversionArgs),
}

/// Runs one simulation subcommand.
pub fn run(cmd: SimulateCmd) -> Result<()> {
    match cmd {
        SimulateCmd::OpenLoop(a) => open_loop(a),
        SimulateCmd::Ctc(a) => super::ctc::run(a),
        SimulateCmd::Inversion(a) => super::inversion::run(a),
    }
}

/// Options of `xneck simulate open-loop`.
#[derive(Debug, Args)]
pub struct OpenLoopArgs {
    #[command(flatten)]
    arm: ArmArgs,
    /// Tensions FL,FR (N) before the step; the arm starts at rest in their equilibrium.
    #[arg(long, value_parser = parse_tensions, default_value = "10,10")]
    from: TendonVector,
    /// Tensions FL,FR (N) from t = 0 on.
    #[arg(long, value_parser = parse_tensions, default_value = "20,10")]
    to: TendonVector,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 3.0)]
    duration: f64,
    /// Integration step (s).
    #[arg(long, default_value_t = DEFAULT_STEP_S)]
    dt: f64,
    /// Output directory for trajectory.csv, plot.png and summary.json.
    #[arg(long, default_value = "results/open-loop")]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct OpenLoopSummary {
    joints: usize,
    from_n: [f64; 2],
    to_n: [f64; 2],
    duration_s: f64,
    dt_s: f64,
    start_alpha_deg: Vec<f64>,
    final_alpha_deg: Vec<f64>,
    static_target_deg: Vec<f64>,
    /// Per joint: +1 starts toward its final value, −1 starts the opposite way.
    initial_direction: Vec<i8>,
    alpha1_starts_opposite: bool,
    csv: PathBuf,
    plot: PathBuf,
}

fn open_loop(args: OpenLoopArgs) -> Result<()> {
    check_duration(args.duration, args.dt)?;
    let params = args.arm.load()?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    with_joints!(args.arm.joints, N => {
        let arm = TendonArm::<N>::new(params)?;
        let response = tension_step(&arm, &args.from, &args.to, args.duration, args.dt, 10)?;
        let summary = write_open_loop(&args, &response)?;
        emit(args.json, &summary, || {
            format!(
                "final alpha = {:?} deg (static target {:?} deg)\ninitial direction per joint: {:?} (-1 = starts the wrong way)\nwrote {} and {}",
                summary.final_alpha_deg.iter().map(|a| (a * 1e4).round() / 1e4).collect::<Vec<_>>(),
                summary.static_target_deg.iter().map(|a| (a * 1e4).round() / 1e4).collect::<Vec<_>>(),
                summary.initial_direction, summary.csv.display(), summary.plot.display()
            )
        })
    })
}

fn write_open_loop<const N: usize>(args: &OpenLoopArgs, r: &StepResponse<N>) -> Result<OpenLoopSummary> {
    let csv_path = args.out.join("trajectory.csv");
    write_trajectory_csv(&csv_path, r)?;
    let plot_path = args.out.join("plot.png");
    let joint_series = |window: f64| -> Vec<Series> {
        (0..N)
            .map(|i| {
                let points = r
                    .samples
                    .iter()
                    .filter(|s| s.time_s <= window)
                    .map(|s| (s.time_s, s.state.alpha[i].to_degrees()));
                Series::new(format!("alpha{}", i + 1), points.collect())
            })
            .collect()
    };
    let zoom = (args.duration * 0.02).max(10.0 * args.dt);
    save_png(
        &plot_path,
        1000,
        &[
            Panel {
                title: format!(
                    "Open loop: tensions {:?} -> {:?} N",
                    [args.from[0], args.from[1]],
                    [args.to[0], args.to[1]]
                ),
                x_label: "time (s)".into(),
                y_label: "angle (deg)".into(),
                series: joint_series(f64::INFINITY),
            },
            Panel {
                title: format!("First {:.0} ms: alpha1 starts the opposite way", zoom * 1e3),
                x_label: "time (s)".into(),
                y_label: "angle (deg)".into(),
                series: joint_series(zoom),
            },
        ],
    )?;
    let last = r.samples.last().expect("at least the initial sample");
    let summary = OpenLoopSummary {
        joints: N,
        from_n: [args.from[0], args.from[1]],
        to_n: [args.to[0], args.to[1]],
        duration_s: args.duration,
        dt_s: args.dt,
        start_alpha_deg: degrees(r.start.iter().copied()),
        final_alpha_deg: degrees(last.state.alpha.iter().copied()),
        static_target_deg: degrees(r.target.iter().copied()),
        initial_direction: r.initial_direction.to_vec(),
        alpha1_starts_opposite: r.initial_direction[0] < 0,
        csv: csv_path,
        plot: plot_path,
    };
    write_json(&args.out.join("summary.json"), &summary)?;
    Ok(summary)
}

fn write_trajectory_csv<const N: usize>(path: &Path, r: &StepResponse<N>) -> Result<()> {
    let header: Vec<String> = std::iter::once("time_s".to_string())
        .chain(joint_columns(N, "alpha", "_rad"))
        .chain(joint_columns(N, "alpha", "_dot_rad_s"))
        .collect();
    let rows = r.samples.iter().map(|s| {
        let mut row = vec![s.time_s];
        row.extend(s.state.alpha.iter().chain(s.state.alpha_dot.iter()));
        row
    });
    write_csv(path, &header, rows)
}
