//! Shared by the bridge's tests: the in-process reference run, and the fake device, the bridge
//! and the controller on threads of this process, linked over loopback UDP and iceoryx2.
#![allow(dead_code)]

pub mod dynamixel;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};
use xneck_bridge::bridge::{self, BridgePorts, BridgeReport};
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::device::{self, FakeDeviceConfig, FakeDeviceReport};
use xneck_bridge::link::UdpLink;
use xneck_common::{ArmParams, Output, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_controller_node::control::{ControllerPorts, ControllerReport};
use xneck_offline::closed_loop::{ClosedLoopSettings, RestToRest, StabilityCriterion, rest_to_rest};
use xneck_plant::arm::DEFAULT_STEP_S;
use xneck_plant::config::PlantConfig;
use xneck_runtime::ipc::{RunNode, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, REFERENCE_BUFFER, RunServices};
use xneck_shaper::reference::{Profile, ReferenceConfig};
use xneck_shaper_node::reference::{ShaperPorts, ShaperProcessConfig};

pub const TARGET_DEG: f64 = 10.0;
pub const MOVE_S: f64 = 1.0;

/// Final joint angles (as bits) of the sim plant's in-process run of the rest-to-rest move.
pub fn in_process_final_alpha(output: &Output, duration_s: f64) -> Vec<u64> {
    let config = ControllerConfig { output: output.clone(), ..ControllerConfig::default() };
    let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let mut ctc = ComputedTorque::new(arm.clone(), &config).unwrap();
    let experiment = RestToRest {
        target_rad: TARGET_DEG.to_radians(),
        move_time_s: MOVE_S,
        settings: ClosedLoopSettings {
            duration_s,
            plant_step_s: DEFAULT_STEP_S,
            criterion: StabilityCriterion::default(),
        },
    };
    let run = rest_to_rest(arm, &mut ctc, &experiment).unwrap();
    run.summary.final_alpha.iter().map(|a| a.to_bits()).collect()
}

pub fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|a| a.to_bits()).collect()
}

pub fn unique_run(tag: &str) -> RunServices {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().subsec_nanos();
    RunServices::new(&format!("b-{tag}-{}-{nanos}", std::process::id())).unwrap()
}

/// Two loopback sockets on ports the system picked: (device's, bridge's).
pub fn socket_pair() -> (UdpSocket, UdpSocket) {
    (UdpSocket::bind("127.0.0.1:0").unwrap(), UdpSocket::bind("127.0.0.1:0").unwrap())
}

/// Settings the three threads share.
pub struct Set {
    pub device: FakeDeviceConfig,
    pub bridge: UdpPlantConfig,
    pub output: Output,
}

pub struct Reports {
    pub device: FakeDeviceReport,
    pub bridge: BridgeReport,
    pub controller: ControllerReport,
}

/// Generous limit for one in-process set (the machine is shared with other builds).
const LIMIT: Duration = Duration::from_secs(90);

/// The real shaper (`xneck_shaper_node::reference::run`, the quintic of [`in_process_final_alpha`]) on
/// a thread.
fn spawn_shaper(run: &RunServices, output: &Output) -> std::thread::JoinHandle<()> {
    let run = run.clone();
    let config = ShaperProcessConfig {
        output: output.to_string(),
        reference: ReferenceConfig {
            profile: Profile::Quintic,
            target_deg: TARGET_DEG,
            move_time_s: MOVE_S,
            ..ReferenceConfig::default()
        },
        ..ShaperProcessConfig::default()
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let node = RunNode::new(&run, "shaper").unwrap();
        let ports = ShaperPorts {
            states: node.inlet(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap(),
            references: node.outlet(&run.reference()).unwrap(),
        };
        ready_tx.send(()).unwrap();
        let give_up = Instant::now() + LIMIT;
        xneck_shaper_node::reference::run(&config, None, &ports, Duration::from_millis(500), || {
            Instant::now() > give_up
        })
        .unwrap();
    });
    ready_rx.recv_timeout(Duration::from_secs(30)).expect("shaper ports ready");
    handle
}

/// The real controller (`xneck_controller_node::control::run`) on a thread, fed by a shaper thread.
pub fn spawn_controller(run: &RunServices, output: &Output) -> std::thread::JoinHandle<ControllerReport> {
    let shaper = spawn_shaper(run, output);
    let run = run.clone();
    let output = output.clone();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = std::thread::spawn(move || {
        let node = RunNode::new(&run, "controller").unwrap();
        let ports = ControllerPorts {
            states: node.inlet(&run.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap(),
            references: node.inlet(&run.reference(), REFERENCE_BUFFER, WaitStrategy::Event).unwrap(),
            commands: node.outlet(&run.tension_command()).unwrap(),
        };
        ready_tx.send(()).unwrap();
        let config = ControllerConfig { output, ..ControllerConfig::default() };
        let mut ctc =
            ComputedTorque::<2>::new(TendonArm::new(ArmParams::default()).unwrap(), &config).unwrap();
        let give_up = Instant::now() + LIMIT;
        let report = xneck_controller_node::control::run(
            &mut ctc,
            Duration::from_secs(2),
            &ports,
            Duration::from_millis(500),
            || Instant::now() > give_up,
        )
        .unwrap();
        shaper.join().unwrap();
        report
    });
    ready_rx.recv_timeout(Duration::from_secs(30)).expect("controller ports ready");
    handle
}

/// The bridge on a thread, on `socket`, talking to `device`.
pub fn spawn_bridge(
    run: &RunServices,
    config: &UdpPlantConfig,
    socket: UdpSocket,
    device: SocketAddr,
) -> std::thread::JoinHandle<BridgeReport> {
    let (run, config) = (run.clone(), config.clone());
    std::thread::spawn(move || {
        let node = RunNode::new(&run, "plant").unwrap();
        let ports = BridgePorts::open(&node, &run, config.wait).unwrap();
        let mut link = UdpLink::from_socket(socket, device).unwrap();
        let give_up = Instant::now() + LIMIT;
        bridge::run(&config.settings().unwrap(), &mut link, &ports, || Instant::now() > give_up).unwrap()
    })
}

/// Device, bridge and controller in this process; returns their reports once all ended, after
/// checking the run left no shared-memory files.
pub fn run_set(run: &RunServices, set: &Set) -> Reports {
    let (device_socket, bridge_socket) = socket_pair();
    let device_addr = device_socket.local_addr().unwrap();
    let bridge_addr = bridge_socket.local_addr().unwrap();
    let controller = spawn_controller(run, &set.output);
    let bridge = spawn_bridge(run, &set.bridge, bridge_socket, device_addr);
    let give_up = Instant::now() + LIMIT;
    let device = device::run::<2>(&set.device, ArmParams::default(), device_socket, bridge_addr, || {
        Instant::now() > give_up
    })
    .unwrap();
    let bridge = bridge.join().unwrap();
    let controller = controller.join().unwrap();
    assert_eq!(finish_run(run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
    Reports { device, bridge, controller }
}

/// The fake device's settings for the rest-to-rest experiment (the sim plant's start).
pub fn device_config(duration_s: f64) -> FakeDeviceConfig {
    device_with(PlantConfig { duration_s, ..PlantConfig::default() })
}

/// [`device_config`] with these arm and pacing settings (the controller's start tensions).
pub fn device_with(plant: PlantConfig) -> FakeDeviceConfig {
    let f_min = ControllerConfig::default().f_min_n;
    FakeDeviceConfig {
        plant: PlantConfig { initial_tension_n: [f_min, f_min], ..plant },
        ..FakeDeviceConfig::default()
    }
}

/// The command numbered `seq` answering state number `state_seq` with `tension_n` (no stamps).
pub fn command(seq: u64, state_seq: u64, tension_n: [f64; 2]) -> TensionCommand {
    TensionCommand {
        seq,
        state_seq,
        state_stamp_ns: 0,
        publish_stamp_ns: 0,
        tension_n,
        q_rad: 0.0,
        q_d_rad: 0.0,
        flags: 0,
        reserved: 0,
    }
}

/// The command numbered `seq` answering `state` with `tension_n`, carrying the state's stamp.
pub fn answer(seq: u64, state: &JointState, tension_n: [f64; 2]) -> TensionCommand {
    TensionCommand { state_stamp_ns: state.publish_stamp_ns, ..command(seq, state.seq, tension_n) }
}
