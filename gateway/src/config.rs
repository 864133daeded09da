//! The gateway's settings: which run, which streams leave and enter this host, and how Zenoh
//! reaches the other hosts.

use crate::GatewayError;
use std::path::PathBuf;
use xneck_runtime::services::{
    CONTROL_BUFFER, CONTROL_MESSAGES, InvalidDomain, InvalidRunId, REFERENCE_BUFFER, RunServices,
};

/// A stream of a run the gateway can forward: named like the [`RunServices`] method that names its
/// service (`joint-state` is `RunServices::joint_state`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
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
        match self {
            Stream::JointState => run.joint_state(),
            Stream::TensionCommand => run.tension_command(),
            Stream::Reference => run.reference(),
            Stream::ToolPose => run.tool_pose(),
            Stream::FlexibleState => run.flexible_state(),
            Stream::Control => run.control(),
            Stream::Status => run.status(),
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

/// Settings of one gateway (TOML; unknown keys are errors).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GatewayConfig {
    /// The run (required): its services are forwarded under `xneck/<run-id>/...`.
    pub run_id: String,
    /// This host's iceoryx2 domain (the `--ipc-domain` of its processes); default: the machine's
    /// default domain.
    pub ipc_domain: Option<String>,
    /// Streams whose writers are on this host and whose readers are on another: read here,
    /// published to Zenoh. Default: none.
    pub export: Vec<Stream>,
    /// Streams whose writers are on another host: received from Zenoh, published here. Default:
    /// none. A stream is exported or imported, never both (no loops).
    pub import: Vec<Stream>,
    /// Zenoh endpoints this gateway listens on, e.g. `"tcp/192.168.1.10:7447"`. Default: none.
    pub listen: Vec<String>,
    /// Zenoh endpoints of the peers this gateway connects to. Default: none.
    pub connect: Vec<String>,
    /// Let Zenoh discover peers by itself (UDP multicast and gossip scouting). Default: false —
    /// only the configured `listen`/`connect` endpoints are ever linked.
    pub scouting: bool,
    /// A Zenoh configuration file (JSON5) to start from, e.g. for TLS (`docs/distributed.md`);
    /// `listen`, `connect` and `scouting` above are applied on top. Default: none (Zenoh's
    /// defaults).
    pub zenoh_config: Option<PathBuf>,
    /// How long to wait for every exported stream to have a reader on another host before the
    /// gateway opens its iceoryx2 ports (ms, 1..=3600000). Default: 10000.
    pub link_timeout_ms: u64,
    /// After forwarding a Stop on the control stream, forward for this long more (the processes'
    /// last messages), then exit (ms, at most 3600000). Default: 500.
    pub linger_after_stop_ms: u64,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        Self {
            run_id: String::new(),
            ipc_domain: None,
            export: Vec::new(),
            import: Vec::new(),
            listen: Vec::new(),
            connect: Vec::new(),
            scouting: false,
            zenoh_config: None,
            link_timeout_ms: 10_000,
            linger_after_stop_ms: 500,
        }
    }
}

/// Longest `link_timeout_ms` and `linger_after_stop_ms`: an hour.
pub const MAX_WAIT_MS: u64 = 3_600_000;

impl GatewayConfig {
    /// Checks every rule; returns the run's services in this host's domain. The error names the
    /// field.
    pub fn validate(&self) -> Result<RunServices, GatewayError> {
        let invalid = |field: &'static str, rule: String| GatewayError::Config { field, rule };
        let run = RunServices::new(&self.run_id)
            .map_err(|InvalidRunId(_)| invalid("run_id", "1 to 64 characters from [A-Za-z0-9_-]".into()))?
            .in_domain(self.ipc_domain.as_deref())
            .map_err(|InvalidDomain(_)| {
                invalid("ipc_domain", "1 to 64 characters from [A-Za-z0-9_-]".into())
            })?;
        for (field, streams) in [("export", &self.export), ("import", &self.import)] {
            let mut seen = std::collections::BTreeSet::new();
            if let Some(twice) = streams.iter().find(|s| !seen.insert(**s)) {
                return Err(invalid(field, format!("'{twice}' is listed twice")));
            }
        }
        if let Some(both) = self.export.iter().find(|s| self.import.contains(s)) {
            return Err(invalid("import", format!("'{both}' is also exported (a stream crosses one way)")));
        }
        if self.export.is_empty() && self.import.is_empty() {
            return Err(invalid("export", "export or import at least one stream".into()));
        }
        if !(1..=MAX_WAIT_MS).contains(&self.link_timeout_ms) {
            return Err(invalid("link_timeout_ms", format!("1..={MAX_WAIT_MS} ms")));
        }
        if self.linger_after_stop_ms > MAX_WAIT_MS {
            return Err(invalid("linger_after_stop_ms", format!("at most {MAX_WAIT_MS} ms")));
        }
        for (field, endpoints) in [("listen", &self.listen), ("connect", &self.connect)] {
            for endpoint in endpoints {
                endpoint.parse::<zenoh::config::EndPoint>().map_err(|_| {
                    invalid(
                        field,
                        format!("'{endpoint}' is not a Zenoh endpoint <protocol>/<address>, e.g. tcp/127.0.0.1:7447"),
                    )
                })?;
            }
        }
        Ok(run)
    }

    /// The settings of `path` (TOML), checked.
    pub fn from_file(path: &std::path::Path) -> Result<(Self, RunServices), GatewayError> {
        let error = |detail: String| GatewayError::File { path: path.to_path_buf(), detail };
        let text = std::fs::read_to_string(path).map_err(|e| error(e.to_string()))?;
        let config: Self = toml::from_str(&text).map_err(|e| error(e.to_string()))?;
        let run = config.validate().map_err(|e| error(e.to_string()))?;
        Ok((config, run))
    }
}
