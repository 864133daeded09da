//! Time of one control step (model evaluation, Cholesky, distribution) at n = 2 and n = 6.
//! Targets: ≤ 1 µs at n = 2, ≤ 5 µs at n = 6.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use xneck_common::reference::ReferenceSample;
use xneck_common::{ArmParams, JointVector, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig};

fn bench_joints<const N: usize>(c: &mut Criterion) {
    let config = ControllerConfig::default();
    let mut controller =
        ComputedTorque::<N>::new(TendonArm::new(ArmParams::default()).unwrap(), &config).unwrap();
    // A state in motion, away from the symmetric rest, so that every term is non-trivial.
    let alpha = JointVector::<N>::from_fn(|i, _| 0.1 + 0.02 * i as f64);
    let alpha_dot = JointVector::<N>::from_fn(|i, _| 0.3 - 0.1 * i as f64);
    let reference = ReferenceSample { position: 0.2, velocity: 0.1, acceleration: 0.5 };
    c.bench_function(&format!("ctc_step_n{N}"), |b| {
        b.iter(|| controller.step(black_box(&alpha), black_box(&alpha_dot), black_box(&reference)))
    });
}

fn benches(c: &mut Criterion) {
    bench_joints::<2>(c);
    bench_joints::<6>(c);
}

criterion_group!(step, benches);
criterion_main!(step);
