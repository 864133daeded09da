//! Dynamics of the planar stack of N X-joints driven by two tendons:
//! M(α)·α̈ + c(α, α̇) + g(α) = Z(α)·f − f_r(α, α̇).
//!
//! Joint i's top bar is joint i+1's base bar; joint 1's base bar is fixed. Bodies per joint: the
//! top bar and the two crossed bars, each a uniform rod. M and c come from the bodies' Jacobians
//! (Kane's form: M = Σ mJᵀJ + IJθᵀJθ, c = Σ mJᵀ(J̇α̇) + IJθᵀ(J̇θα̇)), g from the spring potential,
//! Z = −(∂l/∂α)ᵀ from the tendon routing. Everything is exact; finite differences live only in
//! tests. One evaluation allocates nothing and costs O(N) plus the N² entries of M.

use crate::xjoint::{Jet, XJoint};
use crate::{ArmParams, ModelError, params::check_joint_count};
use nalgebra::{SMatrix, SVector, Vector2};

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
    /// One joint's mass constants.
    masses: JointMasses,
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
        Ok(Self { params, wrap, masses: JointMasses::new(&params) })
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
    /// One walk up the chain builds each joint's [`JointTerms`]; one walk down sums what lies
    /// beyond each joint (composite-body form), which gives c and the columns of M.
    pub fn evaluate(&self, alpha: &JointVector<N>, alpha_dot: &JointVector<N>, out: &mut Dynamics<N>) {
        let p = &self.params;
        let (b, l) = (p.bar_length_m, p.diagonal_length_m);
        let mut frame = Frame::base();
        let mut terms = [JointTerms::default(); N];
        for k in 0..N {
            let g = XJoint::at(alpha[k], b, l);
            let (spring, z_left, z_right) = self.spring_and_tendon(&g, self.wrap[k]);
            out.spring[k] = spring;
            out.tendon[(k, 0)] = z_left;
            out.tendon[(k, 1)] = z_right;
            let (phi, psi) = (g.cross_ae_rates.d1, g.cross_bd_rates.d1);
            // Four pivots: two turn at the rate of φ (bar A→E), two at the rate of ψ (bar B→D).
            out.damping[k] = p.pivot_friction_nm_s_per_rad * 2.0 * (phi * phi + psi * psi);
            out.friction[k] = out.damping[k] * alpha_dot[k];
            terms[k] = frame.joint(&g, &RayMoments::new(&g, &self.masses), alpha_dot[k]);
        }
        // Walking down: `beyond` holds the bodies of the joints after j.
        let mut beyond = Composite::default();
        let mut columns = [(Vector2::zeros(), 0.0); N];
        for j in (0..N).rev() {
            let t = &terms[j];
            let (a, arm) = (t.lever, perp(beyond.moment));
            // Column j's generalized force (Σ m·J_j, Σ m·perp(P)·J_j + I·ω_j): M_ij = a_i·f + n.
            let force = a * beyond.mass + arm;
            columns[j] = (force + t.own_force, a.dot(&arm) + beyond.second + t.own_moment);
            out.mass[(j, j)] = a.dot(&(force + arm)) + beyond.second + t.own_mass;
            out.coriolis[j] = a.dot(&beyond.force) + beyond.torque + t.own_coriolis;
            beyond.add(&t.joint);
        }
        for (j, (force, moment)) in columns.iter().enumerate() {
            for (i, t) in terms.iter().enumerate().take(j) {
                let m_ij = t.lever.dot(force) + moment;
                out.mass[(i, j)] = m_ij;
                out.mass[(j, i)] = m_ij;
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

/// Mass sums of a set of bodies in the world frame, what they weigh in the columns of the joints
/// before them, where every body moves rigidly with the frame: column i of body P is J_i =
/// a_i + perp(P), ω_i = 1, with a_i fixed per frame (see [`JointTerms::lever`]).
#[derive(Debug, Default, Clone, Copy)]
struct Composite {
    /// Σ m (kg).
    mass: f64,
    /// Σ m·P (kg·m).
    moment: Vector2<f64>,
    /// Σ (m·|P|² + I) (kg·m²).
    second: f64,
    /// Σ m·P̈ at α̈ = 0 (N).
    force: Vector2<f64>,
    /// Σ (m·perp(P)·P̈ + I·θ̈) at α̈ = 0 (N·m).
    torque: f64,
}

impl Composite {
    #[inline(always)]
    fn add(&mut self, o: &Self) {
        self.mass += o.mass;
        self.moment += o.moment;
        self.second += o.second;
        self.force += o.force;
        self.torque += o.torque;
    }
}

/// What joint k contributes to M and c, from the walk up the chain.
#[derive(Debug, Clone, Copy)]
struct JointTerms {
    /// a_k = (velocity of frame k+1's origin per α̇_k) − perp(p_{k+1}): the velocity per α̇_k
    /// of the world point at the origin, were it fixed to frame k+1.
    lever: Vector2<f64>,
    /// The joint's own bodies in column k: Σ m·J_k, Σ (m·perp(P)·J_k + I·ω_k), Σ (m·|J_k|² +
    /// I·ω_k²), Σ (m·J_k·P̈ + I·ω_k·θ̈).
    own_force: Vector2<f64>,
    own_moment: f64,
    own_mass: f64,
    own_coriolis: f64,
    /// The joint's bodies as seen by the columns before k.
    joint: Composite,
}

impl Default for JointTerms {
    #[inline(always)]
    fn default() -> Self {
        Self {
            lever: Vector2::zeros(),
            own_force: Vector2::zeros(),
            own_moment: 0.0,
            own_mass: 0.0,
            own_coriolis: 0.0,
            joint: Composite::default(),
        }
    }
}

/// Base frame k (bar k) while walking up the chain: world direction e^{iθ_k}, origin p_k, its
/// acceleration at α̈ = 0, and θ̇_k = Σ_{j<k} α̇_j.
#[derive(Debug)]
struct Frame {
    direction: Vector2<f64>,
    origin: Vector2<f64>,
    origin_accel: Vector2<f64>,
    rate: f64,
}

impl Frame {
    #[inline(always)]
    fn base() -> Self {
        Self {
            direction: Vector2::new(1.0, 0.0),
            origin: Vector2::zeros(),
            origin_accel: Vector2::zeros(),
            rate: 0.0,
        }
    }

    /// Joint k's terms, then moves up to frame k+1.
    ///
    /// Every body of the joint sits at P = p_k + r·U on the ray U = R_k·u, which turns at
    /// ω = θ̇_k + α̇_k/2; with V = perp(U): J_k = r'·U + (r/2)·V and, in polar form,
    /// P̈ = p̈_k + (r''·α̇_k² − r·ω²)·U + 2·r'·α̇_k·ω·V. Hence the joint enters M and c only
    /// through the mass moments of r, r', r'' over its bodies (all functions of α_k alone).
    #[inline(always)]
    fn joint(&mut self, g: &XJoint, m: &RayMoments, rate_k: f64) -> JointTerms {
        let (s, c) = g.half_sin_cos;
        let ray = rotate(self.direction, s, c);
        let (u, v) = (perp(ray), -ray);
        let (q, q_accel, rate) = (self.origin, self.origin_accel, self.rate);
        let spin = rate + 0.5 * rate_k;
        // Frame k+1 is the top bar: at r = S, turning with α_k.
        let centre = g.centre;
        let next = q + u * centre.v;
        self.origin_accel = q_accel
            + u * (rate_k * rate_k * centre.d2 - spin * spin * centre.v)
            + v * (2.0 * rate_k * spin * centre.d1);
        self.origin = next;
        self.direction = rotate(ray, s, c);
        self.rate += rate_k;
        let own_force = u * m.r1 + v * (0.5 * m.r);
        let force = q_accel * m.mass
            + u * (rate_k * rate_k * m.r2 - spin * spin * m.r)
            + v * (2.0 * rate_k * spin * m.r1);
        JointTerms {
            lever: u * centre.d1 + v * (0.5 * centre.v) - perp(next),
            own_force,
            own_moment: perp(q).dot(&own_force) + 0.5 * m.rr + m.angle1,
            own_mass: m.r1r1 + 0.25 * m.rr + m.angle1_sq,
            own_coriolis: own_force.dot(&q_accel)
                + m.rr1 * (0.25 * rate_k * rate_k - rate * rate)
                + rate_k * rate_k * (m.r1r2 + m.angle1_angle2),
            joint: Composite {
                mass: m.mass,
                moment: q * m.mass + u * m.r,
                second: m.mass * q.norm_squared() + 2.0 * m.r * q.dot(&u) + m.rr + m.rotational,
                force,
                torque: perp(q).dot(&force) + m.r * v.dot(&q_accel) + 2.0 * rate_k * spin * m.rr1,
            },
        }
    }
}

/// Mass moments of one joint's bodies along their ray (r the distance, β the angle relative to
/// the base bar): Σm, Σm·r, Σm·r', Σm·r'', Σm·r², Σm·r·r', Σm·r'², Σm·r'·r'', ΣI, ΣI·β', ΣI·β'²,
/// ΣI·β'·β''. (ΣI·β'' = 0: see [`RayMoments::new`].)
#[derive(Debug)]
struct RayMoments {
    mass: f64,
    r: f64,
    r1: f64,
    r2: f64,
    rr: f64,
    rr1: f64,
    r1r1: f64,
    r1r2: f64,
    rotational: f64,
    angle1: f64,
    angle1_sq: f64,
    angle1_angle2: f64,
}

impl RayMoments {
    /// Closed-form: the top bar sits at S and turns at 1; the crossed bars sit at (S ± b·s)/2 and
    /// turn at ½ ± δ, so their sums over ± keep only even powers of b·s, b·c and δ.
    #[inline(always)]
    fn new(g: &XJoint, k: &JointMasses) -> Self {
        let (s, c) = g.half_sin_cos;
        let Jet { v: sq, d1: sq1, d2: sq2 } = g.centre;
        let Jet { d1: phi, d2: phi1, .. } = g.cross_ae_rates;
        let delta = phi - 0.5;
        let sc = k.spread * s * c;
        Self {
            mass: k.mass,
            r: k.ray * sq,
            r1: k.ray * sq1,
            r2: k.ray * sq2,
            rr: k.ray_sq * sq * sq + 0.5 * k.spread * s * s,
            rr1: k.ray_sq * sq * sq1 + 0.25 * sc,
            r1r1: k.ray_sq * sq1 * sq1 + 0.125 * k.spread * c * c,
            r1r2: k.ray_sq * sq1 * sq2 - 0.0625 * sc,
            rotational: k.rotational,
            angle1: k.turning,
            angle1_sq: k.top_rotational + k.cross_rotational * (0.5 + 2.0 * delta * delta),
            angle1_angle2: k.cross_rotational * 2.0 * delta * phi1,
        }
    }
}

/// One joint's mass constants (kg, kg·m²; bars are uniform rods, I = m·length²/12).
#[derive(Debug, Clone, PartialEq)]
struct JointMasses {
    /// m_t + 2·m_x.
    mass: f64,
    /// m_t + m_x and m_t + m_x/2: the weights of S and S² in Σm·r and Σm·r².
    ray: f64,
    ray_sq: f64,
    /// m_x·b².
    spread: f64,
    /// I_t + 2·I_x, I_t and I_x.
    rotational: f64,
    top_rotational: f64,
    cross_rotational: f64,
    /// ΣI·β' = I_t + I_x.
    turning: f64,
}

impl JointMasses {
    fn new(p: &ArmParams) -> Self {
        let (b, l, top, cross) = (p.bar_length_m, p.diagonal_length_m, p.top_bar_mass_kg, p.diagonal_mass_kg);
        let (top_rotational, cross_rotational) = (top * b * b / 12.0, cross * l * l / 12.0);
        Self {
            mass: top + 2.0 * cross,
            ray: top + cross,
            ray_sq: top + 0.5 * cross,
            spread: cross * b * b,
            rotational: top_rotational + 2.0 * cross_rotational,
            top_rotational,
            cross_rotational,
            turning: top_rotational + cross_rotational,
        }
    }
}

/// `direction` turned by the angle of cosine `c` and sine `s` (a complex product).
fn rotate(direction: Vector2<f64>, s: f64, c: f64) -> Vector2<f64> {
    Vector2::new(direction.x * c - direction.y * s, direction.x * s + direction.y * c)
}

/// Solves M·x = rhs for the symmetric positive-definite mass matrix (LDLᵀ, no allocation).
pub fn solve_spd<const N: usize>(mass: JointMatrix<N>, rhs: JointVector<N>) -> JointVector<N> {
    match Ldlt::new(&mass) {
        Some(f) => f.solve(rhs),
        // M is SPD for every valid parameter set; NaN states (a diverged run) end up here.
        None => JointVector::from_element(f64::NAN),
    }
}

/// Solves M·X = Z column by column: B = M⁻¹·Z, the accelerations per unit tension.
pub fn solve_spd_columns<const N: usize>(
    mass: &JointMatrix<N>,
    tendon: &SMatrix<f64, N, 2>,
) -> SMatrix<f64, N, 2> {
    match Ldlt::new(mass) {
        Some(f) => {
            SMatrix::from_columns(&[f.solve(tendon.column(0).into()), f.solve(tendon.column(1).into())])
        }
        None => SMatrix::from_element(f64::NAN),
    }
}

/// M = L·D·Lᵀ with L unit lower triangular: no square roots, one division per row, and loops of
/// constant length that the compiler unrolls for each N.
struct Ldlt<const N: usize> {
    /// L below the diagonal (the rest unused).
    lower: [[f64; N]; N],
    /// 1/D.
    inv_diag: [f64; N],
}

impl<const N: usize> Ldlt<N> {
    /// None unless every pivot is > 0 (M not positive definite, or NaN).
    #[inline]
    fn new(m: &JointMatrix<N>) -> Option<Self> {
        let mut lower = [[0.0; N]; N];
        let mut inv_diag = [0.0; N];
        for i in 0..N {
            // scaled[k] = L_ik·D_k, built left to right from row i of M.
            let mut scaled = [0.0; N];
            let mut pivot = m[(i, i)];
            for k in 0..i {
                let mut t = m[(i, k)];
                for j in 0..k {
                    t -= scaled[j] * lower[k][j];
                }
                scaled[k] = t;
                lower[i][k] = t * inv_diag[k];
                pivot -= t * lower[i][k];
            }
            if pivot.is_nan() || pivot <= 0.0 {
                return None;
            }
            inv_diag[i] = 1.0 / pivot;
        }
        Some(Self { lower, inv_diag })
    }

    #[inline]
    fn solve(&self, mut x: JointVector<N>) -> JointVector<N> {
        for i in 0..N {
            for k in 0..i {
                x[i] -= self.lower[i][k] * x[k];
            }
        }
        for i in 0..N {
            x[i] *= self.inv_diag[i];
        }
        for i in (0..N).rev() {
            for k in i + 1..N {
                x[i] -= self.lower[k][i] * x[k];
            }
        }
        x
    }
}

/// Rotation by +90°: the velocity direction of a point rotating about the origin.
fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation2;

    /// M and c by Kane's form body by body, as the model is usually written: every body's full
    /// Jacobian (linear 2×N, angular 1×N) and velocity-product acceleration J̇·α̇, composed frame
    /// by frame from the joints' vector jets and rotations built from α itself.
    fn reference<const N: usize>(
        arm: &TendonArm<N>,
        alpha: &JointVector<N>,
        rate: &JointVector<N>,
    ) -> (JointMatrix<N>, JointVector<N>) {
        let p = arm.params();
        let (b, l) = (p.bar_length_m, p.diagonal_length_m);
        let (mut mass, mut coriolis) = (JointMatrix::<N>::zeros(), JointVector::<N>::zeros());
        let (mut rot, mut origin, mut origin_accel, mut turn) =
            (Rotation2::identity(), Vector2::zeros(), Vector2::zeros(), 0.0);
        // Columns of the frame origin's Jacobian.
        let mut origin_jac = SMatrix::<f64, 2, N>::zeros();
        for k in 0..N {
            let g = XJoint::at(alpha[k], b, l);
            let top_angle = Jet { v: 0.0, d1: 1.0, d2: 0.0 };
            let (top, cross) = (p.top_bar_mass_kg, p.diagonal_mass_kg);
            let bodies = [
                (g.top_centre(), top_angle, (top, top * b * b / 12.0)),
                (g.cross_ae_mid(), g.cross_ae_angle(), (cross, cross * l * l / 12.0)),
                (g.cross_bd_mid(), g.cross_bd_angle(), (cross, cross * l * l / 12.0)),
            ];
            let accel_of = |offset: &Jet<Vector2<f64>>| {
                origin_accel - rot * offset.v * (turn * turn)
                    + perp(rot * offset.d1) * (2.0 * turn * rate[k])
                    + rot * offset.d2 * (rate[k] * rate[k])
            };
            for (offset, angle, (body_mass, rotational)) in &bodies {
                let mut jac = SMatrix::<f64, 2, N>::zeros();
                let mut spin = JointVector::<N>::zeros();
                for i in 0..k {
                    jac.set_column(i, &(origin_jac.column(i) + perp(rot * offset.v)));
                    spin[i] = 1.0;
                }
                jac.set_column(k, &(rot * offset.d1));
                spin[k] = angle.d1;
                let accel = accel_of(offset);
                let angular_accel = angle.d2 * rate[k] * rate[k];
                mass += jac.transpose() * jac * *body_mass + spin * spin.transpose() * *rotational;
                coriolis += jac.transpose() * accel * *body_mass + spin * (angular_accel * *rotational);
            }
            let top = g.top_centre();
            origin_accel = accel_of(&top);
            for i in 0..k {
                let moved = origin_jac.column(i) + perp(rot * top.v);
                origin_jac.set_column(i, &moved);
            }
            origin_jac.set_column(k, &(rot * top.d1));
            origin += rot * top.v;
            rot *= Rotation2::new(alpha[k]);
            turn += rate[k];
        }
        (mass, coriolis)
    }

    /// Seeded uniform numbers in [−1, 1) (xorshift64*).
    struct Seeded(u64);

    impl Seeded {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let bits = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11;
            bits as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// Largest |new − reference| of M and c over seeded states, relative to the reference's
    /// largest entry.
    fn worst_against_reference<const N: usize>(seed: u64) -> (f64, f64) {
        let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
        let mut rng = Seeded(seed);
        let (mut worst_mass, mut worst_coriolis): (f64, f64) = (0.0, 0.0);
        let mut out = Dynamics::default();
        for _ in 0..200 {
            let alpha = JointVector::<N>::from_fn(|_, _| 1.2 * rng.next());
            let rate = JointVector::<N>::from_fn(|_, _| 8.0 * rng.next());
            arm.evaluate(&alpha, &rate, &mut out);
            let (mass, coriolis) = reference(&arm, &alpha, &rate);
            worst_mass = worst_mass.max((out.mass - mass).amax() / mass.amax());
            worst_coriolis = worst_coriolis.max((out.coriolis - coriolis).amax() / coriolis.amax());
        }
        (worst_mass, worst_coriolis)
    }

    #[test]
    fn evaluation_matches_the_body_by_body_form() {
        let worst = [
            worst_against_reference::<1>(1),
            worst_against_reference::<2>(2),
            worst_against_reference::<3>(3),
            worst_against_reference::<4>(4),
            worst_against_reference::<5>(5),
            worst_against_reference::<6>(6),
            worst_against_reference::<7>(7),
            worst_against_reference::<8>(8),
        ];
        for (n, (mass, coriolis)) in worst.iter().enumerate() {
            println!("n = {}: M {mass:.1e}, c {coriolis:.1e}", n + 1);
            assert!(*mass < 1e-13 && *coriolis < 1e-13, "n = {}: M {mass:e}, c {coriolis:e}", n + 1);
        }
    }

    #[test]
    fn solves_match_a_general_solver() {
        let arm = TendonArm::<6>::new(ArmParams::default()).unwrap();
        let mut rng = Seeded(11);
        let mut out = Dynamics::default();
        for _ in 0..50 {
            let alpha = JointVector::<6>::from_fn(|_, _| 1.2 * rng.next());
            arm.evaluate(&alpha, &JointVector::zeros(), &mut out);
            let rhs = JointVector::<6>::from_fn(|_, _| rng.next());
            let want = out.mass.lu().solve(&rhs).unwrap();
            let got = solve_spd(out.mass, rhs);
            assert!((got - want).amax() < 1e-10 * want.amax(), "{got} vs {want}");
            let columns = solve_spd_columns(&out.mass, &out.tendon);
            let want = out.mass.lu().solve(&out.tendon).unwrap();
            assert!((columns - want).amax() < 1e-10 * want.amax());
        }
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_gives_nan() {
        let m = JointMatrix::<2>::new(1.0, 2.0, 2.0, 1.0);
        assert!(solve_spd(m, JointVector::<2>::new(1.0, 1.0)).iter().all(|x| x.is_nan()));
        let nan = JointMatrix::<2>::from_element(f64::NAN);
        assert!(solve_spd_columns(&nan, &SMatrix::<f64, 2, 2>::identity()).iter().all(|x| x.is_nan()));
    }
}
