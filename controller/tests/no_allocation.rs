//! One control step allocates nothing: a counting global allocator sees zero allocations on this
//! thread across many steps (the controller holds no lock either: it owns all its state).
#![allow(unsafe_code)] // GlobalAlloc is an unsafe trait; this one only counts and forwards.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use xneck_common::reference::{Quintic, ReferenceProfile};
use xneck_common::{ArmParams, JointVector, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig};

struct Counting;

thread_local! {
    // Const-initialised and without destructor: touching it never allocates.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards every call unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

fn steps_allocate<const N: usize>(output: &str) -> usize {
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
    let before = allocations();
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        let alpha = JointVector::<N>::from_fn(|i, _| 0.2 * (t + i as f64).sin());
        let alpha_dot = JointVector::<N>::from_fn(|i, _| 0.2 * (t + i as f64).cos());
        let command = controller.step(&alpha, &alpha_dot, &reference.sample(t));
        saturated += usize::from(command.saturated());
    }
    let count = allocations() - before;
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
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before && v.len() == 16);
}
