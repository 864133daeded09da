//! The Dynamixel link's cycle allocates nothing: against the fake bus (on another thread, whose
//! allocations the counter does not see), many lockstep and real-time cycles (Sync Write of
//! Goal Current by error feedback, the default, Fast Sync Read or Sync Read of the present block, Bulk Read of a load-cell
//! board, the velocity estimate and the tension loop) run inside the counted region after a
//! warm-up.

use std::time::{Duration, Instant};
use xneck_bridge::dynamixel::config::{DynamixelBridgeConfig, Quantity, SensorConfig};
use xneck_bridge::dynamixel::fake::{self, FakeDynamixelConfig, FakePty};
use xneck_bridge::dynamixel::link::DynamixelLink;
use xneck_bridge::dynamixel::{LOAD_CELL_BOARD, PRESENT_LAST};
use xneck_bridge::link::{DeviceCommand, DeviceLink};
use xneck_bridge::protocol::CommandPayload;
use xneck_common::ArmParams;
use xneck_plant::config::{Pacing, PlantConfig};

fn cycles(link: &mut DynamixelLink, from: u64, n: u64) {
    for k in from..from + n {
        let state = loop {
            if let Some(s) = link.poll_state(Duration::from_millis(5)).unwrap() {
                break s;
            }
        };
        let command =
            CommandPayload { state_seq: state.seq, tension_n: [20.0 + (k % 7) as f64, 15.0], flags: 0 };
        link.send_command(&DeviceCommand { seq: k, command }).unwrap();
    }
}

#[test]
fn the_link_cycle_allocates_nothing() {
    for (pacing, fast) in [(Pacing::Lockstep, true), (Pacing::RealTime, true), (Pacing::Lockstep, false)] {
        let pty = FakePty::open(None).unwrap();
        let mut fake_config = FakeDynamixelConfig {
            plant: PlantConfig { pacing, duration_s: 2.0, ..PlantConfig::default() },
            idle_timeout_ms: 200.0,
            ..FakeDynamixelConfig::default()
        };
        fake_config.dynamixel.fast_sync_read = fast;
        // Load cells on a board of their own outside the present block: a Bulk Read and the
        // tension loop every cycle.
        for index in 0..2 {
            fake_config.dynamixel.sensors.push(SensorConfig {
                id: 21,
                model: LOAD_CELL_BOARD,
                address: PRESENT_LAST + 1 + 4 * index as u16,
                bytes: 4,
                signed: true,
                quantity: Quantity::TendonTension,
                index,
                scale: 0.001,
                offset: 0.0,
            });
        }
        let mut config =
            DynamixelBridgeConfig { dynamixel: fake_config.dynamixel.clone(), pacing, ..Default::default() };
        config.dynamixel.port = pty.path().to_str().unwrap().into();
        let served = std::thread::spawn(move || {
            let give_up = Instant::now() + Duration::from_secs(60);
            fake::run::<2>(&fake_config, ArmParams::default(), &pty, || Instant::now() > give_up).unwrap()
        });
        let mut link = DynamixelLink::open(&config).unwrap();
        link.send_hello(2, 1000).unwrap();
        cycles(&mut link, 0, 50);
        let counted = allocation_counter::measure(|| cycles(&mut link, 50, 300));
        assert_eq!(counted.count_total, 0, "{pacing:?}, fast {fast}: {counted:?}");
        assert!(link.bus_counters().bulk_read_ns.0 > 0, "the Bulk Read ran");
        assert_eq!(link.bus_counters().fast_sync_read, fast);
        drop(link);
        served.join().unwrap();
    }
}
