//! Synthetic records for the identification tests: seeded parameter sets off the defaults, the
//! default excitation, the sensors (4096 counts per revolution, σ = 0.1 N).

#![allow(dead_code)]

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use xneck_common::ArmParams;
use xneck_identify::{FreeParam, Record, synthetic};
use xneck_plant::excitation::ExcitationConfig;
use xneck_plant::sensors::{SensorConfig, Sensors};

/// The defaults with each fitted parameter off by up to ±20 % (the friction ±50 %), seeded.
pub fn perturbed(seed: u64) -> ArmParams {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut p = ArmParams::default();
    for param in FreeParam::DEFAULT {
        let span = if param == FreeParam::PivotFriction { 0.5 } else { 0.2 };
        let value = param.get(&p) * (1.0 + span * (2.0 * rng.random::<f64>() - 1.0));
        param.set(&mut p, value);
    }
    p
}

/// The sensors, seeded.
pub fn sensors(seed: u64) -> Sensors {
    Sensors::new(&SensorConfig { encoder_counts_per_rev: 4096, tension_noise_n: 0.1, seed }).unwrap()
}

/// A record of `params`'s N-X arm under `excitation` at 1 kHz.
pub fn record<const N: usize>(params: &ArmParams, excitation: &ExcitationConfig, seed: u64) -> Record {
    excitation.validate(10.0, 50.0).unwrap();
    synthetic::record::<N>(params, &excitation.sequence(), &mut sensors(seed), 1000.0).unwrap()
}
