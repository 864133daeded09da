//! The shaper's process loop (`xneck_shaper_node::reference::run`) on a thread over real shared memory,
//! fed states by this test: on state k it publishes every reference sample up to k + lead, no
//! further, each with the value of the in-process reference (`xneck_shaper::reference`) for its
//! index, whatever the later states say and whichever states were skipped. With targets from
//! outside (`run_with_targets`, the `target` stream that `xneck-ros2`'s `/xneck/target` writes):
//! targets sent during the first move wait for it to end, the newest in-range one wins, the ones
//! out of the shaper's limits (1000°, NaN) are refused and counted and never show in a
//! reference; then the next move runs from where the reference rests, sample for sample the
//! in-process reference of that move.

use std::sync::mpsc;
use std::time::{Duration, Instant};
use xneck_common::reference::ReferenceProfile as _;
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, REFERENCE_FINISHED, Reference, Target};
use xneck_runtime::services::{REFERENCE_BUFFER, RunServices, TARGET_BUFFER};
use xneck_shaper::reference::{Profile, ReferenceConfig, ReferenceTrack, SampledReference};
use xneck_shaper_node::reference::{ShaperPorts, ShaperProcessConfig, ShaperReport, run_with_targets};

/// The whole test gives up after this (the machine is shared with other builds).
const LIMIT: Duration = Duration::from_secs(60);
/// The shaper's state buffer: deep, so that states this test sends back to back all reach it
/// (the runs' buffer of 1 keeps only the newest).
const STATE_BUFFER: usize = 16;
/// α₂ of the first state: where the move starts.
const START_RAD: f64 = 0.05;

fn unique_run(tag: &str) -> RunServices {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    RunServices::new(&format!("shaper-{tag}-{}-{nanos}", std::process::id())).unwrap()
}

/// The shaper loop on a thread, reading the run's target stream too if `targets`; returns once
/// its ports exist (a state sent before would be lost).
fn spawn_shaper(
    run: &RunServices,
    config: &ShaperProcessConfig,
    targets: bool,
) -> std::thread::JoinHandle<ShaperReport> {
    let (run, config) = (run.clone(), config.clone());
    let (ready_tx, ready_rx) = mpsc::channel();
    let handle = std::thread::spawn(move || {
        let node = RunNode::new(&run, "shaper").unwrap();
        let ports = ShaperPorts {
            states: node.inlet(&run.joint_state(), STATE_BUFFER, WaitStrategy::Event).unwrap(),
            references: node.outlet(&run.reference()).unwrap(),
        };
        let targets = targets.then(|| {
            node.polled_inlet::<Target>(&run.target(), TARGET_BUFFER, Duration::from_millis(1)).unwrap()
        });
        ready_tx.send(()).unwrap();
        let give_up = Instant::now() + LIMIT;
        run_with_targets(&config, None, &ports, targets.as_ref(), Duration::from_millis(300), || {
            Instant::now() > give_up
        })
        .unwrap()
    });
    ready_rx.recv_timeout(LIMIT).expect("shaper ports ready");
    handle
}

fn state(seq: u64, alpha: [f64; 2]) -> JointState {
    JointState::new(seq, seq as f64 * 1e-3, &alpha, &[0.0, 0.0], [10.0, 10.0])
}

/// Feeds `seqs` (in this order; repeats, gaps and older numbers allowed) to the shaper and checks
/// every reference it publishes against the in-process reference of `config`.
fn check_references(tag: &str, config: &ShaperProcessConfig, seqs: &[u64]) {
    let run = unique_run(tag);
    let period = 1.0 / config.rate_hz;
    let newest = *seqs.iter().max().unwrap();
    let last = newest + config.lead;
    let expected = SampledReference::record(
        ReferenceTrack::new(&config.reference, START_RAD, period).unwrap(),
        last as f64 * period,
    )
    .unwrap();
    let node = RunNode::new(&run, "harness").unwrap();
    let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
    let references =
        node.inlet::<Reference>(&run.reference(), REFERENCE_BUFFER, WaitStrategy::Event).unwrap();
    let shaper = spawn_shaper(&run, config, false);

    let mut received = 0u64;
    let mut highest = None::<u64>;
    for (i, &seq) in seqs.iter().enumerate() {
        // The move is planned from the first state only: later angles must change nothing.
        let alpha = if i == 0 { [0.02, START_RAD] } else { [0.3, -0.2 - seq as f64 * 1e-3] };
        states.send(state(seq, alpha)).unwrap();
        if highest.is_some_and(|h| seq <= h) {
            continue; // Nothing new is due; a sample sent anyway shows up as out of order below.
        }
        highest = Some(seq);
        while received <= seq + config.lead {
            let r = references
                .receive_within(LIMIT)
                .unwrap()
                .unwrap_or_else(|| panic!("no reference {received} after state {seq}"));
            assert_eq!(r.seq, received, "after state {seq}");
            let time_s = r.seq as f64 * period;
            assert_eq!(r.time_s.to_bits(), time_s.to_bits(), "reference {}: time", r.seq);
            let want = expected.sample(time_s);
            let got = [r.q_d, r.q_d_dot, r.q_d_dd].map(f64::to_bits);
            let want_bits = [want.position, want.velocity, want.acceleration].map(f64::to_bits);
            assert_eq!(got, want_bits, "reference {}: (q_d, q̇_d, q̈_d) vs the in-process one {want:?}", r.seq);
            let finished = time_s >= expected.settle_time_s();
            assert_eq!(r.flags & REFERENCE_FINISHED != 0, finished, "reference {}: finished flag", r.seq);
            received += 1;
        }
    }
    let report = shaper.join().unwrap();
    assert!(
        references.try_receive().unwrap().is_none(),
        "a reference past {last} (newest state {newest} + lead {})",
        config.lead
    );
    assert_eq!(received, last + 1);
    assert_eq!(report.references_published, last + 1, "{report:?}");
    assert_eq!(report.states_seen, seqs.len() as u64, "{report:?}");
    assert_eq!(report.states_rejected, 0, "{report:?}");
    assert_eq!(report.settle_time_s, Some(expected.settle_time_s()));
    assert!(expected.sample(last as f64 * period).position != START_RAD, "the reference did not move");
    drop((states, references, node));
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
}

#[test]
fn jerk_limited_references_run_lead_samples_ahead_of_every_state() {
    // A short move (settles after about 40 samples), so the run sees the finished flag turn on.
    let config = ShaperProcessConfig {
        lead: 8,
        reference: ReferenceConfig {
            profile: Profile::JerkLimited,
            target_deg: 4.0,
            max_velocity_deg_s: 100.0,
            max_acceleration_deg_s2: 5000.0,
            jerk_time_s: 0.01,
            ..ReferenceConfig::default()
        },
        ..ShaperProcessConfig::default()
    };
    let seqs: Vec<u64> = (0..60).collect();
    check_references("jerk", &config, &seqs);
}

#[test]
fn quintic_references_follow_the_newest_state_through_gaps_and_repeats() {
    // A real-time plant's states may come late, twice, or not at all (the shaper's buffer keeps
    // the newest one): the references still run `lead` ahead of the newest state.
    let config = ShaperProcessConfig {
        lead: 5,
        reference: ReferenceConfig {
            profile: Profile::Quintic,
            target_deg: 1.0,
            move_time_s: 0.02,
            ..ReferenceConfig::default()
        },
        ..ShaperProcessConfig::default()
    };
    let mut seqs: Vec<u64> = vec![0, 1, 1, 4, 2, 5, 13, 14, 30];
    seqs.extend(31..40);
    check_references("quintic", &config, &seqs);
}

#[test]
fn a_state_without_a_finite_output_plans_nothing() {
    let run = unique_run("nan");
    let config = ShaperProcessConfig::default();
    let node = RunNode::new(&run, "harness").unwrap();
    let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
    let references =
        node.inlet::<Reference>(&run.reference(), REFERENCE_BUFFER, WaitStrategy::Event).unwrap();
    let shaper = spawn_shaper(&run, &config, false);
    states.send(state(0, [0.0, f64::NAN])).unwrap();
    // The next good state plans the move from its own angle: reference 0 starts there.
    states.send(state(1, [0.0, START_RAD])).unwrap();
    let first = references.receive_within(LIMIT).unwrap().expect("reference 0");
    assert_eq!((first.seq, first.q_d), (0, START_RAD));
    let report = shaper.join().unwrap();
    assert_eq!((report.states_rejected, report.states_seen), (1, 1), "{report:?}");
    assert_eq!(report.references_published, 1 + 1 + config.lead, "{report:?}");
    drop((states, references, node));
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
}

/// The first move's target and the one sent from outside during it.
const FIRST_DEG: f64 = 4.0;
const NEXT_DEG: f64 = 20.0;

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

    let run = unique_run("targets");
    let node = RunNode::new(&run, "harness").unwrap();
    let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
    let targets = node.outlet::<Target>(&run.target()).unwrap();
    let references =
        node.inlet::<Reference>(&run.reference(), REFERENCE_BUFFER, WaitStrategy::Event).unwrap();
    let shaper = spawn_shaper(&run, &config, true);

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
