//! The Dynamixel tests' set: the fake bus on the calling thread, the bridge on a
//! [`DynamixelLink`], the real controller and shaper (threads, iceoryx2); and the in-process
//! reference runs with and without the bus's quantization.

use super::{MOVE_S, TARGET_DEG, spawn_controller};
use std::time::{Duration, Instant};
use xneck_bridge::bridge::{self, BridgePorts, BridgeReport};
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::dynamixel::config::{DynamixelBridgeConfig, DynamixelConfig, Quantity, SensorConfig};
use xneck_bridge::dynamixel::fake::{self, FakeDynamixelConfig, FakeDynamixelReport, FakePty};
use xneck_bridge::dynamixel::link::{BusCounters, DynamixelLink};
use xneck_bridge::dynamixel::units::{VelocityFilter, applied_tension};
use xneck_common::reference::{Quintic, ReferenceProfile};
use xneck_common::{ArmParams, JointVector, Output, TendonArm, TendonVector};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_plant::arm::ArmPlant;
use xneck_plant::config::{Pacing, PlantConfig};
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
    run_set_with(run, fake_config, output, config, pty)
}

pub fn run_set_with(
    run: &RunServices,
    fake_config: &FakeDynamixelConfig,
    output: &Output,
    config: DynamixelBridgeConfig,
    pty: FakePty,
) -> Outcome {
    let controller = spawn_controller(run, output);
    let bridge = {
        let run = run.clone();
        std::thread::spawn(move || {
            let node = RunNode::new(&run, "plant").unwrap();
            let ports = BridgePorts::open(&node, &run, config.bridge.wait).unwrap();
            let mut link = DynamixelLink::open(&config).unwrap();
            let give_up = Instant::now() + LIMIT;
            let settings = config.settings().unwrap();
            let report = bridge::run(&settings, &mut link, &ports, || Instant::now() > give_up);
            link.deactivate();
            (report.map_err(|e| format!("{e} ({e:?})")), *link.bus_counters())
        })
    };
    let give_up = Instant::now() + LIMIT;
    let fake = fake::run::<2>(fake_config, ArmParams::default(), &pty, || Instant::now() > give_up).unwrap();
    let (bridge, bus) = bridge.join().unwrap();
    let commands = controller.join().unwrap().commands_sent;
    assert_eq!(finish_run(run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
    Outcome { fake, bridge, bus, commands }
}

/// The in-process run of the rest-to-rest move with the bus's quantization: the controller sees
/// the encoders' counts and their filtered difference, the arm gets the tension of the quantized
/// Goal Current. Final joint angles.
pub fn in_process_quantized(output: &Output, fake: &FakeDynamixelConfig, limits: (f64, f64)) -> Vec<f64> {
    in_process(output, fake, limits, true).last().unwrap().to_vec()
}

/// α at every tick (0..=ticks) of the in-process rest-to-rest move: with the bus's quantization
/// (`quantized`) or as the sim plant runs it (exact α, the arm's α̇, the tensions unquantized).
pub fn in_process(
    output: &Output,
    fake: &FakeDynamixelConfig,
    limits: (f64, f64),
    quantized: bool,
) -> Vec<[f64; 2]> {
    let config = ControllerConfig {
        output: output.clone(),
        rate_hz: fake.plant.rate_hz,
        ..ControllerConfig::default()
    };
    let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let mut ctc = ComputedTorque::new(arm.clone(), &config).unwrap();
    let plant_config = &fake.plant;
    let bus = &fake.dynamixel;
    let (mut plant, _) =
        ArmPlant::at_equilibrium(arm, &TendonVector::from(plant_config.initial_tension_n)).unwrap();
    // As the bridge's settings make it (device_period_ms = 1e3 / rate_hz).
    let period = Duration::from_secs_f64(1e3 / plant_config.rate_hz * 1e-3);
    let mut velocity = VelocityFilter::<2>::new(period.as_secs_f64(), bus.velocity_cutoff_hz);
    let encoder = |j: usize| -> &SensorConfig {
        bus.sensors.iter().find(|s| s.quantity == Quantity::JointAngle && s.index == j).unwrap()
    };
    let actuator = |t: usize| bus.actuator(t).unwrap();
    let mut reference = None;
    let ticks = plant_config.ticks();
    let mut samples = Vec::with_capacity(ticks as usize + 1);
    for k in 0..=ticks {
        let state = *plant.state();
        samples.push([state.alpha[0], state.alpha[1]]);
        let (a, rate) = if quantized {
            let measured = [encoder(0).quantize(state.alpha[0]), encoder(1).quantize(state.alpha[1])];
            let rate = velocity.update(&measured);
            (JointVector::<2>::from_row_slice(&measured), JointVector::<2>::from_row_slice(&rate))
        } else {
            (state.alpha, state.alpha_dot)
        };
        let reference = *reference.get_or_insert_with(|| Quintic {
            from: ctc.row().dot(&a),
            to: TARGET_DEG.to_radians(),
            start_s: 0.0,
            duration_s: MOVE_S,
        });
        let command = ctc.step(&a, &rate, &reference.sample(k as f64 * period.as_secs_f64()));
        if k == ticks {
            break;
        }
        let f = command.tensions();
        let f = [0, 1].map(|t| {
            let f = f[t].clamp(limits.0, limits.1);
            if quantized { applied_tension(actuator(t), f) } else { f }
        });
        let f = TendonVector::new(f[0], f[1]);
        for _ in 0..plant_config.steps_per_tick() {
            plant.step(&f, plant_config.step_s);
        }
    }
    samples
}
