//! Cost of one RK4 step of the arm plant (four model evaluations and four LDLᵀ solves).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use xneck_common::{ArmParams, JointVector, TendonArm, TendonVector};
use xneck_plant::arm::{ArmPlant, ArmState, DEFAULT_STEP_S};

fn rk4_step<const N: usize>(c: &mut Criterion) {
    let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
    let start = ArmState::at_rest(JointVector::<N>::from_fn(|i, _| 0.1 * i as f64));
    let mut plant = ArmPlant::new(arm, start);
    let f = TendonVector::new(20.0, 10.0);
    c.bench_function(&format!("rk4_step_n{N}"), |b| b.iter(|| plant.step(black_box(&f), DEFAULT_STEP_S)));
}

fn benches(c: &mut Criterion) {
    rk4_step::<2>(c);
    rk4_step::<6>(c);
}

criterion_group!(plant, benches);
criterion_main!(plant);
