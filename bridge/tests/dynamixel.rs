//! The Dynamixel link against the fake bus, over a pseudo-terminal: lockstep through the bridge
//! (with the real controller and shaper on iceoryx2) equals an in-process run that applies the
//! bus's quantization (encoder counts, current units) exactly; a real-time run at 1 kHz
//! completes; each fault injected by the fake bus is counted or named; the settings' rules name
//! their key.

mod common;

use common::dynamixel::{bridge_config, fake_config, in_process_quantized, run_set};
use common::unique_run;
use std::time::{Duration, Instant};
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::dynamixel::config::{CurrentRounding, DynamixelBridgeConfig, DynamixelConfig};
use xneck_bridge::dynamixel::fake::{self, AlertInjection, FakeDynamixelConfig, FakePty};
use xneck_bridge::dynamixel::link::DynamixelLink;
use xneck_bridge::dynamixel::units::tension_to_units;
use xneck_bridge::link::{DeviceCommand, DeviceFault, DeviceLink, LinkError};
use xneck_bridge::protocol::CommandPayload;
use xneck_common::{ArmParams, Output};
use xneck_plant::config::{Pacing, PlantConfig};

#[test]
fn lockstep_through_the_bridge_and_the_fake_bus_equals_the_quantized_in_process_run() {
    let output = Output::Joint(2);
    let fake = fake_config(PlantConfig { duration_s: 1.5, ..PlantConfig::default() });
    let expected = in_process_quantized(&output, &fake);
    let run = unique_run("dxl-lockstep");
    let o = run_set(&run, &fake, &output);
    let summary = format!("fake {:?}\nbus {:?}\nbridge {:?}", o.fake, o.bus, o.bridge);
    assert!(o.fake.final_state_answered, "{summary}");
    assert_eq!(o.fake.ticks, 1500, "{summary}");
    for (got, want) in o.fake.final_alpha_rad.iter().zip(&expected) {
        assert!((got - want).abs() <= 1e-12, "α {got} vs the in-process {want}\n{summary}");
    }
    let bridge = o.bridge.unwrap();
    assert_eq!(bridge.states_missing, 0, "{summary}");
    assert_eq!(bridge.watchdog_trips, 0, "{summary}");
    // Moved by the controller to the target (in counts of the encoder).
    assert!(expected[1].to_degrees() > 5.0, "{expected:?}");
    // Every cycle's present block came by Fast Sync Read, one packet for the four devices.
    assert!(o.bus.fast_sync_read, "{summary}");
    assert_eq!(o.fake.sync_reads, 0, "{summary}");
    // The probe at configure, then every cycle's (a cycle the loaded machine let time out
    // is read again).
    assert!(o.fake.fast_sync_reads > o.bus.cycles, "{summary}");
    assert_eq!(o.fake.bus_watchdog_errors, 0, "{summary}");
    // The report names every device of the bus, in read order, with its counts.
    let ids: Vec<u8> = bridge.servos.iter().map(|s| s.id).collect();
    assert_eq!(ids, [1, 2, 11, 12], "{summary}");
    for (s, slot) in bridge.servos.iter().zip(0..) {
        let counts = (o.bus.no_reply[slot], o.bus.crc_errors[slot], o.bus.alerts[slot]);
        assert_eq!((s.no_reply, s.crc_errors, s.alerts), counts, "{summary}");
    }
}

/// `current_rounding = "nearest"`: the link rounds each Goal Current on its own, as the twin
/// does with the same setting, and lockstep equals it as exactly; the two roundings' runs
/// differ, so each end takes its rounding from the setting.
#[test]
fn lockstep_with_goal_current_to_the_nearest_unit_equals_its_twin() {
    let output = Output::Joint(2);
    let mut fake = fake_config(PlantConfig { duration_s: 1.2, ..PlantConfig::default() });
    let feedback = in_process_quantized(&output, &fake);
    fake.dynamixel.current_rounding = CurrentRounding::Nearest;
    let expected = in_process_quantized(&output, &fake);
    assert!((feedback[1] - expected[1]).abs() > 1e-6, "{feedback:?} vs {expected:?}");
    let run = unique_run("dxl-nearest");
    let o = run_set(&run, &fake, &output);
    let summary = format!("fake {:?}\nbus {:?}\nbridge {:?}", o.fake, o.bus, o.bridge);
    assert!(o.fake.final_state_answered, "{summary}");
    for (got, want) in o.fake.final_alpha_rad.iter().zip(&expected) {
        assert!((got - want).abs() <= 1e-12, "α {got} vs the in-process {want}\n{summary}");
    }
}

/// Devices that do not know Fast Sync Read (an older firmware): the link finds it out at
/// configure and reads with Sync Read; lockstep is as exact.
#[test]
fn a_bus_without_fast_sync_read_is_read_with_sync_read() {
    let output = Output::Joint(2);
    let mut fake = fake_config(PlantConfig { duration_s: 1.2, ..PlantConfig::default() });
    fake.fast_sync_read = false;
    let expected = in_process_quantized(&output, &fake);
    let run = unique_run("dxl-no-fast");
    let o = run_set(&run, &fake, &output);
    let summary = format!("fake {:?}\nbus {:?}\nbridge {:?}", o.fake, o.bus, o.bridge);
    assert!(!o.bus.fast_sync_read, "{summary}");
    assert_eq!(o.fake.fast_sync_reads, 0, "the probe went unanswered: {summary}");
    assert!(o.fake.sync_reads >= o.bus.cycles, "{summary}");
    for (got, want) in o.fake.final_alpha_rad.iter().zip(&expected) {
        assert!((got - want).abs() <= 1e-12, "α {got} vs the in-process {want}\n{summary}");
    }
}

fn total(counts: &[u64]) -> u64 {
    counts.iter().sum()
}

/// Lockstep with seeded dropped replies and damaged CRCs from one servo, read by Fast Sync Read
/// (a damaged block found by its own CRC) and by Sync Read: each is counted, on the id that
/// sent it, by the link as by the fake bus, and named in the bridge's report; the cycle is
/// read again, so the run still equals the in-process one.
#[test]
fn dropped_replies_and_bad_crcs_are_counted_per_id_and_lockstep_stays_exact() {
    for fast in [true, false] {
        dropped_replies_and_bad_crcs(fast);
    }
}

fn dropped_replies_and_bad_crcs(fast: bool) {
    let output = Output::Joint(2);
    let mut fake = fake_config(PlantConfig { duration_s: 1.2, ..PlantConfig::default() });
    fake.seed = 7;
    fake.impair.drop_reply = 0.01;
    fake.impair.bad_crc = 0.01;
    fake.impair.only_id = Some(2);
    fake.dynamixel.fast_sync_read = fast;
    let expected = in_process_quantized(&output, &fake);
    let run = unique_run("dxl-impair");
    let o = run_set(&run, &fake, &output);
    let summary = format!("fast {fast}\nfake {:?}\nbus {:?}\nbridge {:?}", o.fake, o.bus, o.bridge);
    assert_eq!(o.bus.fast_sync_read, fast, "{summary}");
    assert!(o.fake.replies_dropped > 0 && o.fake.replies_damaged > 0, "{summary}");
    // Beyond the cycles the loaded machine let time out whole (every id missing, as id 1's
    // count shows; rare with the lockstep wait of 100 ms), id 2's misses are the drops.
    assert_eq!(o.bus.no_reply_of(2) - o.bus.no_reply_of(1), o.fake.replies_dropped, "{summary}");
    assert_eq!(o.bus.crc_errors_of(2), o.fake.replies_damaged, "{summary}");
    assert_eq!(total(&o.bus.crc_errors), o.fake.replies_damaged, "{summary}");
    let bridge = o.bridge.unwrap();
    assert_eq!(bridge.link.decode_errors.bad_crc, o.fake.replies_damaged, "{summary}");
    assert_eq!(bridge.watchdog_trips, 0, "{summary}");
    let servo = |id: u8| *bridge.servos.iter().find(|s| s.id == id).unwrap();
    assert_eq!(servo(2).crc_errors, o.fake.replies_damaged, "{summary}");
    assert_eq!(servo(2).no_reply, o.bus.no_reply_of(2), "{summary}");
    assert_eq!(servo(1).crc_errors, 0, "{summary}");
    for (got, want) in o.fake.final_alpha_rad.iter().zip(&expected) {
        assert!((got - want).abs() <= 1e-12, "α {got} vs the in-process {want}\n{summary}");
    }
}

/// A servo's Alert (overload) at tick 100: the link reads Hardware Error Status, applies the safe
/// tensions, turns both torques off and fails naming the id and the cause; the controller saw
/// every state up to the fault; the run leaves no shared memory (checked in `run_set`).
#[test]
fn an_alert_is_named_with_its_id_and_cause_after_the_safe_tensions() {
    let output = Output::Joint(2);
    let mut fake = fake_config(PlantConfig { duration_s: 1.0, ..PlantConfig::default() });
    fake.impair.alert = Some(AlertInjection { id: 2, at_tick: 100, hardware_error_status: 0x20 });
    fake.idle_timeout_ms = 300.0;
    let run = unique_run("dxl-alert");
    let o = run_set(&run, &fake, &output);
    let summary = format!("fake {:?}\nbus {:?}\nbridge {:?}", o.fake, o.bus, o.bridge);
    let error = o.bridge.as_ref().expect_err(&summary);
    assert!(error.contains("device 2 reports overload"), "{error}");
    assert!(
        error.contains(&format!(
            "{:?}",
            LinkError::Fault { id: 2, cause: DeviceFault::Overload, status: 0x20 }
        )),
        "{error}"
    );
    assert_eq!(o.fake.ticks, 100, "{summary}");
    assert_eq!(o.commands, 100, "states 0..=99 answered, state 100 carried the Alert: {summary}");
    assert_eq!(o.fake.final_torque, [false, false], "{summary}");
    let bus = DynamixelConfig::default();
    let safe = UdpPlantConfig::default().safe_tension_n;
    let units = [0, 1].map(|t| tension_to_units(bus.actuator(t).unwrap(), safe[t]));
    assert_eq!(o.fake.final_goal_units, units, "the safe tensions went out before the torque off: {summary}");
    assert_eq!(o.bus.alerts[1], 1, "{summary}");
}

/// The servos' Bus Watchdog (100 ms): after 500 ms without an instruction, both servos stop
/// (Goal Current 0: the next state reads no tension though 20 N were commanded) and refuse
/// Goal Current until the error is cleared; the run's end cannot write the safe tensions
/// either.
#[test]
fn a_silent_host_trips_the_servos_bus_watchdog() {
    let pty = FakePty::open(None).unwrap();
    let mut fake = fake_config(PlantConfig { duration_s: 2.0, ..PlantConfig::default() });
    fake.dynamixel.bus_watchdog_ms = 100;
    // Lockstep's longest silence (2 × 40 ms) within the watchdog's 100 ms.
    fake.dynamixel.setup_timeout_ms = 40;
    fake.idle_timeout_ms = 2000.0;
    let config = bridge_config(pty.path().to_str().unwrap(), &fake.dynamixel, Pacing::Lockstep);
    let served = std::thread::spawn(move || {
        let give_up = Instant::now() + Duration::from_secs(30);
        fake::run::<2>(&fake, ArmParams::default(), &pty, || Instant::now() > give_up).unwrap()
    });
    let mut link = DynamixelLink::open(&config).unwrap();
    link.send_hello(2, 1000).unwrap();
    let mut cycle = |k: u64| {
        let state = loop {
            if let Some(s) = link.poll_state(Duration::from_millis(5)).unwrap() {
                break s;
            }
        };
        let command = CommandPayload { state_seq: state.seq, tension_n: [20.0, 20.0], flags: 0 };
        link.send_command(&DeviceCommand { seq: k, command }).unwrap();
        state
    };
    for k in 0..20 {
        cycle(k);
    }
    let before = cycle(20);
    std::thread::sleep(Duration::from_millis(500));
    let after = cycle(21);
    let stopped = cycle(22);
    link.deactivate();
    drop(link);
    let report = served.join().unwrap();
    let tensions = |s: &xneck_bridge::link::DeviceState| s.state.tension_n;
    assert!(tensions(&before).iter().all(|f| (f - 20.0).abs() < 0.2), "{before:?}");
    // The state read at once after the silence: the servos stopped before it.
    assert_eq!(tensions(&after), [0.0, 0.0], "{after:?}\n{report:?}");
    assert_eq!(tensions(&stopped), [0.0, 0.0], "Goal Current refused: {stopped:?}\n{report:?}");
    assert_eq!(report.bus_watchdog_errors, 2, "{report:?}");
    // The two Goal Current writes after the silence and the safe tensions, two servos each.
    assert_eq!(report.goal_writes_refused, 6, "{report:?}");
    assert_eq!(report.final_goal_units, [0, 0], "{report:?}");
    assert_eq!(report.final_torque, [false, false], "{report:?}");
}

/// Real time at 1 kHz, byte pacing at 4 Mbps: the run completes, every tick of the fake bus is
/// stepped and the bridge publishes states (how many deadlines hold is the benchmark's
/// business, not a test's).
#[test]
fn real_time_at_one_kilohertz_completes() {
    let output = Output::Joint(2);
    let fake =
        fake_config(PlantConfig { pacing: Pacing::RealTime, duration_s: 1.0, ..PlantConfig::default() });
    let run = unique_run("dxl-rt");
    let o = run_set(&run, &fake, &output);
    let summary = format!("fake {:?}\nbus {:?}\nbridge {:?}", o.fake, o.bus, o.bridge);
    assert_eq!(o.fake.ticks, 1000, "{summary}");
    let bridge = o.bridge.unwrap();
    assert!(bridge.states_published > 0, "{summary}");
    assert_eq!(bridge.states_published, o.bus.cycles, "{summary}");
}

/// Set-up errors: a missing id and a wrong model number, each named with the id.
#[test]
fn a_missing_id_and_a_wrong_model_are_set_up_errors_naming_the_id() {
    for (change, want) in [
        (
            Box::new(|c: &mut DynamixelConfig| c.actuators[1].id = 9) as Box<dyn Fn(&mut DynamixelConfig)>,
            "id 9 (actuator) did not answer a ping",
        ),
        (
            Box::new(|c: &mut DynamixelConfig| c.actuators[0].model = 1060),
            "id 1 is model 1020, the settings say 1060",
        ),
        (
            Box::new(|c: &mut DynamixelConfig| c.sensors[1].model = 7),
            "id 12 is model 23040, the settings say 7",
        ),
    ] {
        let pty = FakePty::open(None).unwrap();
        let fake = fake_config(PlantConfig::default());
        let mut config = bridge_config(pty.path().to_str().unwrap(), &fake.dynamixel, Pacing::Lockstep);
        change(&mut config.dynamixel);
        // Generous for the ids that answer (a loaded machine); the missing one waits it out.
        // The torque never goes on: no Bus Watchdog to outlast.
        config.dynamixel.setup_timeout_ms = 1000;
        config.dynamixel.bus_watchdog_ms = 0;
        let served = std::thread::spawn(move || {
            let give_up = Instant::now() + Duration::from_secs(5);
            let fake = FakeDynamixelConfig { idle_timeout_ms: 200.0, ..fake };
            fake::run::<2>(&fake, ArmParams::default(), &pty, || Instant::now() > give_up)
        });
        let error = DynamixelLink::open(&config).expect_err(want).to_string();
        assert!(error.contains(want), "{error}");
        served.join().unwrap().unwrap();
    }
}

/// Bad settings: the error names the key.
#[test]
fn bad_settings_name_their_key() {
    let cases: [(&str, &str); 10] = [
        ("[dynamixel]\nbaud = 4500000\n", "invalid setting `dynamixel.baud`"),
        ("[dynamixel]\nbaud = 12345\n", "invalid setting `dynamixel.baud`"),
        (
            "[[dynamixel.actuators]]\nid = 1\ntendon = \"left\"\n[[dynamixel.actuators]]\nid = 1\ntendon = \"right\"\n",
            "invalid setting `dynamixel.actuators[1].id`: must be unique on the bus",
        ),
        (
            "[[dynamixel.actuators]]\nid = 1\ntendon = \"left\"\n",
            "invalid setting `dynamixel.actuators`: every tendon needs an actuator (left and right) (got none for the right tendon)",
        ),
        (
            "[[dynamixel.sensors]]\nid = 11\naddress = 132\nbytes = 2\nindex = 0\n[[dynamixel.sensors]]\nid = 11\naddress = 133\nbytes = 2\nindex = 1\n",
            "invalid setting `dynamixel.sensors[1].address`: must not overlap another register of the same board",
        ),
        (
            "[[dynamixel.sensors]]\nid = 11\nindex = 0\n",
            "invalid setting `dynamixel.sensors`: every joint needs an angle sensor (got none for joint 1)",
        ),
        (
            "[[dynamixel.sensors]]\nid = 1\nindex = 0\n[[dynamixel.sensors]]\nid = 12\nindex = 1\n",
            "invalid setting `dynamixel.sensors[0].id`: must not be an actuator's id",
        ),
        ("[dynamixel]\nreturn_delay_us = 3\n", "invalid setting `dynamixel.return_delay_us`"),
        (
            "[dynamixel]\nbus_watchdog_ms = 200\n",
            "invalid setting `dynamixel.bus_watchdog_ms`: in lockstep must be 0 or longer than the link's longest silence",
        ),
        ("[bridge]\nwatchdog_periods = 0\n", "invalid setting `bridge.watchdog_periods`"),
    ];
    for (text, want) in cases {
        let config: DynamixelBridgeConfig = toml::from_str(text).unwrap();
        let error = config.validate().expect_err(text).to_string();
        assert!(error.starts_with(want), "{text}: {error}");
    }
    let unknown =
        toml::from_str::<DynamixelBridgeConfig>("[dynamixel]\nbaudrate = 1\n").unwrap_err().to_string();
    assert!(unknown.contains("baudrate"), "{unknown}");
    // Goal Current's rounding: error feedback unless set; a value it does not know names the key.
    assert_eq!(DynamixelConfig::default().current_rounding, CurrentRounding::ErrorFeedback);
    let nearest: DynamixelBridgeConfig =
        toml::from_str("[dynamixel]\ncurrent_rounding = \"nearest\"\n").unwrap();
    assert_eq!(nearest.dynamixel.current_rounding, CurrentRounding::Nearest);
    let feedback: DynamixelBridgeConfig =
        toml::from_str("[dynamixel]\ncurrent_rounding = \"error-feedback\"\n").unwrap();
    assert_eq!(feedback.dynamixel.current_rounding, CurrentRounding::ErrorFeedback);
    let rounding = toml::from_str::<DynamixelBridgeConfig>("[dynamixel]\ncurrent_rounding = \"round\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        rounding.contains("current_rounding") && rounding.contains("unknown variant `round`"),
        "{rounding}"
    );
    assert!(rounding.contains("error-feedback") && rounding.contains("nearest"), "{rounding}");
    DynamixelBridgeConfig::default().validate().unwrap();
}
