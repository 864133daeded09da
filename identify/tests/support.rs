//! Synthetic records for the identification tests: the default excitation, the target sensors
//! (4096 counts per revolution, σ = 0.1 N).

#![allow(dead_code)]

use xneck_common::ArmParams;
use xneck_identify::{Record, synthetic};
use xneck_plant::excitation::ExcitationConfig;
use xneck_plant::sensors::{SensorConfig, Sensors};

/// The target sensors, seeded.
pub fn sensors(seed: u64) -> Sensors {
    Sensors::new(&SensorConfig {
        encoder_counts_per_rev: 4096,
        tension_noise_n: 0.1,
        seed,
        ..SensorConfig::default()
    })
    .unwrap()
}

/// A record of `params`'s N-X arm under `excitation` at 1 kHz.
pub fn record<const N: usize>(params: &ArmParams, excitation: &ExcitationConfig, seed: u64) -> Record {
    excitation.validate(10.0, 50.0).unwrap();
    synthetic::record::<N>(params, &excitation.sequence(), &mut sensors(seed), 1000.0).unwrap()
}
