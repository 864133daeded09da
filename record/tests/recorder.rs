//! The recorder against real iceoryx2 publishers: known sequences in, CSV/MCAP/summary out.
//! A unique run id per test; after each, the run leaves no shared-memory or node files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use xneck_record::{RecordSummary, Recorder, RecorderConfig, RecorderThread};
use xneck_runtime::ipc::{Outlet, RunNode, finish_run};
use xneck_runtime::messages::{
    FlexibleLoadState, JointState, Reference, STATE_HELD_COMMAND, TensionCommand, ToolPoseCommand,
};
use xneck_runtime::services::RunServices;

fn unique_run(tag: &str) -> (RunServices, PathBuf) {
    let run = RunServices::new(&format!("rec-{tag}-{}", std::process::id())).unwrap();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(run.run_id());
    let _ = std::fs::remove_dir_all(&dir);
    (run, dir)
}

fn assert_no_leftovers(run: &RunServices) {
    assert_eq!(finish_run(run), Vec::<PathBuf>::new(), "files left behind");
}

/// Synthetic plant stamps: 1 ms ticks alternately 2 µs late and early (nominal 1 ms period).
fn state(seq: u64) -> JointState {
    let mut s =
        JointState::new(seq, seq as f64 * 1e-3, &[0.01 * seq as f64, -0.02], &[0.5, 0.25], [20.0, 10.0]);
    s.publish_stamp_ns = 1_000_000 + seq * 1_000_000 + (seq % 2) * 2_000;
    s.flags = if seq.is_multiple_of(100) { STATE_HELD_COMMAND } else { 0 };
    s
}

/// The controller answers state `seq` after 1..=10 µs.
fn command(seq: u64) -> TensionCommand {
    let answered = state(seq);
    TensionCommand {
        seq,
        state_seq: seq,
        state_stamp_ns: answered.publish_stamp_ns,
        publish_stamp_ns: answered.publish_stamp_ns + (seq % 10 + 1) * 1_000,
        tension_n: [15.0, 12.0],
        q_rad: 0.1,
        q_d_rad: 0.2,
        flags: 0,
        reserved: 0,
    }
}

fn reference(seq: u64) -> Reference {
    Reference {
        seq,
        time_s: seq as f64,
        publish_stamp_ns: 0,
        q_d: 0.1,
        q_d_dot: 0.0,
        q_d_dd: 0.0,
        y_d: 0.1,
        flags: 0,
        reserved: 0,
    }
}

fn tool_pose(seq: u64) -> ToolPoseCommand {
    ToolPoseCommand { seq, time_s: seq as f64, position_m: [0.1, 0.2, 0.3], orientation_rad: [0.0; 3] }
}

fn flexible_state(seq: u64) -> FlexibleLoadState {
    FlexibleLoadState {
        seq,
        sim_time_s: seq as f64,
        publish_stamp_ns: 1_000 + seq,
        tool_position_m: [0.0; 3],
        tool_orientation_rad: [0.0; 3],
        tip_position_m: [0.0; 3],
        deflection_m: [1e-3, 2e-3],
    }
}

/// Polls until `expected` samples were recorded (bounded: a lost sample fails, not hangs).
fn poll_until(recorder: &mut Recorder, expected: u64) {
    let give_up = Instant::now() + Duration::from_secs(10);
    let mut recorded = 0;
    while recorded < expected && Instant::now() < give_up {
        recorded += recorder.poll().unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(recorded, expected, "samples recorded");
}

fn send_all<T: std::fmt::Debug + Copy + iceoryx2::prelude::ZeroCopySend>(
    outlet: &Outlet<T>,
    seqs: impl IntoIterator<Item = u64>,
    make: fn(u64) -> T,
) {
    seqs.into_iter().for_each(|seq| outlet.send(make(seq)).unwrap());
}

fn csv_rows(path: &Path) -> (Vec<String>, usize) {
    let mut reader = csv::Reader::from_path(path).unwrap();
    let header = reader.headers().unwrap().iter().map(String::from).collect();
    let rows = reader.records().inspect(|r| assert!(r.is_ok(), "{r:?}")).count();
    (header, rows)
}

fn close(actual: f64, expected: f64) -> bool {
    (actual - expected).abs() <= expected * 1e-3 + 1e-9
}

#[test]
fn every_stream_reaches_csv_mcap_plots_and_summary() {
    let (run, dir) = unique_run("all");
    let config = RecorderConfig { nominal_period: Some(Duration::from_millis(1)), ..Default::default() };
    let mut recorder = Recorder::new(&run, &dir, config).unwrap();
    let counts = [
        ("joint_state", 500u64),
        ("tension_command", 500),
        ("reference", 50),
        ("tool_pose", 20),
        ("flexible_state", 30),
    ];
    let summary: RecordSummary = {
        // The outlets live until the recorder has read: iceoryx2 drops what a publisher that
        // has gone left unread (see docs/recording.md).
        let node = RunNode::new(&run, "publisher").unwrap();
        let (states, commands) =
            (node.outlet(&run.joint_state()).unwrap(), node.outlet(&run.tension_command()).unwrap());
        let (references, poses) =
            (node.outlet(&run.reference()).unwrap(), node.outlet(&run.tool_pose()).unwrap());
        let flexible = node.outlet(&run.flexible_state()).unwrap();
        send_all(&states, 0..500, state);
        send_all(&commands, 0..500, command);
        send_all(&references, 0..50, reference);
        send_all(&poses, 0..20, tool_pose);
        send_all(&flexible, 0..30, flexible_state);
        poll_until(&mut recorder, counts.iter().map(|(_, n)| n).sum());
        recorder.finish().unwrap()
    };

    assert!(summary.complete, "{summary:#?}");
    for (stream, n) in counts {
        let s = &summary.streams[stream];
        assert_eq!((s.samples, s.missing, s.restarts), (n, 0, 0), "{stream}");
        let (header, rows) = csv_rows(&dir.join(format!("{stream}.csv")));
        assert_eq!(rows as u64, n, "{stream}.csv rows");
        if stream == "joint_state" {
            // 6 scalars, α and α̇ for the 2 active joints, f_L and f_R.
            assert_eq!(header.len(), 6 + 2 + 2 + 2, "{header:?}");
            assert!(header.contains(&"alpha_rad_2".to_string()) && !header.contains(&"alpha_rad_3".into()));
        }
    }

    // Answers took 1..=10 µs, 50 times each; ticks deviate 2 µs from the 1 ms period.
    let answer = summary.round_trip.answer.as_ref().unwrap();
    assert_eq!(answer.samples, 500);
    assert!(close(answer.p50_us, 5.0) && close(answer.p99_us, 10.0), "{answer:?}");
    assert!(close(answer.p999_us, 10.0) && close(answer.max_us, 10.0), "{answer:?}");
    assert_eq!(summary.round_trip.record_lag.as_ref().unwrap().samples, 500);
    let jitter = summary.period_jitter.as_ref().unwrap().deviation.as_ref().unwrap();
    assert_eq!(jitter.samples, 499);
    assert!(close(jitter.p50_us, 2.0) && close(jitter.max_us, 2.0), "{jitter:?}");
    assert_eq!(summary.deadline_misses, 5);
    assert_eq!(summary.sim_time_s, Some([0.0, 0.499]));

    // The MCAP file reads back: one JSON channel with a JSON schema per stream, every message.
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let mut per_topic = BTreeMap::<String, u64>::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        assert_eq!(message.channel.message_encoding, "json");
        let schema = message.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        assert_eq!(value["seq"].as_u64(), Some(u64::from(message.sequence)));
        *per_topic.entry(message.channel.topic.clone()).or_default() += 1;
    }
    let expected: BTreeMap<String, u64> =
        counts.iter().map(|(stream, n)| (format!("/{}", summary.streams[*stream].topic), *n)).collect();
    assert_eq!(per_topic, expected);
    let mcap_summary = mcap::Summary::read(&bytes).unwrap().expect("the file has a summary section");
    assert_eq!(mcap_summary.channels.len(), counts.len());
    assert_eq!(mcap_summary.stats.unwrap().message_count, 1100);

    // The ROS 2 bag, written by the same drain: CDR messages of standard types (their content is
    // checked against rosbags and mcap-ros2-support by .ci/ros2).
    let bag = std::fs::read(dir.join("ros2/ros2_0.mcap")).unwrap();
    let mut per_topic = BTreeMap::<String, u64>::new();
    for message in mcap::MessageStream::new(&bag).unwrap() {
        let message = message.unwrap();
        assert_eq!(message.channel.message_encoding, "cdr");
        assert_eq!(&message.data[..4], &[0, 1, 0, 0], "the CDR little-endian encapsulation header");
        *per_topic.entry(message.channel.topic.clone()).or_default() += 1;
    }
    let expected = [
        ("/diagnostics", 1),
        ("/xneck/joint_states", 500),
        ("/xneck/reference", 50),
        ("/xneck/tensions", 500),
        ("/xneck/tool_pose", 20),
    ];
    assert_eq!(per_topic, expected.iter().map(|(t, n)| (t.to_string(), *n)).collect());
    for file in ["ros2/ros2_0.mcap", "ros2/metadata.yaml"] {
        assert!(summary.files.contains(&PathBuf::from(file)), "{file}");
    }

    for file in &summary.files {
        assert!(dir.join(file).is_file(), "{} listed but missing", file.display());
    }
    for png in ["angles.png", "tensions.png", "latency.png"] {
        assert!(summary.files.contains(&PathBuf::from(png)), "{png}");
    }
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(written["streams"]["joint_state"]["samples"], 500);
    assert_no_leftovers(&run);
}

#[test]
fn skipped_numbers_and_a_restarted_publisher_are_reported() {
    let (run, dir) = unique_run("gaps");
    let mut recorder = Recorder::new(&run, &dir, RecorderConfig::default()).unwrap();
    let first_life = (0..100).filter(|s| !(10..=14).contains(s) && *s != 50);
    let first_count = first_life.clone().count() as u64;
    for (life, expected) in
        [(first_life.collect::<Vec<_>>(), first_count), ((0..20).filter(|s| *s != 7).collect(), 19)]
    {
        // A new node and outlet per life: the plant restarted.
        let plant = RunNode::new(&run, "plant").unwrap();
        let states = plant.outlet(&run.joint_state()).unwrap();
        send_all(&states, life, state);
        poll_until(&mut recorder, expected);
    }
    let summary = recorder.finish().unwrap();

    let states = &summary.streams["joint_state"];
    assert!(!summary.complete);
    assert_eq!((states.samples, states.missing, states.restarts), (first_count + 19, 6 + 1, 1));
    assert_eq!(states.segments[0].gaps, vec![[10, 14], [50, 50]]);
    assert_eq!((states.segments[0].first_seq, states.segments[0].last_seq), (0, 99));
    assert_eq!(states.segments[1].gaps, vec![[7, 7]]);
    assert_eq!(csv_rows(&dir.join("joint_state.csv")).1 as u64, first_count + 19);
    assert_eq!(summary.streams["tension_command"].samples, 0);
    assert!(!dir.join("tension_command.csv").exists(), "a silent stream leaves no file");
    assert_no_leftovers(&run);
}

#[test]
fn run_records_until_stopped_and_keeps_what_came_before_the_stop() {
    let (run, dir) = unique_run("loop");
    let mut recorder = Recorder::new(&run, &dir, RecorderConfig::default()).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let (recorded_tx, recorded_rx) = std::sync::mpsc::channel::<()>();
    let publisher = {
        let (run, stop) = (run.clone(), stop.clone());
        std::thread::spawn(move || {
            let node = RunNode::new(&run, "loop").unwrap();
            let states = node.outlet(&run.joint_state()).unwrap();
            let commands = node.outlet(&run.tension_command()).unwrap();
            for seq in 0..300 {
                states.send(state(seq)).unwrap();
                commands.send(command(seq)).unwrap();
                if seq.is_multiple_of(50) {
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
            stop.store(true, Ordering::SeqCst);
            // Keep the outlets until the recorder has read (unread samples die with them).
            let _ = recorded_rx.recv();
        })
    };
    recorder.run(|| stop.load(Ordering::SeqCst)).unwrap();
    recorded_tx.send(()).unwrap();
    publisher.join().unwrap();
    let summary = recorder.finish().unwrap();
    for stream in ["joint_state", "tension_command"] {
        assert_eq!(summary.streams[stream].samples, 300, "{stream}");
    }
    assert!(summary.complete);
    assert_no_leftovers(&run);
}

#[test]
fn a_recorder_thread_takes_everything_published_before_finish() {
    let (run, dir) = unique_run("thread");
    let recorder = RecorderThread::start(&run, &dir, RecorderConfig::default()).unwrap();
    let node = RunNode::new(&run, "plant").unwrap();
    let states = node.outlet(&run.joint_state()).unwrap();
    let commands = node.outlet(&run.tension_command()).unwrap();
    for seq in 0..1000 {
        states.send(state(seq)).unwrap();
        commands.send(command(seq)).unwrap();
    }
    let summary = recorder.finish().unwrap();
    assert!(summary.complete);
    assert_eq!(summary.streams["joint_state"].samples, 1000);
    assert_eq!(summary.streams["tension_command"].samples, 1000);
    drop((states, commands, node));
    assert_no_leftovers(&run);
}

/// Set in the child process of the crash test: the run id it publishes into before it dies.
const CRASHING_PUBLISHER: &str = "XNECK_TEST_CRASHING_PUBLISHER";

#[test]
fn a_publisher_that_dies_loses_nothing_already_recorded() {
    if let Ok(run_id) = std::env::var(CRASHING_PUBLISHER) {
        let run = RunServices::new(&run_id).unwrap();
        let node = RunNode::new(&run, "crashing").unwrap();
        send_all(&node.outlet(&run.joint_state()).unwrap(), 0..200, state);
        // Wait until the parent has read everything, then die like SIGKILL: no destructor runs.
        let _ = std::io::Read::read_to_end(&mut std::io::stdin(), &mut Vec::new());
        std::process::abort();
    }
    let (run, dir) = unique_run("crash");
    let mut recorder = Recorder::new(&run, &dir, RecorderConfig::default()).unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "a_publisher_that_dies_loses_nothing_already_recorded"])
        .env(CRASHING_PUBLISHER, run.run_id())
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    poll_until(&mut recorder, 200);
    drop(child.stdin.take());
    assert!(!child.wait().unwrap().success(), "the publisher should have died");
    // The recorder goes on after the crash; what it had read is all in the files.
    recorder.poll().unwrap();
    let summary = recorder.finish().unwrap();
    assert!(summary.complete);
    assert_eq!(summary.streams["joint_state"].samples, 200);
    assert_eq!(csv_rows(&dir.join("joint_state.csv")).1, 200);
    // The dead node's files are cleaned by the next node of the run, as at a restart.
    drop(RunNode::new(&run, "cleaner").unwrap());
    assert_no_leftovers(&run);
}
