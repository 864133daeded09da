//! Static analysis commands: params, calibrate, equilibrium, zeros, stability.

use super::{ArmArgs, emit, parse_joint_range, parse_tensions};
use anyhow::{Result, bail};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use xneck_common::analysis::{ComplexPair, OutputZeros, equilibrium as solve, linearize, output_zeros};
use xneck_common::calibration::{FIG2_EQUILIBRIUM_DEG, FIG2_TENSIONS_N, calibrate as derive};
use xneck_common::{JointVector, Output, TendonArm, TendonVector, with_joints};

/// Options of `xneck params`.
#[derive(Debug, Args)]
pub struct ParamsArgs {
    /// TOML parameter file to resolve against the defaults.
    #[arg(long)]
    params: Option<PathBuf>,
}

/// Prints the resolved parameter set.
pub fn params(args: ParamsArgs) -> Result<()> {
    print!("{}", super::load_params(args.params.as_deref())?.to_toml());
    Ok(())
}

/// Options of `xneck calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Parameter file for everything but r and l0.
    #[arg(long)]
    params: Option<PathBuf>,
    /// JSON output.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Calibration {
    tensions_n: [f64; 2],
    target_deg: [f64; 2],
    pulley_radius_m: f64,
    spring_free_length_m: f64,
    check_equilibrium_deg: Vec<f64>,
}

/// Re-derives r and l0 and checks the resulting equilibrium.
pub fn calibrate(args: CalibrateArgs) -> Result<()> {
    let base = super::load_params(args.params.as_deref())?;
    let (r, l0) = derive(&base, FIG2_TENSIONS_N, FIG2_EQUILIBRIUM_DEG)?;
    let arm = TendonArm::<2>::new(xneck_common::ArmParams {
        pulley_radius_m: r,
        spring_free_length_m: l0,
        ..base
    })?;
    let eq = solve(&arm, &TendonVector::from(FIG2_TENSIONS_N), &JointVector::zeros())?;
    let out = Calibration {
        tensions_n: FIG2_TENSIONS_N,
        target_deg: FIG2_EQUILIBRIUM_DEG,
        pulley_radius_m: r,
        spring_free_length_m: l0,
        check_equilibrium_deg: eq.alpha.iter().map(|a| a.to_degrees()).collect(),
    };
    emit(args.json, &out, || {
        format!(
            "pulley_radius_m = {r:.15}\nspring_free_length_m = {l0:.15}\n# equilibrium under {:?} N: [{:.6}, {:.6}] deg",
            FIG2_TENSIONS_N, out.check_equilibrium_deg[0], out.check_equilibrium_deg[1]
        )
    })
}

/// Options of `xneck equilibrium`.
#[derive(Debug, Args)]
pub struct EquilibriumArgs {
    #[command(flatten)]
    arm: ArmArgs,
    /// Tendon tensions FL,FR (N).
    #[arg(long, value_parser = parse_tensions, allow_hyphen_values = true)]
    tension: TendonVector,
    /// JSON output.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct EquilibriumOut {
    joints: usize,
    tensions_n: [f64; 2],
    alpha_deg: Vec<f64>,
    gamma_deg: f64,
    residual_nm: f64,
    iterations: usize,
    /// M(α) at the equilibrium (kg·m²), row by row.
    mass_matrix: Vec<Vec<f64>>,
    /// B = M⁻¹Z (1/(kg·m)), rows = joints, columns = [left, right].
    input_matrix_b: Vec<Vec<f64>>,
}

fn equilibrium_out<const N: usize>(
    arm: &TendonArm<N>,
    f: &TendonVector,
) -> Result<(EquilibriumOut, JointVector<N>)> {
    let eq = solve(arm, f, &JointVector::zeros())?;
    let mut d = xneck_common::Dynamics::default();
    arm.evaluate(&eq.alpha, &JointVector::zeros(), &mut d);
    let b = xneck_common::arm::solve_spd_columns(&d.mass, &d.tendon);
    let rows = |m: &dyn Fn(usize, usize) -> f64, cols: usize| -> Vec<Vec<f64>> {
        (0..N).map(|r| (0..cols).map(|c| m(r, c)).collect()).collect()
    };
    let out = EquilibriumOut {
        mass_matrix: rows(&|r, c| d.mass[(r, c)], N),
        input_matrix_b: rows(&|r, c| b[(r, c)], 2),
        joints: N,
        tensions_n: [f[0], f[1]],
        alpha_deg: eq.alpha.iter().map(|a| a.to_degrees()).collect(),
        gamma_deg: eq.alpha.sum().to_degrees(),
        residual_nm: eq.residual,
        iterations: eq.iterations,
    };
    Ok((out, eq.alpha))
}

fn format_deg(values: &[f64]) -> String {
    let parts: Vec<String> = values.iter().map(|v| format!("{v:.4}")).collect();
    format!("[{}]", parts.join(", "))
}

/// Solves and prints the static equilibrium.
pub fn equilibrium(args: EquilibriumArgs) -> Result<()> {
    let params = args.arm.load()?;
    with_joints!(args.arm.joints, N => {
        let (out, _) = equilibrium_out(&TendonArm::<N>::new(params)?, &args.tension)?;
        emit(args.json, &out, || {
            format!(
                "alpha = {} deg (gamma = {:.4} deg), residual {:.2e} N·m after {} Newton iterations\nM = {:?} kg·m²\nB = M⁻¹Z = {:?} 1/(kg·m)",
                format_deg(&out.alpha_deg), out.gamma_deg, out.residual_nm, out.iterations,
                out.mass_matrix, out.input_matrix_b
            )
        })
    })
}

/// Options of `xneck zeros`.
#[derive(Debug, Args)]
pub struct ZerosArgs {
    #[command(flatten)]
    arm: ArmArgs,
    /// Tendon tensions FL,FR (N) of the static point.
    #[arg(long, value_parser = parse_tensions, allow_hyphen_values = true)]
    tension: TendonVector,
    /// Output q = J·α: alpha1..alphaN, gamma, or row:J1,...,JN.
    #[arg(long)]
    output: Output,
    /// JSON output.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct ZerosOut {
    equilibrium: EquilibriumOut,
    poles: Vec<ComplexPair>,
    #[serde(flatten)]
    zeros: OutputZeros,
}

fn format_complex(values: &[ComplexPair]) -> String {
    let parts: Vec<String> = values.iter().map(|[re, im]| format!("{re:.3}{im:+.3}i")).collect();
    parts.join(", ")
}

/// Prints the equilibrium, poles and zeros of one output.
pub fn zeros(args: ZerosArgs) -> Result<()> {
    let params = args.arm.load()?;
    with_joints!(args.arm.joints, N => {
        let arm = TendonArm::<N>::new(params)?;
        let (equilibrium, alpha) = equilibrium_out(&arm, &args.tension)?;
        let lin = linearize(&arm, &alpha, &args.tension);
        let out = ZerosOut { equilibrium, poles: lin.poles()?, zeros: output_zeros(&lin, &args.output)? };
        emit(args.json, &out, || {
            format!(
                "equilibrium {} deg\npoles: {}\nzeros of {}/f_L: {}\nzeros of {}/f_R: {}\nminimum phase: {} (largest zero real part {:.4} 1/s)",
                format_deg(&out.equilibrium.alpha_deg),
                format_complex(&out.poles),
                out.zeros.output, format_complex(&out.zeros.zeros_left),
                out.zeros.output, format_complex(&out.zeros.zeros_right),
                out.zeros.minimum_phase, out.zeros.max_zero_real
            )
        })
    })
}

/// Options of `xneck stability`.
#[derive(Debug, Args)]
pub struct StabilityArgs {
    /// Joint counts, "2..6" (inclusive) or one count.
    #[arg(long, default_value = "2..6")]
    joints: String,
    /// Parameter file.
    #[arg(long)]
    params: Option<PathBuf>,
    /// One static point: tensions FL,FR (N).
    #[arg(long, value_parser = parse_tensions, conflicts_with = "sweep", allow_hyphen_values = true)]
    tension: Option<TendonVector>,
    /// Check K tension pairs per joint count, spread over [5, 50]² N (Halton sequence).
    #[arg(long)]
    sweep: Option<usize>,
    /// JSON output.
    #[arg(long)]
    json: bool,
}

/// Prints the verdict of every output for every joint count.
pub fn stability(args: StabilityArgs) -> Result<()> {
    let params = super::load_params(args.params.as_deref())?;
    let tensions = match (args.tension, args.sweep) {
        (Some(f), _) => vec![f],
        (None, Some(0)) => bail!("--sweep must be at least 1"),
        (None, Some(k)) => xneck_common::analysis::tension_sweep(k),
        (None, None) => vec![TendonVector::new(20.0, 10.0)],
    };
    let mut rows = Vec::new();
    for n in parse_joint_range(&args.joints)? {
        let table: Result<_> = with_joints!(n, N => {
            Ok(xneck_common::analysis::stability_table(&TendonArm::<N>::new(params)?, &tensions)?)
        });
        rows.extend(table?);
    }
    emit(args.json, &rows, || {
        let mut text = format!(
            "{:<7} {:<8} {:<14} {:>16} {:>22}\n",
            "joints", "output", "minimum_phase", "max_zero_real", "minimum_phase_points"
        );
        for r in &rows {
            text += &format!(
                "{:<7} {:<8} {:<14} {:>16.4} {:>22}\n",
                r.joints,
                r.output,
                r.minimum_phase,
                r.max_zero_real,
                format!("{}/{}", r.points_minimum_phase, r.points)
            );
        }
        text.trim_end().to_string()
    })
}
