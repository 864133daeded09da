//! The output-error fit: the exact model, simulated with the plant's integrator under the
//! record's tensions, against the record's angles; statics, then dynamics, then all together,
//! weighing the held tensions' own errors too (generalized least squares).
//!
//! Parameters are fitted as x = ln(p / p_start) (positive, scale-free); the Jacobian is a finite
//! difference of whole simulations (the columns in parallel). The intervals are a sandwich: the
//! encoder's error is one observation per run of an unchanged reading (a bias while the arm rests,
//! a whole rest segment is one observation), independent between runs; the tension noise is
//! propagated by simulating seeded draws of it through the fitted model.

use crate::error::IdentifyError;
use crate::free::FreeParam;
use crate::noise::{self, Segment};
use crate::record::Record;
use crate::report::{Identification, NoiseFigures, ParameterEstimate, StageReport};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector};
use nalgebra_lm as lm;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::cell::RefCell;
use xneck_common::analysis::equilibrium;
use xneck_common::{ArmParams, Dynamics, JointVector, TendonArm, TendonVector};
use xneck_plant::arm::{ArmPlant, DEFAULT_STEP_S};

/// Fewest samples of a record.
pub const MIN_SAMPLES: usize = 50;
/// Shortest record (s).
pub const MIN_DURATION_S: f64 = 0.5;
/// Two parameters correlated beyond this...
pub const MAX_CORRELATION: f64 = 0.99;
/// ... cannot be told apart unless both are resolved to this relative standard error.
pub const RESOLVED_RELATIVE_SE: f64 = 0.05;
/// A parameter whose standard error exceeds this share of its value is not identifiable.
pub const MAX_RELATIVE_SE: f64 = 0.5;
/// A residual RMS over this many times the rests' noise: the model does not explain the record.
pub const UNEXPLAINED_FACTOR: f64 = 3.0;
/// Relative step of the solver's forward differences (in ln p).
const FORWARD_STEP: f64 = 1e-6;
/// Relative step of the central differences of the final Jacobian (in ln p).
const CENTRAL_STEP: f64 = 1e-5;
/// The solver stops when a step changes the scaled parameters by less than this share: 1e-7 in
/// ln p, far below any standard error a record gives.
const SOLVER_XTOL: f64 = 1e-7;
/// A stage moves a parameter at most this factor from where it starts.
pub const MAX_FACTOR: f64 = 3.0;
/// Largest |α| (rad) a simulation may reach before it counts as diverged.
const DIVERGED_RAD: f64 = 10.0;

/// How to fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// The parameters to fit; the others keep their start values.
    pub free: Vec<FreeParam>,
    /// Encoder counts per revolution; `None`: inferred from the record.
    pub counts_per_rev: Option<u32>,
    /// σ of the recorded tensions' noise (N); `None`: the rests' tension scatter.
    pub tension_noise_n: Option<f64>,
    /// The joint count the record must have; `None`: whatever it has.
    pub joints: Option<usize>,
    /// After statics and dynamics, refine all free parameters together.
    pub refine: bool,
    /// Seeded draws of the tension noise that propagate it into the intervals.
    pub tension_noise_draws: usize,
    /// Seed of those draws.
    pub seed: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            free: FreeParam::DEFAULT.to_vec(),
            counts_per_rev: None,
            tension_noise_n: None,
            joints: None,
            refine: true,
            tension_noise_draws: 32,
            seed: 0,
        }
    }
}

/// Fits `start`'s free parameters to `record`, or refuses with the cause.
pub fn identify(
    record: &Record,
    start: &ArmParams,
    options: &FitOptions,
) -> Result<Identification, IdentifyError> {
    start.validate()?;
    check_options(start, options)?;
    if let Some(expected) = options.joints
        && expected != record.joints
    {
        return Err(IdentifyError::JointCount { expected, found: record.joints });
    }
    check_length(record)?;
    xneck_common::with_joints!(record.joints, N => identify_n::<N>(record, start, options))
}

fn check_options(start: &ArmParams, options: &FitOptions) -> Result<(), IdentifyError> {
    let invalid = |field, rule, value| Err(IdentifyError::InvalidOption { field, rule, value });
    if options.free.is_empty() {
        return invalid("free", "must name at least one parameter", 0.0);
    }
    if let Some(p) = options.free.iter().find(|p| p.get(start) <= 0.0) {
        return Err(IdentifyError::NotIdentifiable {
            name: p.name(),
            detail: "its start value is 0, and a fit scales it (give a positive start value)".into(),
        });
    }
    if options.counts_per_rev == Some(0) {
        return invalid("counts_per_rev", "must be > 0 (leave it out for exact or inferred counts)", 0.0);
    }
    if let Some(s) = options.tension_noise_n
        && !(s.is_finite() && s >= 0.0)
    {
        return invalid("tension_noise_n", "must be finite and >= 0", s);
    }
    if options.tension_noise_draws < 2 {
        return invalid("tension_noise_draws", "must be >= 2", options.tension_noise_draws as f64);
    }
    Ok(())
}

fn check_length(record: &Record) -> Result<(), IdentifyError> {
    let short = |reason: String| Err(IdentifyError::TooShort { reason });
    if record.len() < MIN_SAMPLES {
        return short(format!("{} samples, at least {MIN_SAMPLES} needed", record.len()));
    }
    if let Some(k) = (1..record.len()).find(|k| record.time_s[*k] <= record.time_s[k - 1]) {
        return short(format!("time does not increase at row {k} ({} s)", record.time_s[k]));
    }
    if record.duration_s() < MIN_DURATION_S {
        return short(format!("{:.3} s, at least {MIN_DURATION_S} s needed", record.duration_s()));
    }
    Ok(())
}

/// A rest segment: one observation of its equilibrium.
#[derive(Debug, Clone)]
struct Rest<const N: usize> {
    alpha: JointVector<N>,
    tension: TendonVector,
    /// σ of each angle's observation: the count's and the mean tension's (rad).
    sigma: JointVector<N>,
}

/// What the fit compares the model with.
#[derive(Debug)]
struct Data<const N: usize> {
    /// (substeps, step (s)) of each interval (t_{k−1}, t_k].
    substeps: Vec<(usize, f64)>,
    /// The model's tensions: the recorded ones, each held segment replaced by its mean.
    input: Vec<TendonVector>,
    measured: Vec<JointVector<N>>,
    /// Per sample: 1/σ, or 1/(σ·√m) inside a rest of m samples (one observation in all).
    weight: Vec<f64>,
    /// The rests, then the second halves of the other holds: what the statics stage fits.
    rests: Vec<Rest<N>>,
    held: Vec<Segment>,
    sigma_alpha: f64,
    sigma_tension: f64,
}

/// The free parameters around the start set.
#[derive(Debug, Clone)]
struct Model {
    base: ArmParams,
    free: Vec<FreeParam>,
}

impl Model {
    /// p = p_base·exp(B·tanh(x/B)), B = ln [`MAX_FACTOR`]: ln(p/p_base) to first order about the
    /// base, and never more than that factor from it (the k–l0 valley runs off to l0 → 0).
    fn params(&self, x: &[f64]) -> ArmParams {
        let bound = MAX_FACTOR.ln();
        let mut p = self.base;
        for (param, xi) in self.free.iter().zip(x) {
            param.set(&mut p, param.get(&self.base) * (bound * (xi / bound).tanh()).exp());
        }
        p
    }
}

fn identify_n<const N: usize>(
    record: &Record,
    start: &ArmParams,
    options: &FitOptions,
) -> Result<Identification, IdentifyError> {
    let (data, figures) = prepare::<N>(record, start, options)?;
    let mut stages = Vec::new();
    let mut current = *start;
    // The rests tell r and the springs' stiffness about them, not k from l0 (they correlate at
    // 0.9999 in the statics alone): l0 waits for the joint stage, where the dynamics tell them apart.
    let statics: Vec<FreeParam> =
        options.free.iter().copied().filter(|p| p.is_static() && *p != FreeParam::SpringFreeLength).collect();
    let dynamics: Vec<FreeParam> = options.free.iter().copied().filter(|p| !p.is_static()).collect();
    if !statics.is_empty() {
        let model = Model { base: current, free: statics };
        // Enough rests and holds: their equilibria alone. Too few: the whole record with the
        // dynamics held, which the equilibria dominate all the same.
        let (x, report) = if data.rests.len() * N > model.free.len() {
            solve("statics", &model, &|x: &[f64]| static_residuals(&data, &model.params(x)))?
        } else {
            solve("statics", &model, &|x: &[f64]| dynamic_residuals(&data, &model.params(x), &data.input))?
        };
        current = model.params(&x);
        stages.push(report);
    }
    if !dynamics.is_empty() {
        let model = Model { base: current, free: dynamics };
        let eval = |x: &[f64]| dynamic_residuals(&data, &model.params(x), &data.input);
        let (x, report) = solve("dynamics", &model, &eval)?;
        current = model.params(&x);
        stages.push(report);
    }
    let free: Vec<FreeParam> = FreeParam::ALL.into_iter().filter(|p| options.free.contains(p)).collect();
    // The held tensions' means err by σ/√m each, and the angles answer a differential error far
    // more than a change of l0: weighed as encoder noise only, those errors pull the springs'
    // parameters. The joint stage weighs them too (generalized least squares), about the
    // stages' fit so far.
    let held_errors = if options.refine { HeldTensionErrors::at(&data, &current)? } else { None };
    if options.refine {
        let model = Model { base: current, free: free.clone() };
        let eval = |x: &[f64]| {
            let r = dynamic_residuals(&data, &model.params(x), &data.input)?;
            Some(match &held_errors {
                Some(errors) => errors.whitened(&r),
                None => r,
            })
        };
        let (x, report) = solve("joint", &model, &eval)?;
        current = model.params(&x);
        stages.push(report);
    }
    // The intervals come from the fit's Jacobian at x = 0 about the fitted set.
    let fitted = current;
    let model = Model { base: fitted, free: free.clone() };
    let eval = |x: &[f64]| dynamic_residuals(&data, &model.params(x), &data.input);
    let x = vec![0.0; free.len()];
    let residual = eval(&x).ok_or_else(|| solver_failed("joint", "the fitted model cannot be simulated"))?;
    let jacobian = jacobian_of(&eval, &x, None, CENTRAL_STEP)
        .ok_or_else(|| solver_failed("joint", "the Jacobian at the fit cannot be simulated"))?;
    let j = DMatrix::from_fn(residual.len(), free.len(), |r, c| jacobian[c][r]);
    // What the estimate answers to a change of the residuals: Σ⁻¹·J's rows (J's own without
    // the held tensions' weighing).
    let estimator_rows = match &held_errors {
        Some(errors) => errors.inverse_times(&j),
        None => j.clone(),
    };
    let residual_rms_rad = residual_rms::<N>(&data, &fitted)?;
    // Unexplained first: on a record the model cannot follow, no column means anything.
    check_explained(&residual_rms_rad, &figures)?;
    check_columns(&j, &free)?;
    let (quantization, tension) = covariance(&data, &model, &x, &j, &estimator_rows, options)?;
    let total = &quantization + &tension;
    let values: Vec<f64> = free.iter().map(|p| p.get(&fitted)).collect();
    let se = |c: &DMatrix<f64>, i: usize| values[i] * c[(i, i)].max(0.0).sqrt();
    let correlation: Vec<Vec<f64>> = (0..free.len())
        .map(|a| (0..free.len()).map(|b| total[(a, b)] / (total[(a, a)] * total[(b, b)]).sqrt()).collect())
        .collect();
    let relative: Vec<f64> = (0..free.len()).map(|i| total[(i, i)].max(0.0).sqrt()).collect();
    let mut notes = check_identifiable(&free, &relative, &correlation)?;
    notes.extend(
        stages.iter().filter(|s| s.termination.starts_with("LostPatience")).map(|s| {
            format!("the {} stage stopped at the solver's evaluation limit, not converged", s.stage)
        }),
    );
    let parameters = free
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let standard_error = se(&total, i);
            ParameterEstimate {
                name: p.name(),
                start: p.get(start),
                estimate: values[i],
                standard_error,
                standard_error_quantization: se(&quantization, i),
                standard_error_tension: se(&tension, i),
                ci95_low: values[i] - 1.96 * standard_error,
                ci95_high: values[i] + 1.96 * standard_error,
                relative_change: values[i] / p.get(start) - 1.0,
            }
        })
        .collect();
    Ok(Identification {
        joints: N,
        samples: record.len(),
        duration_s: record.duration_s(),
        noise: figures,
        parameters,
        correlation_names: free.iter().map(|p| p.name()).collect(),
        correlation,
        residual_rms_rad,
        stages,
        notes,
        fitted,
    })
}

fn solver_failed(stage: &'static str, reason: &str) -> IdentifyError {
    IdentifyError::Solver { stage, reason: reason.to_string() }
}

/// The noise model, the rests, the held tensions and the weights.
fn prepare<const N: usize>(
    record: &Record,
    start: &ArmParams,
    options: &FitOptions,
) -> Result<(Data<N>, NoiseFigures), IdentifyError> {
    let (count_rad, counts_source) = match options.counts_per_rev {
        Some(c) => (Some(std::f64::consts::TAU / f64::from(c)), "given"),
        None => match noise::inferred_count_rad(record) {
            Some(q) => (Some(q), "inferred"),
            None => (None, "exact"),
        },
    };
    let rest_segments = noise::rest_segments(record, count_rad);
    if rest_segments.is_empty() {
        return Err(IdentifyError::NoRest { min_s: noise::MIN_REST_S });
    }
    let (sigma_tension, tension_noise_source) = match options.tension_noise_n {
        Some(s) => (s, "given"),
        None => (noise::rest_tension_scatter_n(record, &rest_segments), "estimated"),
    };
    let quantization = count_rad.map_or(0.0, |q| q / 12f64.sqrt());
    // A floor keeps exact records weighable; it is far below any encoder's count.
    let sigma_alpha = quantization.max(noise::rest_angle_scatter_rad(record, &rest_segments)).max(1e-9);
    // Exact tensions: runs of one value (averaging them changes nothing; the statics read them).
    let held = noise::held_segments(&record.tension_n, sigma_tension.max(1e-9));
    let mut input = record.tension_n.clone();
    for s in &held {
        let mean = noise::mean_tension(record, *s);
        input[s.start..s.end].fill(mean);
    }
    let measured: Vec<JointVector<N>> =
        (0..record.len()).map(|k| JointVector::from_fn(|j, _| record.alpha(k, j))).collect();
    let substeps = record
        .time_s
        .windows(2)
        .map(|w| {
            let dt = w[1] - w[0];
            let n = (dt / DEFAULT_STEP_S).round().max(1.0) as usize;
            (n, dt / n as f64)
        })
        .collect();
    let arm = TendonArm::<N>::new(*start)?;
    let mut weight = vec![1.0 / sigma_alpha; record.len()];
    let rests = rest_segments
        .iter()
        .map(|s| {
            let m = s.len() as f64;
            weight[s.start..s.end].fill(1.0 / (sigma_alpha * m.sqrt()));
            let alpha = measured[s.start..s.end].iter().sum::<JointVector<N>>() / m;
            let tension = input[s.start..s.end].iter().sum::<TendonVector>() / m;
            let tension_mean = noise::mean_tension(record, *s);
            let gain = tension_gain(&arm, &alpha, &tension_mean);
            let tension_var = sigma_tension * sigma_tension / m;
            let sigma = JointVector::from_fn(|j, _| {
                (sigma_alpha * sigma_alpha + tension_var * (gain[(j, 0)].powi(2) + gain[(j, 1)].powi(2)))
                    .sqrt()
            });
            Rest { alpha, tension, sigma }
        })
        .collect::<Vec<_>>();
    // The statics' start also reads the holds that end before the arm rests: the second half of
    // a hold averages the ring-down about its equilibrium (a small bias; the joint stage fits the
    // ring-down itself). Its scatter widens its σ.
    let mut points = rests.clone();
    for h in &held {
        if rest_segments.iter().any(|r| r.start < h.end && h.start < r.end) {
            continue;
        }
        let window = &measured[h.start + h.len() / 2..h.end];
        let m = window.len() as f64;
        let alpha = window.iter().sum::<JointVector<N>>() / m;
        let scatter =
            window.iter().map(|a| (a - alpha).component_mul(&(a - alpha))).sum::<JointVector<N>>() / m;
        let sigma = scatter.map(|v| (v + sigma_alpha * sigma_alpha).sqrt());
        points.push(Rest { alpha, tension: input[h.start], sigma });
    }
    let held_samples: usize = held.iter().map(Segment::len).sum();
    let figures = NoiseFigures {
        count_rad,
        counts_per_rev: count_rad.map(noise::counts_per_rev),
        counts_source,
        tension_noise_n: sigma_tension,
        tension_noise_source,
        angle_noise_rad: sigma_alpha,
        rest_segments: rest_segments.len(),
        held_segments: held.len(),
        held_share: held_samples as f64 / record.len() as f64,
    };
    Ok((Data { substeps, input, measured, weight, rests: points, held, sigma_alpha, sigma_tension }, figures))
}

/// ∂α_eq/∂f at a rest: K⁻¹·Z (rad/N), from K·dα = Z·df.
fn tension_gain<const N: usize>(
    arm: &TendonArm<N>,
    alpha: &JointVector<N>,
    tension: &TendonVector,
) -> nalgebra::SMatrix<f64, N, 2> {
    let (_, stiffness) = arm.static_terms(alpha, tension);
    let mut terms = Dynamics::default();
    arm.evaluate(alpha, &JointVector::zeros(), &mut terms);
    stiffness.try_inverse().map_or_else(nalgebra::SMatrix::zeros, |k| k * terms.tendon)
}

/// The arm simulated under `input` from the equilibrium of its first tension; `None` if the
/// parameters are invalid or the motion diverges.
fn simulate<const N: usize>(
    params: &ArmParams,
    data: &Data<N>,
    input: &[TendonVector],
) -> Option<Vec<JointVector<N>>> {
    let arm = TendonArm::<N>::new(*params).ok()?;
    let (mut plant, _) = ArmPlant::at_equilibrium(arm, &input[0]).ok()?;
    let mut out = Vec::with_capacity(input.len());
    out.push(plant.state().alpha);
    for (k, &(n, h)) in data.substeps.iter().enumerate() {
        for _ in 0..n {
            plant.step(&input[k + 1], h);
        }
        let alpha = plant.state().alpha;
        if !alpha.iter().all(|a| a.abs() < DIVERGED_RAD) {
            return None;
        }
        out.push(alpha);
    }
    Some(out)
}

/// Weighted measured-vs-simulated residuals, sample after sample, angle after angle.
fn dynamic_residuals<const N: usize>(
    data: &Data<N>,
    params: &ArmParams,
    input: &[TendonVector],
) -> Option<Vec<f64>> {
    let simulated = simulate(params, data, input)?;
    Some(
        simulated
            .iter()
            .zip(&data.measured)
            .zip(&data.weight)
            .flat_map(|((s, m), w)| (s - m).into_iter().map(move |e| w * e).collect::<Vec<_>>())
            .collect(),
    )
}

/// Per rest and angle: (equilibrium − observed) / σ.
fn static_residuals<const N: usize>(data: &Data<N>, params: &ArmParams) -> Option<Vec<f64>> {
    let arm = TendonArm::<N>::new(*params).ok()?;
    let mut out = Vec::with_capacity(data.rests.len() * N);
    for rest in &data.rests {
        let eq = equilibrium(&arm, &rest.tension, &rest.alpha).ok()?;
        out.extend((eq.alpha - rest.alpha).component_div(&rest.sigma).iter());
    }
    Some(out)
}

fn residual_rms<const N: usize>(data: &Data<N>, fitted: &ArmParams) -> Result<Vec<f64>, IdentifyError> {
    let simulated = simulate(fitted, data, &data.input)
        .ok_or_else(|| solver_failed("joint", "the fitted model diverges"))?;
    let n = simulated.len() as f64;
    Ok((0..N)
        .map(|j| {
            (simulated.iter().zip(&data.measured).map(|(s, m)| (s[j] - m[j]).powi(2)).sum::<f64>() / n).sqrt()
        })
        .collect())
}

type Residuals<'a> = dyn Fn(&[f64]) -> Option<Vec<f64>> + Sync + 'a;

/// Columns of the Jacobian of `eval` at `x`, in parallel: forward differences from `base`, or
/// central ones without it.
fn jacobian_of(eval: &Residuals<'_>, x: &[f64], base: Option<&[f64]>, step: f64) -> Option<Vec<Vec<f64>>> {
    let p = x.len();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(p).max(1);
    let column = |i: usize| -> Option<Vec<f64>> {
        let shifted = |h: f64| {
            let mut y = x.to_vec();
            y[i] += h;
            eval(&y)
        };
        let plus = shifted(step)?;
        match base {
            Some(b) => Some(plus.iter().zip(b).map(|(a, b)| (a - b) / step).collect()),
            None => {
                let minus = shifted(-step)?;
                Some(plus.iter().zip(&minus).map(|(a, b)| (a - b) / (2.0 * step)).collect())
            }
        }
    };
    let mut columns: Vec<Option<Vec<f64>>> = vec![None; p];
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let column = &column;
                s.spawn(move || (t..p).step_by(threads).map(|i| (i, column(i))).collect::<Vec<_>>())
            })
            .collect();
        for h in handles {
            for (i, c) in h.join().unwrap_or_default() {
                columns[i] = c;
            }
        }
    });
    columns.into_iter().collect()
}

/// The held tensions' errors as the residuals see them: a held segment's recorded mean errs by
/// σ/√m in each tendon, the same over the segment, so it moves the simulated angles along one
/// column of G (the residuals' change for one such standard error). The residuals' covariance
/// is then Σ = I + G·Gᵀ (in units of the encoder's noise), and Σ⁻¹ = I − G·(I + GᵀG)⁻¹·Gᵀ.
struct HeldTensionErrors {
    g: DMatrix<f64>,
    /// (I + GᵀG)⁻¹.
    core: DMatrix<f64>,
}

impl HeldTensionErrors {
    /// G about `params`, by forward differences of one standard error; `None` without held
    /// segments or tension noise.
    fn at<const N: usize>(data: &Data<N>, params: &ArmParams) -> Result<Option<Self>, IdentifyError> {
        if data.held.is_empty() || data.sigma_tension <= 0.0 {
            return Ok(None);
        }
        let failed =
            || solver_failed("joint", "the model cannot be simulated under the held tensions' errors");
        let base = dynamic_residuals(data, params, &data.input).ok_or_else(failed)?;
        let shifted = |u: &[f64]| {
            let mut input = data.input.clone();
            for (i, s) in data.held.iter().enumerate() {
                let se = data.sigma_tension / (s.len() as f64).sqrt();
                let shift = TendonVector::new(u[2 * i], u[2 * i + 1]) * se;
                input[s.start..s.end].iter_mut().for_each(|f| *f += shift);
            }
            dynamic_residuals(data, params, &input)
        };
        let u = vec![0.0; 2 * data.held.len()];
        let columns = jacobian_of(&shifted, &u, Some(&base), 1.0).ok_or_else(failed)?;
        let g = DMatrix::from_fn(base.len(), columns.len(), |r, c| columns[c][r]);
        let core = (DMatrix::identity(g.ncols(), g.ncols()) + g.transpose() * &g)
            .try_inverse()
            .ok_or_else(|| solver_failed("joint", "I + GᵀG is singular"))?;
        Ok(Some(Self { g, core }))
    }

    /// Residuals whose squared norm is rᵀ·Σ⁻¹·r: r − G·û, then û = (I + GᵀG)⁻¹·Gᵀ·r (the held
    /// tensions' errors that best explain r, in standard errors).
    fn whitened(&self, r: &[f64]) -> Vec<f64> {
        let r = DVector::from_column_slice(r);
        let u = &self.core * (self.g.transpose() * &r);
        let explained = &r - &self.g * &u;
        explained.iter().chain(u.iter()).copied().collect()
    }

    /// Σ⁻¹·J.
    fn inverse_times(&self, j: &DMatrix<f64>) -> DMatrix<f64> {
        j - &self.g * (&self.core * (self.g.transpose() * j))
    }
}

/// The solver's view of one stage.
struct Stage<'a> {
    x: lm::DVector<f64>,
    eval: &'a Residuals<'a>,
    /// The residuals at `x`, kept for the forward differences of the Jacobian.
    at_x: RefCell<Option<Vec<f64>>>,
    evaluations: RefCell<usize>,
}

impl LeastSquaresProblem<f64, lm::Dyn, lm::Dyn> for Stage<'_> {
    type ResidualStorage = lm::VecStorage<f64, lm::Dyn, lm::U1>;
    type JacobianStorage = lm::VecStorage<f64, lm::Dyn, lm::Dyn>;
    type ParameterStorage = lm::VecStorage<f64, lm::Dyn, lm::U1>;

    fn set_params(&mut self, x: &lm::DVector<f64>) {
        self.x.copy_from(x);
        self.at_x.replace(None);
    }

    fn params(&self) -> lm::DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<lm::DVector<f64>> {
        let r = (self.eval)(self.x.as_slice())?;
        *self.evaluations.borrow_mut() += 1;
        let out = lm::DVector::from_column_slice(&r);
        self.at_x.replace(Some(r));
        Some(out)
    }

    fn jacobian(&self) -> Option<lm::DMatrix<f64>> {
        let base = match self.at_x.borrow().clone() {
            Some(r) => r,
            None => (self.eval)(self.x.as_slice())?,
        };
        let columns = jacobian_of(self.eval, self.x.as_slice(), Some(&base), FORWARD_STEP)?;
        *self.evaluations.borrow_mut() += columns.len();
        Some(lm::DMatrix::from_fn(base.len(), columns.len(), |r, c| columns[c][r]))
    }
}

/// Minimizes one stage from x = 0 (the model's base set).
fn solve(
    stage: &'static str,
    model: &Model,
    eval: &Residuals<'_>,
) -> Result<(Vec<f64>, StageReport), IdentifyError> {
    let problem = Stage {
        x: lm::DVector::zeros(model.free.len()),
        eval,
        at_x: RefCell::new(None),
        evaluations: RefCell::new(0),
    };
    let (problem, report) =
        LevenbergMarquardt::new().with_xtol(SOLVER_XTOL).with_patience(20).minimize(problem);
    if report.termination.was_usage_issue() || !report.objective_function.is_finite() {
        return Err(solver_failed(stage, &format!("{:?}", report.termination)));
    }
    let evaluations = *problem.evaluations.borrow();
    Ok((
        problem.x.as_slice().to_vec(),
        StageReport {
            stage,
            free: model.free.iter().map(|p| p.name()).collect(),
            evaluations,
            termination: format!("{:?}", report.termination),
            cost: report.objective_function,
        },
    ))
}

/// A parameter whose column moves the weighted residual by less than the noise for a change of
/// its whole value (one unit of ln p) is not excited by the record.
fn check_columns(j: &DMatrix<f64>, free: &[FreeParam]) -> Result<(), IdentifyError> {
    for (i, p) in free.iter().enumerate() {
        let norm = j.column(i).norm();
        if norm.is_nan() || norm < 1.0 {
            return Err(IdentifyError::NotIdentifiable {
                name: p.name(),
                detail: format!(
                    "the record's tensions do not excite it: changing it by its whole value moves the fit by \
                     {norm:.2e} of the noise"
                ),
            });
        }
    }
    Ok(())
}

fn check_explained(rms: &[f64], figures: &NoiseFigures) -> Result<(), IdentifyError> {
    let noise_rad = figures.angle_noise_rad;
    match rms.iter().position(|r| r.is_nan() || *r > UNEXPLAINED_FACTOR * noise_rad) {
        Some(j) => Err(IdentifyError::Unexplained { joint: j + 1, rms_rad: rms[j], noise_rad }),
        None => Ok(()),
    }
}

/// The refusals on the covariance; the high correlations that the record still resolves are
/// returned as notes.
fn check_identifiable(
    free: &[FreeParam],
    relative_se: &[f64],
    correlation: &[Vec<f64>],
) -> Result<Vec<String>, IdentifyError> {
    let mut notes = Vec::new();
    for a in 0..free.len() {
        for b in a + 1..free.len() {
            let c = correlation[a][b];
            if c.is_nan() || c.abs() > MAX_CORRELATION {
                let detail = format!(
                    "standard errors {:.2} % and {:.2} %",
                    100.0 * relative_se[a],
                    100.0 * relative_se[b]
                );
                if relative_se[a].max(relative_se[b]) > RESOLVED_RELATIVE_SE || !c.is_finite() {
                    let fix = if relative_se[a] >= relative_se[b] { free[a] } else { free[b] };
                    return Err(IdentifyError::Indistinguishable {
                        first: free[a].name(),
                        second: free[b].name(),
                        correlation: c,
                        fix: fix.name(),
                        detail,
                    });
                }
                notes.push(format!(
                    "{} and {} correlate at {c:.4}, but the record resolves both ({detail})",
                    free[a].name(),
                    free[b].name()
                ));
            }
        }
    }
    if let Some(i) = (0..free.len()).find(|i| relative_se[*i].is_nan() || relative_se[*i] > MAX_RELATIVE_SE) {
        return Err(IdentifyError::NotIdentifiable {
            name: free[i].name(),
            detail: format!("its standard error is {:.0} % of its value", 100.0 * relative_se[i]),
        });
    }
    Ok(notes)
}

/// Covariance of x = ln(p/p_fit) from the encoder (sandwich over rest groups) and from the
/// tension noise (seeded draws simulated through the fitted model).
/// The estimate is linear in the residuals about the fit: Δx = (Wᵀ·J)⁻¹·Wᵀ·Δr, W the
/// estimator's rows (J for least squares, Σ⁻¹·J for generalized least squares).
fn covariance<const N: usize>(
    data: &Data<N>,
    model: &Model,
    x: &[f64],
    j: &DMatrix<f64>,
    w: &DMatrix<f64>,
    options: &FitOptions,
) -> Result<(DMatrix<f64>, DMatrix<f64>), IdentifyError> {
    let p = x.len();
    let information = w.transpose() * j;
    let inverse = information.clone().try_inverse().ok_or_else(|| {
        // Singular although every column passed: some combination is not excited.
        let svd = information.clone().svd(false, true);
        let weakest = svd.singular_values.imin();
        let worst = svd.v_t.as_ref().map_or(0, |v| v.row(weakest).transpose().iamax());
        IdentifyError::NotIdentifiable {
            name: model.free[worst].name(),
            detail: "a combination of it with the other parameters is not excited (singular information)"
                .into(),
        }
    })?;
    // Σ_g v_g·v_gᵀ·σ², v_g = Σ_{k∈g} w_k·J_k over the runs g of one unchanged reading of an angle:
    // rounding is a function of the true angle, so its error is shared while the reading stands
    // (a whole rest segment is one such run) and independent once the angle has moved a count.
    let mut meat = DMatrix::zeros(p, p);
    for a in 0..N {
        let mut v = DVector::zeros(p);
        for k in 0..data.measured.len() {
            if k > 0 && data.measured[k][a] != data.measured[k - 1][a] {
                meat += &v * v.transpose() * data.sigma_alpha.powi(2);
                v.fill(0.0);
            }
            v += w.row(k * N + a).transpose() * data.weight[k];
        }
        meat += &v * v.transpose() * data.sigma_alpha.powi(2);
    }
    let quantization = &inverse * meat * &inverse;
    let tension = if data.sigma_tension > 0.0 {
        tension_covariance(data, model, x, w, &inverse, options)?
    } else {
        DMatrix::zeros(p, p)
    };
    Ok((quantization, tension))
}

fn tension_covariance<const N: usize>(
    data: &Data<N>,
    model: &Model,
    x: &[f64],
    w: &DMatrix<f64>,
    inverse: &DMatrix<f64>,
    options: &FitOptions,
) -> Result<DMatrix<f64>, IdentifyError> {
    let params = model.params(x);
    let nominal = dynamic_residuals(data, &params, &data.input)
        .ok_or_else(|| solver_failed("joint", "the fitted model cannot be simulated"))?;
    let sigma = data.sigma_tension;
    let mut held_of = vec![None; data.input.len()];
    for (i, s) in data.held.iter().enumerate() {
        held_of[s.start..s.end].fill(Some(i));
    }
    let draw = |d: usize| -> Option<DVector<f64>> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(options.seed.wrapping_add(d as u64));
        let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
        // A held segment's mean errs by σ/√m, the same over the segment; other samples by σ each.
        let held: Vec<TendonVector> = data
            .held
            .iter()
            .map(|s| TendonVector::new(normal(), normal()) * (sigma / (s.len() as f64).sqrt()))
            .collect();
        let input: Vec<TendonVector> = data
            .input
            .iter()
            .zip(&held_of)
            .map(|(f, h)| {
                let e = match h {
                    Some(i) => held[*i],
                    None => TendonVector::new(normal(), normal()) * sigma,
                };
                (f + e).map(|v| v.max(0.0))
            })
            .collect();
        let perturbed = dynamic_residuals(data, &params, &input)?;
        let delta = DVector::from_iterator(nominal.len(), perturbed.iter().zip(&nominal).map(|(a, b)| a - b));
        Some(inverse * (w.transpose() * delta))
    };
    let draws = options.tension_noise_draws;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(draws).max(1);
    let mut shifts: Vec<Option<DVector<f64>>> = Vec::with_capacity(draws);
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let draw = &draw;
                s.spawn(move || (t..draws).step_by(threads).map(draw).collect::<Vec<_>>())
            })
            .collect();
        for h in handles {
            shifts.extend(h.join().unwrap_or_default());
        }
    });
    let p = x.len();
    let mut cov = DMatrix::zeros(p, p);
    for shift in shifts {
        let shift =
            shift.ok_or_else(|| solver_failed("joint", "a tension-noise draw cannot be simulated"))?;
        cov += &shift * shift.transpose();
    }
    Ok(cov / draws as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seeded_matrix(rows: usize, cols: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        DMatrix::from_fn(rows, cols, |_, _| StandardNormal.sample(&mut rng))
    }

    /// The Woodbury forms the joint stage and the intervals use equal Σ⁻¹ = (I + G·Gᵀ)⁻¹ itself.
    #[test]
    fn held_tension_errors_whiten_by_the_inverse_covariance() {
        let g = seeded_matrix(40, 6, 1) * 3.0;
        let core = (DMatrix::identity(6, 6) + g.transpose() * &g).try_inverse().unwrap();
        let errors = HeldTensionErrors { g: g.clone(), core };
        let inverse = (DMatrix::identity(40, 40) + &g * g.transpose()).try_inverse().unwrap();
        let r = seeded_matrix(40, 1, 2).column(0).into_owned();
        let whitened = DVector::from_vec(errors.whitened(r.as_slice()));
        assert_eq!(whitened.len(), 46);
        let direct = (r.transpose() * &inverse * &r)[(0, 0)];
        assert!(
            (whitened.norm_squared() - direct).abs() < 1e-9 * direct,
            "{} vs {direct}",
            whitened.norm_squared()
        );
        let j = seeded_matrix(40, 3, 3);
        assert!((errors.inverse_times(&j) - &inverse * &j).amax() < 1e-9);
        // Residuals the held tensions explain, r = G·u, cost less than their errors' own prior:
        // rᵀ·Σ⁻¹·r = uᵀ·GᵀG·(I + GᵀG)⁻¹·u < |u|².
        let u = seeded_matrix(6, 1, 4).column(0).into_owned();
        let explained = DVector::from_vec(errors.whitened((&g * &u).as_slice()));
        assert!(explained.norm_squared() < u.norm_squared());
    }
}
