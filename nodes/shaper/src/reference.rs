//! The shaper as a process: publishes the reference of the controlled output, a fixed number of
//! samples ahead of the plant, so the controller never waits for it.
//!
//! The plant is the clock: on joint state k the shaper publishes every sample up to k + lead
//! (sample j is for t = j·T). The move is planned from the output's value in the first state.
//! Sample values depend only on their index, never on when a state arrived, so lockstep and
//! real-time runs publish the same references — the ones [`xneck_shaper::reference::SampledReference`]
//! replays in process.
//!
//! With `inversion` set, the controlled output stands in for a target output (α1, say) that
//! cannot be controlled directly: the shaper designs the stable inverse on the controller's
//! model at start ([`InversionPlan`]) and publishes q's reference from the preview filter with
//! the target's y_d beside it ([`InversionReference`], the generator of the offline run too).
//!
//! Targets from outside ([`run_with_targets`]: the `target` stream, which the rmw_zenoh export's
//! `/xneck/target` writes): each is checked against the shaper's limits, the rules of an
//! experiment's `reference.target_deg` ([`ReferenceConfig::validate`]); one out of them is
//! refused and counted, never applied. An accepted one waits for the move under way to end (the
//! newest waiting target wins), then a new move of the experiment's profile starts from the
//! reference's position at rest. A run by stable inversion takes no target (its move is
//! designed before the run): every one is refused.

use serde::{Deserialize, Serialize};
use std::time::Duration;
use xneck_common::inversion::{InversionPlan, InversionReference, InversionSettings, TargetedSample};
use xneck_common::{ArmParams, ModelError, Output, TendonArm, with_joints};
use xneck_runtime::ipc::{Inlet, IpcError, Outlet, WaitStrategy, monotonic_ns};
use xneck_runtime::messages::{JointState, REFERENCE_FINISHED, REFERENCE_TARGET_AT_REST, Reference, Target};
use xneck_runtime::realtime::{RealtimeGranted, RealtimeOptions};
use xneck_runtime::services::MAX_REFERENCE_LEAD;
use xneck_shaper::error::ShaperError;
use xneck_shaper::reference::{Profile, ReferenceConfig, ReferenceTrack};
use xneck_shaper::tool_move::ToolMoveConfig;

/// What the shaper process publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShaperMode {
    /// References of the controlled output (`reference`) to the controller, on joint states.
    #[default]
    Reference,
    /// Tool poses of a shaped move (`tool_move`) to the flexible-load plant, on its states
    /// ([`crate::tool_pose`]).
    ToolPose,
}

/// How long one wait for the first state lasts (a polled state stream is looked at this often
/// until the move is planned).
const FIRST_STATE_WAIT: Duration = Duration::from_micros(10);

/// Settings of the shaper process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShaperProcessConfig {
    /// reference (default) or tool-pose.
    pub mode: ShaperMode,
    /// The controlled output the reference is for (`alpha1`, `alpha2`, `gamma`, `row:…`).
    /// Default alpha2.
    pub output: String,
    /// Control rate: one reference sample per period (Hz). Default 1000; 1..=10000.
    pub rate_hz: f64,
    /// Samples published ahead of the newest state (1..=32). Default 8.
    pub lead: u64,
    /// The move (mode reference).
    pub reference: ReferenceConfig,
    /// The tool move (mode tool-pose). Default Table I's case 1.
    pub tool_move: ToolMoveConfig,
    /// How the shaper waits for states. Default auto.
    pub wait: WaitStrategy,
    /// Mode reference: look at the state stream every this many µs instead of waking on each
    /// state (no writer then spends a notify on the shaper). At most lead / rate_hz / 2, so
    /// the published samples stay ahead of the controller. Default 0: wake on each state
    /// (lockstep needs it; `xneck run` sets lead / rate_hz / 2 for real-time runs).
    pub poll_states_us: u64,
    /// CPU pinning, locked memory, SCHED_FIFO (each optional, with fallback). Default none.
    pub realtime: RealtimeOptions,
    /// Mode reference: publish q's reference by stable inversion of the move of a target
    /// output (the move is `reference`, a quintic of the target). Default none.
    pub inversion: Option<ShaperInversion>,
}

/// The shaper's inversion settings: the experiment's, and what the design needs of the arm
/// and the controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShaperInversion {
    /// Target, controlled row, preview, outer integral.
    pub settings: InversionSettings,
    /// X-joints of the arm (1..=8).
    pub joints: usize,
    /// The controller's tension floor f_min (N): the static points of the design hold the
    /// other tendon there.
    pub f_min_n: f64,
}

impl Default for ShaperProcessConfig {
    fn default() -> Self {
        Self {
            mode: ShaperMode::Reference,
            output: "alpha2".into(),
            rate_hz: 1000.0,
            lead: 8,
            reference: ReferenceConfig::default(),
            tool_move: ToolMoveConfig::default(),
            wait: WaitStrategy::default(),
            poll_states_us: 0,
            realtime: RealtimeOptions::default(),
            inversion: None,
        }
    }
}

/// Why the shaper process stopped early.
#[derive(Debug, thiserror::Error)]
pub enum ShaperProcessError {
    /// A setting breaks its rule.
    #[error("invalid shaper setting `{field}`: {rule}")]
    Setting {
        /// Field name.
        field: &'static str,
        /// The rule.
        rule: String,
    },
    /// The move could not be planned.
    #[error(transparent)]
    Shaper(#[from] ShaperError),
    /// The stable inversion could not be designed (model, settings).
    #[error("inversion: {0}")]
    Inversion(#[from] ModelError),
    /// Shared memory failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

impl ShaperProcessConfig {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<Output, ShaperProcessError> {
        let setting = |field, rule: String| Err(ShaperProcessError::Setting { field, rule });
        let output: Output = match self.output.parse() {
            Ok(o) => o,
            Err(e) => return setting("output", format!("{e}")),
        };
        if !(self.rate_hz >= 1.0 && self.rate_hz <= 10_000.0) {
            return setting("rate_hz", format!("must be within 1..=10000 (got {})", self.rate_hz));
        }
        if !(1..=MAX_REFERENCE_LEAD).contains(&self.lead) {
            return setting("lead", format!("must be 1..={MAX_REFERENCE_LEAD} (got {})", self.lead));
        }
        let longest_poll_us = self.lead as f64 / self.rate_hz / 2.0 * 1e6;
        if self.poll_states_us as f64 > longest_poll_us {
            return setting(
                "poll_states_us",
                format!(
                    "must be at most lead / rate_hz / 2 = {longest_poll_us:.0} µs (got {})",
                    self.poll_states_us
                ),
            );
        }
        match self.mode {
            ShaperMode::Reference => self.reference.validate()?,
            ShaperMode::ToolPose => self.tool_move.validate()?,
        }
        if let Some(inversion) = &self.inversion {
            if self.mode != ShaperMode::Reference || self.reference.profile != Profile::Quintic {
                return setting(
                    "inversion",
                    "needs mode reference and a quintic move of the target (reference.profile)".into(),
                );
            }
            with_joints!(inversion.joints, N => inversion.settings.validate::<N>())?;
            if !(inversion.f_min_n >= 0.0 && inversion.f_min_n.is_finite()) {
                return setting("f_min_n", format!("must be >= 0 and finite (got {})", inversion.f_min_n));
            }
        }
        Ok(output)
    }

    /// The stable inversion of `inversion`, designed on the controller's model `params`
    /// (`None` without inversion). The design searches and linearizes: call it before the run.
    pub fn inversion_plan(&self, params: ArmParams) -> Result<Option<InversionPlan>, ShaperProcessError> {
        self.validate()?;
        let Some(inversion) = &self.inversion else { return Ok(None) };
        let plan = with_joints!(inversion.joints, N => {
            let settings = &inversion.settings;
            InversionPlan::new(
                &TendonArm::<N>::new(params)?,
                &settings.target_row::<N>()?,
                &settings.via_row::<N>()?,
                self.reference.target_deg.to_radians(),
                inversion.f_min_n,
            )
        })?;
        Ok(Some(plan))
    }
}

/// What the shaper publishes from: the move of the controlled output, or q's reference by
/// inversion of the target's move.
#[derive(Debug)]
enum Source {
    Direct(ReferenceTrack),
    Inversion(InversionReference),
}

impl Source {
    fn next_sample(&mut self) -> Result<TargetedSample, ShaperError> {
        match self {
            Source::Direct(track) => {
                let q = track.next_sample()?;
                Ok(TargetedSample { q, y_d: q, target_at_rest: false })
            }
            Source::Inversion(reference) => Ok(reference.next_sample()),
        }
    }

    fn settle_time_s(&self) -> f64 {
        match self {
            Source::Direct(track) => track.settle_time_s(),
            Source::Inversion(reference) => reference.settle_time_s(),
        }
    }
}

/// The shaper's ports.
#[derive(Debug)]
pub struct ShaperPorts {
    /// The plant's states (the clock).
    pub states: Inlet<JointState>,
    /// Where references go.
    pub references: Outlet<Reference>,
}

/// What one shaper run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ShaperReport {
    /// Reference samples (tool poses in tool-pose mode) published.
    pub references_published: u64,
    /// States that advanced the shaper.
    pub states_seen: u64,
    /// States refused (wrong joint count, non-finite angles).
    pub states_rejected: u64,
    /// When the planned move comes to rest (s); after a target from outside, the last move's.
    pub settle_time_s: Option<f64>,
    /// Targets from outside that started a move (the `target` stream).
    #[serde(default)]
    pub targets_applied: u64,
    /// Targets from outside refused: out of the shaper's limits (`reference.target_deg`'s
    /// rules), or in a run by stable inversion. None of them was applied.
    #[serde(default)]
    pub targets_refused: u64,
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: RealtimeGranted,
}

/// Publishes references until `stop()` or until no state arrives for `idle` after the first;
/// `inversion` is [`ShaperProcessConfig::inversion_plan`]'s. Takes no target from outside.
pub fn run(
    config: &ShaperProcessConfig,
    inversion: Option<&InversionPlan>,
    ports: &ShaperPorts,
    idle: Duration,
    stop: impl FnMut() -> bool,
) -> Result<ShaperReport, ShaperProcessError> {
    run_with_targets(config, inversion, ports, None, idle, stop)
}

/// Why a target from outside was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetRefused {
    /// Out of the shaper's limits.
    #[error("target {target_deg} deg refused: {rule}")]
    OutOfLimits {
        /// The target (deg).
        target_deg: f64,
        /// The rule it breaks (no allocation: refusing a target costs the loop nothing).
        rule: ShaperError,
    },
    /// The run's reference is a stable inversion, designed before the run.
    #[error("target {0} deg refused: a run by stable inversion takes no target")]
    Inversion(f64),
}

/// Checks a target from outside against the shaper's limits (the rules of an experiment's
/// `reference.target_deg`); returns the move's settings with that target.
pub fn check_target(config: &ShaperProcessConfig, target: &Target) -> Result<ReferenceConfig, TargetRefused> {
    if config.inversion.is_some() {
        return Err(TargetRefused::Inversion(target.target_deg));
    }
    let reference = ReferenceConfig { target_deg: target.target_deg, ..config.reference };
    reference
        .validate()
        .map_err(|rule| TargetRefused::OutOfLimits { target_deg: target.target_deg, rule })?;
    Ok(reference)
}

/// [`run`], also taking targets from outside on `targets` (checked by [`check_target`]).
pub fn run_with_targets(
    config: &ShaperProcessConfig,
    inversion: Option<&InversionPlan>,
    ports: &ShaperPorts,
    targets: Option<&Inlet<Target>>,
    idle: Duration,
    mut stop: impl FnMut() -> bool,
) -> Result<ShaperReport, ShaperProcessError> {
    let output = config.validate()?;
    let period = 1.0 / config.rate_hz;
    let mut report = ShaperReport::default();
    let mut track: Option<Source> = None;
    let mut next_seq = 0;
    // The move under way started at this sample; a target waits for it to end.
    let mut move_start_seq = 0u64;
    let mut waiting: Option<ReferenceConfig> = None;
    let mut last_position = 0.0;
    while !stop() {
        // Until the first state, short waits: the first `lead` samples are due at once.
        let wait = if track.is_some() { idle } else { FIRST_STATE_WAIT };
        let Some(state) = ports.states.receive_within(wait)? else {
            if track.is_some() {
                break;
            }
            continue;
        };
        let joints = (state.joints as usize).min(state.alpha_rad.len());
        let alpha = &state.alpha_rad[..joints];
        let watched = inversion.map_or(&output, |plan| &plan.target);
        let q = match watched.value(alpha) {
            Ok(q) if q.is_finite() && alpha.iter().all(|a| a.is_finite()) => q,
            _ => {
                report.states_rejected += 1;
                continue;
            }
        };
        report.states_seen += 1;
        let track = match &mut track {
            Some(t) => t,
            None => {
                let planned = match (inversion, &config.inversion) {
                    (Some(plan), Some(setup)) => Source::Inversion(InversionReference::new(
                        plan,
                        alpha,
                        config.reference.target_deg.to_radians(),
                        config.reference.move_time_s,
                        setup.settings.preview_s,
                        period,
                    )?),
                    _ => Source::Direct(ReferenceTrack::new(&config.reference, q, period)?),
                };
                report.settle_time_s = Some(planned.settle_time_s());
                track.insert(planned)
            }
        };
        while let Some(target) = targets.map(Inlet::try_receive).transpose()?.flatten() {
            match check_target(config, &target) {
                Ok(reference) => waiting = Some(reference),
                // Counted, never applied (the report's `targets_refused`).
                Err(_) => report.targets_refused += 1,
            }
        }
        while next_seq <= state.seq + config.lead {
            let move_time_s = (next_seq - move_start_seq) as f64 * period;
            if let Some(reference) = waiting
                && move_time_s >= track.settle_time_s()
            {
                // Planned once per target (the profile's buffers), not per sample.
                *track = Source::Direct(ReferenceTrack::new(&reference, last_position, period)?);
                move_start_seq = next_seq;
                waiting = None;
                report.targets_applied += 1;
                report.settle_time_s = Some(next_seq as f64 * period + track.settle_time_s());
            }
            let TargetedSample { q: sample, y_d, target_at_rest } = track.next_sample()?;
            last_position = sample.position;
            let time_s = next_seq as f64 * period;
            let finished = (next_seq - move_start_seq) as f64 * period >= track.settle_time_s();
            // A direct move's target is q itself: at rest when the move is.
            let at_rest = target_at_rest || finished;
            ports.references.send(Reference {
                seq: next_seq,
                time_s,
                publish_stamp_ns: monotonic_ns(),
                q_d: sample.position,
                q_d_dot: sample.velocity,
                q_d_dd: sample.acceleration,
                y_d: y_d.position,
                flags: if finished { REFERENCE_FINISHED } else { 0 }
                    | if at_rest { REFERENCE_TARGET_AT_REST } else { 0 },
                reserved: 0,
            })?;
            next_seq += 1;
            report.references_published += 1;
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule_of(config: ShaperProcessConfig) -> String {
        match config.validate() {
            Err(ShaperProcessError::Setting { field, rule }) => format!("{field}: {rule}"),
            other => panic!("expected a setting error, got {other:?}"),
        }
    }

    #[test]
    fn a_target_out_of_the_shapers_limits_is_refused_naming_the_rule() {
        let config = ShaperProcessConfig::default();
        let target = |target_deg| Target { seq: 0, publish_stamp_ns: 0, target_deg };
        assert_eq!(check_target(&config, &target(20.0)).unwrap().target_deg, 20.0);
        assert_eq!(check_target(&config, &target(20.0)).unwrap().max_velocity_deg_s, 20.0);
        let refused = check_target(&config, &target(500.0)).unwrap_err().to_string();
        assert!(refused.starts_with("target 500 deg refused: target_deg must be within"), "{refused}");
        assert!(check_target(&config, &target(f64::NAN)).is_err());
        assert!(check_target(&config, &target(-360.0)).is_ok());
        let inversion = ShaperInversion { settings: InversionSettings::default(), joints: 2, f_min_n: 1.0 };
        let inverted = ShaperProcessConfig { inversion: Some(inversion), ..ShaperProcessConfig::default() };
        assert_eq!(check_target(&inverted, &target(5.0)), Err(TargetRefused::Inversion(5.0)));
    }

    #[test]
    fn settings_out_of_their_range_are_named() {
        let d = ShaperProcessConfig::default;
        assert!(rule_of(ShaperProcessConfig { lead: 0, ..d() }).starts_with("lead: must be 1..=32"));
        assert!(rule_of(ShaperProcessConfig { rate_hz: 0.5, ..d() }).starts_with("rate_hz:"));
        // lead 8 at 1 kHz: the shaper must look at least every 4 ms.
        let late = rule_of(ShaperProcessConfig { poll_states_us: 4001, ..d() });
        assert_eq!(late, "poll_states_us: must be at most lead / rate_hz / 2 = 4000 µs (got 4001)");
        assert!(ShaperProcessConfig { poll_states_us: 4000, ..d() }.validate().is_ok());
    }

    #[test]
    fn each_upper_bound_is_refused_just_above_it() {
        let d = ShaperProcessConfig::default;
        let cases = [
            (
                ShaperProcessConfig { rate_hz: 10_000.0 * (1.0 + 1e-9), ..d() },
                "rate_hz: must be within 1..=10000",
            ),
            (ShaperProcessConfig { rate_hz: 1e30, ..d() }, "rate_hz: must be within 1..=10000"),
            (ShaperProcessConfig { lead: MAX_REFERENCE_LEAD + 1, ..d() }, "lead: must be 1..=32"),
            (ShaperProcessConfig { poll_states_us: u64::MAX, ..d() }, "poll_states_us: must be at most"),
        ];
        for (config, expected) in cases {
            let rule = rule_of(config);
            assert!(rule.starts_with(expected), "expected {expected:?}, got {rule:?}");
        }
        assert!(
            ShaperProcessConfig { rate_hz: 10_000.0, lead: MAX_REFERENCE_LEAD, ..d() }.validate().is_ok()
        );
    }
}
