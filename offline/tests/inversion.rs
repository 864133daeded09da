//! Stable inversion with preview against the paper's direct computed-torque control of α1, on
//! the default calibrated arm (control at 1 kHz, tensions in [10, 50] N).

use xneck_common::{ArmParams, Output, TendonArm};
use xneck_offline::inversion::{InversionExperiment, InversionRuns, Via, default_controller, simulate};
use xneck_plant::arm::DEFAULT_STEP_S;

fn experiment(target: Output, target_deg: f64, move_time_s: f64, preview_s: f64) -> InversionExperiment {
    InversionExperiment {
        target,
        via: Via::Auto,
        target_rad: target_deg.to_radians(),
        move_time_s,
        preview_s,
        duration_s: 3.0,
        plant_step_s: DEFAULT_STEP_S,
        outer_ki_per_s: 6.0,
        controller: default_controller(),
    }
}

fn run<const N: usize>(e: &InversionExperiment) -> InversionRuns<N> {
    let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
    let runs = simulate(&arm, &arm, e).unwrap();
    eprintln!("{:#?}\n{:#?}\n{:#?}", runs.filter, runs.inversion.1, runs.direct.1);
    runs
}

/// n = 2, α1 from rest to +5° in 0.5 s with 0.15 s of preview.
#[test]
fn alpha1_follows_a_five_degree_move_within_five_hundredths_of_a_degree() {
    let runs = run::<2>(&experiment(Output::Joint(1), 5.0, 0.5, 0.15));
    let s = &runs.inversion.1;
    assert!(s.stable && !s.saturated, "{s:?}");
    assert!(s.max_error_deg <= 0.05, "{s:?}");
    assert!(s.tension_min_n >= 10.0 - 1e-9 && s.tension_max_n <= 50.0 + 1e-9);
    // The direct control of α1 on the same move clips, and does not settle.
    let d = &runs.direct.1;
    assert!(d.saturated && !d.stable, "{d:?}");
}
