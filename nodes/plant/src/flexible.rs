//! The flexible load as a process (`[plant] model = "flexible-load"`): publishes the tool and
//! beam state each tick, applies the tool pose commanded for that tick. The numeric core
//! ([`xneck_plant::flexible::FlexibleLoad`]) knows nothing of this; here it is paced, as the arm is in
//! [`crate::arm`]: the plant is the clock.
//!
//! - Tick k steps the load over one period dt = 1/rate_hz from state k to state k+1 with the
//!   pose whose `seq` is k (the shaper publishes poses ahead of the states, so it is usually
//!   queued already). Lockstep waits for it; the sequence of floating-point operations is then
//!   the in-process one (`xneck shaper table1`, `Experiment::offline`) and results match it bit
//!   for bit.
//! - Real time: tick k happens at the absolute deadline start + (k+1)·period; a pose for k not
//!   there by then is a deadline miss and the last pose is held.
//!
//! Poses are taken in order: one for an earlier tick is late (counted, dropped), one for a later
//! tick is kept for that tick. Nothing on the tick path allocates, locks or logs.

use crate::arm::{PlantError, SecondSummary, TickClock};
use serde::Serialize;
use std::time::{Duration, Instant};
use xneck_plant::config::{Pacing, PlantConfig};
use xneck_plant::flexible::{FlexibleLoad, FlexibleOutput, ToolPose};
use xneck_runtime::ipc::{Inlet, IpcError, Outlet, monotonic_ns};
use xneck_runtime::messages::{FlexibleLoadState, ToolPoseCommand, rotation_from_tilt, tilt_from_rotation};
use xneck_runtime::realtime::RealtimeGranted;

/// The flexible plant's ports.
#[derive(Debug)]
pub struct FlexiblePorts {
    /// Where the tool and beam states go.
    pub states: Outlet<FlexibleLoadState>,
    /// Where the tool poses come from (buffered: the shaper runs ahead).
    pub commands: Inlet<ToolPoseCommand>,
}

impl FlexiblePorts {
    /// Every port has its partner (a pose publisher means the shaper's state subscriber exists,
    /// since processes create inlets before outlets, so state 0 is not lost).
    pub fn connected(&self) -> bool {
        self.commands.writers() > 0 && self.states.readers() > 0
    }
}

/// What one flexible-plant run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FlexiblePlantReport {
    /// States published (state 0 included).
    pub states_published: u64,
    /// Poses applied.
    pub commands_applied: u64,
    /// Real time: ticks whose pose had not arrived by the deadline (the last pose held).
    pub deadline_misses: u64,
    /// Poses for an earlier tick that arrived after it (dropped).
    pub late_answers: u64,
    /// Poses with a non-finite component (dropped).
    pub commands_rejected: u64,
    /// Final simulated time (s).
    pub final_time_s: f64,
    /// Final actual tool position (m).
    pub final_tool_position_m: [f64; 3],
    /// Final actual tool tilt `[θ_y, θ_z]` (rad).
    pub final_tilt_rad: [f64; 2],
    /// Final load tip position (m).
    pub final_tip_m: [f64; 3],
    /// Final elastic tip deflection along y and z (m).
    pub final_deflection_m: [f64; 2],
    /// The real-time settings granted (set by the process wrapper).
    pub realtime: RealtimeGranted,
}

/// What a received pose is for.
enum Sorted {
    /// The pose of this tick.
    Apply(ToolPose),
    /// For a later tick: keep it.
    Later,
    /// Late or invalid (counted).
    Dropped,
}

fn sort(cmd: &ToolPoseCommand, seq: u64, report: &mut FlexiblePlantReport) -> Sorted {
    let finite = cmd.position_m.iter().chain(&cmd.orientation_rad).all(|v| v.is_finite());
    if !finite {
        report.commands_rejected += 1;
        Sorted::Dropped
    } else if cmd.seq < seq {
        report.late_answers += 1;
        Sorted::Dropped
    } else if cmd.seq > seq {
        Sorted::Later
    } else {
        report.commands_applied += 1;
        Sorted::Apply(ToolPose {
            position_m: cmd.position_m,
            tilt_rad: tilt_from_rotation(cmd.orientation_rad),
        })
    }
}

/// State `seq` of the plant's output `o`, stamped now.
fn state_of(o: &FlexibleOutput, seq: u64) -> FlexibleLoadState {
    FlexibleLoadState {
        seq,
        sim_time_s: o.time_s,
        publish_stamp_ns: monotonic_ns(),
        tool_position_m: o.tool.position_m,
        tool_orientation_rad: rotation_from_tilt(o.tool.tilt_rad),
        tip_position_m: o.tip_m,
        deflection_m: o.deflection_m,
    }
}

fn publish(ports: &FlexiblePorts, plant: &FlexibleLoad, seq: u64) -> Result<(), IpcError> {
    ports.states.send(state_of(&plant.output(), seq))
}

/// The plant's output a published state carries: what [`publish`] sent, with the tip error
/// recomputed from the tip and the tool (equal to the plant's within a rounding of the positions,
/// about 1e-16 m).
pub fn output_of(state: &FlexibleLoadState) -> FlexibleOutput {
    let (tool, tip) = (state.tool_position_m, state.tip_position_m);
    FlexibleOutput {
        time_s: state.sim_time_s,
        tool: ToolPose { position_m: tool, tilt_rad: tilt_from_rotation(state.tool_orientation_rad) },
        tip_m: tip,
        deflection_m: state.deflection_m,
        tip_error_m: [tip[1] - tool[1], tip[2] - tool[2]],
    }
}

/// Runs the flexible load for `config.duration_s` of simulated time from rest at the origin.
/// `stop` is polled once per tick (and while waiting in lockstep).
pub fn run(
    config: &PlantConfig,
    ports: &FlexiblePorts,
    mut stop: impl FnMut() -> bool,
) -> Result<FlexiblePlantReport, PlantError> {
    config.validate()?;
    let mut plant = FlexibleLoad::new(config.flexible, ToolPose::default())?;
    let mut applied = ToolPose::default();
    let mut report = FlexiblePlantReport::default();
    let dt = 1.0 / config.rate_hz;
    let period = Duration::from_secs_f64(dt);
    let timeout = Duration::from_secs_f64(config.answer_timeout_ms * 1e-3);
    let give_up = Instant::now() + timeout;
    while !ports.connected() {
        if Instant::now() > give_up || stop() {
            return Err(PlantError::NoToolPoses { timeout_ms: config.answer_timeout_ms });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut pending: Option<ToolPoseCommand> = None;
    let clock = TickClock::start(period);
    publish(ports, &plant, 0)?;
    report.states_published += 1;
    let mut second = SecondSummary::new(config.rate_hz);
    for seq in 0..config.ticks() {
        if stop() {
            break;
        }
        let mut missed = false;
        match config.pacing {
            Pacing::Lockstep => loop {
                let cmd = match pending.take() {
                    Some(cmd) => cmd,
                    None => match ports.commands.receive_within(timeout)? {
                        Some(cmd) => cmd,
                        None if stop() => break,
                        None => return Err(PlantError::NoPose { seq, timeout_ms: config.answer_timeout_ms }),
                    },
                };
                match sort(&cmd, seq, &mut report) {
                    Sorted::Apply(pose) => {
                        applied = pose;
                        break;
                    }
                    // In lockstep every pose comes in order: a later one means this one is lost.
                    Sorted::Later => {
                        return Err(PlantError::NoPose { seq, timeout_ms: config.answer_timeout_ms });
                    }
                    Sorted::Dropped => {}
                }
            },
            Pacing::RealTime => {
                clock.sleep_until(seq + 1);
                let mut answer = None;
                loop {
                    let cmd = match pending.take() {
                        Some(cmd) => cmd,
                        None => match ports.commands.try_receive()? {
                            Some(cmd) => cmd,
                            None => break,
                        },
                    };
                    match sort(&cmd, seq, &mut report) {
                        Sorted::Apply(pose) => {
                            answer = Some(pose);
                            break;
                        }
                        Sorted::Later => {
                            pending = Some(cmd);
                            break;
                        }
                        Sorted::Dropped => {}
                    }
                }
                match answer {
                    Some(pose) => applied = pose,
                    None => {
                        report.deadline_misses += 1;
                        missed = true;
                    }
                }
            }
        }
        plant.step(&applied, dt)?;
        publish(ports, &plant, seq + 1)?;
        report.states_published += 1;
        // The poses carry no answer stamp: no round trip to time.
        second.tick(missed, None);
    }
    second.finish();
    let o = plant.output();
    report.final_time_s = o.time_s;
    report.final_tool_position_m = o.tool.position_m;
    report.final_tilt_rad = o.tool.tilt_rad;
    report.final_tip_m = o.tip_m;
    report.final_deflection_m = o.deflection_m;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use xneck_plant::flexible::FlexibleConfig;

    #[test]
    fn a_published_state_gives_back_the_plant_output() {
        let mut plant = FlexibleLoad::new(FlexibleConfig::default(), ToolPose::default()).unwrap();
        let pose = ToolPose { position_m: [0.1, 0.3, -0.2], tilt_rad: [0.02, -0.01] };
        for _ in 0..50 {
            plant.step(&pose, 0.004).unwrap();
        }
        let (o, back) = (plant.output(), output_of(&state_of(&plant.output(), 50)));
        assert_eq!(
            (back.time_s, back.tool, back.tip_m, back.deflection_m),
            (o.time_s, o.tool, o.tip_m, o.deflection_m)
        );
        assert!(o.tip_error_norm_m() > 1e-3, "{o:?}");
        for i in 0..2 {
            assert!((back.tip_error_m[i] - o.tip_error_m[i]).abs() < 1e-15, "{back:?} vs {o:?}");
        }
    }
}
