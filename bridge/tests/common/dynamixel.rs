//! The Dynamixel tests' set: the fake bus on the calling thread, the bridge on a
//! [`DynamixelLink`], the real controller and shaper (threads, iceoryx2); and the in-process
//! reference runs with and without the bus's quantization.

use super::{MOVE_S, TARGET_DEG, spawn_controller};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use xneck_bridge::bridge::{BridgePorts, BridgeReport};
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::dynamixel::config::{DynamixelBridgeConfig, DynamixelConfig};
use xneck_bridge::dynamixel::fake::{self, FakeDynamixelConfig, FakeDynamixelReport, FakePty};
use xneck_bridge::dynamixel::link::{BusCounters, DynamixelLink};
use xneck_bridge::dynamixel::process_cli::run_on_bus;
use xneck_bridge::dynamixel::twin::BusTwin;
use xneck_common::reference::Quintic;
use xneck_common::{ArmParams, Output, TendonArm, TendonVector};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_offline::closed_loop::{ClosedLoopSettings, StabilityCriterion, simulate};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::{Pacing, PlantConfig};
use xneck_plant::signal_path::SignalPath;
use xneck_runtime::ipc::{RunNode, finish_run};
use xneck_runtime::services::RunServices;

pub const LIMIT: Duration = Duration::from_secs(90);

/// The fake bus's arm for the rest-to-rest move (the controller's start tensions).
pub fn fake_config(plant: PlantConfig) -> FakeDynamixelConfig {
    let f_min = ControllerConfig::default().f_min_n;
    FakeDynamixelConfig {
        plant: PlantConfig { initial_tension_n: [f_min, f_min], ..plant },
        ..FakeDynamixelConfig::default()
    }
}

/// The bridge's settings on `port`, pacing as the fake's.
pub fn bridge_config(port: &str, bus: &DynamixelConfig, pacing: Pacing) -> DynamixelBridgeConfig {
    DynamixelBridgeConfig {
        bridge: UdpPlantConfig { idle_timeout_ms: 300.0, ..UdpPlantConfig::default() },
        dynamixel: DynamixelConfig { port: port.into(), ..bus.clone() },
        pacing,
    }
}

pub struct Outcome {
    pub fake: FakeDynamixelReport,
    pub bridge: Result<BridgeReport, String>,
    pub bus: BusCounters,
    /// Commands the controller sent (one per state it saw).
    pub commands: u64,
}

/// Fake bus (this thread), bridge, controller and shaper (threads) on one run; checks that the
/// run left no shared memory behind.
pub fn run_set(run: &RunServices, fake_config: &FakeDynamixelConfig, output: &Output) -> Outcome {
    let pty = FakePty::open(None).unwrap();
    let port = pty.path().to_str().unwrap().to_string();
    let config = bridge_config(&port, &fake_config.dynamixel, fake_config.plant.pacing);
    run_set_with(run, fake_config, output, config, pty, false)
}

/// [`run_set`] with these bridge settings on `pty`. `ends_with_bus`: the bridge stops as soon as
/// the fake bus has ended (its counts then hold the run's cycles only), else at its idle
/// time-out, whose silent cycles count as failed ones.
pub fn run_set_with(
    run: &RunServices,
    fake_config: &FakeDynamixelConfig,
    output: &Output,
    config: DynamixelBridgeConfig,
    pty: FakePty,
    ends_with_bus: bool,
) -> Outcome {
    let controller = spawn_controller(run, output);
    let bus_ended = Arc::new(AtomicBool::new(false));
    let bridge = {
        let run = run.clone();
        let bus_ended = Arc::clone(&bus_ended);
        std::thread::spawn(move || {
            let node = RunNode::new(&run, "plant").unwrap();
            let ports = BridgePorts::open(&node, &run, config.bridge.wait).unwrap();
            let mut link = DynamixelLink::open(&config).unwrap();
            let give_up = Instant::now() + LIMIT;
            let settings = config.settings().unwrap();
            let stop = || Instant::now() > give_up || (ends_with_bus && bus_ended.load(Ordering::Acquire));
            let report = run_on_bus(&settings, &mut link, &ports, stop);
            link.deactivate();
            (report.map_err(|e| format!("{e} ({e:?})")), *link.bus_counters())
        })
    };
    let give_up = Instant::now() + LIMIT;
    let fake = fake::run::<2>(fake_config, ArmParams::default(), &pty, || Instant::now() > give_up).unwrap();
    bus_ended.store(true, Ordering::Release);
    let (bridge, bus) = bridge.join().unwrap();
    let commands = controller.join().unwrap().commands_sent;
    assert_eq!(finish_run(run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
    Outcome { fake, bridge, bus, commands }
}

/// The bus's quantization between the controller and the arm, as the bridge on `fake`'s bus
/// applies it (its period from the fake's rate).
pub fn twin(fake: &FakeDynamixelConfig) -> BusTwin {
    let mut config = bridge_config("in process", &fake.dynamixel, Pacing::Lockstep);
    config.bridge.device_period_ms = 1e3 / fake.plant.rate_hz;
    BusTwin::new(&config).unwrap()
}

/// The in-process run of the rest-to-rest move through the bus's quantization ([`twin`]): the
/// controller sees the encoders' counts and their filtered difference, the arm gets the tension
/// of the quantized Goal Current. Final joint angles.
pub fn in_process_quantized(output: &Output, fake: &FakeDynamixelConfig) -> Vec<f64> {
    in_process(output, fake, &mut twin(fake)).last().unwrap().to_vec()
}

/// α at every tick (0..=ticks) of the in-process rest-to-rest move on `fake`'s arm through
/// `path`: [`twin`], or [`Direct`] as the sim plant runs it.
pub fn in_process(output: &Output, fake: &FakeDynamixelConfig, path: &mut dyn SignalPath) -> Vec<[f64; 2]> {
    let config = ControllerConfig {
        output: output.clone(),
        rate_hz: fake.plant.rate_hz,
        ..ControllerConfig::default()
    };
    let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let mut ctc = ComputedTorque::new(arm.clone(), &config).unwrap();
    let (mut plant, start) =
        ArmPlant::at_equilibrium(arm, &TendonVector::from(fake.plant.initial_tension_n)).unwrap();
    let mut seen = start.alpha;
    path.angles(start.alpha.as_slice(), seen.as_mut_slice());
    let reference =
        Quintic { from: ctc.row().dot(&seen), to: TARGET_DEG.to_radians(), start_s: 0.0, duration_s: MOVE_S };
    let settings = ClosedLoopSettings {
        duration_s: fake.plant.duration_s,
        plant_step_s: fake.plant.step_s,
        // The verdict plays no part; the window only has to follow the move.
        criterion: StabilityCriterion {
            window_s: fake.plant.duration_s - MOVE_S,
            ..StabilityCriterion::default()
        },
    };
    let run = simulate(&mut plant, &mut ctc, &reference, &settings, path).unwrap();
    run.samples.iter().map(|s| [s.state.alpha[0], s.state.alpha[1]]).collect()
}
