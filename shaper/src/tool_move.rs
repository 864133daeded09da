//! The tool move of Table I: a shaped rest-to-rest 3-D move of the tool, optionally with the
//! deformation-compensation tilt, one pose per sample period. One definition for
//! `xneck shaper table1`, the shaper process in tool-pose mode and the in-process twin of the
//! flexible-load experiments.

use crate::compensation::Compensation;
use crate::error::{ShaperError, positive, within};
use crate::generator::{Shaper, ShaperInput, ShaperOutput, ShaperSetup, Shaping, Status};
use crate::stage::ModeEstimate;
use serde::{Deserialize, Serialize};

/// The paper's controller period T_e, s.
pub const TABLE1_PERIOD_S: f64 = 0.004;
/// The move of Table I: from the origin to here, m (load along x, so y and z bend it).
pub const TABLE1_TARGET_M: [f64; 3] = [0.3, 0.6, 0.3];
/// Path velocity limit of the Table I move, m/s.
pub const TABLE1_MAX_VELOCITY_M_S: f64 = 0.5;
/// Path acceleration limit of the Table I move, m/s²: case 1 then has w_max ≈ 12 mm with the
/// default servo, like the paper's 12.3 mm.
pub const TABLE1_MAX_ACCEL_M_S2: f64 = 1.0;

/// Largest coordinate of `target_m` in magnitude (m).
pub const MAX_TARGET_M: f64 = 100.0;
/// Largest `max_velocity_m_s` (m/s).
pub const MAX_VELOCITY_M_S: f64 = 100.0;
/// Largest `max_accel_m_s2` (m/s²).
pub const MAX_ACCEL_M_S2: f64 = 1e4;

/// What the tool does: a straight rest-to-rest move from where the tool is to `target_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ToolMoveConfig {
    /// Where the move ends, m; each coordinate within -100..=100. Default [0.3, 0.6, 0.3]
    /// (Table I).
    pub target_m: [f64; 3],
    /// Path velocity limit before shaping, m/s. Default 0.5; at most 100.
    pub max_velocity_m_s: f64,
    /// Path acceleration limit before shaping, m/s². Default 1; at most 1e4.
    pub max_accel_m_s2: f64,
    /// Shaping filter and its mode estimate. Default none: the acceleration-limited profile.
    pub shaping: Shaping,
    /// Deformation compensation (tool tilt, eq. 7) from these estimates. Default none.
    pub compensation: Option<Compensation>,
}

impl Default for ToolMoveConfig {
    fn default() -> Self {
        Self {
            target_m: TABLE1_TARGET_M,
            max_velocity_m_s: TABLE1_MAX_VELOCITY_M_S,
            max_accel_m_s2: TABLE1_MAX_ACCEL_M_S2,
            shaping: Shaping::none(),
            compensation: None,
        }
    }
}

impl ToolMoveConfig {
    /// Checks the move, the shaping and the compensation; errors name the field.
    pub fn validate(&self) -> Result<(), ShaperError> {
        for t in self.target_m {
            within("target_m", t, -MAX_TARGET_M, MAX_TARGET_M)?;
        }
        positive("max_velocity_m_s", self.max_velocity_m_s)?;
        within("max_velocity_m_s", self.max_velocity_m_s, 0.0, MAX_VELOCITY_M_S)?;
        positive("max_accel_m_s2", self.max_accel_m_s2)?;
        within("max_accel_m_s2", self.max_accel_m_s2, 0.0, MAX_ACCEL_M_S2)?;
        self.shaping.validate()?;
        if let Some(c) = &self.compensation {
            c.validate()?;
        }
        Ok(())
    }

    fn input(&self, from: [f64; 3]) -> ShaperInput<3> {
        ShaperInput {
            current_position: from,
            target_position: self.target_m,
            max_velocity: self.max_velocity_m_s,
            max_acceleration: self.max_accel_m_s2,
            shaping: self.shaping,
        }
    }
}

/// One Table I case: which feedforward stages are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Table1Case {
    /// 1 to 4.
    pub number: u8,
    /// As in the paper.
    pub name: &'static str,
    /// The moving-average FIR (jerk-limited profile).
    pub fir: bool,
    /// The deformation compensation.
    pub compensation: bool,
}

/// The four cases of Table I.
pub const TABLE1_CASES: [Table1Case; 4] = [
    Table1Case { number: 1, name: "acceleration-limited", fir: false, compensation: false },
    Table1Case { number: 2, name: "compensation only", fir: false, compensation: true },
    Table1Case { number: 3, name: "jerk-limited (FIR)", fir: true, compensation: false },
    Table1Case { number: 4, name: "FIR + compensation", fir: true, compensation: true },
];

impl Table1Case {
    /// The Table I move of this case, shaped and compensated from `estimate` (both directions)
    /// for a load of `length_m` with translation participation estimate `participation`.
    pub fn tool_move(&self, estimate: ModeEstimate, length_m: f64, participation: f64) -> ToolMoveConfig {
        ToolMoveConfig {
            shaping: if self.fir {
                Shaping { mode: estimate, ..Shaping::default() }
            } else {
                Shaping::none()
            },
            compensation: self.compensation.then_some(Compensation {
                length_m,
                mode_y: estimate,
                mode_z: estimate,
                translation_participation: participation,
            }),
            ..ToolMoveConfig::default()
        }
    }
}

/// One commanded tool pose.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ToolSample {
    /// Tool position, m.
    pub position_m: [f64; 3],
    /// Compensation tilt `[θ_y, θ_z]`, rad (zero without compensation).
    pub tilt_rad: [f64; 2],
    /// The move is over: this and every later sample is the target at rest.
    pub finished: bool,
}

/// The sample stream of one move. Built once; [`ToolMove::next_sample`] never allocates.
#[derive(Debug, Clone)]
pub struct ToolMove {
    shaper: Shaper<3>,
    input: ShaperInput<3>,
    compensation: Option<Compensation>,
    out: ShaperOutput<3>,
}

impl ToolMove {
    /// The move of `config` from `from_m`, one sample per `period_s`.
    pub fn new(config: &ToolMoveConfig, from_m: [f64; 3], period_s: f64) -> Result<Self, ShaperError> {
        config.validate()?;
        let shaper = Shaper::<3>::new(ShaperSetup { period_s, ..ShaperSetup::default() })?;
        let input = config.input(from_m);
        input.validate()?;
        Ok(Self { shaper, input, compensation: config.compensation, out: ShaperOutput::default() })
    }

    /// The pose one period after the previous one (the first call: one period after the start).
    pub fn next_sample(&mut self) -> Result<ToolSample, ShaperError> {
        let status = self.shaper.update(&self.input, &mut self.out)?;
        let tilt_rad = match &self.compensation {
            Some(c) => c.tilt_rad(self.out.new_velocity, self.out.new_acceleration),
            None => [0.0; 2],
        };
        Ok(ToolSample { position_m: self.out.new_position, tilt_rad, finished: status == Status::Finished })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_switch_the_stages_and_configs_refuse_unknown_fields() {
        let m = TABLE1_CASES[3].tool_move(ModeEstimate::default(), 0.25, 1.0);
        assert_eq!(m.shaping.kind, crate::ShaperKind::Ma);
        assert_eq!(m.compensation.unwrap().length_m, 0.25);
        let m = TABLE1_CASES[0].tool_move(ModeEstimate::default(), 0.25, 1.0);
        assert_eq!((m.shaping.kind, m.compensation), (crate::ShaperKind::None, None));
        let c: ToolMoveConfig = toml::from_str("[compensation]\nlength_m = 0.3").unwrap();
        assert_eq!(c.target_m, TABLE1_TARGET_M);
        assert_eq!(c.compensation.unwrap().mode_y, ModeEstimate::default());
        assert!(toml::from_str::<ToolMoveConfig>("target = [1.0, 0.0, 0.0]").is_err());
        let bad = ToolMoveConfig { max_accel_m_s2: -1.0, ..ToolMoveConfig::default() };
        assert_eq!(bad.validate().unwrap_err().to_string(), "max_accel_m_s2 must be > 0 (got -1)");
    }

    #[test]
    fn the_move_ends_at_rest_at_the_target() {
        let config = TABLE1_CASES[3].tool_move(ModeEstimate::default(), 0.25, 1.0);
        let mut m = ToolMove::new(&config, [0.0; 3], TABLE1_PERIOD_S).unwrap();
        let mut last = ToolSample::default();
        for _ in 0..1000 {
            last = m.next_sample().unwrap();
        }
        assert!(last.finished);
        assert_eq!((last.position_m, last.tilt_rad), (TABLE1_TARGET_M, [0.0; 2]));
    }
}
