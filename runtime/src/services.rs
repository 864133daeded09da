//! The one place that owns service names and their quality of service.
//!
//! Every name lives under a per-run prefix, `xneck/<run-id>/…`, so concurrent runs and parallel
//! tests never share a service (and each user's runs live under an iceoryx2 root of their own:
//! [`crate::ipc::ipc_root`]).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Longest run id, and longest run id, `.` and domain together: they make the iceoryx2 file
/// prefix (`xneck<uid>_<run-id>[.<domain>]_`), and iceoryx2 fails to create an event service
/// (`ResourceCreationFailed`) once its root directory and that prefix are longer than
/// [`crate::ipc::MAX_ROOT_AND_PREFIX_LEN`] together (measured under `/tmp/iceoryx2/`: a
/// 56-character prefix works, 58 fails). 49 fits uid 0's default root, `/tmp/xneck-0/`; a longer
/// uid or root leaves less ([`crate::ipc::max_run_id_len`]: a run id too long for its root is
/// refused when the run's first node is created).
pub const MAX_RUN_ID_LEN: usize = 49;

/// Characters allowed in a run id or domain (they become part of shared-memory file names).
fn valid_name(id: &str, max_len: usize) -> bool {
    !id.is_empty()
        && id.len() <= max_len
        && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// A run id that is not usable in a service name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid run id '{0}': use 1 to 49 characters from [A-Za-z0-9_-]")]
pub struct InvalidRunId(pub String);

/// An iceoryx2 domain name that is not usable in a file name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "invalid iceoryx2 domain '{0}': use characters from [A-Za-z0-9_-], at most 48 with the run id (one `.` between)"
)]
pub struct InvalidDomain(pub String);

/// Service names of one run, and the iceoryx2 domain of this host's part of it.
///
/// The domain only separates shared memory: the processes of one run in different domains (two
/// "hosts" on one machine) cannot see each other's services, and the service names stay the same
/// in every domain (a gateway forwards them under those names).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunServices {
    run_id: String,
    domain: Option<String>,
}

/// Buffer of each controller/plant subscriber: only the newest sample matters to a control loop
/// (an older state is stale), so one slot with safe overflow (the newest replaces the oldest).
pub const CONTROL_BUFFER: usize = 1;
/// Buffer of the controller's reference subscriber: the shaper publishes up to its lead (at most
/// [`MAX_REFERENCE_LEAD`]) samples ahead of the plant, none may be overwritten before use.
pub const REFERENCE_BUFFER: usize = 64;
/// Largest lead of the shaper over the plant (samples).
pub const MAX_REFERENCE_LEAD: u64 = 32;
/// Buffer the recorder asks for: deep enough to ride out a 1 s stall at 10 kHz without loss.
pub const RECORDER_BUFFER: usize = 16_384;
/// Subscribers per stream: the loop partners (a state goes to the controller and the shaper), the
/// recorder, one spare (a latency probe).
pub const MAX_SUBSCRIBERS: usize = 4;
/// Publishers per stream: the status stream has one per process; a restarted process also joins
/// before its dead twin is cleaned.
pub const MAX_PUBLISHERS: usize = 8;
/// Buffer of the run-control and status subscribers: a handful of messages per run, none may be
/// lost (every process's Ready must reach the launcher).
pub const CONTROL_MESSAGES: usize = 16;
/// Buffer of the shaper's target subscriber ([`RunServices::target`]): a person's or a ROS
/// node's targets, a handful a second; the newest replaces the oldest beyond it.
pub const TARGET_BUFFER: usize = 16;

impl RunServices {
    /// Names under `xneck/<run_id>/`.
    pub fn new(run_id: &str) -> Result<Self, InvalidRunId> {
        if valid_name(run_id, MAX_RUN_ID_LEN) {
            Ok(Self { run_id: run_id.to_string(), domain: None })
        } else {
            Err(InvalidRunId(run_id.to_string()))
        }
    }

    /// The same run in the iceoryx2 domain `domain` (same rule as a run id); `None` is the
    /// machine's one default domain.
    pub fn in_domain(mut self, domain: Option<&str>) -> Result<Self, InvalidDomain> {
        if let Some(d) = domain
            && !valid_name(d, MAX_RUN_ID_LEN.saturating_sub(self.run_id.len() + 1))
        {
            return Err(InvalidDomain(d.to_string()));
        }
        self.domain = domain.map(str::to_string);
        Ok(self)
    }

    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The iceoryx2 domain (`None`: the default one).
    pub fn domain(&self) -> Option<&str> {
        self.domain.as_deref()
    }

    fn name(&self, stream: Stream) -> String {
        stream.service(self)
    }

    /// Plant → controller: [`crate::messages::JointState`] (pub/sub and its wake-up event).
    pub fn joint_state(&self) -> String {
        self.name(Stream::JointState)
    }

    /// Controller → plant: [`crate::messages::TensionCommand`].
    pub fn tension_command(&self) -> String {
        self.name(Stream::TensionCommand)
    }

    /// Shaper → controller: [`crate::messages::Reference`].
    pub fn reference(&self) -> String {
        self.name(Stream::Reference)
    }

    /// Shaper → flexible-load plant: [`crate::messages::ToolPoseCommand`].
    pub fn tool_pose(&self) -> String {
        self.name(Stream::ToolPose)
    }

    /// Flexible-load plant → recorder: [`crate::messages::FlexibleLoadState`].
    pub fn flexible_state(&self) -> String {
        self.name(Stream::FlexibleState)
    }

    /// An outside process (the rmw_zenoh export) → shaper: [`crate::messages::Target`]. Not a
    /// [`Stream`]: no role of the run writes it, and no gateway forwards it between hosts (the
    /// export runs on the shaper's host).
    pub fn target(&self) -> String {
        format!("xneck/{}/target", self.run_id)
    }

    /// Launcher → processes: [`crate::messages::RunControl`] (start, stop).
    pub fn control(&self) -> String {
        self.name(Stream::Control)
    }

    /// Processes → launcher: [`crate::messages::RunControl`] (ready, fault).
    pub fn status(&self) -> String {
        self.name(Stream::Status)
    }
}

/// A stream of a run (each one service); also what a gateway between hosts forwards, named like the [`RunServices`] method that names its
/// service (`joint-state` is `RunServices::joint_state`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Stream {
    /// Plant → controller, shaper, recorder: `JointState`.
    JointState,
    /// Controller → plant: `TensionCommand`.
    TensionCommand,
    /// Shaper → controller: `Reference`.
    Reference,
    /// Shaper → flexible-load plant: `ToolPoseCommand`.
    ToolPose,
    /// Flexible-load plant → shaper (tool-pose mode), recorder: `FlexibleLoadState`.
    FlexibleState,
    /// Launcher → processes: `RunControl` (start, stop).
    Control,
    /// Processes → launcher: `RunControl` (ready, fault).
    Status,
}

/// How a stream crosses: the loop's streams want the newest sample soon, the run-control
/// protocol wants every message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// A control-loop stream: express, real-time priority, dropped rather than queued when the
    /// link is congested (a late state or command is worth nothing).
    Loop,
    /// The ready/start/stop protocol and its faults: reliable, the publisher blocks rather
    /// than drops.
    Protocol,
}

impl Stream {
    /// Every stream.
    pub const ALL: [Stream; 7] = [
        Stream::JointState,
        Stream::TensionCommand,
        Stream::Reference,
        Stream::ToolPose,
        Stream::FlexibleState,
        Stream::Control,
        Stream::Status,
    ];

    /// The name in settings files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Stream::JointState => "joint-state",
            Stream::TensionCommand => "tension-command",
            Stream::Reference => "reference",
            Stream::ToolPose => "tool-pose",
            Stream::FlexibleState => "flexible-state",
            Stream::Control => "control",
            Stream::Status => "status",
        }
    }

    /// The iceoryx2 service of the stream in `run`; also its Zenoh key (`xneck/<run-id>/...`).
    pub fn service(self, run: &RunServices) -> String {
        format!("xneck/{}/{}", run.run_id, self.path())
    }

    /// The Zenoh key expression of the stream in every run, `xneck/*/...` (a watcher's).
    pub fn key_in_every_run(self) -> String {
        format!("xneck/*/{}", self.path())
    }

    /// The service name under the run's prefix.
    fn path(self) -> &'static str {
        match self {
            Stream::JointState => "arm/state",
            Stream::TensionCommand => "arm/tension",
            Stream::Reference => "reference",
            Stream::ToolPose => "tool/pose",
            Stream::FlexibleState => "tool/load",
            Stream::Control => "control",
            Stream::Status => "status",
        }
    }

    /// How the stream crosses.
    pub fn class(self) -> Class {
        match self {
            Stream::Control | Stream::Status => Class::Protocol,
            _ => Class::Loop,
        }
    }

    /// Samples kept on either side of the link: what the stream's own readers keep (the
    /// newest state or command; a reference lead; every protocol message).
    pub fn buffer(self) -> usize {
        match self {
            Stream::Reference | Stream::ToolPose => REFERENCE_BUFFER,
            Stream::Control | Stream::Status => CONTROL_MESSAGES,
            Stream::JointState | Stream::TensionCommand | Stream::FlexibleState => CONTROL_BUFFER,
        }
    }
}

impl std::fmt::Display for Stream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_live_under_the_run_prefix() {
        let s = RunServices::new("test-42").unwrap();
        assert_eq!(s.joint_state(), "xneck/test-42/arm/state");
        assert_eq!(s.control(), "xneck/test-42/control");
        let all = [
            s.joint_state(),
            s.tension_command(),
            s.reference(),
            s.tool_pose(),
            s.flexible_state(),
            s.control(),
            s.status(),
            s.target(),
        ];
        let unique: std::collections::BTreeSet<_> = all.iter().collect();
        assert_eq!(unique.len(), all.len());
    }

    #[test]
    fn bad_run_ids_are_refused() {
        for id in ["", "a/b", "a b", &"x".repeat(65)] {
            assert!(RunServices::new(id).is_err(), "{id}");
            assert_eq!(RunServices::new("r").unwrap().in_domain(Some(id)), Err(InvalidDomain(id.into())));
        }
    }

    #[test]
    fn a_domain_keeps_the_service_names() {
        let plain = RunServices::new("r").unwrap();
        let hosted = plain.clone().in_domain(Some("host-b")).unwrap();
        assert_eq!(hosted.domain(), Some("host-b"));
        assert_eq!(hosted.joint_state(), plain.joint_state());
        assert_ne!(hosted, plain);
    }
}
