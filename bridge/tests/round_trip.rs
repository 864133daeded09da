//! The bridge measures the loop's round trip as the sim plant does: a real-time device, a
//! controller answering every state, and each state after a forwarded answer carries when that
//! answer reached the bridge (`answer_received_ns`), between the answered state's publication
//! and its own.

mod common;

use common::*;
use std::time::{Duration, Instant};
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::device;
use xneck_common::ArmParams;
use xneck_plant::config::{Pacing, PlantConfig};
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::REFERENCE_BUFFER;

#[test]
fn real_time_states_carry_the_arrival_of_the_previous_answer() {
    let run = unique_run("stamp");
    let (device_socket, bridge_socket) = socket_pair();
    let (device_addr, bridge_addr) =
        (device_socket.local_addr().unwrap(), bridge_socket.local_addr().unwrap());
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let controller = {
        let run = run.clone();
        std::thread::spawn(move || {
            let node = RunNode::new(&run, "answerer").unwrap();
            let states =
                // Deep enough to see every state: each one is checked.
                node.inlet::<JointState>(&run.joint_state(), REFERENCE_BUFFER, WaitStrategy::Event).unwrap();
            let commands = node.outlet::<TensionCommand>(&run.tension_command()).unwrap();
            ready_tx.send(()).unwrap();
            let mut seen = Vec::new();
            while let Some(s) =
                states.receive_within(Duration::from_secs(if seen.is_empty() { 30 } else { 1 })).unwrap()
            {
                commands.send(answer(seen.len() as u64, &s, [20.0, 10.0])).unwrap();
                seen.push(s);
            }
            seen
        })
    };
    ready_rx.recv_timeout(Duration::from_secs(30)).unwrap();
    let bridge_config =
        UdpPlantConfig { watchdog_periods: 10_000, idle_timeout_ms: 300.0, ..UdpPlantConfig::default() };
    let bridge = spawn_bridge(&run, &bridge_config, bridge_socket, device_addr);
    let config =
        device_with(PlantConfig { pacing: Pacing::RealTime, duration_s: 0.3, ..PlantConfig::default() });
    let give_up = Instant::now() + Duration::from_secs(60);
    let d = device::run::<2>(&config, ArmParams::default(), device_socket, bridge_addr, || {
        Instant::now() > give_up
    })
    .unwrap();
    let b = bridge.join().unwrap();
    let seen = controller.join().unwrap();
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
    let summary = format!("device {d:?}\nbridge {b:?}");

    assert_eq!(seen[0].answer_received_ns, 0, "nothing answered before the first state");
    // States come in order, none lost (`states_missing` 0): a state's answer is to seq − 1.
    assert_eq!(b.states_missing, 0, "{summary}");
    let published_ns: std::collections::HashMap<u64, u64> =
        seen.iter().map(|s| (s.seq, s.publish_stamp_ns)).collect();
    let mut stamped = 0;
    for next in seen.iter().filter(|s| s.answer_received_ns != 0) {
        stamped += 1;
        // Only an answer to the newest state is forwarded: the controller saw that one.
        let answered_ns = published_ns[&(next.seq - 1)];
        assert!(
            answered_ns <= next.answer_received_ns && next.answer_received_ns <= next.publish_stamp_ns,
            "state {} stamped {} outside [{answered_ns}, {}]",
            next.seq,
            next.answer_received_ns,
            next.publish_stamp_ns
        );
    }
    // Every forwarded answer is stamped into the next state (the final one's has none).
    assert!(stamped > 0 && stamped <= b.commands_forwarded, "{stamped} stamped: {summary}");
    if seen.len() as u64 == b.states_published {
        assert!(stamped + 1 >= b.commands_forwarded, "{stamped} stamped: {summary}");
    }
}
