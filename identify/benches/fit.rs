//! The fit's time: a 10 s record of the default excitation at 1 kHz, n = 2, the simulated arm off
//! the defaults, 4096 counts per revolution and σ = 0.1 N on the recorded tensions; the fit starts
//! from the defaults and frees the six fitted parameters (issue 28's target: ≤ 30 s).

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use xneck_common::ArmParams;
use xneck_identify::{FitOptions, identify, synthetic};
use xneck_plant::excitation::ExcitationConfig;
use xneck_plant::sensors::{SensorConfig, Sensors};

fn fit(c: &mut Criterion) {
    let truth = ArmParams {
        pulley_radius_m: ArmParams::default().pulley_radius_m * 1.1,
        spring_stiffness_n_per_m: 540.0,
        spring_free_length_m: ArmParams::default().spring_free_length_m * 1.05,
        top_bar_mass_kg: 0.18,
        diagonal_mass_kg: 0.022,
        pivot_friction_nm_s_per_rad: 0.027,
        ..ArmParams::default()
    };
    let config = SensorConfig {
        encoder_counts_per_rev: 4096,
        tension_noise_n: 0.1,
        seed: 1,
        ..SensorConfig::default()
    };
    let mut sensors = Sensors::new(&config).expect("valid sensors");
    let sequence = ExcitationConfig::default().sequence();
    let record = synthetic::record::<2>(&truth, &sequence, &mut sensors, 1000.0).expect("the arm simulates");
    let mut group = c.benchmark_group("identify");
    group.sample_size(10);
    group.bench_function("fit_10s_1khz_n2", |b| {
        b.iter(|| identify(black_box(&record), &ArmParams::default(), &FitOptions::default()).expect("fits"))
    });
    group.finish();
}

criterion_group!(benches, fit);
criterion_main!(benches);
