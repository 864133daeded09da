//! The shaper's look at the target stream, once per state on the real-time path, allocates
//! nothing: the inlet the shaper opens (`RunServices::target`, polled, `TARGET_BUFFER`), fed by
//! the outlet `xneck-ros2` opens, over a run's iceoryx2 services. Counted on this thread by the
//! counting global allocator of `allocation_counter`, with no target waiting (every cycle of a
//! run) and while targets are read (the sample is a `Copy` of 24 bytes). The shaper's check of a
//! target (`check_target`) is allocation-free by construction (its refusal carries the shaper
//! library's error, no string); only an applied target plans a new move, once per target.

use allocation_counter::measure;
use std::time::Duration;
use xneck_runtime::ipc::{RunNode, finish_run};
use xneck_runtime::messages::Target;
use xneck_runtime::services::{RunServices, TARGET_BUFFER};

#[test]
fn polling_the_target_stream_allocates_nothing() {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    let run = RunServices::new(&format!("g-target-{}-{nanos}", std::process::id())).unwrap();
    {
        let shaper = RunNode::new(&run, "shaper").unwrap();
        let export = RunNode::new(&run, "ros2").unwrap();
        let targets =
            shaper.polled_inlet::<Target>(&run.target(), TARGET_BUFFER, Duration::from_millis(1)).unwrap();
        let outlet = export.outlet::<Target>(&run.target()).unwrap();
        // Connections are made on the first looks (and may allocate there), not after.
        for _ in 0..10 {
            assert_eq!(targets.try_receive().unwrap(), None);
        }
        let probe = measure(|| drop(std::hint::black_box(Vec::<u8>::with_capacity(8))));
        assert!(probe.count_total > 0, "the counter sees allocations");

        let mut empty = 0;
        let idle = measure(|| {
            for _ in 0..10_000 {
                empty += usize::from(targets.try_receive().unwrap().is_none());
            }
        });
        assert_eq!(empty, 10_000);
        assert_eq!(
            idle.count_total, 0,
            "10 000 looks at an empty target stream allocated {} times",
            idle.count_total
        );

        for seq in 0..4 {
            outlet.send(Target { seq, publish_stamp_ns: 0, target_deg: 5.0 * seq as f64 }).unwrap();
        }
        let mut read = Vec::with_capacity(8);
        let reading = measure(|| {
            while let Some(target) = targets.try_receive().unwrap() {
                read.push(target.target_deg);
            }
        });
        assert_eq!(read, [0.0, 5.0, 10.0, 15.0]);
        assert_eq!(reading.count_total, 0, "reading 4 targets allocated {} times", reading.count_total);
    }
    finish_run(&run);
}
