//! The computed-torque control law of eqs. 7–9 on one output q = J·α.

use crate::distribution::{TensionDistribution, TensionRange, TensionStatus, distribute};
use crate::{ControllerConfig, ControllerError};
use xneck_common::inversion::InversionPlan;
use xneck_common::reference::ReferenceSample;
use xneck_common::{Dynamics, JointVector, TendonArm, TendonVector};

/// The desired value of a target output y = T·α other than q, for the outer integral of
/// [`ComputedTorque::with_outer_integral`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetSample {
    /// y_d (rad).
    pub position: f64,
    /// The reference is at rest (the integral only runs then).
    pub at_rest: bool,
}

/// ξ̇ = gain·(y_d − T·α), added to q_d: removes the steady error of y that a wrong model leaves
/// when q is controlled in y's place.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OuterIntegral<const N: usize> {
    row: JointVector<N>,
    gain_per_s: f64,
    offset: f64,
}

/// PID gains of eq. 7.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Gains {
    kp: f64,
    kd: f64,
    ki: f64,
}

/// What one control step computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Measured output q = J·α (rad).
    pub q: f64,
    /// Tracking error e = q_d − q (rad).
    pub error: f64,
    /// Closed-loop acceleration w of eq. 7 (rad/s²).
    pub w: f64,
    /// w_c of eq. 9: w plus the model's compensation (rad/s²).
    pub w_c: f64,
    /// JB = J·M⁻¹·Z as [JB_L, JB_R] (rad/(s²·N)).
    pub jb: TendonVector,
    /// The tension distribution, with the commanded tensions and whether a limit was hit.
    pub distribution: TensionDistribution,
}

impl ControlOutput {
    /// The commanded tensions [f_L, f_R] (N).
    pub fn tensions(&self) -> TendonVector {
        self.distribution.tensions
    }

    /// A tension limit changed the command (f_max reached, or w_c out of reach above f_min).
    pub fn saturated(&self) -> bool {
        self.distribution.saturated()
    }
}

/// Computed-torque controller of one output of the N-joint arm. Its model may differ from the
/// plant's (model-error studies). [`ComputedTorque::step`] allocates nothing and takes no lock.
#[derive(Debug, Clone)]
pub struct ComputedTorque<const N: usize> {
    model: TendonArm<N>,
    row: JointVector<N>,
    gains: Gains,
    limits: TensionRange,
    period_s: f64,
    /// ∫e dt (rad·s).
    integral: f64,
    /// Sign of the part of w_c the last command could not deliver (0 when it was exact): the
    /// integral is frozen while the error would push it further that way (anti-windup).
    windup: f64,
    scratch: Dynamics<N>,
    /// Evaluate the law at the state predicted half a period ahead (the middle of the hold).
    hold_compensation: bool,
    /// The tensions last commanded (what acts until the next command), for that prediction.
    last_tensions: Option<TendonVector>,
    outer: Option<OuterIntegral<N>>,
}

impl<const N: usize> ComputedTorque<N> {
    /// A controller for `config.output` using `model` for the compensation and B = M⁻¹Z.
    pub fn new(model: TendonArm<N>, config: &ControllerConfig) -> Result<Self, ControllerError> {
        config.validate()?;
        Ok(Self {
            model,
            row: config.row::<N>()?,
            gains: Gains { kp: config.kp_per_s2, kd: config.kd_per_s, ki: config.ki_per_s3 },
            limits: TensionRange { min_n: config.f_min_n, max_n: config.f_max_n },
            period_s: config.period_s(),
            integral: 0.0,
            windup: 0.0,
            scratch: Dynamics::default(),
            hold_compensation: false,
            last_tensions: None,
            outer: None,
        })
    }

    /// The controller of a stable inversion: `config`'s law on the plan's controlled row, with
    /// hold compensation and the outer integral (gain `outer_ki_per_s`, G0 of the plan's map) on
    /// its target.
    pub fn for_inversion(
        model: TendonArm<N>,
        config: &ControllerConfig,
        plan: &InversionPlan,
        outer_ki_per_s: f64,
    ) -> Result<Self, ControllerError> {
        let via_config = ControllerConfig { output: plan.via.clone(), ..config.clone() };
        let target = plan.target.row::<N>().map_err(ControllerError::Output)?;
        Self::new(model, &via_config)?.with_hold_compensation().with_outer_integral(
            target,
            outer_ki_per_s,
            plan.map.gain_static,
        )
    }

    /// Evaluates the law at the state and reference predicted half a control period ahead, the
    /// middle of the zero-order hold the command is applied over: α + α̇·T/2 + α̈·T²/8 with α̈
    /// from the model under the tensions last commanded (second-order Taylor for the reference).
    /// Off by default.
    pub fn with_hold_compensation(mut self) -> Self {
        self.hold_compensation = true;
        self
    }

    /// Adds the outer integral ξ̇ = (ki/G0)·(y_d − T·α) to q_d, run by [`ComputedTorque::step_toward`]
    /// only while the target is at rest and the last command was not clipped. `static_gain` is
    /// G0, the static gain from q to y = T·α (so that ki is the loop's gain, 1/s). Off by default.
    pub fn with_outer_integral(
        mut self,
        target_row: JointVector<N>,
        ki_per_s: f64,
        static_gain: f64,
    ) -> Result<Self, ControllerError> {
        if !(ki_per_s >= 0.0 && ki_per_s.is_finite()) {
            return Err(ControllerError::InvalidSetting {
                field: "outer_ki_per_s",
                rule: "must be >= 0 and finite",
                value: ki_per_s,
            });
        }
        if !(static_gain.is_finite() && static_gain != 0.0) {
            return Err(ControllerError::InvalidSetting {
                field: "static_gain",
                rule: "must be finite and nonzero",
                value: static_gain,
            });
        }
        self.outer = Some(OuterIntegral { row: target_row, gain_per_s: ki_per_s / static_gain, offset: 0.0 });
        Ok(self)
    }

    /// The outer integral's current offset ξ on q_d (rad); 0 without one.
    pub fn outer_offset(&self) -> f64 {
        self.outer.map_or(0.0, |o| o.offset)
    }

    /// One control step toward the target y_d: advances the outer integral (if any), shifts
    /// q_d by it, then [`ComputedTorque::step`]. Allocates nothing.
    pub fn step_toward(
        &mut self,
        alpha: &JointVector<N>,
        alpha_dot: &JointVector<N>,
        reference: &ReferenceSample,
        target: &TargetSample,
    ) -> ControlOutput {
        let mut shifted = *reference;
        if let Some(outer) = &mut self.outer {
            if target.at_rest && self.windup == 0.0 {
                outer.offset += outer.gain_per_s * (target.position - outer.row.dot(alpha)) * self.period_s;
            }
            shifted.position += outer.offset;
        }
        self.step(alpha, alpha_dot, &shifted)
    }

    /// The output row J.
    pub fn row(&self) -> &JointVector<N> {
        &self.row
    }

    /// Sampling period (s): the command is meant to be held that long.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// The tension limits in force.
    pub fn limits(&self) -> &TensionRange {
        &self.limits
    }

    /// The model the controller computes with.
    pub fn model(&self) -> &TendonArm<N> {
        &self.model
    }

    /// One control step from the measured state and the reference at the same instant.
    pub fn step(
        &mut self,
        alpha: &JointVector<N>,
        alpha_dot: &JointVector<N>,
        reference: &ReferenceSample,
    ) -> ControlOutput {
        if !self.hold_compensation {
            return self.control(alpha, alpha_dot, reference);
        }
        let half = 0.5 * self.period_s;
        let accel = match self.last_tensions {
            Some(f) => self.model.acceleration(alpha, alpha_dot, &f, &mut self.scratch),
            None => JointVector::zeros(),
        };
        let alpha_ahead = alpha + alpha_dot * half + accel * (0.5 * half * half);
        let rate_ahead = alpha_dot + accel * half;
        let reference_ahead = ReferenceSample {
            position: reference.position
                + reference.velocity * half
                + reference.acceleration * (0.5 * half * half),
            velocity: reference.velocity + reference.acceleration * half,
            acceleration: reference.acceleration,
        };
        let out = self.control(&alpha_ahead, &rate_ahead, &reference_ahead);
        self.last_tensions = Some(out.tensions());
        out
    }

    /// The law of eqs. 7–9 at one state and reference sample.
    fn control(
        &mut self,
        alpha: &JointVector<N>,
        alpha_dot: &JointVector<N>,
        reference: &ReferenceSample,
    ) -> ControlOutput {
        let q = self.row.dot(alpha);
        let error = reference.position - q;
        let error_rate = reference.velocity - self.row.dot(alpha_dot);
        if error * self.windup <= 0.0 {
            self.integral += error * self.period_s;
        }
        let Gains { kp, kd, ki } = self.gains;
        let w = reference.acceleration + kp * error + kd * error_rate + ki * self.integral;

        self.model.evaluate(alpha, alpha_dot, &mut self.scratch);
        let (jb, drift) = match self.scratch.mass.cholesky() {
            Some(chol) => {
                let input = chol.solve(&self.scratch.tendon);
                let drift = chol.solve(&self.scratch.passive_torque());
                (input.tr_mul(&self.row), self.row.dot(&drift))
            }
            // Only a non-finite state (a diverged run) gets here; the distribution then holds
            // the tensions at the floor.
            None => (TendonVector::from_element(f64::NAN), f64::NAN),
        };
        let w_c = w + drift;
        let distribution = distribute(&jb, w_c, &self.limits);
        self.windup = match distribution.status {
            TensionStatus::Exact => 0.0,
            _ => (w_c - jb.dot(&distribution.tensions)).signum(),
        };
        ControlOutput { q, error, w, w_c, jb, distribution }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_common::{ArmParams, Output};

    /// Holds the arm at rest at α = 0 while the reference sits 0.2 rad above: a persistent
    /// error. Returns w over `steps` control steps and whether the last one was saturated.
    fn persistent_error(f_max_n: f64, steps: usize) -> (Vec<f64>, bool) {
        let config = ControllerConfig { output: Output::Joint(2), f_max_n, ..ControllerConfig::default() };
        let mut controller =
            ComputedTorque::<2>::new(TendonArm::new(ArmParams::default()).unwrap(), &config).unwrap();
        let reference = ReferenceSample { position: 0.2, ..ReferenceSample::default() };
        let zero = JointVector::zeros();
        let outputs: Vec<_> = (0..steps).map(|_| controller.step(&zero, &zero, &reference)).collect();
        (outputs.iter().map(|o| o.w).collect(), outputs.last().unwrap().saturated())
    }

    #[test]
    fn integral_is_frozen_while_the_tensions_cannot_follow() {
        // Unsaturated: ∫e grows by e·T every step, so w grows by ki·e·T.
        let (w, saturated) = persistent_error(1.0e6, 50);
        assert!(!saturated);
        let growth = 125_000.0 * 0.2 * 1e-3;
        assert!(w.windows(2).all(|p| (p[1] - p[0] - growth).abs() < 1e-9), "{w:?}");
        // Capped at f_max: after the first (saturated) step the integral stops, w stays put.
        let (w, saturated) = persistent_error(12.0, 50);
        assert!(saturated);
        assert!(w[1..].iter().all(|v| *v == w[1]), "{w:?}");
    }

    #[test]
    fn matched_model_gets_the_requested_output_acceleration() {
        // With the controller's model equal to the plant, J·α̈ = w whenever the tensions are free.
        let arm = TendonArm::<3>::new(ArmParams::default()).unwrap();
        let config = ControllerConfig { output: Output::Gamma, ..ControllerConfig::default() };
        let mut controller = ComputedTorque::new(arm.clone(), &config).unwrap();
        let alpha = JointVector::<3>::new(0.1, -0.05, 0.2);
        let alpha_dot = JointVector::<3>::new(0.3, 0.1, -0.2);
        let reference = ReferenceSample { position: 0.3, velocity: 0.2, acceleration: 1.0 };
        let out = controller.step(&alpha, &alpha_dot, &reference);
        assert!(!out.saturated());
        let accel = arm.acceleration(&alpha, &alpha_dot, &out.tensions(), &mut Dynamics::default());
        assert!((controller.row().dot(&accel) - out.w).abs() < 1e-9 * out.w.abs().max(1.0));
        assert!((out.tensions().min() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn the_outer_integral_runs_only_at_rest_and_unclipped() {
        let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
        let mut controller = ComputedTorque::new(arm, &ControllerConfig::default())
            .unwrap()
            .with_outer_integral(JointVector::<2>::new(1.0, 0.0), 6.0, 0.5)
            .unwrap();
        let (zero, reference) = (JointVector::zeros(), ReferenceSample::default());
        let moving = TargetSample { position: 0.01, at_rest: false };
        controller.step_toward(&zero, &zero, &reference, &moving);
        assert_eq!(controller.outer_offset(), 0.0);
        let resting = TargetSample { at_rest: true, ..moving };
        controller.step_toward(&zero, &zero, &reference, &resting);
        assert!((controller.outer_offset() - 6.0 / 0.5 * 0.01 * 1e-3).abs() < 1e-15);
        assert!(
            ComputedTorque::new(
                TendonArm::<2>::new(ArmParams::default()).unwrap(),
                &ControllerConfig::default()
            )
            .unwrap()
            .with_outer_integral(JointVector::<2>::new(1.0, 0.0), f64::NAN, 0.5)
            .unwrap_err()
            .to_string()
            .contains("outer_ki_per_s")
        );
    }

    #[test]
    fn hold_compensation_evaluates_the_law_half_a_period_ahead() {
        let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
        let mut plain = ComputedTorque::new(arm.clone(), &ControllerConfig::default()).unwrap();
        let mut ahead = plain.clone().with_hold_compensation();
        let (alpha, rate) = (JointVector::<2>::new(0.05, 0.04), JointVector::<2>::new(0.2, -0.1));
        let reference = ReferenceSample { position: 0.1, velocity: 0.3, acceleration: 2.0 };
        // First step: no command yet, so α̈ is taken as 0.
        let half = 5e-4;
        let shifted = ReferenceSample {
            position: 0.1 + 0.3 * half + 2.0 * half * half / 2.0,
            velocity: 0.3 + 2.0 * half,
            acceleration: 2.0,
        };
        let out = ahead.step(&alpha, &rate, &reference);
        let expected = plain.step(&(alpha + rate * half), &rate, &shifted);
        assert!(
            (out.w_c - expected.w_c).abs() < 1e-9 && (out.tensions() - expected.tensions()).norm() < 1e-9
        );
        // Later steps add the model's acceleration under the last command.
        let accel = arm.acceleration(&alpha, &rate, &out.tensions(), &mut Dynamics::default());
        let second = ahead.step(&alpha, &rate, &reference);
        let expected = plain.step(
            &(alpha + rate * half + accel * (half * half / 2.0)),
            &(rate + accel * half),
            &shifted,
        );
        assert!((second.w_c - expected.w_c).abs() < 1e-9 * expected.w_c.abs().max(1.0));
    }
}
