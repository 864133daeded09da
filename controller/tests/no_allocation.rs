//! One control step allocates nothing: the counting global allocator of `allocation_counter` sees
//! zero allocations on this thread across many steps (the controller holds no lock either: it
//! owns all its state).

use allocation_counter::measure;
use xneck_common::reference::{Quintic, ReferenceProfile};
use xneck_common::{ArmParams, JointVector, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig};

fn steps_allocate<const N: usize>(output: &str) -> u64 {
    let config = ControllerConfig {
        output: output.parse().expect("a valid output"),
        // Low limit so that saturated steps and the anti-windup path are exercised too.
        f_max_n: 12.0,
        ..ControllerConfig::default()
    };
    let mut controller =
        ComputedTorque::<N>::new(TendonArm::new(ArmParams::default()).unwrap(), &config).unwrap();
    let reference = Quintic { from: 0.0, to: 0.5, start_s: 0.0, duration_s: 0.5 };
    let mut saturated = 0;
    let count = measure(|| {
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let alpha = JointVector::<N>::from_fn(|i, _| 0.2 * (t + i as f64).sin());
            let alpha_dot = JointVector::<N>::from_fn(|i, _| 0.2 * (t + i as f64).cos());
            let command = controller.step(&alpha, &alpha_dot, &reference.sample(t));
            saturated += usize::from(command.saturated());
        }
    })
    .count_total;
    assert!(saturated > 0, "the saturated path was not exercised");
    count
}

#[test]
fn control_step_allocates_nothing() {
    assert_eq!(steps_allocate::<1>("alpha1"), 0);
    assert_eq!(steps_allocate::<2>("alpha1"), 0);
    assert_eq!(steps_allocate::<2>("gamma"), 0);
    assert_eq!(steps_allocate::<6>("alpha6"), 0);
    assert_eq!(steps_allocate::<8>("gamma"), 0);
    // The counter does count: a Vec on this thread shows up.
    let mut len = 0;
    let counted = measure(|| len = std::hint::black_box(vec![1u8; 16]).len()).count_total;
    assert!(counted > 0 && len == 16);
}
