//! Cost of one full model evaluation (M, c, g, Z, f_r), of one acceleration (the evaluation and the
//! solve M·α̈ = Z·f − c − g − f_r) and of one equilibrium + zeros analysis.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use xneck_common::analysis::{equilibrium, linearize, output_zeros};
use xneck_common::{ArmParams, Dynamics, JointVector, Output, TendonArm, TendonVector};

fn evaluate<const N: usize>(c: &mut Criterion) {
    let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
    let alpha = JointVector::<N>::from_fn(|i, _| 0.2 + 0.05 * i as f64);
    let rate = JointVector::<N>::from_fn(|i, _| 1.0 - 0.1 * i as f64);
    let mut out = Dynamics::default();
    c.bench_function(&format!("model_evaluate_n{N}"), |b| {
        b.iter(|| arm.evaluate(black_box(&alpha), black_box(&rate), &mut out))
    });
}

fn acceleration<const N: usize>(c: &mut Criterion) {
    let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
    let alpha = JointVector::<N>::from_fn(|i, _| 0.2 + 0.05 * i as f64);
    let rate = JointVector::<N>::from_fn(|i, _| 1.0 - 0.1 * i as f64);
    let f = TendonVector::new(20.0, 10.0);
    let mut scratch = Dynamics::default();
    c.bench_function(&format!("model_acceleration_n{N}"), |b| {
        b.iter(|| arm.acceleration(black_box(&alpha), black_box(&rate), black_box(&f), &mut scratch))
    });
}

fn analysis<const N: usize>(c: &mut Criterion) {
    let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
    let f = TendonVector::new(20.0, 10.0);
    c.bench_function(&format!("equilibrium_and_zeros_n{N}"), |b| {
        b.iter(|| {
            let eq = equilibrium(&arm, black_box(&f), &JointVector::zeros()).unwrap();
            let lin = linearize(&arm, &eq.alpha, &f);
            output_zeros(&lin, &Output::Gamma).unwrap()
        })
    });
}

fn benches(c: &mut Criterion) {
    evaluate::<2>(c);
    evaluate::<6>(c);
    acceleration::<2>(c);
    acceleration::<6>(c);
    analysis::<2>(c);
    analysis::<6>(c);
}

criterion_group!(model, benches);
criterion_main!(model);
