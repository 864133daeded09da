//! The paper's statements about the statics, the input matrix B and the zeros.

use nalgebra::{Complex, DMatrix};
use xneck_common::analysis::{Linearization, Tendon, equilibrium, linearize, stability_table, tension_sweep};
use xneck_common::{ArmParams, Dynamics, JointVector, Output, TendonArm};

fn arm<const N: usize>() -> TendonArm<N> {
    TendonArm::new(ArmParams::default()).unwrap()
}

/// In static configurations M11 ≥ M12 ≥ M22, and B = M⁻¹Z has B_1L < 0 < B_1R, B_2L > 0 > B_2R.
#[test]
fn inertia_ordering_and_input_signs_at_static_points() {
    let arm = arm::<2>();
    for f in tension_sweep(200) {
        let eq = equilibrium(&arm, &f, &JointVector::zeros()).unwrap();
        let mut d = Dynamics::default();
        arm.evaluate(&eq.alpha, &JointVector::zeros(), &mut d);
        let m = d.mass;
        assert!(m[(0, 0)] >= m[(0, 1)] && m[(0, 1)] >= m[(1, 1)], "M ordering fails at f = {f}: {m}");
        let b = m.cholesky().unwrap().inverse() * d.tendon;
        assert!(b[(0, 0)] < 0.0 && b[(0, 1)] > 0.0, "B row 1 signs at f = {f}: {b}");
        assert!(b[(1, 0)] > 0.0 && b[(1, 1)] < 0.0, "B row 2 signs at f = {f}: {b}");
        // γ is driven the right way: |B_2X| > |B_1X| (the paper's argument for Fig. 8).
        assert!(b[(1, 0)].abs() > b[(0, 0)].abs() && b[(1, 1)].abs() > b[(0, 1)].abs());
    }
}

/// det [[M s² + D s + K, −Z_X], [J, 0]] vanishes at a zero: checked in complex arithmetic,
/// independently of the projection used to compute the zeros.
fn assert_is_zero<const N: usize>(lin: &Linearization<N>, row: &JointVector<N>, tendon: Tendon, z: [f64; 2]) {
    let s = Complex::new(z[0], z[1]);
    let col = match tendon {
        Tendon::Left => 0,
        Tendon::Right => 1,
    };
    let system = DMatrix::<Complex<f64>>::from_fn(N + 1, N + 1, |r, c| match (r < N, c < N) {
        (true, true) => {
            Complex::from(lin.mass[(r, c)]) * s * s
                + Complex::from(lin.damping[(r, c)]) * s
                + Complex::from(lin.stiffness[(r, c)])
        }
        (true, false) => Complex::from(-lin.tendon[(r, col)]),
        (false, true) => Complex::from(row[c]),
        (false, false) => Complex::from(0.0),
    });
    let sv = system.singular_values();
    let ratio = sv.min() / sv.max();
    assert!(ratio < 1e-9, "s = {s} is not a zero: singular value ratio {ratio:e}");
}

#[test]
fn zeros_are_zeros_and_poles_are_stable() {
    fn check<const N: usize>() {
        let arm = arm::<N>();
        for f in tension_sweep(20) {
            let eq = equilibrium(&arm, &f, &JointVector::zeros()).unwrap();
            let lin = linearize(&arm, &eq.alpha, &f);
            assert!(lin.poles().unwrap().iter().all(|p| p[0] < 0.0), "open loop must be stable");
            for output in Output::all_named(N) {
                let row = output.row::<N>().unwrap();
                for tendon in Tendon::BOTH {
                    let zeros = lin.zeros(&row, tendon).unwrap();
                    assert_eq!(zeros.len(), 2 * (N - 1));
                    zeros.iter().for_each(|z| assert_is_zero(&lin, &row, tendon, *z));
                }
            }
        }
    }
    check::<2>();
    check::<3>();
    check::<6>();
}

/// α₁ is non-minimum-phase, α₂ and γ are minimum-phase (2-X); for 3..6 joints only the last
/// joint and γ are.
#[test]
fn only_the_last_joint_and_gamma_are_minimum_phase() {
    fn check<const N: usize>() {
        let rows = stability_table(&arm::<N>(), &tension_sweep(100)).unwrap();
        for row in rows {
            let expected = row.output == format!("alpha{N}") || row.output == "gamma";
            assert_eq!(row.minimum_phase, expected, "{N} joints, {}: {row:?}", row.output);
            if !expected {
                // Not a marginal case: a zero is clearly in the right half-plane at every point.
                assert_eq!(row.points_minimum_phase, 0, "{row:?}");
            }
        }
    }
    check::<2>();
    check::<3>();
    check::<4>();
    check::<5>();
    check::<6>();
}
