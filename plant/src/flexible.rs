//! Flexible-load plant: a tool servo of finite bandwidth carrying a cantilever load whose first bending
//! mode, in each of the two transverse directions, is excited by the root's translation and rotation.
//!
//! # Model
//! Tool frame = world axes at the nominal orientation; the load lies along x, bends along y and z. The
//! tool pose is the position p and the tilt `[θ_y, θ_z]`: the small rotation that moves the rigid load
//! tip by l·θ_y along y and l·θ_z along z (the same convention as `xneck_shaper::compensation`).
//!
//! **Servo**: each of the 5 pose channels follows its command through x'' = ω_s²(u − x) − 2ζω_s x'
//! (default 15 Hz, ζ = 0.7), or exactly (`ideal`). The command is linearly interpolated between the
//! previous and the new one over each [`FlexibleLoad::step`].
//!
//! **Load**, per direction j with root translation y_j and tilt θ_j: the tip-normalised modal
//! coordinate q (the tip's elastic deflection) obeys
//! q'' + 2ξω(q' + L_t·y_j' + L_r·θ_j') + ω²q = −L_t·y_j'' − L_r·θ_j'',
//! with the participation factors L_t = ∫ρAφ/∫ρAφ² and L_r = ∫ρA·x·φ/∫ρAφ² (m) of the mode shape φ,
//! φ(l) = 1. Damping acts on the absolute velocity as in the paper's eq. 4 (with ξ = 0.001 the
//! difference from relative damping is a static 2ξv/ω, 0.07 mm at 0.5 m/s). It is integrated as
//! z = q + L_t·y_j + L_r·θ_j, which obeys z'' + 2ξωz' + ω²z = ω²(L_t·y_j + L_r·θ_j): only root
//! positions drive it, so a servo-less (ideal) step of the tilt needs no derivative of the command.
//! - [`LoadModel::TipMass`] (default): the load's mass at its tip, L_t = 1, L_r = l. With pure
//!   translation this is exactly the paper's eq. 4–6: y_ob/y_tcp = ω²/(s² + 2ξωs + ω²).
//! - [`LoadModel::UniformBeam`]: the first Euler–Bernoulli clamped-free mode, β₁l = 1.8751; by
//!   quadrature of φ, L_t = 1.566, L_r = 1.138·l (61.3% effective modal mass).
//!
//! **Outputs** (small angles, eq. 3): tip = p + (l, l·θ_y + q_y, l·θ_z + q_z); deflection w = (q_y, q_z);
//! tip error = the tip's transverse offset from the straight extension p + l·x̂ of the tool's actual
//! position along the nominal load axis = (l·θ_y + q_y, l·θ_z + q_z). Gravity sag is static and left out.
//!
//! The integrator is a fixed-step RK4 on the injected `dt` (8 substeps per call), local to this module
//! and specific to its fixed-size state.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use thiserror::Error;

/// Rejected configuration or command; the message names the field and the rule.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FlexibleError {
    /// A number that must be finite and > 0 is not.
    #[error("{field} must be finite and > 0 (got {value})")]
    NotPositive {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// A damping ratio outside [0, 1).
    #[error("{field} must be in [0, 1) (got {value})")]
    Damping {
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: f64,
    },
    /// A command with a NaN or infinite component.
    #[error("command must be finite (got {0:?})")]
    NotFinite(ToolPose),
}

fn positive(field: &'static str, value: f64) -> Result<(), FlexibleError> {
    if value.is_finite() && value > 0.0 { Ok(()) } else { Err(FlexibleError::NotPositive { field, value }) }
}

/// Tool servo kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ServoKind {
    /// The tool is exactly at the (interpolated) command.
    Ideal,
    /// A second-order lag per pose channel.
    #[default]
    SecondOrder,
}

/// The robot's tool servo.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServoConfig {
    /// Ideal or second-order. Default second-order.
    pub kind: ServoKind,
    /// Natural frequency of the lag, Hz. Default 15.
    pub bandwidth_hz: f64,
    /// Damping ratio of the lag (> 0). Default 0.7: well damped, 4.6% step overshoot.
    pub damping: f64,
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self { kind: ServoKind::SecondOrder, bandwidth_hz: 15.0, damping: 0.7 }
    }
}

impl ServoConfig {
    /// The ideal servo.
    pub fn ideal() -> Self {
        Self { kind: ServoKind::Ideal, ..Self::default() }
    }
}

/// One bending mode of the load.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BendingMode {
    /// Natural frequency, Hz. Default 2.2 (the paper's beam).
    pub freq_hz: f64,
    /// Damping ratio in [0, 1). Default 0.001 (the paper's beam).
    pub damping: f64,
}

impl Default for BendingMode {
    fn default() -> Self {
        Self { freq_hz: 2.2, damping: 0.001 }
    }
}

/// Mass distribution of the load, which sets the participation factors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LoadModel {
    /// Mass at the tip of a light beam: the paper's eq. 4 (L_t = 1, L_r = l).
    #[default]
    TipMass,
    /// Uniform Euler–Bernoulli beam, first mode (L_t = 1.566, L_r = 1.138·l).
    UniformBeam,
}

/// How strongly root motion excites the mode (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Participation {
    /// L_t, dimensionless: tip deflection per unit root translation, quasi-statically per ω².
    pub translation: f64,
    /// L_r, m: the same for root rotation.
    pub rotation_m: f64,
}

/// (∫φ, ∫x·φ) / ∫φ² on [0, 1] for the first clamped-free mode shape, φ(1) = 1, by Simpson's rule.
fn uniform_beam_factors() -> (f64, f64) {
    let b = 1.875_104_068_711_961_f64;
    let sigma = (b.cosh() + b.cos()) / (b.sinh() + b.sin());
    let shape = |x: f64| (b * x).cosh() - (b * x).cos() - sigma * ((b * x).sinh() - (b * x).sin());
    let tip = shape(1.0);
    let n = 2000;
    let (mut i1, mut ix, mut i2) = (0.0, 0.0, 0.0);
    for k in 0..=n {
        let x = k as f64 / n as f64;
        let w = if k == 0 || k == n {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        };
        let phi = shape(x) / tip;
        i1 += w * phi;
        ix += w * x * phi;
        i2 += w * phi * phi;
    }
    (i1 / i2, ix / i2)
}

impl LoadModel {
    /// The participation factors for a load of length `length_m`.
    pub fn participation(self, length_m: f64) -> Participation {
        match self {
            LoadModel::TipMass => Participation { translation: 1.0, rotation_m: length_m },
            LoadModel::UniformBeam => {
                let (t, r) = uniform_beam_factors();
                Participation { translation: t, rotation_m: r * length_m }
            }
        }
    }
}

/// The cantilever load.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoadConfig {
    /// Length l from the grasp (tool point) to the tip, m. Default 0.25.
    pub length_m: f64,
    /// Mode bending along tool y. Default 2.2 Hz, ξ = 0.001.
    pub mode_y: BendingMode,
    /// Mode bending along tool z. Default 2.2 Hz, ξ = 0.001.
    pub mode_z: BendingMode,
    /// Mass distribution. Default tip-mass.
    pub model: LoadModel,
}

impl Default for LoadConfig {
    fn default() -> Self {
        Self {
            length_m: 0.25,
            mode_y: BendingMode::default(),
            mode_z: BendingMode::default(),
            model: LoadModel::TipMass,
        }
    }
}

/// The whole plant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlexibleConfig {
    /// Tool servo. Default second-order 15 Hz, ζ = 0.7.
    pub servo: ServoConfig,
    /// Load. Default the paper's beam.
    pub load: LoadConfig,
}

impl FlexibleConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), FlexibleError> {
        positive("servo.bandwidth_hz", self.servo.bandwidth_hz)?;
        positive("servo.damping", self.servo.damping)?;
        positive("load.length_m", self.load.length_m)?;
        for (f, d, m) in [
            ("load.mode_y.freq_hz", "load.mode_y.damping", self.load.mode_y),
            ("load.mode_z.freq_hz", "load.mode_z.damping", self.load.mode_z),
        ] {
            positive(f, m.freq_hz)?;
            if !(0.0..1.0).contains(&m.damping) {
                return Err(FlexibleError::Damping { field: d, value: m.damping });
            }
        }
        Ok(())
    }
}

/// Tool position and tilt (see the module docs for the convention).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ToolPose {
    /// Tool point position, m.
    pub position_m: [f64; 3],
    /// Tilt `[θ_y, θ_z]` from the nominal orientation, rad.
    pub tilt_rad: [f64; 2],
}

impl ToolPose {
    /// The tool orientation relative to the nominal one: about z by θ_y, then about y by −θ_z.
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.tilt_rad[0])
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -self.tilt_rad[1])
    }

    fn channels(&self) -> [f64; CHANNELS] {
        let [x, y, z] = self.position_m;
        [x, y, z, self.tilt_rad[0], self.tilt_rad[1]]
    }

    fn from_channels(c: &[f64]) -> Self {
        Self { position_m: [c[0], c[1], c[2]], tilt_rad: [c[3], c[4]] }
    }
}

/// What the plant shows after a step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FlexibleOutput {
    /// Simulated time, s.
    pub time_s: f64,
    /// Actual tool pose (servo output).
    pub tool: ToolPose,
    /// Load tip position, m.
    pub tip_m: [f64; 3],
    /// Elastic tip deflection w along tool y and z, m.
    pub deflection_m: [f64; 2],
    /// Tip offset from the straight extension of the actual tool position along the nominal load
    /// axis, along y and z, m.
    pub tip_error_m: [f64; 2],
}

impl FlexibleOutput {
    /// Distance of the tip from that straight extension, m.
    pub fn tip_error_norm_m(&self) -> f64 {
        self.tip_error_m[0].hypot(self.tip_error_m[1])
    }
}

/// Pose channels: x, y, z, θ_y, θ_z.
const CHANNELS: usize = 5;
/// Servo (position, velocity) per channel, then (z, z') per bending direction.
const STATES: usize = 2 * CHANNELS + 4;
/// RK4 steps per `step` call.
const SUBSTEPS: usize = 8;

type State = [f64; STATES];

/// The simulated plant.
#[derive(Debug, Clone)]
pub struct FlexibleLoad {
    config: FlexibleConfig,
    participation: Participation,
    command: [f64; CHANNELS],
    state: State,
    time_s: f64,
}

impl FlexibleLoad {
    /// A plant at rest at the pose `initial` (load undeformed).
    pub fn new(config: FlexibleConfig, initial: ToolPose) -> Result<Self, FlexibleError> {
        config.validate()?;
        let participation = config.load.model.participation(config.load.length_m);
        let mut plant =
            Self { config, participation, command: initial.channels(), state: [0.0; STATES], time_s: 0.0 };
        let c = plant.command;
        for (i, ci) in c.iter().enumerate() {
            plant.state[2 * i] = *ci;
        }
        let mut drive = [0.0; 2];
        plant.load_drive(&c, &mut drive);
        plant.state[2 * CHANNELS] = drive[0];
        plant.state[2 * CHANNELS + 2] = drive[1];
        Ok(plant)
    }

    /// The participation factors in use.
    pub fn participation(&self) -> Participation {
        self.participation
    }

    /// The rest position of z per direction for root pose channels `c`: L_t·y_j + L_r·θ_j.
    fn load_drive(&self, c: &[f64], out: &mut [f64; 2]) {
        let p = self.participation;
        *out = [p.translation * c[1] + p.rotation_m * c[3], p.translation * c[2] + p.rotation_m * c[4]];
    }

    /// The root pose channels for state `x` and interpolated command `u`.
    fn root<'a>(&self, x: &'a State, u: &'a [f64; CHANNELS], buf: &'a mut [f64; CHANNELS]) -> &'a [f64] {
        match self.config.servo.kind {
            ServoKind::Ideal => u,
            ServoKind::SecondOrder => {
                for (i, b) in buf.iter_mut().enumerate() {
                    *b = x[2 * i];
                }
                buf
            }
        }
    }

    fn derivative(&self, x: &State, u: &[f64; CHANNELS]) -> State {
        let mut dx = [0.0; STATES];
        let ws = 2.0 * PI * self.config.servo.bandwidth_hz;
        let zs = self.config.servo.damping;
        for i in 0..CHANNELS {
            dx[2 * i] = x[2 * i + 1];
            dx[2 * i + 1] = ws * ws * (u[i] - x[2 * i]) - 2.0 * zs * ws * x[2 * i + 1];
        }
        let mut buf = [0.0; CHANNELS];
        let mut drive = [0.0; 2];
        self.load_drive(self.root(x, u, &mut buf), &mut drive);
        for (j, m) in [self.config.load.mode_y, self.config.load.mode_z].iter().enumerate() {
            let w = 2.0 * PI * m.freq_hz;
            let k = 2 * CHANNELS + 2 * j;
            dx[k] = x[k + 1];
            dx[k + 1] = w * w * (drive[j] - x[k]) - 2.0 * m.damping * w * x[k + 1];
        }
        dx
    }

    /// Advances by `dt` while the command moves linearly from the previous one to `command`.
    pub fn step(&mut self, command: &ToolPose, dt: f64) -> Result<(), FlexibleError> {
        positive("dt", dt)?;
        let target = command.channels();
        if target.iter().any(|v| !v.is_finite()) {
            return Err(FlexibleError::NotFinite(*command));
        }
        let start = self.command;
        let at =
            |f: f64| -> [f64; CHANNELS] { std::array::from_fn(|i| start[i] + (target[i] - start[i]) * f) };
        let h = dt / SUBSTEPS as f64;
        let axpy = |x: &State, k: &State, a: f64| -> State { std::array::from_fn(|i| x[i] + a * k[i]) };
        for s in 0..SUBSTEPS {
            let f0 = s as f64 / SUBSTEPS as f64;
            let (u0, um, u1) = (at(f0), at(f0 + 0.5 / SUBSTEPS as f64), at(f0 + 1.0 / SUBSTEPS as f64));
            let x = self.state;
            let k1 = self.derivative(&x, &u0);
            let k2 = self.derivative(&axpy(&x, &k1, 0.5 * h), &um);
            let k3 = self.derivative(&axpy(&x, &k2, 0.5 * h), &um);
            let k4 = self.derivative(&axpy(&x, &k3, h), &u1);
            self.state =
                std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        }
        self.command = target;
        self.time_s += dt;
        Ok(())
    }

    /// The current outputs.
    pub fn output(&self) -> FlexibleOutput {
        let mut buf = [0.0; CHANNELS];
        let root = self.root(&self.state, &self.command, &mut buf);
        let tool = ToolPose::from_channels(root);
        let mut drive = [0.0; 2];
        self.load_drive(root, &mut drive);
        let l = self.config.load.length_m;
        let q = [self.state[2 * CHANNELS] - drive[0], self.state[2 * CHANNELS + 2] - drive[1]];
        let e = [l * tool.tilt_rad[0] + q[0], l * tool.tilt_rad[1] + q[1]];
        let p = tool.position_m;
        FlexibleOutput {
            time_s: self.time_s,
            tool,
            tip_m: [p[0] + l, p[1] + e[0], p[2] + e[1]],
            deflection_m: q,
            tip_error_m: e,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(y: f64, tilt: f64) -> ToolPose {
        ToolPose { position_m: [0.0, y, 0.0], tilt_rad: [tilt, 0.0] }
    }

    #[test]
    fn uniform_beam_participation_factors() {
        let p = LoadModel::UniformBeam.participation(0.25);
        assert!((p.translation - 1.5660).abs() < 1e-4, "{p:?}");
        assert!((p.rotation_m / 0.25 - 1.1377).abs() < 1e-4, "{p:?}");
        // Effective modal mass fraction of the first cantilever mode: L_t²·∫φ²/∫1 = 0.613.
        assert!((p.translation * p.translation * 0.25 - 0.613).abs() < 1e-3);
    }

    /// Pure translation with the tip-mass model and the ideal servo follows eq. 4: a step of the root
    /// by Y makes the tip oscillate about Y with amplitude Y at ω_d, decaying as e^(−ξωt).
    #[test]
    fn pure_translation_follows_eq_4() {
        let cfg = FlexibleConfig { servo: ServoConfig::ideal(), ..FlexibleConfig::default() };
        let mut plant = FlexibleLoad::new(cfg, pose(0.0, 0.0)).unwrap();
        let (w, xi): (f64, f64) = (2.0 * PI * 2.2, 0.001);
        let wd = w * (1.0 - xi * xi).sqrt();
        let dt = 1e-4;
        plant.step(&pose(0.01, 0.0), dt).unwrap();
        let mut worst: f64 = 0.0;
        for _ in 0..20000 {
            plant.step(&pose(0.01, 0.0), dt).unwrap();
            let o = plant.output();
            // Step response of eq. 4 (input ramped over the first dt: compare from the ramp's middle).
            let t = o.time_s - 0.5 * dt;
            let y_ob = 0.01 * (1.0 - (-xi * w * t).exp() * ((wd * t).cos() + xi * w / wd * (wd * t).sin()));
            worst = worst.max((o.tip_m[1] - y_ob).abs());
        }
        assert!(worst < 1e-7, "max error {worst}");
    }

    /// A slow tilt (quasi-static) moves the tip rigidly by l·θ: the tip-mass load barely deforms.
    #[test]
    fn slow_tilt_moves_the_tip_rigidly_and_servo_follows() {
        let mut plant = FlexibleLoad::new(FlexibleConfig::default(), pose(0.0, 0.0)).unwrap();
        let dt = 0.004;
        for k in 1..=3000 {
            // Smooth 10 s blend from 0 to 0.02 rad, then hold.
            let tilt = 0.01 * (1.0 - (PI * (k as f64 * dt / 10.0).min(1.0)).cos());
            plant.step(&pose(0.0, tilt), dt).unwrap();
        }
        let o = plant.output();
        assert!((o.tool.tilt_rad[0] - 0.02).abs() < 1e-9);
        assert!((o.tip_error_m[0] - 0.25 * 0.02).abs() < 1e-5, "{o:?}");
        assert!(o.deflection_m[0].abs() < 1e-5);
        let q = o.tool.orientation();
        let tip_dir = q * Vector3::x();
        assert!((tip_dir.y - 0.02f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn bad_config_and_commands_are_rejected() {
        let mut cfg = FlexibleConfig::default();
        cfg.load.mode_y.damping = 1.0;
        let e = FlexibleLoad::new(cfg, ToolPose::default()).unwrap_err();
        assert_eq!(e.to_string(), "load.mode_y.damping must be in [0, 1) (got 1)");
        cfg = FlexibleConfig::default();
        cfg.servo.bandwidth_hz = -15.0;
        assert!(FlexibleLoad::new(cfg, ToolPose::default()).is_err());
        let mut plant = FlexibleLoad::new(FlexibleConfig::default(), ToolPose::default()).unwrap();
        assert!(plant.step(&pose(f64::NAN, 0.0), 0.004).is_err());
        assert!(plant.step(&pose(0.0, 0.0), 0.0).is_err());
    }
}
