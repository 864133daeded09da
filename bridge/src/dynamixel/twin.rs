//! The bus between the controller and the arm as an in-process run applies it
//! ([`BusTwin`], a [`SignalPath`]): the encoders' counts, the velocity estimate on them, the
//! bridge's clamp to [f_min, f_max] and Goal Current in whole current units (rounded as
//! `current_rounding` says, by the link's own [`CurrentQuantizer`], its residual carried from
//! period to period as the link carries it from cycle to cycle), computed by the same functions
//! as the link and the fake bus ([`super::units`], [`SensorConfig`]). A lockstep
//! run through the bridge and the fake bus equals a run through this twin to 1e-12 rad
//! (`bridge/tests/dynamixel.rs`, `tests/tests/lockstep.rs`).

use super::config::{ActuatorConfig, BusConfigError, DynamixelBridgeConfig, Quantity, SensorConfig};
use super::units::{CurrentQuantizer, VelocityFilter, units_to_tension};
use crate::MAX_JOINTS;
use xneck_plant::guard::{RangePolicy, TensionLimits};
use xneck_plant::signal_path::SignalPath;

/// The bus's quantization, period by period (see the module documentation).
#[derive(Debug, Clone)]
pub struct BusTwin {
    /// The angle register of each joint, in joint order.
    encoders: Vec<SensorConfig>,
    velocity: VelocityFilter<MAX_JOINTS>,
    actuators: [ActuatorConfig; 2],
    /// Goal Current's rounding per tendon, as the link's (a fresh twin is a just-activated link).
    quantizers: [CurrentQuantizer; 2],
    limits: TensionLimits,
}

impl BusTwin {
    /// The twin of the bridge `config` runs. Refused, naming the key, where the twin would not
    /// be the bus: load cells (their tension loop), the reject policy and a slew limit (the
    /// bridge's guard then depends on more than the command).
    pub fn new(config: &DynamixelBridgeConfig) -> Result<Self, BusConfigError> {
        config.validate()?;
        let settings = config.settings()?;
        let unmodelled = |key: &str, rule: &'static str, value: &str| BusConfigError {
            key: key.into(),
            rule,
            value: value.into(),
        };
        if config.dynamixel.has_load_cells() {
            return Err(unmodelled(
                "dynamixel.sensors",
                "the in-process twin has no tension loop: no tendon-tension sensors",
                "a tendon-tension sensor",
            ));
        }
        if settings.limits.out_of_range != RangePolicy::Clamp {
            return Err(unmodelled("bridge.out_of_range", "the in-process twin applies \"clamp\"", "reject"));
        }
        if let Some(slew) = settings.limits.slew_limit_n_per_s {
            return Err(unmodelled(
                "bridge.slew_limit_n_per_s",
                "the in-process twin applies none",
                &slew.to_string(),
            ));
        }
        let bus = &config.dynamixel;
        let encoders = (0..settings.joints)
            .filter_map(|j| bus.sensors.iter().find(|s| s.quantity == Quantity::JointAngle && s.index == j))
            .cloned()
            .collect();
        let actuator = |t: usize| bus.actuator(t).cloned().expect("validated: one actuator per tendon");
        Ok(Self {
            encoders,
            velocity: VelocityFilter::new(settings.device_period.as_secs_f64(), bus.velocity_cutoff_hz),
            actuators: [actuator(0), actuator(1)],
            quantizers: [CurrentQuantizer::new(bus.current_rounding); 2],
            limits: settings.limits,
        })
    }
}

impl SignalPath for BusTwin {
    fn angles(&self, alpha: &[f64], out: &mut [f64]) {
        for (j, e) in self.encoders.iter().enumerate() {
            out[j] = e.quantize(alpha[j]);
        }
    }

    fn measure(&mut self, alpha: &[f64], _alpha_dot: &[f64], out_alpha: &mut [f64], out_rate: &mut [f64]) {
        let mut seen = [0.0; MAX_JOINTS];
        self.angles(alpha, &mut seen[..alpha.len()]);
        out_alpha.copy_from_slice(&seen[..alpha.len()]);
        let rate = self.velocity.update(&seen);
        out_rate.copy_from_slice(&rate[..alpha.len()]);
    }

    fn apply(&mut self, f: [f64; 2]) -> [f64; 2] {
        // Clamp admits every finite command; a non-finite one, which the bridge would drop, is
        // passed on (the controller gives none while it is stable).
        let f = self.limits.admit(f).tensions().unwrap_or(f);
        [0, 1].map(|t| {
            let a = &self.actuators[t];
            units_to_tension(a, self.quantizers[t].units(a, f[t]))
        })
    }
}
