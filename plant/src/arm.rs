//! The simulated n-X tendon arm: the model of `xneck-common` integrated by RK4 with the tensions
//! held constant over each step (zero-order hold, as a motor drive applies them).

use crate::integrate::rk4_step;
use std::ops::{Add, Mul};
use xneck_common::analysis::{Equilibrium, equilibrium};
use xneck_common::{Dynamics, JointVector, ModelError, TendonArm, TendonVector};

/// Default plant step (s): 0.1 ms.
pub const DEFAULT_STEP_S: f64 = 1e-4;

/// Joint angles (rad) and rates (rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState<const N: usize> {
    /// α.
    pub alpha: JointVector<N>,
    /// α̇.
    pub alpha_dot: JointVector<N>,
}

impl<const N: usize> ArmState<N> {
    /// At rest at `alpha`.
    pub fn at_rest(alpha: JointVector<N>) -> Self {
        Self { alpha, alpha_dot: JointVector::zeros() }
    }
}

impl<const N: usize> Add for ArmState<N> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self { alpha: self.alpha + o.alpha, alpha_dot: self.alpha_dot + o.alpha_dot }
    }
}

impl<const N: usize> Mul<f64> for ArmState<N> {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Self { alpha: self.alpha * s, alpha_dot: self.alpha_dot * s }
    }
}

/// The arm plant: state, simulated time and the scratch space one step needs.
#[derive(Debug, Clone)]
pub struct ArmPlant<const N: usize> {
    arm: TendonArm<N>,
    state: ArmState<N>,
    time_s: f64,
    scratch: Dynamics<N>,
}

impl<const N: usize> ArmPlant<N> {
    /// A plant starting in `state` at t = 0.
    pub fn new(arm: TendonArm<N>, state: ArmState<N>) -> Self {
        Self { arm, state, time_s: 0.0, scratch: Dynamics::default() }
    }

    /// A plant at rest in the static equilibrium held by `tensions`.
    pub fn at_equilibrium(
        arm: TendonArm<N>,
        tensions: &TendonVector,
    ) -> Result<(Self, Equilibrium<N>), ModelError> {
        let eq = equilibrium(&arm, tensions, &JointVector::zeros())?;
        Ok((Self::new(arm, ArmState::at_rest(eq.alpha)), eq))
    }

    /// Advances by `dt` seconds with `tensions` held over the step. Allocates nothing.
    pub fn step(&mut self, tensions: &TendonVector, dt: f64) {
        let (arm, scratch) = (&self.arm, &mut self.scratch);
        self.state = rk4_step(&self.state, dt, |s| ArmState {
            alpha: s.alpha_dot,
            alpha_dot: arm.acceleration(&s.alpha, &s.alpha_dot, tensions, scratch),
        });
        self.time_s += dt;
    }

    /// Current state.
    pub fn state(&self) -> &ArmState<N> {
        &self.state
    }

    /// Simulated time (s).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The model being integrated.
    pub fn model(&self) -> &TendonArm<N> {
        &self.arm
    }

    /// Mechanical energy under constant tensions: kinetic + spring + f·l (J). The tendons do work
    /// −f·dl, so without friction this is conserved.
    pub fn energy(&self, tensions: &TendonVector) -> f64 {
        let s = &self.state;
        self.arm.kinetic_energy(&s.alpha, &s.alpha_dot)
            + self.arm.spring_energy(&s.alpha)
            + tensions.dot(&self.arm.tendon_lengths(&s.alpha))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_common::ArmParams;

    fn energy_drift<const N: usize>() -> f64 {
        let params = ArmParams { pivot_friction_nm_s_per_rad: 0.0, ..ArmParams::default() };
        let arm = TendonArm::<N>::new(params).unwrap();
        let tensions = TendonVector::new(20.0, 10.0);
        let mut plant = ArmPlant::new(arm, ArmState::at_rest(JointVector::zeros()));
        let start = plant.energy(&tensions);
        let (mut worst, mut peak_kinetic): (f64, f64) = (0.0, 0.0);
        for _ in 0..20_000 {
            plant.step(&tensions, DEFAULT_STEP_S);
            worst = worst.max((plant.energy(&tensions) - start).abs());
            let s = plant.state();
            peak_kinetic = peak_kinetic.max(plant.model().kinetic_energy(&s.alpha, &s.alpha_dot));
        }
        // The arm really moved: the step from rest is far from the new equilibrium.
        assert!(peak_kinetic > 1e-3, "arm barely moved: peak kinetic energy {peak_kinetic} J");
        // Relative to the energy that sloshes between kinetic and potential form, a stricter
        // yardstick than the total (dominated by the constant f·l).
        worst / peak_kinetic
    }

    #[test]
    fn energy_is_conserved_without_friction() {
        for drift in [energy_drift::<1>(), energy_drift::<2>(), energy_drift::<6>()] {
            assert!(drift < 1e-6, "energy drift {drift:e} of the peak kinetic energy over 2 s");
        }
    }

    #[test]
    fn friction_dissipates_energy() {
        let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
        let tensions = TendonVector::new(20.0, 10.0);
        let mut plant = ArmPlant::new(arm, ArmState::at_rest(JointVector::zeros()));
        let mut previous = plant.energy(&tensions);
        for _ in 0..1000 {
            plant.step(&tensions, DEFAULT_STEP_S);
            let now = plant.energy(&tensions);
            assert!(now <= previous + 1e-12, "energy rose from {previous} to {now}");
            previous = now;
        }
    }
}
