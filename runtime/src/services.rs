//! The one place that owns service names and their quality of service.
//!
//! Every name lives under a per-run prefix, `xneck/<run-id>/…`, so concurrent runs and parallel
//! tests never share a service.

use std::fmt;

/// Longest run id, and longest run id, `.` and domain together: they make the iceoryx2 file
/// prefix (`xneck_<run-id>[.<domain>]_`), and iceoryx2 fails to create an event service
/// (`ResourceCreationFailed`) once that prefix is longer than 56 characters under its default
/// root `/tmp/iceoryx2/` (measured: 56 works, 58 fails).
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
        format!("xneck/{}/{}", self.run_id, stream)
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

    /// Launcher → processes: [`crate::messages::RunControl`] (start, stop).
    pub fn control(&self) -> String {
        self.name(Stream::Control)
    }

    /// Processes → launcher: [`crate::messages::RunControl`] (ready, fault).
    pub fn status(&self) -> String {
        self.name(Stream::Status)
    }
}

#[derive(Debug, Clone, Copy)]
enum Stream {
    JointState,
    TensionCommand,
    Reference,
    ToolPose,
    FlexibleState,
    Control,
    Status,
}

impl fmt::Display for Stream {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Stream::JointState => "arm/state",
            Stream::TensionCommand => "arm/tension",
            Stream::Reference => "reference",
            Stream::ToolPose => "tool/pose",
            Stream::FlexibleState => "tool/load",
            Stream::Control => "control",
            Stream::Status => "status",
        })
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
