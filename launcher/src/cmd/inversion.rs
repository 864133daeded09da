//! `xneck simulate inversion`: a non-minimum-phase output (α1) follows a move by stable
//! inversion with preview, beside the paper's direct computed-torque control of it on the same
//! move (docs/inversion.md).

use super::{ArmArgs, emit, joint_columns, load_params, write_csv, write_json};
use crate::plot::{Panel, Series, save_png};
use anyhow::{Context, Result};
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use xneck_common::{Output, TendonArm, with_joints};
use xneck_controller::ControllerConfig;
use xneck_offline::inversion::{
    FilterFigures, InversionExperiment, InversionRuns, InversionSample, InversionSummary, Via,
    default_controller, simulate,
};
use xneck_plant::arm::DEFAULT_STEP_S;

/// `--via`: `auto`, or an output name / row (`gamma`, `alpha2`, `row:3.7,1.5,1`, `3.7,1.5,1`).
#[derive(Debug, Clone)]
pub struct ViaArg(Option<Output>);

impl FromStr for ViaArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "auto" {
            return Ok(Self(None));
        }
        let text = if s.contains(',') && !s.starts_with("row:") { format!("row:{s}") } else { s.to_string() };
        text.parse().map(|o| Self(Some(o))).map_err(|e: xneck_common::ModelError| e.to_string())
    }
}

/// Options of `xneck simulate inversion`.
#[derive(Debug, Args)]
pub struct InversionArgs {
    /// Plant: joint count and parameter file (`--params`).
    #[command(flatten)]
    arm: ArmArgs,
    /// The output to move (non-minimum-phase ones are the point): alpha1..alphaN or row:...
    #[arg(long, default_value = "alpha1")]
    target: Output,
    /// The minimum-phase output controlled in its place: `auto` (searched), `gamma`, `alpha<i>`
    /// or a row `J1,...,JN`.
    #[arg(long, default_value = "auto")]
    via: ViaArg,
    /// Final value of the target (deg); the move starts from its value at rest under [10, 10] N.
    #[arg(long, default_value_t = 5.0, allow_hyphen_values = true)]
    target_deg: f64,
    /// Length of the quintic move (s).
    #[arg(long, default_value_t = 0.5)]
    move_time: f64,
    /// Preview window H of the anti-causal part of the inverse (s).
    #[arg(long, default_value_t = 0.15)]
    preview: f64,
    /// Simulated time from the start of the move (s); at least the move plus 1 s.
    #[arg(long, default_value_t = 3.0)]
    duration: f64,
    /// ki of the outer integral on the target's error (1/s); 0 turns it off.
    #[arg(long, default_value_t = 6.0)]
    outer_ki: f64,
    /// Controller settings (TOML: gains, tension limits, rate; `output` is ignored). Default:
    /// kp = 400 /s², kd = 40 /s, ki = 0, tensions in [10, 50] N, 1 kHz.
    #[arg(long)]
    controller: Option<PathBuf>,
    /// Parameter file of the controller's own model (model-error studies, a fitted model);
    /// the plant's (`--params`) otherwise. Also `--controller-params`.
    #[arg(long, visible_alias = "controller-params", value_name = "FILE")]
    model_params: Option<PathBuf>,
    /// Plant integration step (s); must divide the control period.
    #[arg(long, default_value_t = DEFAULT_STEP_S)]
    dt: f64,
    /// Output directory for trajectory.csv, plot.png and summary.json.
    #[arg(long, default_value = "results/inversion")]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// summary.json.
#[derive(Debug, Serialize)]
struct Summary {
    joints: usize,
    target: String,
    target_deg: f64,
    move_time_s: f64,
    duration_s: f64,
    outer_ki_per_s: f64,
    controller_model_differs: bool,
    filter: FilterFigures,
    inversion: InversionSummary,
    direct: InversionSummary,
    csv: PathBuf,
    plot: PathBuf,
}

/// Runs both simulations and writes the results.
pub fn run(args: InversionArgs) -> Result<()> {
    let plant_params = args.arm.load()?;
    let model_params = match &args.model_params {
        Some(path) => load_params(Some(path))?,
        None => plant_params,
    };
    let controller = match &args.controller {
        None => default_controller(),
        Some(path) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            ControllerConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?
        }
    };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let experiment = InversionExperiment {
        target: args.target.clone(),
        via: match &args.via.0 {
            None => Via::Auto,
            Some(output) => Via::Row(
                with_joints!(args.arm.joints, N => output.row::<N>().map(|r| r.iter().copied().collect::<Vec<f64>>()))?,
            ),
        },
        target_rad: args.target_deg.to_radians(),
        move_time_s: args.move_time,
        preview_s: args.preview,
        duration_s: args.duration,
        plant_step_s: args.dt,
        outer_ki_per_s: args.outer_ki,
        controller,
    };
    let summary: Summary = with_joints!(args.arm.joints, N => {
        let runs = simulate(&TendonArm::<N>::new(plant_params)?, &TendonArm::<N>::new(model_params)?, &experiment)?;
        write_results(&args, plant_params != model_params, &runs)
    })?;
    emit(args.json, &summary, || table(&summary))
}

fn table(s: &Summary) -> String {
    let f = &s.filter;
    let zeros = |z: &[[f64; 2]]| {
        z.iter()
            .map(|[re, im]| if *im == 0.0 { format!("{re:.1}") } else { format!("{re:.1}{im:+.1}j") })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut text = format!(
        "target {} -> {} deg in {} s, via row {:?} ({}), preview {} s, linearized at the {}\n\
         zeros of the target: {}; of the via row: {}; G0 = {:.4}, G_inf = {:.4}, d0 = {:.4}\n\
         predicted by the linear map: max error {:.5} deg, wrong way {:.6} deg\n\n",
        s.target,
        s.target_deg,
        s.move_time_s,
        f.via_row,
        f.via_source,
        f.preview_s,
        f.linearized_at,
        zeros(&f.target_zeros),
        zeros(&f.via_zeros),
        f.gain_static,
        f.gain_infinity,
        f.d0,
        f.predicted_max_error_deg,
        f.predicted_wrong_way_deg,
    );
    text += &format!(
        "{:<10} {:<7} {:>10} {:>10} {:>10} {:>11} {:>9} {:>12} {:>10} {:>10}\n",
        "method",
        "stable",
        "max_deg",
        "rms_deg",
        "final_deg",
        "wrong_deg",
        "settle_s",
        "tensions_N",
        "clip_at_s",
        "in_0.05_s"
    );
    for r in [&s.inversion, &s.direct] {
        let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.3}"));
        text += &format!(
            "{:<10} {:<7} {:>10.5} {:>10.5} {:>10.5} {:>11.6} {:>9} {:>12} {:>10} {:>10}\n",
            r.method,
            r.stable,
            r.max_error_deg,
            r.rms_error_deg,
            r.final_error_deg,
            r.wrong_way_deg,
            opt(r.settle_time_s),
            format!("{:.1}..{:.1}", r.tension_min_n, r.tension_max_n),
            opt(r.first_saturation_s),
            opt(r.within_tolerance_s),
        );
    }
    text + &format!("wrote {} and {}", s.csv.display(), s.plot.display())
}

fn write_results<const N: usize>(
    args: &InversionArgs,
    model_differs: bool,
    runs: &InversionRuns<N>,
) -> Result<Summary> {
    let csv = args.out.join("trajectory.csv");
    write_trajectory(&csv, runs)?;
    let plot = args.out.join("plot.png");
    let (inv, direct) = (&runs.inversion.0, &runs.direct.0);
    let deg = |samples: &[InversionSample<N>], f: &dyn Fn(&InversionSample<N>) -> f64| -> Vec<(f64, f64)> {
        samples.iter().map(|s| (s.time_s, f(s).to_degrees())).collect()
    };
    let start = inv[0].y;
    let around_start: Vec<InversionSample<N>> =
        inv.iter().filter(|s| s.time_s <= 0.1 * args.move_time.max(0.5)).copied().collect();
    save_png(
        &plot,
        1000,
        &[
            Panel {
                title: format!("{}: inversion via {:?} vs direct CTC", args.target, runs.filter.via_row),
                x_label: "time from the move's start (s)".into(),
                y_label: "target (deg)".into(),
                series: vec![
                    Series::reference("target desired", deg(inv, &|s| s.y_d)),
                    Series::new("target, inversion", deg(inv, &|s| s.y)),
                    Series::new("target, direct CTC", deg(direct, &|s| s.y)),
                ],
            },
            Panel {
                title: "Controlled output q (inversion run)".into(),
                x_label: "time from the move's start (s)".into(),
                y_label: "q (deg)".into(),
                series: vec![
                    Series::reference("q_d (filtered)", deg(inv, &|s| s.q_d)),
                    Series::new("q", deg(inv, &|s| s.q)),
                ],
            },
            Panel {
                title: "Wrong-way start of the target and its error (inversion run)".into(),
                x_label: "time from the move's start (s)".into(),
                y_label: "deg".into(),
                series: vec![
                    Series::new("target - start", deg(&around_start, &|s| s.y - start)),
                    Series::new("target error", deg(&around_start, &|s| s.y - s.y_d)),
                ],
            },
            Panel {
                title: "Tensions".into(),
                x_label: "time from the move's start (s)".into(),
                y_label: "N".into(),
                series: ["L", "R"]
                    .iter()
                    .enumerate()
                    .flat_map(|(i, side)| {
                        [
                            Series::new(
                                format!("f_{side} inversion"),
                                inv.iter().map(|s| (s.time_s, s.tensions[i])).collect(),
                            ),
                            Series::reference(
                                format!("f_{side} direct"),
                                direct.iter().map(|s| (s.time_s, s.tensions[i])).collect(),
                            ),
                        ]
                    })
                    .collect(),
            },
        ],
    )?;
    let summary = Summary {
        joints: N,
        target: args.target.to_string(),
        target_deg: args.target_deg,
        move_time_s: args.move_time,
        duration_s: args.duration,
        outer_ki_per_s: args.outer_ki,
        controller_model_differs: model_differs,
        filter: runs.filter.clone(),
        inversion: runs.inversion.1.clone(),
        direct: runs.direct.1.clone(),
        csv,
        plot,
    };
    write_json(&args.out.join("summary.json"), &summary)?;
    Ok(summary)
}

/// One row per control step of the inversion run, with the direct run's target beside it
/// (empty once the direct run stopped on divergence).
fn write_trajectory<const N: usize>(path: &Path, runs: &InversionRuns<N>) -> Result<()> {
    let header: Vec<String> =
        ["time_s", "y_d_rad", "y_rad", "q_d_rad", "q_rad", "f_l_n", "f_r_n", "direct_y_rad"]
            .iter()
            .map(|s| s.to_string())
            .chain(joint_columns(N, "alpha", "_rad"))
            .collect();
    let rows = runs.inversion.0.iter().enumerate().map(|(k, s)| {
        let direct = runs.direct.0.get(k).map_or(f64::NAN, |d| d.y);
        let mut row = vec![s.time_s, s.y_d, s.y, s.q_d, s.q, s.tensions[0], s.tensions[1], direct];
        row.extend(s.state.alpha.iter());
        row
    });
    write_csv(path, &header, rows)
}
