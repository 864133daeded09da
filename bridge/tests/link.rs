//! Fake device ↔ bridge ↔ controller in one process over loopback UDP and iceoryx2, with
//! impairments: every injected fault shows in the counters, and lockstep stays bit-for-bit equal
//! to the sim plant's in-process run through loss, duplication, reordering and corruption.

mod common;

use common::*;
use xneck_bridge::config::UdpPlantConfig;
use xneck_bridge::impair::Impairment;
use xneck_common::Output;
use xneck_plant::config::{Pacing, PlantConfig};

const DURATION_S: f64 = 2.0;

fn rough_link() -> Impairment {
    Impairment {
        latency_ms: 0.0,
        loss_probability: 0.04,
        duplicate_probability: 0.04,
        corrupt_probability: 0.04,
        reorder_probability: 0.03,
    }
}

#[test]
fn lockstep_through_an_impaired_link_equals_the_in_process_run() {
    let output = Output::Joint(2);
    let expected = in_process_final_alpha(&output, DURATION_S);
    let run = unique_run("lossy");
    let device = device_config(DURATION_S);
    let set = Set {
        device: xneck_bridge::device::FakeDeviceConfig {
            seed: 7,
            resend_timeout_ms: 5.0,
            impair_send: rough_link(),
            impair_receive: rough_link(),
            ..device
        },
        // Watchdog far beyond any stall of a shared machine: lockstep must stay exact.
        bridge: UdpPlantConfig {
            watchdog_periods: 10_000,
            idle_timeout_ms: 300.0,
            ..UdpPlantConfig::default()
        },
        output,
    };
    let Reports { device: d, bridge: b, controller: c } = run_set(&run, &set);
    let summary = format!("device {d:?}\nbridge {b:?}\ncontroller {c:?}");
    let ticks = (DURATION_S * 1000.0) as u64;

    assert_eq!(bits(&d.final_alpha_rad), expected, "{summary}");
    assert_eq!(bits(&b.final_alpha_rad), expected, "{summary}");
    assert_eq!(
        (d.states_sent, d.commands_applied, d.final_state_answered),
        (ticks + 1, ticks, true),
        "{summary}"
    );
    assert_eq!(
        (b.states_published, b.states_missing, b.last_state_seq),
        (ticks + 1, 0, Some(ticks)),
        "{summary}"
    );

    // Every impairment was exercised, both ways.
    let (tx, rx) = (d.injected.send, d.injected.receive);
    for counts in [tx, rx] {
        assert!(
            counts.lost > 0 && counts.duplicated > 0 && counts.corrupted > 0 && counts.reordered > 0,
            "{summary}"
        );
        assert_eq!(
            counts.released + counts.in_flight,
            counts.offered - counts.lost + counts.duplicated,
            "{summary}"
        );
        assert_eq!(counts.overflowed, 0);
    }
    // The device sends all it holds before it exits.
    assert_eq!(tx.in_flight, 0);
    // Device → bridge: every copy released arrived (loopback loses nothing), each corrupted one
    // failed to decode and nothing else did.
    assert_eq!(b.link.packets_received, tx.released - d.send_errors, "{summary}");
    assert_eq!(b.link.decode_errors.total(), tx.corrupted, "{summary}");
    assert_eq!(b.link.foreign_packets, 0);
    assert_eq!(
        b.states_received,
        b.states_published + b.states_duplicate + b.states_out_of_order,
        "every valid state is published once or counted as a repeat: {summary}"
    );
    assert!(b.states_duplicate > 0 && b.commands_retransmitted > 0, "{summary}");
    // Bridge → device: the same on the way back, but for copies still held back (delayed or
    // reordered) when the device ended.
    let undecoded = rx.corrupted - d.decode_errors.total();
    assert!(d.decode_errors.total() <= rx.corrupted && undecoded <= rx.in_flight, "{summary}");
    assert!(rx.offered <= b.link.packets_sent, "{summary}");
    // Only answers sent after the device finished can be missing (a repeat of the final state).
    assert!(b.link.packets_sent - rx.offered <= 4, "{summary}");
    assert_eq!(
        d.commands_received,
        d.commands_applied + u64::from(d.final_state_answered) + d.commands_out_of_order + d.commands_stale,
        "{summary}"
    );
    assert!(d.commands_out_of_order > 0 && d.states_resent > 0, "{summary}");
    // Nothing tripped, nothing was refused for its values.
    assert_eq!((d.watchdog_trips, b.watchdog_trips, b.safe_commands_sent), (0, 0, 0), "{summary}");
    assert_eq!(b.commands_forwarded, b.states_published, "{summary}");
    assert_eq!(c.commands_sent, b.commands_received, "{summary}");
    assert_eq!(b.fault, None);
}

#[test]
fn real_time_through_a_lossy_link_accounts_for_every_tick() {
    let run = unique_run("rt");
    let lossy = Impairment { loss_probability: 0.05, corrupt_probability: 0.05, ..Impairment::default() };
    let set = Set {
        device: xneck_bridge::device::FakeDeviceConfig {
            seed: 3,
            impair_send: lossy,
            // Latency adds one to two periods to every answer: the device applies late answers.
            impair_receive: Impairment { latency_ms: 1.5, ..lossy },
            ..device_with(PlantConfig { pacing: Pacing::RealTime, duration_s: 0.5, ..PlantConfig::default() })
        },
        bridge: UdpPlantConfig {
            watchdog_periods: 10_000,
            idle_timeout_ms: 300.0,
            ..UdpPlantConfig::default()
        },
        output: Output::Joint(2),
    };
    let Reports { device: d, bridge: b, .. } = run_set(&run, &set);
    let summary = format!("device {d:?}\nbridge {b:?}");
    let ticks = 500;
    assert_eq!(d.states_sent, ticks + 1, "{summary}");
    // Every tick applied a command or held the last one.
    assert_eq!(d.commands_applied + d.deadline_misses, ticks, "{summary}");
    assert!(d.late_commands_applied > 0, "{summary}");
    let (tx, rx) = (d.injected.send, d.injected.receive);
    assert_eq!(b.link.decode_errors.total(), tx.corrupted, "{summary}");
    // Copies still held back (delayed, reordered) when the device ended were never decoded.
    let undecoded = rx.corrupted - d.decode_errors.total();
    assert!(d.decode_errors.total() <= rx.corrupted && undecoded <= rx.in_flight, "{summary}");
    // No re-sends in real time: a state is published unless it was lost or corrupted.
    let last = b.last_state_seq.unwrap();
    assert_eq!(b.states_published + b.states_missing, last + 1, "{summary}");
    assert_eq!(b.states_published, tx.released - tx.corrupted - (ticks - last), "{summary}");
    assert_eq!(d.watchdog_trips, 0, "{summary}");
}
