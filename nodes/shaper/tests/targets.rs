//! Targets from outside (`run_with_targets`, the `target` stream that `xneck-ros2`'s
//! `/xneck/target` writes) on a thread over real shared memory: targets sent during the first
//! move wait for it to end, the newest in-range one wins, the ones out of the shaper's limits
//! (1000°, NaN) are refused and counted and never show in a reference; then the next move runs
//! from where the reference rests, sample for sample the in-process reference of that move.

use std::sync::mpsc;
use std::time::{Duration, Instant};
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, Reference, Target};
use xneck_runtime::services::{REFERENCE_BUFFER, RunServices, TARGET_BUFFER};
use xneck_shaper::reference::{Profile, ReferenceConfig, ReferenceTrack};
use xneck_shaper_node::reference::{ShaperPorts, ShaperProcessConfig, ShaperReport, run_with_targets};

/// The whole test gives up after this (the machine is shared with other builds).
const LIMIT: Duration = Duration::from_secs(60);
const STATE_BUFFER: usize = 16;
const FIRST_DEG: f64 = 4.0;
const NEXT_DEG: f64 = 20.0;

fn unique_run() -> RunServices {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    RunServices::new(&format!("shaper-targets-{}-{nanos}", std::process::id())).unwrap()
}

fn spawn_shaper(run: &RunServices, config: &ShaperProcessConfig) -> std::thread::JoinHandle<ShaperReport> {
    let (run, config) = (run.clone(), config.clone());
    let (ready_tx, ready_rx) = mpsc::channel();
    let handle = std::thread::spawn(move || {
        let node = RunNode::new(&run, "shaper").unwrap();
        let ports = ShaperPorts {
            states: node.inlet(&run.joint_state(), STATE_BUFFER, WaitStrategy::Event).unwrap(),
            references: node.outlet(&run.reference()).unwrap(),
        };
        let targets =
            node.polled_inlet::<Target>(&run.target(), TARGET_BUFFER, Duration::from_millis(1)).unwrap();
        ready_tx.send(()).unwrap();
        let give_up = Instant::now() + LIMIT;
        run_with_targets(&config, None, &ports, Some(&targets), Duration::from_millis(300), || {
            Instant::now() > give_up
        })
        .unwrap()
    });
    ready_rx.recv_timeout(LIMIT).expect("shaper ports ready");
    handle
}

#[test]
fn a_target_in_range_moves_the_reference_after_the_move_under_way_and_one_out_of_range_is_refused() {
    let config = ShaperProcessConfig {
        lead: 8,
        reference: ReferenceConfig {
            profile: Profile::JerkLimited,
            target_deg: FIRST_DEG,
            max_velocity_deg_s: 100.0,
            max_acceleration_deg_s2: 5000.0,
            jerk_time_s: 0.01,
            ..ReferenceConfig::default()
        },
        ..ShaperProcessConfig::default()
    };
    let period = 1.0 / config.rate_hz;
    let mut first = ReferenceTrack::new(&config.reference, 0.0, period).unwrap();
    // The next move starts on the first sample at or after the first one's settle time.
    let start = (0u64..).find(|i| *i as f64 * period >= first.settle_time_s()).unwrap();
    let next_config = ReferenceConfig { target_deg: NEXT_DEG, ..config.reference };
    let states_to_send = start + 400;

    let run = unique_run();
    let node = RunNode::new(&run, "harness").unwrap();
    let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
    let targets = node.outlet::<Target>(&run.target()).unwrap();
    let references =
        node.inlet::<Reference>(&run.reference(), REFERENCE_BUFFER, WaitStrategy::Event).unwrap();
    let shaper = spawn_shaper(&run, &config);

    let mut q_d = Vec::new();
    for seq in 0..states_to_send {
        if seq == 5 {
            // During the first move: 15° is replaced by 20° before the move ends; 1000° and NaN
            // break `target_deg`'s rule.
            for (i, target_deg) in [15.0, 1000.0, f64::NAN, NEXT_DEG].into_iter().enumerate() {
                targets.send(Target { seq: i as u64, publish_stamp_ns: 0, target_deg }).unwrap();
            }
        }
        states
            .send(JointState::new(seq, seq as f64 * period, &[0.0, 0.0], &[0.0, 0.0], [10.0, 10.0]))
            .unwrap();
        while (q_d.len() as u64) <= seq + config.lead {
            let r = references
                .receive_within(LIMIT)
                .unwrap()
                .unwrap_or_else(|| panic!("no reference {} after state {seq}", q_d.len()));
            assert_eq!(r.seq, q_d.len() as u64);
            q_d.push(r.q_d);
        }
    }
    let report = shaper.join().unwrap();
    assert_eq!((report.targets_applied, report.targets_refused), (1, 2), "{report:?}");

    for (i, q) in q_d.iter().enumerate().take(start as usize) {
        let want = first.next_sample().unwrap().position;
        assert_eq!(q.to_bits(), want.to_bits(), "sample {i} of the first move");
    }
    let from = q_d[start as usize - 1];
    assert!((from - FIRST_DEG.to_radians()).abs() < 1e-12, "the first move rests at {from} rad");
    let mut next = ReferenceTrack::new(&next_config, from, period).unwrap();
    let next_settle = next.settle_time_s();
    assert!(((q_d.len() as u64 - start) as f64 * period) > next_settle, "the test ends before the next move");
    for (k, q) in q_d.iter().enumerate().skip(start as usize) {
        let want = next.next_sample().unwrap().position;
        assert_eq!(q.to_bits(), want.to_bits(), "sample {k} ({} of the next move)", k as u64 - start);
    }
    assert_eq!(
        q_d.last().unwrap().to_bits(),
        NEXT_DEG.to_radians().to_bits(),
        "the next move ends on its target"
    );
    assert!(q_d.iter().all(|q| *q <= NEXT_DEG.to_radians()), "no reference beyond the target in range");
    assert_eq!(report.settle_time_s, Some(start as f64 * period + next_settle));
    drop((states, targets, references, node));
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
}
