//! The bridge loop against an in-memory [`DeviceLink`] (as a CAN or EtherCAT link would plug in):
//! each command rule — order, stale, future, non-finite, range, slew — and the re-send of an
//! answer when the device repeats a state, checked command by command.

mod common;

use common::unique_run;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use xneck_bridge::bridge::{self, BridgePorts, BridgeReport};
use xneck_bridge::config::{RangePolicy, UdpPlantConfig};
use xneck_bridge::link::{DeviceCommand, DeviceLink, DeviceState, LinkCounters, LinkError};
use xneck_bridge::protocol::{COMMAND_HOST_SAFE, StatePayload};
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

const STATES: u64 = 8;
/// The device repeats this state once after it was answered.
const REPEATED: u64 = 6;

/// Emits state k+1 once a command answering k came (state 0 after the hello).
struct ScriptedDevice {
    next: u64,
    armed: bool,
    repeated: bool,
    sent: Arc<Mutex<Vec<DeviceCommand>>>,
    counters: LinkCounters,
}

impl DeviceLink for ScriptedDevice {
    fn send_command(&mut self, command: &DeviceCommand) -> Result<(), LinkError> {
        self.sent.lock().unwrap().push(*command);
        self.counters.packets_sent += 1;
        self.armed = command.command.state_seq + 1 == self.next;
        Ok(())
    }

    fn send_hello(&mut self, _joints: u8, _period_us: u32) -> Result<(), LinkError> {
        self.armed = self.next == 0;
        Ok(())
    }

    fn poll_state(&mut self, timeout: Duration) -> Result<Option<DeviceState>, LinkError> {
        let seq = if self.armed && self.next == REPEATED + 1 && !self.repeated {
            self.repeated = true;
            REPEATED
        } else if self.armed && self.next < STATES {
            self.armed = false;
            self.next += 1;
            self.next - 1
        } else {
            std::thread::sleep(timeout.min(Duration::from_millis(1)));
            return Ok(None);
        };
        self.counters.packets_received += 1;
        let state = StatePayload::new(0, &[0.0, 0.0], &[0.0, 0.0], [10.0, 10.0]);
        Ok(Some(DeviceState { seq, device_time_ns: seq * 20_000_000, state }))
    }

    fn counters(&self) -> LinkCounters {
        self.counters
    }
}

/// The controller's answer to state k: (seq, state_seq, tensions).
fn script(k: u64) -> (u64, u64, [f64; 2]) {
    match k {
        0 => (0, 0, [10.5, 9.5]),
        1 => (1, 1, [f64::NAN, 10.0]),
        2 => (2, 2, [200.0, 10.0]),
        3 => (3, 99, [10.0, 10.0]),
        4 => (4, 2, [10.0, 10.0]),
        5 => (4, 5, [10.0, 10.0]),
        6 => (6, 6, [10.5, 10.0]),
        k => (k, k, [10.0, 10.0]),
    }
}

fn controller(run: &RunServices) -> std::thread::JoinHandle<u64> {
    let run = run.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let node = RunNode::new(&run, "scripted-controller").unwrap();
        let states =
            node.inlet::<JointState>(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        let commands = node.outlet::<TensionCommand>(&run.tension_command()).unwrap();
        ready_tx.send(()).unwrap();
        let mut answered = 0;
        while let Some(s) =
            states.receive_within(Duration::from_secs(if answered == 0 { 30 } else { 1 })).unwrap()
        {
            let (seq, state_seq, tension_n) = script(s.seq);
            let msg = TensionCommand { seq, state_seq, tension_n, ..bare() };
            commands.send(msg).unwrap();
            answered += 1;
        }
        answered
    });
    ready_rx.recv_timeout(Duration::from_secs(30)).unwrap();
    handle
}

fn bare() -> TensionCommand {
    TensionCommand {
        seq: 0,
        state_seq: 0,
        state_stamp_ns: 0,
        publish_stamp_ns: 0,
        tension_n: [0.0; 2],
        q_rad: 0.0,
        q_d_rad: 0.0,
        flags: 0,
        reserved: 0,
    }
}

fn run_script(tag: &str, policy: RangePolicy) -> (BridgeReport, Vec<DeviceCommand>) {
    let run = unique_run(tag);
    let config = UdpPlantConfig {
        // Long periods: the scripted controller answers well within half of one.
        device_period_ms: 20.0,
        watchdog_periods: 5,
        safe_tension_n: [10.0, 10.0],
        slew_limit_n_per_s: Some(50.0),
        out_of_range: policy,
        idle_timeout_ms: 300.0,
        ..UdpPlantConfig::default()
    };
    let answerer = controller(&run);
    let sent = Arc::new(Mutex::new(Vec::new()));
    let mut device = ScriptedDevice {
        next: 0,
        armed: false,
        repeated: false,
        sent: sent.clone(),
        counters: LinkCounters::default(),
    };
    let report = {
        let node = RunNode::new(&run, "plant").unwrap();
        let commands = node.inlet(&run.tension_command(), CONTROL_BUFFER, WaitStrategy::Event).unwrap();
        let ports = BridgePorts { states: node.outlet(&run.joint_state()).unwrap(), commands };
        let give_up = Instant::now() + Duration::from_secs(60);
        bridge::run(&config.settings().unwrap(), &mut device, &ports, || Instant::now() > give_up).unwrap()
    };
    assert_eq!(answerer.join().unwrap(), STATES);
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
    let sent = sent.lock().unwrap().clone();
    (report, sent)
}

fn sent_as_tuples(sent: &[DeviceCommand]) -> Vec<(u64, u64, [f64; 2], u32)> {
    sent.iter().map(|c| (c.seq, c.command.state_seq, c.command.tension_n, c.command.flags)).collect()
}

const SAFE: [f64; 2] = [10.0, 10.0];
const S: u32 = COMMAND_HOST_SAFE;

#[test]
fn every_command_rule_with_clamping() {
    let (r, sent) = run_script("clamp", RangePolicy::Clamp);
    assert_eq!(
        sent_as_tuples(&sent),
        vec![
            (0, 0, [10.5, 9.5], 0),
            (1, 1, SAFE, S),         // NaN refused, the watchdog answers
            (2, 2, [11.0, 10.0], 0), // 200 clamped to 100, then slewed to +1 N (50 N/s × 20 ms)
            (3, 3, SAFE, S),         // answers state 99: refused
            (4, 4, SAFE, S),         // answers state 2: stale
            (5, 5, SAFE, S),         // repeats seq 4: out of order
            (6, 6, [10.5, 10.0], 0),
            (6, 6, [10.5, 10.0], 0), // state 6 came again: same command, same seq
            (7, 7, [10.0, 10.0], 0),
        ],
        "{r:?}"
    );
    assert_eq!(r.states_published, STATES);
    assert_eq!(r.states_duplicate, 1);
    assert_eq!(r.commands_retransmitted, 1);
    assert_eq!(
        (r.commands_rejected_non_finite, r.commands_rejected_future, r.commands_rejected_stale),
        (1, 1, 1)
    );
    assert_eq!((r.commands_rejected_out_of_order, r.commands_clamped, r.commands_slew_limited), (1, 1, 1));
    assert_eq!((r.commands_forwarded, r.safe_commands_sent), (4, 4));
    assert_eq!((r.watchdog_trips, r.watchdog_recoveries), (2, 2));
    assert_eq!(r.commands_received, STATES);
}

#[test]
fn out_of_range_commands_are_refused_under_the_reject_policy() {
    let (r, sent) = run_script("reject", RangePolicy::Reject);
    assert_eq!(sent_as_tuples(&sent)[2], (2, 2, SAFE, S));
    assert_eq!((r.commands_rejected_out_of_range, r.commands_clamped), (1, 0));
    // Tripped at state 1, still tripped through 5, back at 6.
    assert_eq!((r.watchdog_trips, r.watchdog_recoveries), (1, 1));
    assert_eq!((r.commands_forwarded, r.safe_commands_sent), (3, 5));
}
