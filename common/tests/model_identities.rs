//! The analytic model against independent finite differences and an independent forward
//! kinematics built from the pivots.

use nalgebra::{Rotation2, Vector2};
use proptest::prelude::*;
use xneck_common::xjoint::XJoint;
use xneck_common::{ArmParams, Dynamics, JointMatrix, JointVector, TendonArm, TendonVector};

const H: f64 = 1e-6;

fn arm<const N: usize>() -> TendonArm<N> {
    TendonArm::new(ArmParams::default()).unwrap()
}

fn unit<const N: usize>(k: usize) -> JointVector<N> {
    JointVector::from_fn(|i, _| f64::from(i == k))
}

/// Body poses (centre, angle, mass, inertia) rebuilt from the four pivots of every joint.
fn bodies<const N: usize>(alpha: &JointVector<N>) -> Vec<(Vector2<f64>, f64, f64, f64)> {
    let p = ArmParams::default();
    let (b, l) = (p.bar_length_m, p.diagonal_length_m);
    let (mut origin, mut angle) = (Vector2::zeros(), 0.0_f64);
    let mut out = Vec::new();
    for a in alpha.iter() {
        let rot = Rotation2::new(angle);
        let j = XJoint::at(*a, b, l);
        let (pa, pb) = (Vector2::new(-b / 2.0, 0.0), Vector2::new(b / 2.0, 0.0));
        let dir = Vector2::new(a.cos(), a.sin());
        let (pd, pe) = (j.top_centre().v - dir * (b / 2.0), j.top_centre().v + dir * (b / 2.0));
        let world = |v: Vector2<f64>| origin + rot * v;
        let bar = |from: Vector2<f64>, to: Vector2<f64>| {
            let d = to - from;
            (world((from + to) / 2.0), angle + d.y.atan2(d.x))
        };
        let (c1, a1) = bar(pa, pe);
        let (c2, a2) = bar(pb, pd);
        out.push((world(j.top_centre().v), angle + a, p.top_bar_mass_kg, p.top_bar_mass_kg * b * b / 12.0));
        out.push((c1, a1, p.diagonal_mass_kg, p.diagonal_mass_kg * l * l / 12.0));
        out.push((c2, a2, p.diagonal_mass_kg, p.diagonal_mass_kg * l * l / 12.0));
        origin = world(j.top_centre().v);
        angle += a;
    }
    out
}

/// M from finite-difference Jacobians of the independent forward kinematics.
fn mass_by_fd<const N: usize>(alpha: &JointVector<N>) -> JointMatrix<N> {
    let base = bodies(alpha);
    let cols: Vec<Vec<(Vector2<f64>, f64)>> = (0..N)
        .map(|k| {
            let (plus, minus) = (bodies(&(alpha + unit::<N>(k) * H)), bodies(&(alpha - unit::<N>(k) * H)));
            plus.iter().zip(&minus).map(|(p, m)| ((p.0 - m.0) / (2.0 * H), (p.1 - m.1) / (2.0 * H))).collect()
        })
        .collect();
    JointMatrix::from_fn(|i, j| {
        base.iter()
            .enumerate()
            .map(|(n, (_, _, mass, inertia))| {
                mass * cols[i][n].0.dot(&cols[j][n].0) + inertia * cols[i][n].1 * cols[j][n].1
            })
            .sum()
    })
}

fn angles<const N: usize>() -> impl Strategy<Value = JointVector<N>> {
    proptest::array::uniform::<_, N>(-1.2..1.2_f64).prop_map(JointVector::from)
}

fn check_all<const N: usize>(alpha: JointVector<N>, rate: JointVector<N>, tensions: TendonVector) {
    let arm = arm::<N>();
    let mut d = Dynamics::default();
    arm.evaluate(&alpha, &rate, &mut d);
    // M symmetric positive definite and equal to the independent one.
    assert!((d.mass - d.mass.transpose()).amax() == 0.0);
    assert!(d.mass.cholesky().is_some(), "M not positive definite: {}", d.mass);
    let fd = mass_by_fd(&alpha);
    assert!((d.mass - fd).amax() < 1e-7 * d.mass.amax(), "M {} vs fd {}", d.mass, fd);
    // Coriolis from the Christoffel symbols of M: c_i = Σ (∂M_ij/∂α_k − ½ ∂M_jk/∂α_i) α̇_j α̇_k.
    let dm: Vec<JointMatrix<N>> = (0..N)
        .map(|k| {
            (arm.mass_matrix(&(alpha + unit::<N>(k) * H)) - arm.mass_matrix(&(alpha - unit::<N>(k) * H)))
                / (2.0 * H)
        })
        .collect();
    let c = JointVector::<N>::from_fn(|i, _| {
        let mut sum = 0.0;
        for j in 0..N {
            for k in 0..N {
                sum += (dm[k][(i, j)] - 0.5 * dm[i][(j, k)]) * rate[j] * rate[k];
            }
        }
        sum
    });
    assert!((d.coriolis - c).amax() < 1e-6 * (1.0 + c.amax()), "c {} vs {}", d.coriolis, c);
    // Z = −(∂l/∂α)ᵀ and g = ∂V/∂α.
    for k in 0..N {
        let (ap, am) = (alpha + unit::<N>(k) * H, alpha - unit::<N>(k) * H);
        let dl = (arm.tendon_lengths(&ap) - arm.tendon_lengths(&am)) / (2.0 * H);
        assert!((d.tendon[(k, 0)] + dl[0]).abs() < 1e-8 && (d.tendon[(k, 1)] + dl[1]).abs() < 1e-8);
        let dv = (arm.spring_energy(&ap) - arm.spring_energy(&am)) / (2.0 * H);
        assert!((d.spring[k] - dv).abs() < 1e-7, "g {} vs {dv}", d.spring[k]);
    }
    // K = ∂(g − Z·f)/∂α.
    let (_, k) = arm.static_terms(&alpha, &tensions);
    for col in 0..N {
        let rp = arm.static_terms(&(alpha + unit::<N>(col) * H), &tensions).0;
        let rm = arm.static_terms(&(alpha - unit::<N>(col) * H), &tensions).0;
        let fd = (rp - rm) / (2.0 * H);
        for row in 0..N {
            assert!((k[(row, col)] - fd[row]).abs() < 1e-5 * (1.0 + fd.amax()));
        }
    }
    // Friction: 2·f_v·(φ'² + ψ'²) with φ, ψ measured on the rebuilt bodies.
    let fv = ArmParams::default().pivot_friction_nm_s_per_rad;
    for i in 0..N {
        let (bp, bm) = (bodies(&(alpha + unit::<N>(i) * H)), bodies(&(alpha - unit::<N>(i) * H)));
        // The joint's base bar does not turn with α_i, so the crossed bars' absolute angle rates
        // are their rates relative to it.
        let dphi = (bp[3 * i + 1].1 - bm[3 * i + 1].1) / (2.0 * H);
        let dpsi = (bp[3 * i + 2].1 - bm[3 * i + 2].1) / (2.0 * H);
        let want = 2.0 * fv * (dphi * dphi + dpsi * dpsi);
        assert!((d.damping[i] - want).abs() < 1e-7, "D {} vs {want}", d.damping[i]);
        assert!((d.friction[i] - want * rate[i]).abs() < 1e-7);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn two_joint_model_is_consistent(alpha in angles::<2>(), rate in angles::<2>(), fl in 5.0..60.0_f64, fr in 5.0..60.0_f64) {
        check_all(alpha, rate * 5.0, TendonVector::new(fl, fr));
    }

    #[test]
    fn four_joint_model_is_consistent(alpha in angles::<4>(), rate in angles::<4>(), fl in 5.0..60.0_f64, fr in 5.0..60.0_f64) {
        check_all(alpha, rate * 5.0, TendonVector::new(fl, fr));
    }

    #[test]
    fn six_joint_model_is_consistent(alpha in angles::<6>(), rate in angles::<6>(), fl in 5.0..60.0_f64, fr in 5.0..60.0_f64) {
        check_all(alpha, rate * 5.0, TendonVector::new(fl, fr));
    }
}

#[test]
fn one_joint_model_is_consistent() {
    check_all(JointVector::<1>::new(0.4), JointVector::<1>::new(-2.0), TendonVector::new(12.0, 30.0));
}
