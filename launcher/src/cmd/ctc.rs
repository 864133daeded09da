//! `xneck simulate ctc`: closed-loop computed-torque control of one output (the paper's
//! Figs. 6–8), or of every named output with `--output all` next to its zeros verdict.

use super::{ArmArgs, check_duration, degrees, emit, joint_columns, load_params, write_csv, write_json};
use crate::plot::{Panel, Series, save_png};
use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use xneck_common::analysis::{stability_table, tension_sweep};
use xneck_common::{ArmParams, Output, TendonArm, with_joints};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_offline::closed_loop::{
    ClosedLoopRun, ClosedLoopSample, ClosedLoopSettings, RestToRest, StabilityCriterion, rest_to_rest,
};
use xneck_plant::arm::DEFAULT_STEP_S;

/// Static points behind the zeros verdict printed next to each closed-loop verdict: the same
/// Halton sweep as `xneck stability --sweep 100`.
const VERDICT_SWEEP_POINTS: usize = 100;

/// Which outputs to control: one, or every named one in turn.
#[derive(Debug, Clone)]
pub enum OutputChoice {
    /// Every named output alpha1..alphaN, gamma.
    All,
    /// One output.
    One(Output),
}

impl FromStr for OutputChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "all" => Ok(Self::All),
            _ => s.parse().map(Self::One).map_err(|e: xneck_common::ModelError| e.to_string()),
        }
    }
}

/// Options of `xneck simulate ctc`.
#[derive(Debug, Args)]
pub struct CtcArgs {
    /// Plant: joint count and parameter file (`--params`).
    #[command(flatten)]
    arm: ArmArgs,
    /// Controlled output: alpha1..alphaN, gamma, row:J1,...,JN, or `all` (each named output in
    /// turn). Overrides the controller file's `output`.
    #[arg(long)]
    output: Option<OutputChoice>,
    /// Controller settings (TOML: output, gains, tension limits, rate; see docs/controller.md).
    #[arg(long)]
    controller: Option<PathBuf>,
    /// Parameter file of the controller's own model (model-error studies, a fitted model);
    /// the plant's (`--params`) otherwise. Also `--controller-params`.
    #[arg(long, visible_alias = "controller-params", value_name = "FILE")]
    model_params: Option<PathBuf>,
    /// Final value of the output (deg); the move starts from its value at rest.
    #[arg(long, default_value_t = 10.0, allow_hyphen_values = true)]
    target: f64,
    /// Length of the quintic rest-to-rest move, starting at t = 0 (s).
    #[arg(long, default_value_t = 1.0)]
    move_time: f64,
    /// Simulated duration (s); the last second decides `stable`.
    #[arg(long, default_value_t = 5.0)]
    duration: f64,
    /// Plant integration step (s); must divide the control period.
    #[arg(long, default_value_t = DEFAULT_STEP_S)]
    dt: f64,
    /// Output directory for trajectory.csv, plot.png and summary.json (one subdirectory per
    /// output with `--output all`).
    #[arg(long, default_value = "results/ctc")]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// The JSON summary of one run (summary.json).
#[derive(Debug, Serialize)]
struct CtcSummary {
    joints: usize,
    output: String,
    row: Vec<f64>,
    /// The closed-loop verdict (see docs/reproduction-ctc.md: settled in the last second).
    stable: bool,
    /// `xneck stability` verdict of this output on the plant model (None for a user row).
    zeros_minimum_phase: Option<bool>,
    diverged: bool,
    rms_error_deg: f64,
    max_error_deg: f64,
    window_max_error_deg: f64,
    settling_band_deg: f64,
    window_max_rate_deg_s: f64,
    saturated: bool,
    saturated_in_window: bool,
    first_saturation_s: Option<f64>,
    final_alpha_deg: Vec<f64>,
    final_q_deg: f64,
    target_deg: f64,
    min_tension_n: f64,
    max_tension_n: f64,
    move_time_s: f64,
    duration_s: f64,
    plant_step_s: f64,
    controller: ControllerConfig,
    controller_model_differs: bool,
    csv: PathBuf,
    plot: PathBuf,
}

/// Runs the closed-loop simulation(s).
pub fn run(args: CtcArgs) -> Result<()> {
    check_duration(args.duration, args.dt)?;
    let plant_params = args.arm.load()?;
    let controller_params = match &args.model_params {
        Some(path) => load_params(Some(path))?,
        None => plant_params,
    };
    let base_config = match &args.controller {
        None => ControllerConfig::default(),
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            ControllerConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?
        }
    };
    let outputs = match &args.output {
        Some(OutputChoice::All) => Output::all_named(args.arm.joints),
        Some(OutputChoice::One(output)) => vec![output.clone()],
        None => vec![base_config.output.clone()],
    };
    let all = matches!(args.output, Some(OutputChoice::All));
    let mut summaries = Vec::new();
    for output in &outputs {
        let config = ControllerConfig { output: output.clone(), ..base_config.clone() };
        let out_dir = if all { args.out.join(output.to_string()) } else { args.out.clone() };
        std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
        let summary: Result<CtcSummary> = with_joints!(args.arm.joints, N => {
            run_one::<N>(&args, &config, plant_params, controller_params, &out_dir)
        });
        summaries.push(summary?);
    }
    let human = || {
        let mut text = format!(
            "{:<7} {:<8} {:<7} {:<10} {:>9} {:>9} {:<10} {:>14}  final alpha (deg)\n",
            "joints", "output", "stable", "zeros_mp", "rms_deg", "max_deg", "saturated", "tensions_N"
        );
        for s in &summaries {
            let zeros = s.zeros_minimum_phase.map_or("-".to_string(), |v| v.to_string());
            let tensions = format!("{:.1}..{:.1}", s.min_tension_n, s.max_tension_n);
            let alpha: Vec<String> = s.final_alpha_deg.iter().map(|a| format!("{a:.3}")).collect();
            text += &format!(
                "{:<7} {:<8} {:<7} {:<10} {:>9.4} {:>9.4} {:<10} {:>14}  [{}]\n",
                s.joints,
                s.output,
                s.stable,
                zeros,
                s.rms_error_deg,
                s.max_error_deg,
                s.saturated,
                tensions,
                alpha.join(", ")
            );
        }
        text + &format!("wrote {}", args.out.display())
    };
    if all { emit(args.json, &summaries, human) } else { emit(args.json, &summaries[0], human) }
}

fn run_one<const N: usize>(
    args: &CtcArgs,
    config: &ControllerConfig,
    plant_params: ArmParams,
    controller_params: ArmParams,
    out_dir: &Path,
) -> Result<CtcSummary> {
    let plant = TendonArm::<N>::new(plant_params)?;
    let mut controller = ComputedTorque::new(TendonArm::<N>::new(controller_params)?, config)?;
    let experiment = RestToRest {
        target_rad: args.target.to_radians(),
        move_time_s: args.move_time,
        settings: ClosedLoopSettings {
            duration_s: args.duration,
            plant_step_s: args.dt,
            criterion: StabilityCriterion::default(),
        },
    };
    let run = rest_to_rest(plant.clone(), &mut controller, &experiment)?;
    let zeros_minimum_phase = match &config.output {
        Output::Row(_) => None,
        named => stability_table(&plant, &tension_sweep(VERDICT_SWEEP_POINTS))?
            .into_iter()
            .find(|r| r.output == named.to_string())
            .map(|r| r.minimum_phase),
    };
    let csv = out_dir.join("trajectory.csv");
    write_trajectory(&csv, &run)?;
    let plot = out_dir.join("plot.png");
    plot_run(&plot, config, &run)?;
    let s = &run.summary;
    let last = run.samples.last().expect("at least the t = 0 sample");
    let summary = CtcSummary {
        joints: N,
        output: config.output.to_string(),
        row: controller.row().iter().copied().collect(),
        stable: s.stable,
        zeros_minimum_phase,
        diverged: s.diverged,
        rms_error_deg: s.rms_error_rad.to_degrees(),
        max_error_deg: s.max_error_rad.to_degrees(),
        window_max_error_deg: s.window_max_error_rad.to_degrees(),
        settling_band_deg: s.band_rad.to_degrees(),
        window_max_rate_deg_s: s.window_max_rate_rad_s.to_degrees(),
        saturated: s.saturated,
        saturated_in_window: s.saturated_in_window,
        first_saturation_s: s.first_saturation_s,
        final_alpha_deg: degrees(s.final_alpha.iter().copied()),
        final_q_deg: last.q.to_degrees(),
        target_deg: args.target,
        min_tension_n: s.tension_range_n[0],
        max_tension_n: s.tension_range_n[1],
        move_time_s: args.move_time,
        duration_s: args.duration,
        plant_step_s: args.dt,
        controller: config.clone(),
        controller_model_differs: plant_params != controller_params,
        csv,
        plot,
    };
    write_json(&out_dir.join("summary.json"), &summary)?;
    Ok(summary)
}

fn write_trajectory<const N: usize>(path: &Path, run: &ClosedLoopRun<N>) -> Result<()> {
    let header: Vec<String> = std::iter::once("time_s".to_string())
        .chain(joint_columns(N, "alpha", "_rad"))
        .chain(joint_columns(N, "alpha", "_dot_rad_s"))
        .chain(["q_rad", "q_d_rad", "f_left_n", "f_right_n", "saturated"].map(String::from))
        .collect();
    let rows = run.samples.iter().map(|s| {
        let mut row = vec![s.time_s];
        row.extend(s.state.alpha.iter().chain(s.state.alpha_dot.iter()));
        row.extend([
            s.q,
            s.reference.position,
            s.tensions[0],
            s.tensions[1],
            f64::from(u8::from(s.saturated)),
        ]);
        row
    });
    write_csv(path, &header, rows)
}

/// Angles (every joint, q and q_d) over tensions (with the limits), as in the paper's Figs. 6–8.
fn plot_run<const N: usize>(path: &Path, config: &ControllerConfig, run: &ClosedLoopRun<N>) -> Result<()> {
    // A diverged run is drawn up to its last finite sample.
    let samples: Vec<_> = run
        .samples
        .iter()
        .take_while(|s| s.state.alpha.iter().chain(s.tensions.iter()).all(|v| v.is_finite()))
        .collect();
    let curve = |name: String, value: &dyn Fn(usize) -> f64| {
        Series::new(name, (0..samples.len()).map(|k| (samples[k].time_s, value(k))).collect())
    };
    let mut angles: Vec<Series> = (0..N)
        .map(|i| curve(format!("alpha{}", i + 1), &|k| samples[k].state.alpha[i].to_degrees()))
        .collect();
    if !matches!(config.output, Output::Joint(_)) {
        angles.push(curve(format!("q = {}", config.output), &|k| samples[k].q.to_degrees()));
    }
    angles.push(Series::reference(
        format!("{} desired", config.output),
        samples.iter().map(|s| (s.time_s, s.reference.position.to_degrees())).collect(),
    ));
    let span = [samples.first(), samples.last()].map(|s| s.map_or(0.0, |s| s.time_s));
    let limit = |name: &str, value: f64| Series::reference(name, vec![(span[0], value), (span[1], value)]);
    let tensions = vec![
        curve("f_L".into(), &|k| samples[k].tensions[0]),
        curve("f_R".into(), &|k| samples[k].tensions[1]),
        limit("f_min", config.f_min_n),
        limit("f_max", config.f_max_n),
    ];
    let verdict = if run.summary.stable { "stable" } else { "unstable" };
    let mut panels = vec![
        Panel {
            title: format!("Computed-torque control of {} ({N}-X): {verdict}", config.output),
            x_label: "time (s)".into(),
            y_label: "angle (deg)".into(),
            series: angles,
        },
        Panel {
            title: "Tendon tensions".into(),
            x_label: "time (s)".into(),
            y_label: "tension (N)".into(),
            series: tensions,
        },
    ];
    // Saturated runs: zoom on q until the first saturation, where an unstable output first
    // follows its reference and then turns away.
    if let Some(first) = run.summary.first_saturation_s {
        let zoom = first.max(0.05);
        let early = |value: &dyn Fn(&&ClosedLoopSample<N>) -> f64| -> Vec<(f64, f64)> {
            samples.iter().filter(|s| s.time_s <= zoom).map(|s| (s.time_s, value(s))).collect()
        };
        panels.push(Panel {
            title: format!("Until the tensions first saturate ({first:.3} s)"),
            x_label: "time (s)".into(),
            y_label: "angle (deg)".into(),
            series: vec![
                Series::new(format!("q = {}", config.output), early(&|s| s.q.to_degrees())),
                Series::reference("desired", early(&|s| s.reference.position.to_degrees())),
            ],
        });
    }
    Ok(save_png(path, 1000, &panels)?)
}
