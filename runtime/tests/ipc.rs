//! Round trips through real iceoryx2 shared memory, with a unique run id per test.

use std::time::Duration;
use xneck_runtime::ipc::{RunNode, WaitReport, WaitStrategy, finish_run, leftover_files};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

fn unique_run(tag: &str) -> RunServices {
    RunServices::new(&format!("test-{tag}-{}", std::process::id())).unwrap()
}

fn echo_round_trips(strategy: WaitStrategy, tag: &str) {
    let run = unique_run(tag);
    let answerer_run = run.clone();
    let rounds = 200u64;
    let answerer = std::thread::spawn(move || {
        let node = RunNode::new(&answerer_run, "answerer").unwrap();
        let states = node.inlet::<JointState>(&answerer_run.joint_state(), CONTROL_BUFFER, strategy).unwrap();
        let commands = node.outlet::<TensionCommand>(&answerer_run.tension_command()).unwrap();
        let mut answered = 0;
        while answered < rounds {
            let Some(state) = states.receive_within(Duration::from_secs(5)).unwrap() else { break };
            let reply = TensionCommand {
                seq: answered,
                state_seq: state.seq,
                state_stamp_ns: state.publish_stamp_ns,
                publish_stamp_ns: 0,
                tension_n: [state.alpha_rad[0] * 2.0, state.alpha_rad[1] * 3.0],
                q_rad: 0.0,
                q_d_rad: 0.0,
                flags: 0,
                reserved: 0,
            };
            commands.send(reply).unwrap();
            answered += 1;
        }
        answered
    });
    {
        let node = RunNode::new(&run, "asker").unwrap();
        let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
        let commands =
            node.inlet::<TensionCommand>(&run.tension_command(), CONTROL_BUFFER, strategy).unwrap();
        // The answerer's ports may not exist yet: resend the first state until it answers.
        let mut seq = 0u64;
        let mut answered = 0u64;
        while answered < rounds {
            let alpha = [seq as f64, -(seq as f64)];
            states.send(JointState::new(seq, seq as f64 * 1e-3, &alpha, &[0.0, 0.0], [0.0, 0.0])).unwrap();
            let Some(reply) = commands.receive_within(Duration::from_millis(200)).unwrap() else {
                assert_eq!(answered, 0, "the answerer stopped answering after {answered} rounds");
                continue;
            };
            assert_eq!(reply.state_seq, seq, "reply answers another state");
            assert_eq!(reply.tension_n, [alpha[0] * 2.0, alpha[1] * 3.0]);
            answered += 1;
            seq += 1;
        }
        assert_eq!(answerer.join().unwrap(), rounds);
    }
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "files left behind");
    assert!(leftover_files(&run).is_empty(), "files left behind: {:?}", leftover_files(&run));
}

#[test]
fn event_round_trips_arrive_in_order_and_leave_no_files() {
    echo_round_trips(WaitStrategy::Event, "event");
}

#[test]
fn busy_poll_and_hybrid_round_trips_work_too() {
    echo_round_trips(WaitStrategy::BusyPoll, "busy");
    echo_round_trips(WaitStrategy::Hybrid, "hybrid");
}

#[test]
fn waiter_flag_and_predictive_round_trips_work_and_leave_no_files() {
    echo_round_trips(WaitStrategy::WaiterFlag, "flag");
    echo_round_trips(WaitStrategy::Predictive, "predict");
}

#[test]
fn auto_round_trips_work_and_leave_no_files() {
    echo_round_trips(WaitStrategy::Auto, "auto");
}

#[test]
fn futex_round_trips_work_and_leave_no_files() {
    echo_round_trips(WaitStrategy::Futex, "futex");
}

/// A futex reader is woken by the stream's futex word, not by the notify: its writer skips the
/// notify while it is the only reader, a reader of another strategy beside it still gets every
/// sample, and a sleeping futex reader wakes for a sample sent from another thread without a
/// wake-up lost.
#[test]
fn a_futex_reader_needs_no_notify_and_wakes_for_every_sample() {
    let run = unique_run("futex-wake");
    {
        let node = RunNode::new(&run, "one").unwrap();
        let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
        // Deeper than the samples sent: a reader descheduled on a busy machine loses none, so a
        // missing sample can only be the protocol's.
        let futex = node.inlet::<JointState>(&run.joint_state(), 1024, WaitStrategy::Futex).unwrap();
        let state = |seq| JointState::new(seq, 0.0, &[0.0], &[0.0], [0.0, 0.0]);
        states.send(state(0)).unwrap();
        assert_eq!(states.notifies_skipped(), 1, "the futex reader alone was notified");
        assert_eq!(futex.receive_within(Duration::from_millis(100)).unwrap().map(|s| s.seq), Some(0));
        assert!(futex.receive_within(Duration::from_millis(2)).unwrap().is_none());
        let writer_run = run.clone();
        let count = 300;
        let writer = std::thread::spawn(move || {
            let node = RunNode::new(&writer_run, "writer").unwrap();
            let states = node.outlet::<JointState>(&writer_run.joint_state()).unwrap();
            for seq in 1..=count {
                // Irregular gaps: the reader is asleep for some samples and not yet for others.
                if seq % 3 == 0 {
                    std::thread::sleep(Duration::from_micros(200));
                }
                states.send(JointState::new(seq, 0.0, &[0.0], &[0.0], [0.0; 2])).unwrap();
            }
        });
        for seq in 1..=count {
            let got = futex.receive_within(Duration::from_secs(5)).unwrap().map(|s| s.seq);
            assert_eq!(got, Some(seq), "the futex reader lost or reordered a sample");
        }
        writer.join().unwrap();
        let report = futex.wait_report();
        assert_eq!(report.strategy, WaitStrategy::Futex);
        assert_eq!(report.ready + report.spun + report.woken, count + 1);
        assert!(report.woken > 0, "never slept: {report:?}");
        assert_eq!(report.spun, 0, "a futex reader never spins");
        assert_eq!(futex.timed_out_with_sample(), 0, "a wake-up was lost");
        // An event reader beside it: notified, and both read the sample.
        let plain = node.inlet::<JointState>(&run.joint_state(), 64, WaitStrategy::Event).unwrap();
        let skipped = states.notifies_skipped();
        states.send(state(count + 1)).unwrap();
        assert_eq!(states.notifies_skipped(), skipped, "the event reader must be notified");
        assert_eq!(plain.receive_within(Duration::from_millis(100)).unwrap().map(|s| s.seq), Some(count + 1));
        assert_eq!(futex.receive_within(Duration::from_millis(100)).unwrap().map(|s| s.seq), Some(count + 1));
    }
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "files left behind");
}

/// Sends `count` states, sleeping `interval(i)` before the i-th; returns the notifies skipped.
fn auto_reader_of(
    tag: &str,
    count: u64,
    interval: impl Fn(u64) -> Duration + Send + 'static,
) -> (u64, WaitReport) {
    let run = unique_run(tag);
    let result = {
        let node = RunNode::new(&run, "auto").unwrap();
        // A deep buffer: a reader descheduled for a few periods on a busy machine loses nothing,
        // so a missing sample can only be the protocol's.
        let reader = node.inlet::<JointState>(&run.joint_state(), 64, WaitStrategy::Auto).unwrap();
        let writer_run = run.clone();
        let writer = std::thread::spawn(move || {
            let node = RunNode::new(&writer_run, "writer").unwrap();
            let states = node.outlet::<JointState>(&writer_run.joint_state()).unwrap();
            for seq in 0..count {
                std::thread::sleep(interval(seq));
                states.send(JointState::new(seq, 0.0, &[0.0], &[0.0], [0.0; 2])).unwrap();
            }
            states.notifies_skipped()
        });
        let mut received = 0;
        while received < count {
            let Some(state) = reader.receive_within(Duration::from_secs(5)).unwrap() else { break };
            assert_eq!(state.seq, received, "auto lost or reordered a sample");
            received += 1;
        }
        assert_eq!(received, count);
        assert_eq!(reader.timed_out_with_sample(), 0, "a wake-up was lost");
        (writer.join().unwrap(), reader.wait_report())
    };
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "files left behind");
    result
}

/// A periodic stream: the reader spins around the predicted samples, so the writer skips
/// notifies (how often depends on the machine's load: the verdict's arithmetic is a unit test
/// in `ipc.rs`); an irregular one (intervals 0.1–6.4 ms, a random power of two): the spin
/// catches too few, and the reader goes back to blocking as `event` does.
#[test]
fn auto_spins_for_a_periodic_stream_and_blocks_for_an_irregular_one() {
    let (skipped, report) = auto_reader_of("auto-periodic", 600, |_| Duration::from_millis(2));
    assert!(skipped > 0, "no notify was ever skipped: auto never caught a periodic sample spinning");
    assert!(report.spun > 0, "{report:?}");
    assert_eq!(report.ready + report.spun + report.woken, 600);
    let (_, report) = auto_reader_of("auto-irregular", 300, |seq| {
        // xorshift of the sequence number: deterministic, no pattern the prediction can follow.
        let mut x = seq.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        Duration::from_micros(100 << (x % 7))
    });
    assert!(report.auto_fallbacks > 0, "auto kept spinning on a stream it cannot predict: {report:?}");
}

/// The writer skips the notify exactly while its only reader is known to spin, and notifies
/// once the reader has announced that it blocks; a reader of another strategy is always notified.
#[test]
fn waiter_flag_skips_the_notify_only_while_every_reader_spins() {
    let run = unique_run("skip");
    {
        let node = RunNode::new(&run, "one").unwrap();
        let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
        let flagged =
            node.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::WaiterFlag).unwrap();
        let state = |seq| JointState::new(seq, 0.0, &[0.0], &[0.0], [0.0, 0.0]);
        // Registered as spinning at creation: no notify.
        states.send(state(0)).unwrap();
        assert_eq!(states.notifies_skipped(), 1);
        assert_eq!(flagged.try_receive().unwrap().map(|s| s.seq), Some(0));
        // Nothing comes: the reader spins, announces that it blocks, times out.
        assert!(flagged.receive_within(Duration::from_millis(2)).unwrap().is_none());
        states.send(state(1)).unwrap();
        assert_eq!(states.notifies_skipped(), 1, "a blocked reader must be notified");
        assert_eq!(flagged.receive_within(Duration::from_millis(100)).unwrap().map(|s| s.seq), Some(1));
        assert_eq!(flagged.timed_out_with_sample(), 0);
        // The blocked reader leaves; a new one registers as spinning: skipped again.
        drop(flagged);
        let spinning =
            node.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::WaiterFlag).unwrap();
        states.send(state(2)).unwrap();
        assert_eq!(states.notifies_skipped(), 2);
        assert_eq!(spinning.try_receive().unwrap().map(|s| s.seq), Some(2));
        // A reader that announces nothing (event strategy): every send notifies.
        let plain =
            node.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        states.send(state(3)).unwrap();
        assert_eq!(states.notifies_skipped(), 2);
        assert_eq!(plain.receive_within(Duration::from_millis(100)).unwrap().map(|s| s.seq), Some(3));
    }
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "files left behind");
}

#[test]
fn a_polled_reader_takes_every_sample_and_times_out_on_time() {
    let run = unique_run("polled");
    {
        let node = RunNode::new(&run, "polled").unwrap();
        let states = node.outlet::<JointState>(&run.joint_state()).unwrap();
        let reader =
            node.polled_inlet::<JointState>(&run.joint_state(), 16, Duration::from_millis(1)).unwrap();
        let start = std::time::Instant::now();
        assert_eq!(reader.receive_within(Duration::from_millis(20)).unwrap(), None);
        assert!(start.elapsed() >= Duration::from_millis(20), "gave up early: {:?}", start.elapsed());
        for seq in 0..5 {
            states.send(JointState::new(seq, 0.0, &[0.0], &[0.0], [0.0; 2])).unwrap();
        }
        let seqs: Vec<u64> = std::iter::from_fn(|| reader.receive_within(Duration::from_millis(50)).unwrap())
            .take(5)
            .map(|s| s.seq)
            .collect();
        assert_eq!(seqs, [0, 1, 2, 3, 4]);
    }
    finish_run(&run);
    assert!(leftover_files(&run).is_empty(), "files left behind: {:?}", leftover_files(&run));
}

#[test]
fn an_event_reader_times_out_within_a_period_not_a_kernel_tick() {
    // The listener's own timed wait rounds up to the scheduler tick (4 ms at HZ = 250); the
    // inlet's must end close to its time-out, or a plant waiting for an answer misses ticks.
    let run = unique_run("timeout");
    {
        let node = RunNode::new(&run, "timeout").unwrap();
        let _states = node.outlet::<JointState>(&run.joint_state()).unwrap();
        let reader = node.inlet::<JointState>(&run.joint_state(), 1, WaitStrategy::Event).unwrap();
        // The shortest of several waits: a shared machine may preempt any single one.
        let shortest = (0..20)
            .map(|_| {
                let start = std::time::Instant::now();
                assert_eq!(reader.receive_within(Duration::from_micros(200)).unwrap(), None);
                start.elapsed()
            })
            .min()
            .unwrap();
        assert!(shortest >= Duration::from_micros(200), "woke early: {shortest:?}");
        assert!(shortest < Duration::from_millis(2), "a 200 µs wait took {shortest:?}");
    }
    finish_run(&run);
    assert!(leftover_files(&run).is_empty(), "files left behind: {:?}", leftover_files(&run));
}
