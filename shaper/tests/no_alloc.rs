//! `Shaper::update` never allocates: not per sample, not when it plans a new move.
// A counting global allocator needs `unsafe impl GlobalAlloc`; it only forwards to the system allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use xneck_shaper::{
    ModeEstimate, Shaper, ShaperInput, ShaperKind, ShaperOutput, ShaperSetup, Shaping, Status,
};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: forwards the caller's layout unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_does_not_allocate() {
    let mut shaper = Shaper::<3>::new(ShaperSetup::default()).unwrap();
    let mut out = ShaperOutput::default();
    let mut input = ShaperInput {
        current_position: [0.0; 3],
        target_position: [0.2, 0.5, 0.3],
        max_velocity: 0.5,
        max_acceleration: 1.2,
        shaping: Shaping {
            kind: ShaperKind::Ma,
            mode: ModeEstimate::default(),
            second_mode: Some(ModeEstimate { freq_hz: 3.1, damping: 0.01 }),
            ..Shaping::default()
        },
    };
    // The counter does see allocations.
    let probe = ALLOCATIONS.load(Ordering::SeqCst);
    std::hint::black_box(Vec::<u8>::with_capacity(8));
    assert!(ALLOCATIONS.load(Ordering::SeqCst) > probe);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let mut samples = 0;
    for kind in [ShaperKind::Ma, ShaperKind::Ei3, ShaperKind::Zv, ShaperKind::None] {
        input.shaping.kind = kind;
        while shaper.update(&input, &mut out).unwrap() == Status::Working {
            samples += 1;
        }
        input.current_position = out.new_position;
        input.target_position = input.target_position.map(|x| -x);
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(samples > 1000);
    assert_eq!(after - before, 0, "update allocated {} times in {samples} samples", after - before);
}
