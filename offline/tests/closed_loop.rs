//! The paper's closed-loop experiments (Figs. 6–8, §6) on the simulated arm: which outputs the
//! computed-torque controller stabilises, and that this matches the zeros verdicts.

use xneck_common::analysis::{stability_table, tension_sweep};
use xneck_common::{ArmParams, Output, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_offline::closed_loop::{
    ClosedLoopRun, ClosedLoopSettings, RestToRest, StabilityCriterion, rest_to_rest,
};
use xneck_plant::arm::DEFAULT_STEP_S;

const TARGET_DEG: f64 = 10.0;

fn experiment() -> RestToRest {
    RestToRest {
        target_rad: TARGET_DEG.to_radians(),
        move_time_s: 1.0,
        settings: ClosedLoopSettings {
            duration_s: 5.0,
            plant_step_s: DEFAULT_STEP_S,
            criterion: StabilityCriterion::default(),
        },
    }
}

fn run<const N: usize>(output: &str, plant: ArmParams, model: ArmParams) -> ClosedLoopRun<N> {
    let config =
        ControllerConfig { output: output.parse().expect("a known output"), ..ControllerConfig::default() };
    let mut controller = ComputedTorque::new(TendonArm::<N>::new(model).unwrap(), &config).unwrap();
    rest_to_rest(TendonArm::<N>::new(plant).unwrap(), &mut controller, &experiment()).unwrap()
}

fn nominal<const N: usize>(output: &str) -> ClosedLoopRun<N> {
    run(output, ArmParams::default(), ArmParams::default())
}

/// Fig. 6: α₂ tracks its reference with tensions inside the limits; α₁, left free, settles.
#[test]
fn fig6_alpha2_tracks() {
    let r = nominal::<2>("alpha2");
    let s = &r.summary;
    assert!(s.stable, "{s:?}");
    assert!(!s.saturated, "{s:?}");
    assert!(s.max_error_rad.to_degrees() < 0.05, "max error {} deg", s.max_error_rad.to_degrees());
    assert!((s.final_alpha[1].to_degrees() - TARGET_DEG).abs() < 0.01, "{s:?}");
    assert!(s.tension_range_n[0] >= 10.0 - 1e-9 && s.tension_range_n[1] < 50.0, "{s:?}");
    // Every command keeps one tendon at the 10 N floor (minimum tension).
    assert!(r.samples.iter().all(|k| (k.tensions.min() - 10.0).abs() < 1e-9));
    // α₁ settles: at rest at the end.
    assert!(s.window_max_rate_rad_s.to_degrees() < 0.1, "{s:?}");
}

/// Fig. 7: α₁ first moves toward the target, then diverges the other way until the tensions
/// saturate; not stable.
#[test]
fn fig7_alpha1_diverges_until_saturation() {
    let r = nominal::<2>("alpha1");
    let s = &r.summary;
    assert!(!s.stable && s.saturated, "{s:?}");
    let first_saturation = s.first_saturation_s.unwrap();
    // Toward the target while the tensions are free: the right tendon pulls (α₁'s initial
    // acceleration is opposite to its static response) and α₁ follows the start of its reference;
    // the zero at ≈ +77 1/s makes the reversal come within about a tenth of a second.
    let before: Vec<_> = r.samples.iter().filter(|k| k.time_s < first_saturation).collect();
    let peak = before.iter().map(|k| k.q).fold(f64::MIN, f64::max);
    assert!(peak.to_degrees() > 0.02, "peak before saturation {} deg", peak.to_degrees());
    assert!(before.iter().all(|k| k.tensions[0] <= k.tensions[1] + 1e-9), "the right tendon pulls");
    let early = before.iter().find(|k| k.time_s >= 0.05).unwrap();
    assert!((early.reference.position - early.q).abs().to_degrees() < 0.01, "tracks at first");
    // ...then the other way, far past the start.
    let last = r.samples.last().unwrap();
    assert!(last.q.to_degrees() < -TARGET_DEG, "final alpha1 {} deg", last.q.to_degrees());
    assert!(s.saturated_in_window, "{s:?}");
    assert!(s.max_error_rad.to_degrees() > 2.0 * TARGET_DEG, "{s:?}");
}

/// Fig. 8: γ is stable.
#[test]
fn fig8_gamma_tracks() {
    let s = nominal::<2>("gamma").summary;
    assert!(s.stable && !s.saturated, "{s:?}");
    assert!(s.max_error_rad.to_degrees() < 0.05, "{s:?}");
    assert!((s.final_alpha.sum().to_degrees() - TARGET_DEG).abs() < 0.01, "{s:?}");
}

/// §6: for 2..6 joints only the last joint and γ are stable in closed loop, the same verdicts as
/// the zeros of `xneck stability` for every named output.
#[test]
fn closed_loop_verdicts_agree_with_zeros() {
    fn check<const N: usize>() {
        let arm = TendonArm::<N>::new(ArmParams::default()).unwrap();
        let table = stability_table(&arm, &tension_sweep(50)).unwrap();
        for (row, output) in table.iter().zip(Output::all_named(N)) {
            let s = nominal::<N>(&output.to_string()).summary;
            assert_eq!(s.stable, row.minimum_phase, "{N} joints, {output}: {s:?} vs {row:?}");
            let expected = output == Output::Joint(N) || output == Output::Gamma;
            assert_eq!(s.stable, expected, "{N} joints, {output}: {s:?}");
        }
    }
    check::<2>();
    check::<3>();
    check::<4>();
    check::<5>();
    check::<6>();
}

/// The controller's model off by `scale` in the masses, the spring stiffness, or both.
fn model_errors(scale: f64) -> [ArmParams; 3] {
    let nominal = ArmParams::default();
    let masses = ArmParams {
        top_bar_mass_kg: nominal.top_bar_mass_kg * scale,
        diagonal_mass_kg: nominal.diagonal_mass_kg * scale,
        ..nominal
    };
    let stiffness =
        ArmParams { spring_stiffness_n_per_m: nominal.spring_stiffness_n_per_m * scale, ..nominal };
    let both = ArmParams { spring_stiffness_n_per_m: stiffness.spring_stiffness_n_per_m, ..masses };
    [masses, stiffness, both]
}

/// The controller's model off by ±10 % in the masses and/or the spring stiffness: on the 2-X arm
/// the stable outputs stay stable (the integral removes the steady error of a wrong stiffness)
/// and α₁ stays unstable.
#[test]
fn model_error_keeps_the_verdicts_2x() {
    for model in [0.9, 1.1].into_iter().flat_map(model_errors) {
        for (output, stable) in [("alpha1", false), ("alpha2", true), ("gamma", true)] {
            let s = run::<2>(output, ArmParams::default(), model).summary;
            assert_eq!(s.stable, stable, "{output}, model {model:?}: {s:?}");
        }
    }
}

/// The same for 3..6 joints, on the stable outputs (the last joint and γ) with masses and
/// stiffness both off by ±10 %.
#[test]
fn model_error_keeps_the_stable_outputs_stable() {
    fn check<const N: usize>() {
        for scale in [0.9, 1.1] {
            let model = model_errors(scale)[2];
            for output in [Output::Joint(N), Output::Gamma] {
                let s = run::<N>(&output.to_string(), ArmParams::default(), model).summary;
                assert!(s.stable, "{N} joints, {output}, scale {scale}: {s:?}");
            }
        }
    }
    check::<3>();
    check::<4>();
    check::<5>();
    check::<6>();
}
