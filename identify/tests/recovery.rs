//! Recovery of seeded parameter sets unknown to the fit, which starts from the defaults: issue
//! 28's targets (r, k, l0 within 1 %, masses and friction within 3 %, each true value inside its
//! 95 % interval) on the default excitation's 10 s record, n = 2 and n = 3.

mod support;

use xneck_common::ArmParams;
use xneck_identify::{FitOptions, FreeParam, identify};
use xneck_plant::excitation::ExcitationConfig;

fn recovers<const N: usize>(seed: u64) {
    let truth = xneck_identify::synthetic::perturbed(seed);
    let record = support::record::<N>(&truth, &ExcitationConfig::default(), seed);
    // Fewer noise draws than the default keep the suite's time modest; they only set the intervals.
    let options = FitOptions { tension_noise_draws: 12, seed, ..FitOptions::default() };
    let fit =
        identify(&record, &ArmParams::default(), &options).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
    assert_eq!(fit.parameters.len(), 6);
    for e in &fit.parameters {
        let param = FreeParam::parse(e.name).unwrap();
        let true_value = param.get(&truth);
        let error = e.estimate / true_value - 1.0;
        let tolerance = if param.is_static() { 0.01 } else { 0.03 };
        assert!(error.abs() < tolerance, "seed {seed}, n = {N}: {} off by {:.3} %", e.name, 100.0 * error);
        assert!(
            (e.ci95_low..=e.ci95_high).contains(&true_value),
            "seed {seed}, n = {N}: {} = {true_value} outside [{}, {}]",
            e.name,
            e.ci95_low,
            e.ci95_high
        );
        assert_eq!(param.get(&fit.fitted), e.estimate);
    }
    assert!(fit.residual_rms_rad.iter().all(|r| *r < 3.0 * fit.noise.angle_noise_rad));
    assert_eq!(fit.noise.counts_source, "inferred");
    assert!((fit.noise.counts_per_rev.unwrap() - 4096.0).abs() < 1e-6);
    assert!((fit.noise.tension_noise_n - 0.1).abs() < 0.02, "estimated from the rests");
    let back = ArmParams::from_toml(&fit.fitted.to_toml()).unwrap();
    assert_eq!(back, fit.fitted);
}

// Seeds 11 to 15 of the study (docs/identification.md), about 10 to 20 s each (the crate is built
// at opt-level 3).
#[test]
fn two_joints_seed_11() {
    recovers::<2>(11);
}

#[test]
fn two_joints_seed_12() {
    recovers::<2>(12);
}

#[test]
fn two_joints_seed_13() {
    recovers::<2>(13);
}

#[test]
fn two_joints_seed_14() {
    recovers::<2>(14);
}

#[test]
fn two_joints_seed_15() {
    recovers::<2>(15);
}

// The 2-X arm's default excitation on the 3-X arm (about 3 times the 2-X fit's time).
#[test]
fn three_joints_seed_13() {
    recovers::<3>(13);
}
