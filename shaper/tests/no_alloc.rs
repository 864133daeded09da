//! `Shaper::update` never allocates: not per sample, not when it plans a new move.
//! Counted on this thread by the counting global allocator of `allocation_counter`.

use allocation_counter::measure;
use xneck_shaper::{
    ModeEstimate, Shaper, ShaperInput, ShaperKind, ShaperOutput, ShaperSetup, Shaping, Status,
};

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
    let probe = measure(|| drop(std::hint::black_box(Vec::<u8>::with_capacity(8))));
    assert!(probe.count_total > 0);
    let mut samples = 0;
    let count = measure(|| {
        for kind in [ShaperKind::Ma, ShaperKind::Ei3, ShaperKind::Zv, ShaperKind::None] {
            input.shaping.kind = kind;
            while shaper.update(&input, &mut out).unwrap() == Status::Working {
                samples += 1;
            }
            input.current_position = out.new_position;
            input.target_position = input.target_position.map(|x| -x);
        }
    })
    .count_total;
    assert!(samples > 1000);
    assert_eq!(count, 0, "update allocated {count} times in {samples} samples");
}
