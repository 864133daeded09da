//! Records of a simulated arm, made in-process: the plant under a tension sequence, seen through
//! the sensors, sampled as `xneck-plant`'s `run` records (row k: α at t_k, the tension applied
//! over (t_{k−1}, t_k]; row 0: the initial tension, the arm at rest in its equilibrium).

use crate::free::FreeParam;
use crate::record::Record;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use xneck_common::{ArmParams, ModelError, TendonArm, TendonVector};
use xneck_plant::arm::{ArmPlant, DEFAULT_STEP_S};
use xneck_plant::excitation::TensionSequence;
use xneck_plant::sensors::Sensors;

/// The defaults with each of [`FreeParam::DEFAULT`] off by up to ±20 % (the pivot friction
/// ±50 %), uniformly, seeded: an arm unknown to a fit that starts from the defaults.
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

/// The record of `params`'s arm under `sequence` for its duration, at `rate_hz`, through
/// `sensors`. The tension of each period is the sequence's at the period's start.
pub fn record<const N: usize>(
    params: &ArmParams,
    sequence: &TensionSequence,
    sensors: &mut Sensors,
    rate_hz: f64,
) -> Result<Record, ModelError> {
    let period_s = 1.0 / rate_hz;
    let substeps = (period_s / DEFAULT_STEP_S).round().max(1.0) as usize;
    let step_s = period_s / substeps as f64;
    let ticks = (sequence.duration_s() * rate_hz).round() as usize;
    let initial = sequence.tension_at(0.0);
    let (mut plant, _) = ArmPlant::at_equilibrium(TendonArm::<N>::new(*params)?, &initial)?;
    let mut out = Record { joints: N, time_s: vec![], alpha_rad: vec![], tension_n: vec![] };
    let mut push = |time_s: f64, plant: &ArmPlant<N>, applied: &TendonVector, out: &mut Record| {
        out.time_s.push(time_s);
        out.alpha_rad.extend(sensors.alpha(&plant.state().alpha).iter());
        out.tension_n.push(sensors.tensions(applied));
    };
    push(0.0, &plant, &initial, &mut out);
    for tick in 0..ticks {
        let applied = sequence.tension_at(tick as f64 * period_s);
        for _ in 0..substeps {
            plant.step(&applied, step_s);
        }
        push((tick + 1) as f64 * period_s, &plant, &applied, &mut out);
    }
    Ok(out)
}
