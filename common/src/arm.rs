//! Dynamics of the planar stack of N X-joints driven by two tendons:
//! M(α)·α̈ + c(α, α̇) + g(α) = Z(α)·f − f_r(α, α̇).
//!
//! Joint i's top bar is joint i+1's base bar; joint 1's base bar is fixed. Bodies per joint: the
//! top bar and the two crossed bars, each a uniform rod. M and c come from the bodies' Jacobians
//! (Kane's form: M = Σ mJᵀJ + IJθᵀJθ, c = Σ mJᵀ(J̇α̇) + IJθᵀ(J̇θα̇)), g from the spring potential,
//! Z = −(∂l/∂α)ᵀ from the tendon routing. Everything is exact; finite differences live only in
//! tests. One evaluation allocates nothing.

use crate::xjoint::{Jet, XJoint};
use crate::{ArmParams, ModelError, params::check_joint_count};
use nalgebra::{Matrix2, Rotation2, SMatrix, SVector, Vector2};

/// Joint-space vector.
pub type JointVector<const N: usize> = SVector<f64, N>;
/// Joint-space square matrix.
pub type JointMatrix<const N: usize> = SMatrix<f64, N, N>;
/// Tendon tensions [f_L, f_R] (N) or tendon lengths [l_L, l_R] (m).
pub type TendonVector = SVector<f64, 2>;

/// The terms of the equation of motion at one state.
#[derive(Debug, Clone, PartialEq)]
pub struct Dynamics<const N: usize> {
    /// M(α), symmetric positive definite (kg·m²).
    pub mass: JointMatrix<N>,
    /// c(α, α̇): Coriolis and centrifugal terms (N·m).
    pub coriolis: JointVector<N>,
    /// g(α) = ∂V/∂α: spring torques (N·m).
    pub spring: JointVector<N>,
    /// Z(α) = −(∂l/∂α)ᵀ: tendon tensions → joint torques (m); columns [left, right].
    pub tendon: SMatrix<f64, N, 2>,
    /// f_r = D(α)·α̇: pivot friction torques (N·m).
    pub friction: JointVector<N>,
    /// Diagonal of D(α) = ∂f_r/∂α̇ (N·m·s/rad).
    pub damping: JointVector<N>,
}

impl<const N: usize> Default for Dynamics<N> {
    fn default() -> Self {
        Self {
            mass: JointMatrix::zeros(),
            coriolis: JointVector::zeros(),
            spring: JointVector::zeros(),
            tendon: SMatrix::zeros(),
            friction: JointVector::zeros(),
            damping: JointVector::zeros(),
        }
    }
}

impl<const N: usize> Dynamics<N> {
    /// Torques that are not produced by the tendons: c + g + f_r.
    pub fn passive_torque(&self) -> JointVector<N> {
        self.coriolis + self.spring + self.friction
    }
}

/// The n-X tendon arm, N = number of X-joints (1..=8).
#[derive(Debug, Clone, PartialEq)]
pub struct TendonArm<const N: usize> {
    params: ArmParams,
    /// ∂T/∂α_i, T = α₁/2 + Σ_{i<N} (α_i + α_{i+1})/2: constant because T is linear in α.
    wrap: [f64; N],
}

impl<const N: usize> TendonArm<N> {
    /// Builds the model after validating `params` and N.
    pub fn new(params: ArmParams) -> Result<Self, ModelError> {
        check_joint_count(N)?;
        params.validate()?;
        let mut wrap = [0.0; N];
        wrap[0] = 0.5;
        for i in 0..N - 1 {
            wrap[i] += 0.5;
            wrap[i + 1] += 0.5;
        }
        Ok(Self { params, wrap })
    }

    /// The parameters the model was built with.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// ∂T/∂α: how much each joint wraps the tendons around the pulleys.
    pub fn wrap_coefficients(&self) -> &[f64; N] {
        &self.wrap
    }

    /// Each joint's geometry with its pulley-wrap coefficient.
    fn joints<'a>(&'a self, alpha: &'a JointVector<N>) -> impl Iterator<Item = (XJoint, f64)> + 'a {
        let (b, l) = (self.params.bar_length_m, self.params.diagonal_length_m);
        alpha.iter().zip(self.wrap).map(move |(a, w)| (XJoint::at(*a, b, l), w))
    }

    /// Tendon lengths [l_L, l_R] (m): l_L = Σ l_iL − r·T, l_R = Σ l_iR + r·T.
    pub fn tendon_lengths(&self, alpha: &JointVector<N>) -> TendonVector {
        let r = self.params.pulley_radius_m;
        let wrap: f64 = self.wrap.iter().zip(alpha.iter()).map(|(w, a)| w * a).sum();
        let (mut left, mut right) = (-r * wrap, r * wrap);
        for (g, _) in self.joints(alpha) {
            left += g.left.v;
            right += g.right.v;
        }
        TendonVector::new(left, right)
    }

    /// Spring potential V = ½k·Σ(l − l0)² over both sides of every joint (J).
    pub fn spring_energy(&self, alpha: &JointVector<N>) -> f64 {
        let (k, l0) = (self.params.spring_stiffness_n_per_m, self.params.spring_free_length_m);
        self.joints(alpha).map(|(g, _)| 0.5 * k * ((g.left.v - l0).powi(2) + (g.right.v - l0).powi(2))).sum()
    }

    /// Kinetic energy ½·α̇ᵀ·M·α̇ (J).
    pub fn kinetic_energy(&self, alpha: &JointVector<N>, alpha_dot: &JointVector<N>) -> f64 {
        0.5 * alpha_dot.dot(&(self.mass_matrix(alpha) * alpha_dot))
    }

    /// M(α) alone.
    pub fn mass_matrix(&self, alpha: &JointVector<N>) -> JointMatrix<N> {
        let mut out = Dynamics::default();
        self.evaluate(alpha, &JointVector::zeros(), &mut out);
        out.mass
    }

    /// Evaluates every term of the equation of motion at (α, α̇) into `out`.
    ///
    /// One walk up the chain: frame k is bar k (k = 0 is the fixed base) with world rotation R_k
    /// and origin p_k; each joint's three bodies add their share of M and c as they are reached.
    pub fn evaluate(&self, alpha: &JointVector<N>, alpha_dot: &JointVector<N>, out: &mut Dynamics<N>) {
        let p = &self.params;
        let (b, l) = (p.bar_length_m, p.diagonal_length_m);
        let top = Inertia { mass: p.top_bar_mass_kg, rotational: p.top_bar_mass_kg * b * b / 12.0 };
        let cross = Inertia { mass: p.diagonal_mass_kg, rotational: p.diagonal_mass_kg * l * l / 12.0 };
        out.mass.fill(0.0);
        out.coriolis.fill(0.0);
        let mut chain = ChainWalk::<N>::default();
        // Only the rates of the bodies' angles enter M and c.
        let top_angle = Jet { v: 0.0, d1: 1.0, d2: 0.0 };
        for k in 0..N {
            let g = XJoint::at(alpha[k], b, l);
            let (spring, z_left, z_right) = self.spring_and_tendon(&g, self.wrap[k]);
            out.spring[k] = spring;
            out.tendon[(k, 0)] = z_left;
            out.tendon[(k, 1)] = z_right;
            let (phi, psi) = (g.cross_ae_angle_rates(), g.cross_bd_angle_rates());
            // Four pivots: two turn at the rate of φ (bar A→E), two at the rate of ψ (bar B→D).
            out.damping[k] = p.pivot_friction_nm_s_per_rad * 2.0 * (phi.d1 * phi.d1 + psi.d1 * psi.d1);
            out.friction[k] = out.damping[k] * alpha_dot[k];
            chain.enter_joint(&g, alpha_dot[k]);
            chain.add_body(k, &g.top_centre, &top_angle, top, out);
            chain.add_body(k, &g.cross_ae_mid, &phi, cross, out);
            chain.add_body(k, &g.cross_bd_mid, &psi, cross, out);
            chain.flush_joint(k, out);
            chain.leave_joint(k, &g);
        }
        for i in 0..N {
            for j in 0..i {
                out.mass[(j, i)] = out.mass[(i, j)];
            }
        }
    }

    /// Static residual r = g(α) − Z(α)·f (N·m) and its Jacobian K = ∂(g − Z·f)/∂α (N·m/rad), the
    /// stiffness of eq. 10. Both are exact; K is diagonal because each joint's springs and sides
    /// depend on its own angle only and the pulley wrap is linear in α.
    pub fn static_terms(
        &self,
        alpha: &JointVector<N>,
        tensions: &TendonVector,
    ) -> (JointVector<N>, JointMatrix<N>) {
        let (k, l0) = (self.params.spring_stiffness_n_per_m, self.params.spring_free_length_m);
        let (f_left, f_right) = (tensions[0], tensions[1]);
        let mut residual = JointVector::zeros();
        let mut stiffness = JointMatrix::zeros();
        for (i, (g, wrap)) in self.joints(alpha).enumerate() {
            let (spring, z_left, z_right) = self.spring_and_tendon(&g, wrap);
            residual[i] = spring - (z_left * f_left + z_right * f_right);
            let (left, right) = (g.left, g.right);
            let spring_rate = k * (left.d1 * left.d1 + (left.v - l0) * left.d2)
                + k * (right.d1 * right.d1 + (right.v - l0) * right.d2);
            // ∂Z/∂α = −∂²l/∂α² (the wrap term is linear in α).
            stiffness[(i, i)] = spring_rate + left.d2 * f_left + right.d2 * f_right;
        }
        (residual, stiffness)
    }

    /// g_i, Z_iL, Z_iR of one joint.
    fn spring_and_tendon(&self, g: &XJoint, wrap: f64) -> (f64, f64, f64) {
        let p = &self.params;
        let (k, l0, r) = (p.spring_stiffness_n_per_m, p.spring_free_length_m, p.pulley_radius_m);
        let (left, right) = (g.left, g.right);
        let spring = k * ((left.v - l0) * left.d1 + (right.v - l0) * right.d1);
        (spring, -(left.d1 - r * wrap), -(right.d1 + r * wrap))
    }

    /// α̈ from the equation of motion with tensions `f`.
    pub fn acceleration(
        &self,
        alpha: &JointVector<N>,
        alpha_dot: &JointVector<N>,
        tensions: &TendonVector,
        scratch: &mut Dynamics<N>,
    ) -> JointVector<N> {
        self.evaluate(alpha, alpha_dot, scratch);
        let rhs = scratch.tendon * tensions - scratch.passive_torque();
        solve_spd(scratch.mass, rhs)
    }
}

/// Mass and rotational inertia of a body (kg, kg·m²).
#[derive(Debug, Clone, Copy)]
struct Inertia {
    mass: f64,
    rotational: f64,
}

/// Kinematic state carried up the chain while M and c are accumulated (Kane's form:
/// M = Σ m·JᵀJ + I·JθᵀJθ, c = Σ m·Jᵀ(J̇α̇) + I·Jθᵀ(J̇θα̇)).
///
/// For a body at world point P beyond frame i, column i of its Jacobian is
/// R_{i}·C_i' + perp(P − o_i) = a_i + perp(P) with a_i = R_{i}·C_i' − perp(o_i) fixed per frame.
/// So the three bodies of a joint enter the columns of earlier joints only through a few sums
/// (mass, first moments, second moment, inertia), and each joint costs O(k²) once instead of
/// once per body; the Gram matrix a_i·a_j is filled as frames are reached.
#[derive(Debug)]
struct ChainWalk<const N: usize> {
    /// R_k of the current joint's base bar, composed from each joint's cos α, sin α.
    rot: Rotation2<f64>,
    /// p_k, its world velocity-product acceleration, and its angular rate Σ_{j<k} α̇_j.
    origin: Vector2<f64>,
    origin_accel: Vector2<f64>,
    rate: f64,
    /// α̇_k of the current joint.
    joint_rate: f64,
    /// a_i of every frame reached so far, and their Gram matrix a_i·a_j.
    lever: [Vector2<f64>; N],
    gram: JointMatrix<N>,
    /// R_k·C_k' of the current joint (how α_k moves the next frame's origin).
    translate: Vector2<f64>,
    /// Sums over the current joint's bodies (see the type's doc).
    sums: BodySums,
}

/// Per-joint sums: Σm, Σm·perp(P), Σ(m|P|² + I), Σm·J_k, Σ(m·perp(P)·J_k + I·β'), Σm·a, Σ(m·perp(P)·a + I·β̈).
#[derive(Debug, Default, Clone, Copy)]
struct BodySums {
    mass: f64,
    moment: Vector2<f64>,
    second: f64,
    col_k: Vector2<f64>,
    col_k_scalar: f64,
    accel: Vector2<f64>,
    accel_scalar: f64,
}

impl<const N: usize> Default for ChainWalk<N> {
    fn default() -> Self {
        Self {
            rot: Rotation2::identity(),
            origin: Vector2::zeros(),
            origin_accel: Vector2::zeros(),
            rate: 0.0,
            joint_rate: 0.0,
            lever: [Vector2::zeros(); N],
            gram: JointMatrix::zeros(),
            translate: Vector2::zeros(),
            sums: BodySums::default(),
        }
    }
}

impl<const N: usize> ChainWalk<N> {
    #[inline(always)]
    fn enter_joint(&mut self, g: &XJoint, joint_rate: f64) {
        self.joint_rate = joint_rate;
        self.translate = self.rot * g.top_centre.d1;
        self.sums = BodySums::default();
    }

    /// Adds the body at `offset` (in joint k's base frame) whose angle rates are `angle`: its own
    /// column-k terms go straight into M and c, the rest into the joint's sums.
    #[inline(always)]
    fn add_body(
        &mut self,
        k: usize,
        offset: &Jet<Vector2<f64>>,
        angle: &Jet<f64>,
        body: Inertia,
        out: &mut Dynamics<N>,
    ) {
        let (rot, rate, rate_k) = (self.rot, self.rate, self.joint_rate);
        let world = rot * offset.v;
        let turn = perp(self.origin + world);
        let col_k = rot * offset.d1;
        // Acceleration of the body for α̈ = 0 (the velocity-product part, J̇·α̇).
        let accel = self.origin_accel - world * (rate * rate)
            + perp(col_k) * (2.0 * rate * rate_k)
            + (rot * offset.d2) * (rate_k * rate_k);
        let angular_accel = angle.d2 * rate_k * rate_k;
        let (m, inertia) = (body.mass, body.rotational);
        out.mass[(k, k)] += m * col_k.norm_squared() + inertia * angle.d1 * angle.d1;
        out.coriolis[k] += m * col_k.dot(&accel) + inertia * angle.d1 * angular_accel;
        let s = &mut self.sums;
        s.mass += m;
        s.moment += turn * m;
        s.second += m * turn.norm_squared() + inertia;
        s.col_k += col_k * m;
        s.col_k_scalar += m * turn.dot(&col_k) + inertia * angle.d1;
        s.accel += accel * m;
        s.accel_scalar += m * turn.dot(&accel) + inertia * angular_accel;
    }

    /// Adds the joint's sums to the columns of the earlier joints (lower triangle of M).
    #[inline(always)]
    fn flush_joint(&mut self, k: usize, out: &mut Dynamics<N>) {
        let s = self.sums;
        for i in 0..k {
            let a_i = self.lever[i];
            out.mass[(k, i)] += a_i.dot(&s.col_k) + s.col_k_scalar;
            out.coriolis[i] += a_i.dot(&s.accel) + s.accel_scalar;
            let moment_i = a_i.dot(&s.moment);
            for j in 0..=i {
                out.mass[(i, j)] +=
                    s.mass * self.gram[(i, j)] + moment_i + self.lever[j].dot(&s.moment) + s.second;
            }
        }
    }

    /// Moves up to bar k+1: its centre, rotated by α_k more.
    #[inline(always)]
    fn leave_joint(&mut self, k: usize, g: &XJoint) {
        let (rate, rate_k) = (self.rate, self.joint_rate);
        let world_offset = self.rot * g.top_centre.v;
        self.origin_accel += -world_offset * (rate * rate)
            + perp(self.translate) * (2.0 * rate * rate_k)
            + (self.rot * g.top_centre.d2) * (rate_k * rate_k);
        self.origin += world_offset;
        self.lever[k] = self.translate - perp(self.origin);
        for j in 0..=k {
            let dot = self.lever[k].dot(&self.lever[j]);
            self.gram[(k, j)] = dot;
        }
        let (cos, sin) = g.cos_sin;
        self.rot *= Rotation2::from_matrix_unchecked(Matrix2::new(cos, -sin, sin, cos));
        self.rate += rate_k;
    }
}

/// Solves M·x = rhs for the symmetric positive-definite mass matrix (Cholesky, no allocation).
pub fn solve_spd<const N: usize>(mass: JointMatrix<N>, rhs: JointVector<N>) -> JointVector<N> {
    match mass.cholesky() {
        Some(chol) => chol.solve(&rhs),
        // M is SPD for every valid parameter set; NaN states (a diverged run) end up here.
        None => JointVector::from_element(f64::NAN),
    }
}

/// Solves M·X = Z column by column: B = M⁻¹·Z, the accelerations per unit tension.
pub fn solve_spd_columns<const N: usize>(
    mass: &JointMatrix<N>,
    tendon: &SMatrix<f64, N, 2>,
) -> SMatrix<f64, N, 2> {
    match mass.cholesky() {
        Some(chol) => chol.solve(tendon),
        None => SMatrix::from_element(f64::NAN),
    }
}

/// Rotation by +90°: the velocity direction of a point rotating about the origin.
fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}
