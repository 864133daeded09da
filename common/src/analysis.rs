//! Static equilibria, linearization (eq. 10) and the poles and zeros of q/f_L and q/f_R.
//!
//! Not on the real-time path: eigenvalues use faer's dense solver and allocate.

use crate::{JointMatrix, JointVector, ModelError, TendonArm, TendonVector};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// Newton's stopping rule on |g − Z·f| (N·m).
const RESIDUAL_TOLERANCE_NM: f64 = 1e-12;
/// Largest Newton step per joint (rad): keeps the first iterates inside the joint's range.
const MAX_STEP_RAD: f64 = 0.3;
/// Joint angles stay inside ±(π − margin): at ±π the X-joint folds flat.
const JOINT_LIMIT_RAD: f64 = std::f64::consts::PI - 0.05;

/// A static configuration: g(α) = Z(α)·f.
#[derive(Debug, Clone, PartialEq)]
pub struct Equilibrium<const N: usize> {
    /// Joint angles (rad).
    pub alpha: JointVector<N>,
    /// Tensions it holds under (N).
    pub tensions: TendonVector,
    /// |g − Z·f| at `alpha` (N·m).
    pub residual: f64,
    /// Newton iterations used.
    pub iterations: usize,
}

/// Checks tensions: finite and ≥ 0 (tendons only pull).
pub fn check_tensions(tensions: &TendonVector) -> Result<(), ModelError> {
    match tensions.iter().find(|f| !f.is_finite() || **f < 0.0) {
        Some(f) => Err(ModelError::InvalidTension(*f)),
        None => Ok(()),
    }
}

/// Static equilibrium under `tensions`, by Newton on g(α) − Z(α)·f = 0 from `start`.
///
/// Safeguards: the step is clipped to [`MAX_STEP_RAD`] per joint and halved until the residual
/// decreases (backtracking), and iterates stay inside the joint range.
pub fn equilibrium<const N: usize>(
    arm: &TendonArm<N>,
    tensions: &TendonVector,
    start: &JointVector<N>,
) -> Result<Equilibrium<N>, ModelError> {
    check_tensions(tensions)?;
    let mut alpha = *start;
    let (mut residual, mut stiffness) = arm.static_terms(&alpha, tensions);
    for iteration in 0..100 {
        let norm = residual.norm();
        if norm < RESIDUAL_TOLERANCE_NM {
            return Ok(Equilibrium { alpha, tensions: *tensions, residual: norm, iterations: iteration });
        }
        let mut step = match stiffness.cholesky() {
            Some(chol) => -chol.solve(&residual),
            // K not positive definite (far from a stable rest, or past a fold): scale each
            // residual by its own stiffness magnitude instead.
            None => JointVector::from_fn(|i, _| -residual[i] / stiffness[(i, i)].abs().max(1e-6)),
        };
        let largest = step.amax();
        if largest > MAX_STEP_RAD {
            step *= MAX_STEP_RAD / largest;
        }
        let mut accepted = false;
        for _ in 0..40 {
            let trial = (alpha + step).map(|a| a.clamp(-JOINT_LIMIT_RAD, JOINT_LIMIT_RAD));
            let (trial_residual, trial_stiffness) = arm.static_terms(&trial, tensions);
            if trial_residual.norm() < norm {
                alpha = trial;
                residual = trial_residual;
                stiffness = trial_stiffness;
                accepted = true;
                break;
            }
            step *= 0.5;
        }
        if !accepted {
            // No descent left at machine precision: accept if already tiny.
            if norm < 1e-9 {
                return Ok(Equilibrium { alpha, tensions: *tensions, residual: norm, iterations: iteration });
            }
            return Err(ModelError::NoEquilibrium { iterations: iteration, residual: norm });
        }
    }
    Err(ModelError::NoEquilibrium { iterations: 100, residual: residual.norm() })
}

/// The linearized dynamics M·α̈* + D·α̇* + K·α* = Z·f* at a static point (eq. 10).
#[derive(Debug, Clone, PartialEq)]
pub struct Linearization<const N: usize> {
    /// M(α₀) (kg·m²).
    pub mass: JointMatrix<N>,
    /// D = ∂f_r/∂α̇ at (α₀, 0) (N·m·s/rad).
    pub damping: JointMatrix<N>,
    /// K = ∂(g − Z·f)/∂α at α₀ (N·m/rad).
    pub stiffness: JointMatrix<N>,
    /// Z(α₀) (m), columns [left, right].
    pub tendon: nalgebra::SMatrix<f64, N, 2>,
}

/// Linearizes the arm about the static point (α₀, f₀).
pub fn linearize<const N: usize>(
    arm: &TendonArm<N>,
    alpha0: &JointVector<N>,
    tensions: &TendonVector,
) -> Linearization<N> {
    let mut dynamics = crate::Dynamics::default();
    arm.evaluate(alpha0, &JointVector::zeros(), &mut dynamics);
    let (_, stiffness) = arm.static_terms(alpha0, tensions);
    Linearization {
        mass: dynamics.mass,
        damping: JointMatrix::from_diagonal(&dynamics.damping),
        stiffness,
        tendon: dynamics.tendon,
    }
}

/// A complex number as the JSON pair [re, im].
pub type ComplexPair = [f64; 2];

/// Which tendon drives the transfer function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Tendon {
    /// f_L, column 0 of Z.
    Left,
    /// f_R, column 1 of Z.
    Right,
}

impl Tendon {
    /// Both tendons in column order.
    pub const BOTH: [Tendon; 2] = [Tendon::Left, Tendon::Right];

    fn column(self) -> usize {
        match self {
            Tendon::Left => 0,
            Tendon::Right => 1,
        }
    }
}

impl<const N: usize> Linearization<N> {
    /// Poles: the roots of det(M·s² + D·s + K), the eigenvalues of the first-order state matrix.
    pub fn poles(&self) -> Result<Vec<ComplexPair>, ModelError> {
        let inv_mass = self.mass.cholesky().ok_or(ModelError::Singular("mass matrix"))?.inverse();
        companion_eigenvalues(
            &to_dynamic(&(inv_mass * self.damping)),
            &to_dynamic(&(inv_mass * self.stiffness)),
        )
    }

    /// Zeros of H(s) = J·(M·s² + D·s + K)⁻¹·Z_X for the output row `j` and tendon X.
    ///
    /// s is a zero when (M·s² + D·s + K)·v = Z_X·u has a solution with J·v = 0. Writing v = N_J·y
    /// (N_J spans ker J) and projecting on W (spanning Z_X's orthogonal complement) leaves the
    /// (N−1)-square quadratic eigenproblem det(Wᵀ(M·s² + D·s + K)·N_J) = 0: its 2(N−1) roots are
    /// the zeros, provided Wᵀ·M·N_J is invertible (relative degree 2, i.e. J·M⁻¹·Z_X ≠ 0).
    pub fn zeros(&self, j: &JointVector<N>, tendon: Tendon) -> Result<Vec<ComplexPair>, ModelError> {
        if N == 1 {
            return Ok(Vec::new());
        }
        let z = self.tendon.column(tendon.column()).into_owned();
        let kernel = complement_basis(&to_dynamic_vector(j));
        let cokernel = complement_basis(&to_dynamic_vector(&z));
        let project = |a: &JointMatrix<N>| cokernel.transpose() * to_dynamic(a) * &kernel;
        let (m, d, k) = (project(&self.mass), project(&self.damping), project(&self.stiffness));
        // Wᵀ·M·N_J is singular exactly when the high-frequency gain J·M⁻¹·Z_X vanishes.
        let inv_mass = self.mass.cholesky().ok_or(ModelError::Singular("mass matrix"))?.inverse();
        let gain = j.dot(&(inv_mass * z));
        if gain.abs() <= 1e-12 * j.norm() * inv_mass.norm() * z.norm() {
            return Err(ModelError::Singular("J·M⁻¹·Z = 0: the output's relative degree exceeds 2"));
        }
        let inv = m.try_inverse().ok_or(ModelError::Singular("Wᵀ·M·N_J"))?;
        companion_eigenvalues(&(&inv * d), &(&inv * k))
    }
}

/// Roots of det(I·s² + d·s + k): eigenvalues of [[0, I], [−k, −d]], sorted by decreasing real part.
fn companion_eigenvalues(d: &DMatrix<f64>, k: &DMatrix<f64>) -> Result<Vec<ComplexPair>, ModelError> {
    let n = d.nrows();
    let state = faer::Mat::<f64>::from_fn(2 * n, 2 * n, |r, c| match (r < n, c < n) {
        (true, true) => 0.0,
        (true, false) => f64::from(r == c - n),
        (false, true) => -k[(r - n, c)],
        (false, false) => -d[(r - n, c - n)],
    });
    let values =
        state.eigenvalues().map_err(|_| ModelError::Singular("eigenvalue iteration did not converge"))?;
    let mut pairs: Vec<ComplexPair> = values.iter().map(|v| [v.re, v.im]).collect();
    pairs.sort_by(|a, b| b[0].total_cmp(&a[0]).then(b[1].total_cmp(&a[1])));
    Ok(pairs)
}

/// Minimum phase: every zero strictly in the left half-plane.
pub fn is_minimum_phase(zeros: &[ComplexPair]) -> bool {
    zeros.iter().all(|z| z[0] < 0.0)
}

/// Largest real part (−∞ when there is none).
pub fn max_real_part(values: &[ComplexPair]) -> f64 {
    values.iter().map(|z| z[0]).fold(f64::NEG_INFINITY, f64::max)
}

/// An orthonormal basis (n × (n−1)) of the orthogonal complement of `v`, from the Householder
/// reflection that maps v to a multiple of e₁.
fn complement_basis(v: &DVector<f64>) -> DMatrix<f64> {
    let n = v.len();
    // Reflect v onto −sign(v₀)·e₁: adding sign(v₀) to w₀ avoids cancellation.
    let mut w = v.normalize();
    let sign = if w[0] >= 0.0 { 1.0 } else { -1.0 };
    w[0] += sign;
    let w = w.normalize();
    let householder = DMatrix::identity(n, n) - 2.0 * &w * w.transpose();
    householder.columns(1, n - 1).into_owned()
}

fn to_dynamic<const N: usize>(m: &JointMatrix<N>) -> DMatrix<f64> {
    DMatrix::from_fn(N, N, |r, c| m[(r, c)])
}

fn to_dynamic_vector<const N: usize>(v: &JointVector<N>) -> DVector<f64> {
    DVector::from_fn(N, |r, _| v[r])
}

/// Lower bound of the tension sweep (N): both tensions at least 5 N.
pub const SWEEP_MIN_TENSION_N: f64 = 5.0;
/// Upper bound of the tension sweep (N).
pub const SWEEP_MAX_TENSION_N: f64 = 50.0;

/// `count` tension pairs spread over [5, 50]² N by the Halton sequence (bases 2 and 3):
/// deterministic, and every prefix covers the square evenly.
pub fn tension_sweep(count: usize) -> Vec<TendonVector> {
    let halton = |mut i: usize, base: usize| {
        let (mut f, mut r) = (1.0, 0.0);
        while i > 0 {
            f /= base as f64;
            r += f * (i % base) as f64;
            i /= base;
        }
        r
    };
    let span = SWEEP_MAX_TENSION_N - SWEEP_MIN_TENSION_N;
    (1..=count)
        .map(|i| {
            TendonVector::new(
                SWEEP_MIN_TENSION_N + span * halton(i, 2),
                SWEEP_MIN_TENSION_N + span * halton(i, 3),
            )
        })
        .collect()
}

/// Zeros of one output for both tendons at one static point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OutputZeros {
    /// Output name (`alpha1`, `gamma`, ...).
    pub output: String,
    /// Zeros of q/f_L as [re, im].
    pub zeros_left: Vec<ComplexPair>,
    /// Zeros of q/f_R as [re, im].
    pub zeros_right: Vec<ComplexPair>,
    /// Largest real part among all of them (1/s).
    pub max_zero_real: f64,
    /// Every zero strictly in the left half-plane.
    pub minimum_phase: bool,
}

/// Zeros of `output` for both tendons of the linearization.
pub fn output_zeros<const N: usize>(
    lin: &Linearization<N>,
    output: &crate::Output,
) -> Result<OutputZeros, ModelError> {
    let row = output.row::<N>()?;
    let zeros_left = lin.zeros(&row, Tendon::Left)?;
    let zeros_right = lin.zeros(&row, Tendon::Right)?;
    let max_zero_real = max_real_part(&zeros_left).max(max_real_part(&zeros_right));
    let minimum_phase = is_minimum_phase(&zeros_left) && is_minimum_phase(&zeros_right);
    Ok(OutputZeros { output: output.to_string(), zeros_left, zeros_right, max_zero_real, minimum_phase })
}

/// One row of the stability table: an output's verdict over every tested static point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StabilityRow {
    /// Joint count.
    pub joints: usize,
    /// Output name.
    pub output: String,
    /// Minimum-phase at every tested point (so computed-torque control of it is stable).
    pub minimum_phase: bool,
    /// Largest real part of any zero over all points (1/s).
    pub max_zero_real: f64,
    /// Points where the verdict held / points tested.
    pub points_minimum_phase: usize,
    /// Static points tested.
    pub points: usize,
}

/// Verdict of every named output (alpha1..alphaN, gamma) over the static points held by `tensions`.
pub fn stability_table<const N: usize>(
    arm: &TendonArm<N>,
    tensions: &[TendonVector],
) -> Result<Vec<StabilityRow>, ModelError> {
    let outputs = crate::Output::all_named(N);
    let mut rows: Vec<StabilityRow> = outputs
        .iter()
        .map(|o| StabilityRow {
            joints: N,
            output: o.to_string(),
            minimum_phase: true,
            max_zero_real: f64::NEG_INFINITY,
            points_minimum_phase: 0,
            points: 0,
        })
        .collect();
    for f in tensions {
        let eq = equilibrium(arm, f, &JointVector::zeros())?;
        let lin = linearize(arm, &eq.alpha, f);
        for (row, output) in rows.iter_mut().zip(&outputs) {
            let z = output_zeros(&lin, output)?;
            row.points += 1;
            row.points_minimum_phase += usize::from(z.minimum_phase);
            row.minimum_phase &= z.minimum_phase;
            row.max_zero_real = row.max_zero_real.max(z.max_zero_real);
        }
    }
    Ok(rows)
}
