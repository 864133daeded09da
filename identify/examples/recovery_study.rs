//! Recovery study (docs/identification.md): seeded parameter sets off the defaults (±20 %, the
//! friction ±50 %), a record of the default excitation with the sensors, the fit from the
//! defaults; prints each parameter's error and whether its 95 % interval holds the truth.
//!
//! `cargo run --release -p xneck-identify --example recovery_study -- FIRST_SEED COUNT`

use std::time::Instant;
use xneck_common::ArmParams;
use xneck_identify::synthetic::{self, perturbed};
use xneck_identify::{FitOptions, FreeParam, identify};
use xneck_plant::excitation::ExcitationConfig;
use xneck_plant::sensors::{SensorConfig, Sensors};

fn main() {
    let args: Vec<u64> = std::env::args().skip(1).map(|a| a.parse().expect("FIRST_SEED COUNT")).collect();
    let (first, count) = (args.first().copied().unwrap_or(11), args.get(1).copied().unwrap_or(1));
    let excitation = ExcitationConfig::default();
    let (mut inside, mut total) = (0, 0);
    for seed in first..first + count {
        let truth = perturbed(seed);
        let sensors = SensorConfig { encoder_counts_per_rev: 4096, tension_noise_n: 0.1, seed };
        let record = synthetic::record::<2>(
            &truth,
            &excitation.sequence(),
            &mut Sensors::new(&sensors).unwrap(),
            1000.0,
        )
        .unwrap();
        let started = Instant::now();
        let fit =
            match identify(&record, &ArmParams::default(), &FitOptions { seed, ..FitOptions::default() }) {
                Ok(fit) => fit,
                Err(e) => {
                    println!("seed {seed}: refused: {e}");
                    continue;
                }
            };
        print!("seed {seed} ({:.1} s):", started.elapsed().as_secs_f64());
        for e in &fit.parameters {
            let true_value = FreeParam::parse(e.name).unwrap().get(&truth);
            let holds = (e.ci95_low..=e.ci95_high).contains(&true_value);
            inside += usize::from(holds);
            total += 1;
            print!(
                " {} {:+.3} %{}",
                e.name,
                100.0 * (e.estimate / true_value - 1.0),
                if holds { "" } else { " (outside)" }
            );
        }
        println!();
    }
    println!("true values inside their 95 % interval: {inside} of {total}");
}
