//! Both watchdogs with a controller that goes silent for a while: the host watchdog sends the
//! bridge's safe tensions, the device watchdog applies the device's own, each flags and counts
//! it, and normal commands resume when the controller does. Datagrams from strangers are dropped
//! and counted on both ends.

mod common;

use common::*;
use std::net::UdpSocket;
use std::time::{Duration, Instant};
use xneck_bridge::bridge::{BridgeFault, BridgeReport};
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::device::{self, FakeDeviceConfig, FakeDeviceReport};
use xneck_common::ArmParams;
use xneck_plant::config::{Pacing, PlantConfig};
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, STATE_SAFE_MODE, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

const SILENT: std::ops::Range<u64> = 100..300;
const STRANGER_PACKETS: u64 = 10;

/// What the stand-in controller saw.
struct Seen {
    /// Tensions the device reported while the controller was silent.
    silent_tensions: Vec<[f64; 2]>,
    /// States flagged safe mode.
    safe_flagged: u64,
}

/// Answers every state with [20, 10] except those in [`SILENT`]; after the first state, a
/// stranger sends a few datagrams to both ends.
fn stand_in(run: &RunServices, targets: [std::net::SocketAddr; 2]) -> std::thread::JoinHandle<Seen> {
    let run = run.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let node = RunNode::new(&run, "stand-in").unwrap();
        let states =
            node.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        let commands = node.outlet::<TensionCommand>(&run.tension_command()).unwrap();
        ready_tx.send(()).unwrap();
        let mut seen = Seen { silent_tensions: Vec::new(), safe_flagged: 0 };
        let mut sent = 0;
        let mut first = true;
        while let Some(s) = states.receive_within(Duration::from_secs(if first { 30 } else { 1 })).unwrap() {
            if first {
                let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
                for _ in 0..STRANGER_PACKETS {
                    for to in targets {
                        stranger.send_to(b"XNKB not from you", to).unwrap();
                    }
                }
                first = false;
            }
            seen.safe_flagged += u64::from(s.flags & STATE_SAFE_MODE != 0);
            if SILENT.contains(&s.seq) {
                seen.silent_tensions.push(s.tension_n);
                continue;
            }
            commands.send(answer(sent, &s, [20.0, 10.0])).unwrap();
            sent += 1;
        }
        seen
    });
    ready_rx.recv_timeout(Duration::from_secs(30)).unwrap();
    handle
}

fn run_with(
    tag: &str,
    device_config: FakeDeviceConfig,
    bridge: UdpPlantConfig,
) -> (FakeDeviceReport, BridgeReport, Seen) {
    let run = unique_run(tag);
    let (device_socket, bridge_socket) = socket_pair();
    let (device_addr, bridge_addr) =
        (device_socket.local_addr().unwrap(), bridge_socket.local_addr().unwrap());
    let standin = stand_in(&run, [device_addr, bridge_addr]);
    let bridge = spawn_bridge(&run, &bridge, bridge_socket, device_addr);
    let give_up = Instant::now() + Duration::from_secs(60);
    let d = device::run::<2>(&device_config, ArmParams::default(), device_socket, bridge_addr, || {
        Instant::now() > give_up
    })
    .unwrap();
    let b = bridge.join().unwrap();
    let seen = standin.join().unwrap();
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
    (d, b, seen)
}

fn real_time(device_watchdog: u32, safe: [f64; 2]) -> FakeDeviceConfig {
    device_with(PlantConfig {
        pacing: Pacing::RealTime,
        duration_s: 0.5,
        watchdog_periods: device_watchdog,
        safe_tension_n: safe,
        ..PlantConfig::default()
    })
}

#[test]
fn host_watchdog_sends_safe_tensions_until_the_controller_returns() {
    let bridge = UdpPlantConfig {
        watchdog_periods: 10,
        safe_tension_n: [15.0, 15.0],
        idle_timeout_ms: 300.0,
        ..UdpPlantConfig::default()
    };
    let (d, b, seen) = run_with("host-wd", real_time(100_000, [5.0, 5.0]), bridge);
    let summary = format!("device {d:?}\nbridge {b:?}");
    // A stall of the shared machine may trip it once more; each trip ends in a recovery.
    assert!(b.watchdog_trips >= 1 && b.watchdog_recoveries == b.watchdog_trips, "{summary}");
    assert!(!b.watchdog_tripped_at_end, "{summary}");
    assert!(matches!(b.fault, Some(BridgeFault::ControllerSilent { .. })), "{summary}");
    // One safe command per newest unanswered state: ~190 on a quiet machine, fewer when a loaded
    // one delivers the states in bursts (the bridge answers only the newest of a burst).
    let silent_states = SILENT.end - SILENT.start;
    assert!(b.safe_commands_sent > 0 && b.safe_commands_sent <= silent_states, "{summary}");
    // The device applied the bridge's safe tensions (never its own) while the controller was
    // silent. The stand-in keeps only the newest state, so a loaded machine shows it fewer of the
    // 200 silent states: what it saw last of them must be the safe tensions.
    assert_eq!(seen.silent_tensions.last(), Some(&[15.0, 15.0]), "{summary}");
    assert!(!seen.silent_tensions.contains(&[5.0, 5.0]), "{summary}");
    assert_eq!(d.watchdog_trips, 0, "{summary}");
    assert_eq!(
        (b.link.foreign_packets, d.foreign_packets),
        (STRANGER_PACKETS, STRANGER_PACKETS),
        "{summary}"
    );
}

#[test]
fn device_watchdog_applies_its_safe_tensions_and_flags_them() {
    // The host watchdog waits longer than the run: only the device's can act.
    let bridge =
        UdpPlantConfig { watchdog_periods: 100_000, idle_timeout_ms: 300.0, ..UdpPlantConfig::default() };
    let (d, b, seen) = run_with("dev-wd", real_time(10, [5.0, 5.0]), bridge);
    let summary = format!("device {d:?}\nbridge {b:?}");
    assert!(d.watchdog_trips >= 1 && d.watchdog_recoveries == d.watchdog_trips, "{summary}");
    assert!(d.safe_mode_ticks > 100, "{summary}");
    // The bridge sees every state; the stand-in only the newest (fewer on a loaded machine).
    assert_eq!(seen.silent_tensions.last(), Some(&[5.0, 5.0]), "{summary}");
    assert!(b.states_device_safe_mode > 100 && seen.safe_flagged > 0, "{summary}");
    assert!(matches!(b.fault, Some(BridgeFault::DeviceSafeMode { .. })), "{summary}");
    assert_eq!(b.watchdog_trips, 0, "{summary}");
}
