//! The Dynamixel bus's benchmark (`docs/dynamixel.md`, "Measured"): the real-time set (fake bus
//! with byte pacing, the bridge on the Dynamixel link, the real controller and shaper over
//! iceoryx2) at a rate and baud, then the tracking of the bus's quantization against the sim
//! plant's in-process run.
//!
//! `cargo run -p xneck-bridge --example dynamixel_bench -- [RATE_HZ] [BAUD] [SECONDS] [fifo|-]
//! [sync]` (defaults 1000, 4000000, 10; `sync`: the present block by Sync Read, not Fast Sync
//! Read). The controller thread runs at 1 kHz's settings
//! (`tests/common`), so only the 1 kHz run is the default experiment's loop; at other rates it
//! measures the bus. Prints markdown rows; asserts nothing.

#[path = "../tests/common/mod.rs"]
mod common;

use common::dynamixel::{bridge_config, fake_config, in_process, run_set_with, twin};
use common::unique_run;
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::dynamixel::config::{
    ActuatorConfig, CurrentRounding, DynamixelConfig, Quantity, SensorConfig,
};
use xneck_bridge::dynamixel::fake::FakePty;
use xneck_bridge::dynamixel::units::{CurrentQuantizer, VelocityFilter, units_to_tension};
use xneck_common::Output;
use xneck_plant::config::{Pacing, PlantConfig};
use xneck_plant::signal_path::{Direct, SignalPath};

fn mean_max_us((sum, max): (u64, u64), n: u64) -> String {
    format!("{:.1} / {:.1}", sum as f64 / n.max(1) as f64 * 1e-3, max as f64 * 1e-3)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: f64| args.get(i).map_or(default, |a| a.parse().expect("a number"));
    let (rate_hz, baud, seconds) = (arg(0, 1000.0), arg(1, 4e6) as u32, arg(2, 10.0));
    // `fifo`: SCHED_FIFO (priority 70) and locked memory for this process before its threads
    // start (they inherit it), as `[bridge] realtime` and `[plant.realtime]` would do per process.
    if args.get(3).is_some_and(|a| a == "fifo") {
        let granted = xneck_runtime::realtime::apply(&xneck_common::settings::RealtimeOptions {
            fifo_priority: Some(70),
            lock_memory: true,
            ..Default::default()
        });
        println!("real time: {granted:?}");
    }
    let output = Output::Joint(2);
    let mut fake = fake_config(PlantConfig {
        pacing: Pacing::RealTime,
        rate_hz,
        duration_s: seconds,
        ..PlantConfig::default()
    });
    fake.dynamixel.baud = baud;
    fake.dynamixel.fast_sync_read = args.get(4).is_none_or(|a| a != "sync");
    let pty = FakePty::open(None).unwrap();
    let mut config = bridge_config(pty.path().to_str().unwrap(), &fake.dynamixel, Pacing::RealTime);
    config.bridge.device_period_ms = 1e3 / rate_hz;
    config.dynamixel.reply_timeout_us = (0.7e6 / rate_hz) as u32;
    let run = unique_run("dxl-bench");
    // The bridge ends with the fake bus: the cycles a bridge would poll the silent bus after the
    // run (its idle time-out, 300 ms: 3 % of a 10 s run) are no deadline misses of the run.
    let o = run_set_with(&run, &fake, &output, config, pty, true);
    let (f, b) = (&o.fake, &o.bus);
    let bridge = o.bridge.expect("the bridge ran");
    let ticks = f.ticks;
    // The link's ticks of the run are states 0..=ticks (state 0 at the Torque Enable); the one
    // in flight when the bus ended may fail too.
    let missed = b.failed_cycles + b.ticks_skipped;
    println!(
        "| rate | baud | ticks | missed ticks (link: no state in its period) | fake: a period without a new Goal Current | link cycles / failed / ticks skipped |"
    );
    println!(
        "| {rate_hz} Hz | {baud} | {ticks} | {missed} ({:.3} %) | {} ({:.3} %) | {} / {} / {} |",
        100.0 * missed as f64 / ticks.max(1) as f64,
        f.deadline_misses,
        100.0 * f.deadline_misses as f64 / ticks.max(1) as f64,
        b.cycles,
        b.failed_cycles,
        b.ticks_skipped
    );
    let n = b.cycles + b.failed_cycles;
    println!();
    println!(
        "| per cycle (µs, mean / max) | start past the tick | read instruction to first reply byte | to last reply | Bulk Read | state to command (bridge, controller) | Sync Write (port write) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    println!(
        "| measured by the link ({}) | {} | {} | {} | {} | {} | {} |",
        if b.fast_sync_read { "Fast Sync Read" } else { "Sync Read" },
        mean_max_us(b.start_late_ns, n),
        mean_max_us(b.first_reply_ns, n),
        mean_max_us(b.sync_read_ns, n),
        mean_max_us(b.bulk_read_ns, n),
        mean_max_us(b.answer_ns, b.cycles),
        mean_max_us(b.write_ns, n),
    );
    let per = |ns: u64| ns as f64 / n.max(1) as f64 * 1e-3;
    println!(
        "| wire-time model (fake, per cycle) | | read instruction {:.1} + return delay {:.1} | + replies {:.1} | (in the read columns) | | {:.1} |",
        per(f.wire.read_instructions_ns),
        per(f.wire.return_delay_ns),
        per(f.wire.replies_ns),
        per(f.wire.sync_write_ns),
    );
    println!();
    println!(
        "late replies (past their wire-time schedule by > 50 µs): {} of {}",
        f.wire.late_replies, f.replies_sent
    );
    println!(
        "bridge: states published {}, watchdog trips {}",
        bridge.states_published, bridge.watchdog_trips
    );
    // Tracking: the bus's quantization (lockstep through the bus equals it to 1e-12 rad, see
    // tests/dynamixel.rs) against the sim plant's run of the same move, then each part of it
    // alone: which one moves α₂.
    let lockstep = fake_config(PlantConfig { rate_hz, duration_s: 2.0, ..PlantConfig::default() });
    let sim = in_process(&output, &lockstep, &mut Direct);
    println!();
    println!("| tracking α₂, 2 s, {rate_hz} Hz, against the sim plant | max abs Δα₂ (°) | at the end (°) |");
    println!("| --- | --- | --- |");
    let twin_path = twin(&lockstep);
    // The default bus (Goal Current by error feedback), and the same bus rounding each cycle to
    // the nearest unit on its own.
    let bus = &lockstep.dynamixel;
    assert_eq!(bus.current_rounding, CurrentRounding::ErrorFeedback);
    let nearest = DynamixelConfig { current_rounding: CurrentRounding::Nearest, ..bus.clone() };
    let cutoff = |hz: Option<f64>| DynamixelConfig { velocity_cutoff_hz: hz, ..bus.clone() };
    let unit = |bus: &DynamixelConfig, scale: f64| {
        let mut finer = bus.clone();
        for a in &mut finer.actuators {
            a.current_unit_ma *= scale;
        }
        finer
    };
    let (c100, c50, raw) = (cutoff(Some(100.0)), cutoff(Some(50.0)), cutoff(None));
    let (half, quarter, eighth) = (unit(bus, 0.5), unit(bus, 0.25), unit(bus, 0.125));
    let (n_half, n_quarter, n_eighth) = (unit(&nearest, 0.5), unit(&nearest, 0.25), unit(&nearest, 0.125));
    let parts: [(&str, Parts); 20] = [
        (
            "the bus (encoders, velocity estimate, current units by error feedback)",
            Parts::new(bus, rate_hz, true, true, true),
        ),
        ("the bus, current units to the nearest", Parts::new(&nearest, rate_hz, true, true, true)),
        ("encoder counts alone (α̇ exact)", Parts::new(bus, rate_hz, true, false, false)),
        ("velocity estimate alone (on exact α)", Parts::new(bus, rate_hz, false, true, false)),
        ("encoders and velocity estimate (current exact)", Parts::new(bus, rate_hz, true, true, false)),
        ("current units alone, error feedback", Parts::new(bus, rate_hz, false, false, true)),
        ("current units alone, nearest", Parts::new(&nearest, rate_hz, false, false, true)),
        ("the bus, α̇ low-passed at 100 Hz", Parts::new(&c100, rate_hz, true, true, true)),
        ("the bus, α̇ low-passed at 50 Hz", Parts::new(&c50, rate_hz, true, true, true)),
        ("the bus, α̇ the raw difference", Parts::new(&raw, rate_hz, true, true, true)),
        (
            "current units of 1/2 the size alone, error feedback",
            Parts::new(&half, rate_hz, false, false, true),
        ),
        (
            "current units of 1/4 the size alone, error feedback",
            Parts::new(&quarter, rate_hz, false, false, true),
        ),
        (
            "current units of 1/8 the size alone, error feedback",
            Parts::new(&eighth, rate_hz, false, false, true),
        ),
        ("current units of 1/2 the size alone, nearest", Parts::new(&n_half, rate_hz, false, false, true)),
        ("current units of 1/4 the size alone, nearest", Parts::new(&n_quarter, rate_hz, false, false, true)),
        ("current units of 1/8 the size alone, nearest", Parts::new(&n_eighth, rate_hz, false, false, true)),
        (
            "the bus, current units of 1/2 the size, error feedback",
            Parts::new(&half, rate_hz, true, true, true),
        ),
        (
            "the bus, current units of 1/4 the size, error feedback",
            Parts::new(&quarter, rate_hz, true, true, true),
        ),
        ("the bus, current units of 1/2 the size, nearest", Parts::new(&n_half, rate_hz, true, true, true)),
        (
            "the bus, current units of 1/4 the size, nearest",
            Parts::new(&n_quarter, rate_hz, true, true, true),
        ),
    ];
    for (name, mut path) in parts {
        let run = in_process(&output, &lockstep, &mut path);
        let worst = run.iter().zip(&sim).map(|(q, s)| (q[1] - s[1]).abs()).fold(0.0, f64::max);
        let end = (run.last().unwrap()[1] - sim.last().unwrap()[1]).abs();
        println!("| {name} | {:.4} | {:.4} |", worst.to_degrees(), end.to_degrees());
    }
    let twin_run = in_process(&output, &lockstep, &mut twin_path.clone());
    let all = in_process(&output, &lockstep, &mut Parts::new(bus, rate_hz, true, true, true));
    assert_eq!(twin_run, all, "the parts together are the twin");
    let final_rt = f.final_alpha_rad[1];
    let sim_rt = in_process(&output, &fake, &mut Direct);
    println!(
        "real-time run's final α₂ vs the sim plant's: {:.4}° vs {:.4}° (Δ {:.4}°)",
        final_rt.to_degrees(),
        sim_rt.last().unwrap()[1].to_degrees(),
        (final_rt - sim_rt.last().unwrap()[1]).abs().to_degrees()
    );
}

/// The bus's quantization in parts, each on or off (all on: the twin's).
struct Parts {
    encoders: Option<[SensorConfig; 2]>,
    velocity: Option<VelocityFilter<2>>,
    actuators: Option<[ActuatorConfig; 2]>,
    quantizers: [CurrentQuantizer; 2],
}

impl Parts {
    fn new(bus: &DynamixelConfig, rate_hz: f64, encoders: bool, velocity: bool, current: bool) -> Self {
        let encoder = |j: usize| {
            bus.sensors.iter().find(|s| s.quantity == Quantity::JointAngle && s.index == j).unwrap().clone()
        };
        let period = std::time::Duration::from_secs_f64(1e3 / rate_hz * 1e-3).as_secs_f64();
        Self {
            encoders: encoders.then(|| [encoder(0), encoder(1)]),
            velocity: velocity.then(|| VelocityFilter::new(period, bus.velocity_cutoff_hz)),
            actuators: current.then(|| [bus.actuator(0).unwrap().clone(), bus.actuator(1).unwrap().clone()]),
            quantizers: [CurrentQuantizer::new(bus.current_rounding); 2],
        }
    }
}

impl SignalPath for Parts {
    fn angles(&self, alpha: &[f64], out: &mut [f64]) {
        for j in 0..2 {
            out[j] = self.encoders.as_ref().map_or(alpha[j], |e| e[j].quantize(alpha[j]));
        }
    }

    fn measure(&mut self, alpha: &[f64], alpha_dot: &[f64], out_alpha: &mut [f64], out_rate: &mut [f64]) {
        self.angles(alpha, out_alpha);
        match &mut self.velocity {
            Some(v) => out_rate.copy_from_slice(&v.update(out_alpha)),
            None => out_rate.copy_from_slice(alpha_dot),
        }
    }

    fn apply(&mut self, f: [f64; 2]) -> [f64; 2] {
        let limits = UdpPlantConfig::default();
        let f = f.map(|f| f.clamp(limits.f_min_n, limits.f_max_n));
        match &self.actuators {
            Some(a) => [0, 1].map(|t| units_to_tension(&a[t], self.quantizers[t].units(&a[t], f[t]))),
            None => f,
        }
    }
}
