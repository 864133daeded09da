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
    assert!(s.max_error_deg <= 0.05 && s.wrong_way_deg <= 0.02, "{s:?}");
    assert!(s.settle_time_s.is_some_and(|t| t <= 0.6), "{s:?}");
    assert!(s.tension_min_n >= 10.0 - 1e-9 && s.tension_max_n <= 50.0 + 1e-9);
    // The direct control of α1 on the same move clips, and does not settle.
    let d = &runs.direct.1;
    assert!(d.first_saturation_s.is_some_and(|t| t <= 0.2) && !d.stable, "{d:?}");
}

/// n = 3: α1 (preview 0.3 s: its slowest right-half-plane zero is near 20 /s) and α2, each to
/// 5° in 0.5 s.
#[test]
fn alpha1_and_alpha2_of_three_joints_follow_within_five_hundredths_of_a_degree() {
    for joint in [1, 2] {
        let runs = run::<3>(&experiment(Output::Joint(joint), 5.0, 0.5, 0.3));
        let s = &runs.inversion.1;
        assert!(s.stable && !s.saturated && s.max_error_deg <= 0.05, "alpha{joint}: {s:?}");
        assert!(runs.direct.1.saturated && !runs.direct.1.stable, "alpha{joint}: {:?}", runs.direct.1);
    }
}

/// The controller's model wrong (pulley radius 5 mm, springs +10 %, friction +50 %, masses
/// +10 %): the map is wrong too, the error during the move grows, and the outer integral brings
/// α1 back within 0.05° of its target by 2 s, without clipping.
#[test]
fn with_a_wrong_model_the_outer_integral_removes_the_steady_error() {
    let plant = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let defaults = ArmParams::default();
    let model = TendonArm::<2>::new(ArmParams {
        pulley_radius_m: 0.005,
        spring_stiffness_n_per_m: 1.1 * defaults.spring_stiffness_n_per_m,
        pivot_friction_nm_s_per_rad: 1.5 * defaults.pivot_friction_nm_s_per_rad,
        top_bar_mass_kg: 1.1 * defaults.top_bar_mass_kg,
        diagonal_mass_kg: 1.1 * defaults.diagonal_mass_kg,
        ..defaults
    })
    .unwrap();
    let e = experiment(Output::Joint(1), 5.0, 0.5, 0.15);
    let with = simulate(&plant, &model, &e).unwrap().inversion.1;
    assert!(with.stable && !with.saturated, "{with:?}");
    assert!(with.within_tolerance_s.is_some_and(|t| t <= 2.0), "{with:?}");
    // Without the integral the wrong static gain stays.
    let without =
        simulate(&plant, &model, &InversionExperiment { outer_ki_per_s: 0.0, ..e }).unwrap().inversion.1;
    assert!(without.final_error_deg > 0.05, "{without:?}");
}
