//! Recovery study (docs/identification.md): seeded parameter sets off the defaults (±20 %, the
//! friction ±50 %), a record of the default excitation with the sensors, the fit from the
//! defaults; prints each parameter's error, its standard error and whether its 95 % interval holds
//! the truth.
//!
//! `cargo run --release -p xneck-identify --example recovery_study -- FIRST_SEED COUNT`: one noise
//! draw for each of COUNT parameter sets.
//! `… -- --coverage SEED DRAWS`: one parameter set, DRAWS independent draws of the sensors' noise
//! (encoder phase and tension noise): how often each interval holds the truth, against the
//! nominal 95 %.
//! `--joints N` (default 2) and `--excitation FILE.toml` (an `[excitation]` table, as in an
//! experiment; default the default excitation) choose the arm and what it plays.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::time::Instant;
use xneck_common::ArmParams;
use xneck_identify::synthetic::{self, perturbed};
use xneck_identify::{FitOptions, FreeParam, Identification, identify};
use xneck_plant::excitation::{ExcitationConfig, TensionSequence};
use xneck_plant::sensors::{SensorConfig, Sensors};

const USAGE: &str = "usage: recovery_study [--joints N] [--excitation FILE.toml] [--coverage] SEED COUNT";

fn main() -> Result<(), String> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    // Another excitation than the default: a file with an `[excitation]` table, as in an experiment.
    let excitation = match take_option(&mut args, "--excitation")? {
        Some(path) => {
            let text = std::fs::read_to_string(&path).map_err(|e| format!("{path}: {e}"))?;
            let file: toml::Table = toml::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
            let table = file.get("excitation").ok_or(format!("{path}: no [excitation] table"))?;
            table.clone().try_into::<ExcitationConfig>().map_err(|e| format!("{path}: {e}"))?
        }
        None => ExcitationConfig::default(),
    };
    let sequence = excitation.sequence();
    let joints = match take_option(&mut args, "--joints")? {
        Some(n) => n.parse().map_err(|_| format!("--joints {n}: not a joint count\n{USAGE}"))?,
        None => 2,
    };
    let coverage = args.iter().position(|a| a == "--coverage").map(|i| args.remove(i)).is_some();
    let numbers = args
        .iter()
        .map(|a| a.parse::<u64>().map_err(|_| format!("{a}: not a number\n{USAGE}")))
        .collect::<Result<Vec<_>, _>>()?;
    let (first, count) = (numbers.first().copied().unwrap_or(11), numbers.get(1).copied().unwrap_or(1));
    // (parameter set, noise seed, encoder phase) of each fit: a coverage draw also draws where the
    // encoder's counts lie (uniform over a count), the rest of a real encoder's error at a rest.
    let cases: Vec<(u64, u64, f64)> = if coverage {
        let mut phases = Xoshiro256PlusPlus::seed_from_u64(first);
        (0..count).map(|draw| (first, 1000 + draw, phases.random::<f64>() - 0.5)).collect()
    } else {
        (first..first + count).map(|seed| (seed, seed, 0.0)).collect()
    };
    let mut held = vec![0usize; FreeParam::DEFAULT.len()];
    let mut fits = 0usize;
    for (set, noise_seed, phase) in cases {
        let truth = perturbed(set);
        let started = Instant::now();
        let (fit, widest_deg) = match fit_one(joints, &truth, &sequence, noise_seed, phase) {
            Ok(fit) => fit,
            Err(refusal) => {
                println!("set {set}, noise {noise_seed}: refused: {refusal}");
                continue;
            }
        };
        print!(
            "set {set}, noise {noise_seed} ({:.1} s, |α| up to {:.1}°):",
            started.elapsed().as_secs_f64(),
            widest_deg
        );
        fits += 1;
        for (i, e) in fit.parameters.iter().enumerate() {
            let true_value = FreeParam::parse(e.name).unwrap().get(&truth);
            let holds = (e.ci95_low..=e.ci95_high).contains(&true_value);
            held[i] += usize::from(holds);
            print!(
                " {} {:+.3} % (se {:.3} %: encoder {:.3} %, tension {:.3} %){}",
                e.name,
                100.0 * (e.estimate / true_value - 1.0),
                100.0 * e.standard_error / true_value.abs(),
                100.0 * e.standard_error_quantization / true_value.abs(),
                100.0 * e.standard_error_tension / true_value.abs(),
                if holds { "" } else { " outside" }
            );
        }
        println!();
    }
    let total: usize = held.iter().sum();
    println!("true values inside their 95 % interval: {total} of {}", fits * held.len());
    for (param, inside) in FreeParam::DEFAULT.iter().zip(&held) {
        println!("  {}: {inside} of {fits}", param.name());
    }
    Ok(())
}

/// Removes `name VALUE` from `args` and returns the value.
fn take_option(args: &mut Vec<String>, name: &str) -> Result<Option<String>, String> {
    let Some(i) = args.iter().position(|a| a == name) else { return Ok(None) };
    if i + 1 >= args.len() {
        return Err(format!("{name} needs a value\n{USAGE}"));
    }
    Ok(Some(args.drain(i..i + 2).nth(1).unwrap_or_default()))
}

/// One record of the `joints`-X arm `truth` under the excitation's `sequence`, the tension noise drawn from `noise_seed`,
/// the encoder at `phase` counts, and its fit from the defaults; with the record's largest |α| (°).
fn fit_one(
    joints: usize,
    truth: &ArmParams,
    sequence: &TensionSequence,
    noise_seed: u64,
    phase: f64,
) -> Result<(Identification, f64), String> {
    let sensors = SensorConfig {
        encoder_counts_per_rev: 4096,
        tension_noise_n: 0.1,
        encoder_phase_counts: phase,
        seed: noise_seed,
    };
    let mut sensors = Sensors::new(&sensors).map_err(|e| e.to_string())?;
    let record =
        xneck_common::with_joints!(joints, N => synthetic::record::<N>(truth, sequence, &mut sensors, 1000.0))
            .map_err(|e| e.to_string())?;
    let widest_deg = record.alpha_rad.iter().fold(0.0_f64, |m, a| m.max(a.abs())).to_degrees();
    identify(&record, &ArmParams::default(), &FitOptions { seed: noise_seed, ..FitOptions::default() })
        .map(|fit| (fit, widest_deg))
        .map_err(|e| e.to_string())
}
