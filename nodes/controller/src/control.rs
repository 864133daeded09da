//! The controller as a process: answers every joint state with a tension command. The control
//! law ([`xneck_controller::ComputedTorque`]) knows nothing of this crate.
//!
//! The reference comes from the shaper process: the sample with the state's `seq` (the shaper
//! publishes ahead of the plant). A state whose reference has not arrived within
//! [`ControllerProcessConfig::reference_wait_ms`] is answered with the last reference held (and
//! counted); lockstep runs wait long enough that this never happens, so they compute exactly
//! what the in-process simulation computes.
//!
//! With `inversion` set, the controlled row and the outer integral's G0 come from the stable
//! inversion the process designs at start on its own model ([`ControllerInversion`]), the same
//! design the shaper makes; each step goes toward the target y_d the reference carries.

use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};
use xneck_common::inversion::{InversionPlan, InversionSettings};
use xneck_common::reference::ReferenceSample;
use xneck_common::{JointVector, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig, ControllerError, TargetSample};
use xneck_plant::excitation::ExcitationConfig;
use xneck_runtime::ipc::{Inlet, IpcError, Outlet, WaitStrategy, monotonic_ns};
use xneck_runtime::messages::{
    COMMAND_SATURATED, JointState, REFERENCE_TARGET_AT_REST, Reference, TensionCommand,
};
use xneck_runtime::services::REFERENCE_BUFFER;

/// Settings of the controller process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerProcessConfig {
    /// The control law.
    pub controller: ControllerConfig,
    /// Longest wait for the reference of a state before answering with the last one (ms).
    /// Default 2000 (lockstep); `xneck run` uses a quarter period in real time. 0..=60000 (at
    /// most one minute).
    pub reference_wait_ms: f64,
    /// How the controller waits for states. Default auto.
    pub wait: WaitStrategy,
    /// CPU pinning, locked memory, SCHED_FIFO (each optional, with fallback). Default none.
    pub realtime: xneck_runtime::realtime::RealtimeOptions,
    /// Control a stand-in row for a target output by stable inversion. Default none.
    pub inversion: Option<ControllerInversion>,
    /// Play this tension sequence instead of the control law (an identification excitation,
    /// [`crate::player`]): no reference, no model. Default none.
    pub excitation: Option<ExcitationConfig>,
}

/// The controller's inversion settings: the experiment's, and the move's end the design is for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerInversion {
    /// Target, controlled row, preview, outer integral.
    pub settings: InversionSettings,
    /// Final value of the target output (deg), as in the shaper's move.
    pub target_deg: f64,
}

impl ControllerProcessConfig {
    /// The control law for an N-joint arm on `model`: [`ComputedTorque::new`] of `controller`,
    /// or, with `inversion`, [`ComputedTorque::for_inversion`] of the inversion designed on
    /// `model` (what the shaper designs on the same model and settings).
    pub fn control_law<const N: usize>(
        &self,
        model: TendonArm<N>,
    ) -> Result<ComputedTorque<N>, ControllerError> {
        let Some(inversion) = &self.inversion else { return ComputedTorque::new(model, &self.controller) };
        let settings = &inversion.settings;
        settings.validate::<N>()?;
        let plan = InversionPlan::new(
            &model,
            &settings.target_row::<N>()?,
            &settings.via_row::<N>()?,
            inversion.target_deg.to_radians(),
            self.controller.f_min_n,
        )?;
        ComputedTorque::for_inversion(model, &self.controller, &plan, settings.outer_ki_per_s)
    }
}

impl Default for ControllerProcessConfig {
    fn default() -> Self {
        Self {
            controller: ControllerConfig::default(),
            reference_wait_ms: 2000.0,
            wait: WaitStrategy::default(),
            realtime: Default::default(),
            inversion: None,
            excitation: None,
        }
    }
}

impl ControllerProcessConfig {
    /// Checks every rule; the error names the field.
    pub fn validate(&self) -> Result<(), ControllerError> {
        self.controller.validate()?;
        if !(self.reference_wait_ms >= 0.0 && self.reference_wait_ms <= 60_000.0) {
            return Err(ControllerError::InvalidSetting {
                field: "reference_wait_ms",
                rule: "must be within 0..=60000",
                value: self.reference_wait_ms,
            });
        }
        Ok(())
    }
}

/// The controller's ports. Create the inlets before `commands`: the plant takes a command
/// publisher as proof that the state subscriber exists.
#[derive(Debug)]
pub struct ControllerPorts {
    /// Where states come from.
    pub states: Inlet<JointState>,
    /// Where references come from (buffer [`REFERENCE_BUFFER`]).
    pub references: Inlet<Reference>,
    /// Where commands go.
    pub commands: Outlet<TensionCommand>,
}

impl ControllerPorts {
    /// Every port has its partner: a plant, a shaper and a state consumer of the commands.
    pub fn connected(&self) -> bool {
        self.states.writers() > 0 && self.references.writers() > 0 && self.commands.readers() > 0
    }
}

/// What one controller run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerReport {
    /// States answered.
    pub commands_sent: u64,
    /// Commands that hit a tension limit.
    pub saturated_commands: u64,
    /// States refused (wrong joint count, non-finite values).
    pub states_rejected: u64,
    /// States older than (or repeating) one already answered, dropped.
    pub states_out_of_order: u64,
    /// States answered with the last reference held because theirs had not arrived.
    pub reference_misses: u64,
    /// References refused (non-finite values).
    pub references_rejected: u64,
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: xneck_runtime::realtime::RealtimeGranted,
    /// How it waited for the plant's states.
    pub wait: xneck_runtime::ipc::WaitReport,
}

/// The references received and not yet used, by sequence number. Fixed size, no allocation.
#[derive(Debug)]
struct ReferenceWindow {
    slots: [Option<Reference>; REFERENCE_BUFFER],
    held: Option<(ReferenceSample, TargetSample)>,
}

impl ReferenceWindow {
    fn insert(&mut self, r: Reference, report: &mut ControllerReport) {
        if [r.q_d, r.q_d_dot, r.q_d_dd, r.y_d, r.time_s].iter().all(|v| v.is_finite()) {
            self.slots[r.seq as usize % REFERENCE_BUFFER] = Some(r);
        } else {
            report.references_rejected += 1;
        }
    }

    fn take(&mut self, seq: u64) -> Option<(ReferenceSample, TargetSample)> {
        let slot = &mut self.slots[seq as usize % REFERENCE_BUFFER];
        let r = slot.filter(|r| r.seq == seq)?;
        *slot = None;
        let sample = ReferenceSample { position: r.q_d, velocity: r.q_d_dot, acceleration: r.q_d_dd };
        let target = TargetSample { position: r.y_d, at_rest: r.flags & REFERENCE_TARGET_AT_REST != 0 };
        self.held = Some((sample, target));
        Some((sample, target))
    }

    /// The reference (and target) of state `seq`, waiting for it up to `wait`; else the last one
    /// held (or, before any, rest at `q` with the target's integral idle).
    fn reference_for(
        &mut self,
        seq: u64,
        q: f64,
        references: &Inlet<Reference>,
        wait: Duration,
        report: &mut ControllerReport,
    ) -> Result<(ReferenceSample, TargetSample), IpcError> {
        let give_up = Instant::now() + wait;
        loop {
            while let Some(r) = references.try_receive()? {
                self.insert(r, report);
            }
            if let Some(sample) = self.take(seq) {
                return Ok(sample);
            }
            let now = Instant::now();
            let next = if now < give_up { references.receive_within(give_up - now)? } else { None };
            match next {
                Some(r) => self.insert(r, report),
                None if Instant::now() >= give_up => {
                    report.reference_misses += 1;
                    let rest = ReferenceSample { position: q, ..Default::default() };
                    return Ok(self.held.unwrap_or((rest, TargetSample::default())));
                }
                None => {}
            }
        }
    }
}

/// Answers states until `stop()` or until no state arrives for `idle` after the first one.
pub fn run<const N: usize>(
    controller: &mut ComputedTorque<N>,
    reference_wait: Duration,
    ports: &ControllerPorts,
    idle: Duration,
    mut stop: impl FnMut() -> bool,
) -> Result<ControllerReport, IpcError> {
    let mut report = ControllerReport::default();
    let mut window = ReferenceWindow { slots: [None; REFERENCE_BUFFER], held: None };
    let mut last_answered: Option<u64> = None;
    while !stop() {
        let Some(state) = ports.states.receive_within(idle)? else {
            if last_answered.is_some() {
                break;
            }
            continue;
        };
        let valid = state.joints as usize == N
            && state.alpha_rad.iter().chain(state.alpha_dot_rad_s.iter()).all(|v| v.is_finite());
        if !valid {
            report.states_rejected += 1;
            continue;
        }
        if last_answered.is_some_and(|last| state.seq <= last) {
            report.states_out_of_order += 1;
            continue;
        }
        let alpha = JointVector::<N>::from_fn(|i, _| state.alpha_rad[i]);
        let alpha_dot = JointVector::<N>::from_fn(|i, _| state.alpha_dot_rad_s[i]);
        let q = controller.row().dot(&alpha);
        let (wanted, target) =
            window.reference_for(state.seq, q, &ports.references, reference_wait, &mut report)?;
        // Without an outer integral this is `step` (the target is not looked at).
        let out = controller.step_toward(&alpha, &alpha_dot, &wanted, &target);
        let tensions = out.tensions();
        ports.commands.send(TensionCommand {
            seq: report.commands_sent,
            state_seq: state.seq,
            state_stamp_ns: state.publish_stamp_ns,
            publish_stamp_ns: monotonic_ns(),
            tension_n: [tensions[0], tensions[1]],
            q_rad: out.q,
            q_d_rad: wanted.position + controller.outer_offset(),
            flags: if out.saturated() { COMMAND_SATURATED } else { 0 },
            reserved: 0,
        })?;
        report.commands_sent += 1;
        last_answered = Some(state.seq);
        report.saturated_commands += u64::from(out.saturated());
    }
    report.wait = ports.states.wait_report();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reference_wait_is_bounded_and_its_bound_named() {
        let d = ControllerProcessConfig::default;
        for wait in [60_000.0 * (1.0 + 1e-9), 1e30, f64::INFINITY, f64::NAN, -1e-9] {
            let e = ControllerProcessConfig { reference_wait_ms: wait, ..d() }
                .validate()
                .unwrap_err()
                .to_string();
            assert!(e.contains("`reference_wait_ms`: must be within 0..=60000"), "{wait}: {e}");
        }
        for wait in [0.0, 60_000.0] {
            assert_eq!(ControllerProcessConfig { reference_wait_ms: wait, ..d() }.validate(), Ok(()));
        }
    }
}
