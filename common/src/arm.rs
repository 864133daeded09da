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

/// Per-joint scalar terms that depend on that joint's angle only (springs, tendons, friction).
#[derive(Debug, Clone, Copy)]
struct JointLocal {
    geometry: XJoint,
    /// ∂T/∂α_i of the pulley wrap T.
    wrap: f64,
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

    fn local(&self, alpha: &JointVector<N>) -> [JointLocal; N] {
        let (b, l) = (self.params.bar_length_m, self.params.diagonal_length_m);
        std::array::from_fn(|i| JointLocal {
            geometry: XJoint::at(alpha[i], b, l),
            wrap: self.wrap[i],
        })
    }

    /// Tendon lengths [l_L, l_R] (m): l_L = Σ l_iL − r·T, l_R = Σ l_iR + r·T.
    pub fn tendon_lengths(&self, alpha: &JointVector<N>) -> TendonVector {
        let r = self.params.pulley_radius_m;
        let wrap: f64 = self.wrap.iter().zip(alpha.iter()).map(|(w, a)| w * a).sum();
        let (mut left, mut right) = (-r * wrap, r * wrap);
        for j in self.local(alpha) {
            left += j.geometry.left.v;
            right += j.geometry.right.v;
        }
        TendonVector::new(left, right)
    }

    /// Spring potential V = ½k·Σ(l − l0)² over both sides of every joint (J).
    pub fn spring_energy(&self, alpha: &JointVector<N>) -> f64 {
        let (k, l0) = (
            self.params.spring_stiffness_n_per_m,
            self.params.spring_free_length_m,
        );
        self.local(alpha)
            .iter()
            .map(|j| 0.5 * k * ((j.geometry.left.v - l0).powi(2) + (j.geometry.right.v - l0).powi(2)))
            .sum()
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
    pub fn evaluate(&self, alpha: &JointVector<N>, alpha_dot: &JointVector<N>, out: &mut Dynamics<N>) {
        let p = &self.params;
        let local = self.local(alpha);
        self.evaluate_inertia(&local, alpha, alpha_dot, out);
        for (i, j) in local.iter().enumerate() {
            let (spring, z_left, z_right) = self.spring_and_tendon(j);
            out.spring[i] = spring;
            out.tendon[(i, 0)] = z_left;
            out.tendon[(i, 1)] = z_right;
            // Four pivots: two turn at the rate of φ (bar A→E), two at the rate of ψ (bar B→D).
            let (dphi, dpsi) = (j.geometry.cross_ae_angle.d1, j.geometry.cross_bd_angle.d1);
            out.damping[i] = p.pivot_friction_nm_s_per_rad * 2.0 * (dphi * dphi + dpsi * dpsi);
            out.friction[i] = out.damping[i] * alpha_dot[i];
        }
    }

    /// M and c by walking the chain once: frame k is bar k (k = 0 is the fixed base), with world
    /// angle θ_k = Σ_{j≤k} α_j and origin p_k.
    fn evaluate_inertia(
        &self,
        local: &[JointLocal; N],
        alpha: &JointVector<N>,
        alpha_dot: &JointVector<N>,
        out: &mut Dynamics<N>,
    ) {
        let p = &self.params;
        let (b, l) = (p.bar_length_m, p.diagonal_length_m);
        let top = (p.top_bar_mass_kg, p.top_bar_mass_kg * b * b / 12.0);
        let cross = (p.diagonal_mass_kg, p.diagonal_mass_kg * l * l / 12.0);
        out.mass.fill(0.0);
        out.coriolis.fill(0.0);
        // Per frame: origin, the direction R_{j−1}·C_j' along which α_j translates it.
        let mut origin = [Vector2::zeros(); N];
        let mut translate = [Vector2::zeros(); N];
        let (mut base_origin, mut base_angle, mut base_rate) = (Vector2::zeros(), 0.0, 0.0);
        let mut base_accel = Vector2::zeros();
        let mut jac = [Vector2::zeros(); N];
        let mut jac_angle = [0.0; N];
        for k in 0..N {
            let g = &local[k].geometry;
            let rot = nalgebra::Rotation2::new(base_angle);
            let rate_k = alpha_dot[k];
            let top_angle = Jet {
                v: alpha[k],
                d1: 1.0,
                d2: 0.0,
            };
            let bodies = [
                (g.top_centre, top_angle, top),
                (g.cross_ae_mid, g.cross_ae_angle, cross),
                (g.cross_bd_mid, g.cross_bd_angle, cross),
            ];
            translate[k] = rot * g.top_centre.d1;
            for (offset, angle, (mass, inertia)) in bodies {
                let world = rot * offset.v;
                let position = base_origin + world;
                for j in 0..k {
                    jac[j] = translate[j] + perp(position - origin[j]);
                    jac_angle[j] = 1.0;
                }
                jac[k] = rot * offset.d1;
                jac_angle[k] = angle.d1;
                // Acceleration of the body for α̈ = 0 (the velocity-product part, J̇·α̇).
                let accel = base_accel - world * (base_rate * base_rate)
                    + perp(rot * offset.d1) * (2.0 * base_rate * rate_k)
                    + (rot * offset.d2) * (rate_k * rate_k);
                let angular_accel = angle.d2 * rate_k * rate_k;
                for i in 0..=k {
                    out.coriolis[i] += mass * jac[i].dot(&accel) + inertia * jac_angle[i] * angular_accel;
                    for j in 0..=i {
                        out.mass[(i, j)] +=
                            mass * jac[i].dot(&jac[j]) + inertia * jac_angle[i] * jac_angle[j];
                    }
                }
            }
            // Advance to frame k: bar k's centre, rotated by α_k more.
            let world_offset = rot * g.top_centre.v;
            base_accel += -world_offset * (base_rate * base_rate)
                + perp(translate[k]) * (2.0 * base_rate * rate_k)
                + (rot * g.top_centre.d2) * (rate_k * rate_k);
            base_origin += world_offset;
            origin[k] = base_origin;
            base_angle += alpha[k];
            base_rate += rate_k;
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
        let (k, l0) = (
            self.params.spring_stiffness_n_per_m,
            self.params.spring_free_length_m,
        );
        let (f_left, f_right) = (tensions[0], tensions[1]);
        let mut residual = JointVector::zeros();
        let mut stiffness = JointMatrix::zeros();
        for (i, j) in self.local(alpha).iter().enumerate() {
            let (spring, z_left, z_right) = self.spring_and_tendon(j);
            residual[i] = spring - (z_left * f_left + z_right * f_right);
            let (left, right) = (j.geometry.left, j.geometry.right);
            let spring_rate = k * (left.d1 * left.d1 + (left.v - l0) * left.d2)
                + k * (right.d1 * right.d1 + (right.v - l0) * right.d2);
            // ∂Z/∂α = −∂²l/∂α² (the wrap term is linear in α).
            stiffness[(i, i)] = spring_rate + left.d2 * f_left + right.d2 * f_right;
        }
        (residual, stiffness)
    }

    /// g_i, Z_iL, Z_iR of one joint.
    fn spring_and_tendon(&self, j: &JointLocal) -> (f64, f64, f64) {
        let p = &self.params;
        let (k, l0, r) = (
            p.spring_stiffness_n_per_m,
            p.spring_free_length_m,
            p.pulley_radius_m,
        );
        let (left, right) = (j.geometry.left, j.geometry.right);
        let spring = k * ((left.v - l0) * left.d1 + (right.v - l0) * right.d1);
        (spring, -(left.d1 - r * j.wrap), -(right.d1 + r * j.wrap))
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

/// Solves M·x = rhs for the symmetric positive-definite mass matrix (Cholesky, no allocation).
pub fn solve_spd<const N: usize>(mass: JointMatrix<N>, rhs: JointVector<N>) -> JointVector<N> {
    match mass.cholesky() {
        Some(chol) => chol.solve(&rhs),
        // M is SPD for every valid parameter set; NaN states (a diverged run) end up here.
        None => JointVector::from_element(f64::NAN),
    }
}

/// Rotation by +90°: the velocity direction of a point rotating about the origin.
fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}
