//! Cost of one shaped sample: a 1-D joint reference and a 3-D tool position, for the moving average
//! and the longest impulse shaper. Run: `cargo bench -p xneck-shaper --bench shaper`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use xneck_shaper::{Shaper, ShaperInput, ShaperKind, ShaperOutput, ShaperSetup, Shaping, Status};

fn bench_axis<const N: usize>(c: &mut Criterion, kind: ShaperKind) {
    let mut shaper = Shaper::<N>::new(ShaperSetup::default()).unwrap();
    let mut out = ShaperOutput::default();
    let mut input = ShaperInput {
        current_position: [0.0; N],
        target_position: [0.6; N],
        max_velocity: 0.5,
        max_acceleration: 1.2,
        shaping: Shaping { kind, ..Shaping::default() },
    };
    c.bench_function(&format!("update/{}d/{kind}", N), |b| {
        b.iter(|| {
            if shaper.update(black_box(&input), &mut out).unwrap() == Status::Finished {
                // Move back: the next call plans a new move (planning cost is included, amortised).
                input.current_position = out.new_position;
                input.target_position = input.target_position.map(|x| 0.6 - x);
            }
            black_box(&out);
        })
    });
}

fn benches(c: &mut Criterion) {
    for kind in [ShaperKind::Ma, ShaperKind::Ei3, ShaperKind::None] {
        bench_axis::<1>(c, kind);
        bench_axis::<3>(c, kind);
    }
}

criterion_group!(shaper_benches, benches);
criterion_main!(shaper_benches);
