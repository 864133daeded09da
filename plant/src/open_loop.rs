//! Open-loop tension-step experiment (the paper's Fig. 2): rest at the equilibrium of `from`,
//! then the tensions jump to `to` at t = 0 and stay.

use crate::arm::{ArmPlant, ArmState};
use xneck_common::{JointVector, ModelError, TendonArm, TendonVector};

/// One recorded sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample<const N: usize> {
    /// Simulated time (s).
    pub time_s: f64,
    /// State at that time.
    pub state: ArmState<N>,
}

/// Result of a tension step.
#[derive(Debug, Clone)]
pub struct StepResponse<const N: usize> {
    /// Recorded samples, t = 0 first.
    pub samples: Vec<Sample<N>>,
    /// Equilibrium before the step (rad).
    pub start: JointVector<N>,
    /// Static equilibrium under the new tensions (rad): where the motion should settle.
    pub target: JointVector<N>,
    /// Sign (−1, 0, +1) of each joint's first motion, relative to the direction of its final
    /// displacement: −1 means it starts the wrong way.
    pub initial_direction: [i8; N],
}

/// Runs the step for `duration_s`, integrating at `dt_s` and recording every `record_every` steps.
pub fn tension_step<const N: usize>(
    arm: &TendonArm<N>,
    from: &TendonVector,
    to: &TendonVector,
    duration_s: f64,
    dt_s: f64,
    record_every: usize,
) -> Result<StepResponse<N>, ModelError> {
    let (mut plant, start) = ArmPlant::at_equilibrium(arm.clone(), from)?;
    let target = xneck_common::analysis::equilibrium(arm, to, &start.alpha)?;
    let steps = (duration_s / dt_s).round() as usize;
    let mut samples = Vec::with_capacity(steps / record_every.max(1) + 2);
    samples.push(Sample { time_s: 0.0, state: *plant.state() });
    // The first motion is read after a few steps, long before any oscillation can reverse it.
    let mut initial_direction = [0i8; N];
    for step in 1..=steps {
        plant.step(to, dt_s);
        if step == 10 {
            let moved = plant.state().alpha - start.alpha;
            let wanted = target.alpha - start.alpha;
            initial_direction = std::array::from_fn(|i| (moved[i] * wanted[i]).signum() as i8);
        }
        if step % record_every.max(1) == 0 || step == steps {
            samples.push(Sample { time_s: plant.time_s(), state: *plant.state() });
        }
    }
    Ok(StepResponse { samples, start: start.alpha, target: target.alpha, initial_direction })
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_common::ArmParams;

    /// Fig. 2: from [0, 0] at [10, 10] N, a step to [20, 10] N settles at [14.0°, 12.4°] after
    /// oscillations, and α₁ first moves the opposite way.
    #[test]
    fn fig2_step_response() {
        let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
        let r =
            tension_step(&arm, &TendonVector::new(10.0, 10.0), &TendonVector::new(20.0, 10.0), 3.0, 1e-4, 10)
                .unwrap();
        assert!(r.start.amax() < 1e-12);
        let last = r.samples.last().unwrap().state.alpha;
        for (got, want) in last.iter().zip([14.0, 12.4]) {
            assert!((got.to_degrees() - want).abs() < 0.05, "final {} vs {want}", got.to_degrees());
        }
        assert_eq!(r.initial_direction, [-1, 1], "alpha1 must start the wrong way, alpha2 the right way");
        // Oscillations: α₂ overshoots its final value before settling.
        let peak = r.samples.iter().map(|s| s.state.alpha[1]).fold(f64::MIN, f64::max);
        assert!(peak > last[1] * 1.05, "no overshoot: peak {peak}, final {}", last[1]);
    }
}
