//! What the gateway between hosts (`xneck-gateway`, its own crate: it links Zenoh) shares with the
//! launcher that writes its settings and reads its report: the streams of a run that can cross
//! hosts, the settings file, the report. No Zenoh here; the gateway adds the full endpoint check.

use crate::realtime::{RealtimeGranted, RealtimeOptions};
pub use crate::services::{Class, Stream};
use crate::services::{InvalidDomain, InvalidRunId, RunServices};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Settings of one gateway (TOML; unknown keys are errors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The loop streams block on a congested link instead of dropping: every sample crosses.
    /// For lockstep runs, whose plant waits for the answer to each state (a dropped one stalls
    /// the loop until its time-out). Default: false (real time: a late sample is worth nothing).
    pub lossless_loop: bool,
    /// Which Zenoh unicast transport the link runs (every gateway of a run must run the same; Zenoh
    /// links two peers only when they agree). Default: `low-latency`.
    pub zenoh_transport: ZenohTransport,
    /// Real-time settings of the gateway's stream threads (one per forwarded stream: an
    /// exported stream's reads its iceoryx2 service and puts each sample to Zenoh), e.g.
    /// `{ fifo_priority = 40, cpu = 1 }`. Default: none (the normal scheduler, not pinned).
    pub realtime: RealtimeOptions,
    /// Real-time settings of Zenoh's own threads (its tokio runtimes: the links, the
    /// subscribers' callbacks, which publish each imported sample on this host's iceoryx2
    /// service), e.g. `{ fifo_priority = 30 }`: applied to the thread that opens
    /// the session, whose policy, priority and CPU set the threads Zenoh starts inherit (Linux
    /// threads inherit them from their creator). Default: none.
    pub zenoh_realtime: RealtimeOptions,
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
            link_timeout_ms: DEFAULT_LINK_TIMEOUT_MS,
            linger_after_stop_ms: 500,
            lossless_loop: false,
            zenoh_transport: ZenohTransport::default(),
            realtime: RealtimeOptions::default(),
            zenoh_realtime: RealtimeOptions::default(),
        }
    }
}

/// Zenoh's unicast transport between the gateways.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ZenohTransport {
    /// Zenoh's low-latency transport (`transport/unicast/lowlatency`, QoS off): a put is written
    /// to the link by the thread that puts it, with no batching and no transmission thread. No
    /// priorities and no congestion drop: every stream shares one ordered, reliable writer, and
    /// a congested link holds the exporting thread (whose iceoryx2 reader then overwrites its
    /// oldest samples, counted as `overwritten`).
    #[default]
    LowLatency,
    /// Zenoh's default transport with QoS: a queue per priority emptied by Zenoh's transmission
    /// thread; the loop streams are express, real-time priority and dropped on congestion
    /// (unless `lossless_loop`), the protocol streams block.
    Qos,
}

/// The gateway's executable, which the launcher looks for beside `xneck`.
pub const GATEWAY_EXECUTABLE: &str = "xneck-gateway";

/// A Zenoh endpoint on a loopback TCP port that was free a moment ago (the OS picked it), for
/// gateways and links that stay on this machine.
pub fn free_loopback_endpoint() -> std::io::Result<String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

/// Default `link_timeout_ms`.
pub const DEFAULT_LINK_TIMEOUT_MS: u64 = 10_000;
/// Longest `link_timeout_ms` and `linger_after_stop_ms`: an hour.
pub const MAX_WAIT_MS: u64 = 3_600_000;

/// A gateway setting that breaks its rule.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("gateway settings: {field}: {rule}")]
pub struct GatewaySettingError {
    /// The key in the settings file.
    pub field: &'static str,
    /// The rule it breaks.
    pub rule: String,
}

/// Whether `endpoint` has the shape `<protocol>/<address>` of a Zenoh endpoint (the gateway
/// parses it fully).
pub fn endpoint_shape_ok(endpoint: &str) -> bool {
    endpoint.split_once('/').is_some_and(|(protocol, address)| {
        !protocol.is_empty() && protocol.chars().all(|c| c.is_ascii_alphanumeric()) && !address.is_empty()
    })
}

impl GatewayConfig {
    /// Checks every rule but the full Zenoh parse of the endpoints; returns the run's services in
    /// this host's domain. The error names the field.
    pub fn validate(&self) -> Result<RunServices, GatewaySettingError> {
        let invalid = |field: &'static str, rule: String| GatewaySettingError { field, rule };
        let run = RunServices::new(&self.run_id)
            .map_err(|InvalidRunId(_)| invalid("run_id", "1 to 49 characters from [A-Za-z0-9_-]".into()))?
            .in_domain(self.ipc_domain.as_deref())
            .map_err(|InvalidDomain(_)| {
                invalid(
                    "ipc_domain",
                    "characters from [A-Za-z0-9_-], at most 48 with the run id (one `.` between)".into(),
                )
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
            if let Some(bad) = endpoints.iter().find(|e| !endpoint_shape_ok(e)) {
                return Err(invalid(field, not_an_endpoint(bad)));
            }
        }
        Ok(run)
    }
}

xneck_common::checked_settings!(GatewayConfig);

/// The rule a malformed endpoint breaks.
pub fn not_an_endpoint(endpoint: &str) -> String {
    format!("'{endpoint}' is not a Zenoh endpoint <protocol>/<address>, e.g. tcp/127.0.0.1:7447")
}

/// Which way a stream crosses a gateway.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// iceoryx2 → Zenoh.
    Export,
    /// Zenoh → iceoryx2.
    Import,
}

/// Samples refused on an imported stream, by reason (never applied).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Refused {
    /// Too short, or its lengths do not add up.
    pub malformed: u64,
    /// Another header format.
    pub format: u64,
    /// Another message type.
    #[serde(rename = "type")]
    pub type_: u64,
    /// The same type in another version.
    pub version: u64,
    /// The right type of the wrong size.
    pub size: u64,
}

impl Refused {
    /// Every refused sample.
    pub fn total(&self) -> u64 {
        self.malformed + self.format + self.type_ + self.version + self.size
    }
}

/// The counters of one stream in a gateway's report.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StreamReport {
    /// The stream.
    pub stream: Stream,
    /// Which way it crossed.
    pub direction: Direction,
    /// Its Zenoh key (the iceoryx2 service name).
    pub key: String,
    /// Samples forwarded (export: put to Zenoh; import: published on iceoryx2).
    pub forwarded: u64,
    /// Imported samples refused, by reason.
    pub refused: Refused,
    /// Samples lost, by where and why.
    pub dropped: Dropped,
}

/// Samples of one stream that did not cross, by cause, each counted by the gateway that saw it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Dropped {
    /// Export: samples this host's writer published that the gateway's iceoryx2 reader never
    /// read (overwritten while the gateway was behind or the link held it), from the gaps in the
    /// messages' own sequence numbers.
    pub overwritten: u64,
    /// Export: puts Zenoh refused.
    pub put_failed: u64,
    /// Import: samples the other gateway put that never arrived (dropped by Zenoh on congestion,
    /// or lost with a cut link), from the gaps in the gateways' own sample numbers on the wire.
    pub link: u64,
    /// Import: samples that arrived while the queue to the iceoryx2 writer was full.
    pub queue_full: u64,
}

impl Dropped {
    /// Every lost sample.
    pub fn total(&self) -> u64 {
        self.overwritten + self.put_failed + self.link + self.queue_full
    }
}

/// What the gateway prints when it ends (one JSON line on stdout, like every process's report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GatewayReport {
    /// The run.
    pub run_id: String,
    /// This host's iceoryx2 domain (`None`: the default one).
    pub ipc_domain: Option<String>,
    /// From the session's opening until every exported stream had a reader on another host (ms).
    pub link_wait_ms: f64,
    /// Why the gateway ended: "the run's stop", "stop request" (a signal) or "a stream failed".
    pub ended_by: String,
    /// One entry per stream, exported ones first.
    pub streams: Vec<StreamReport>,
    /// The Zenoh transport the link ran.
    #[serde(default)]
    pub zenoh_transport: ZenohTransport,
    /// What the stream threads got of `realtime` (each asks for the same).
    #[serde(default)]
    pub realtime: RealtimeGranted,
    /// What the thread that opened the Zenoh session got of `zenoh_realtime` (and with it the
    /// threads Zenoh started).
    #[serde(default)]
    pub zenoh_realtime: RealtimeGranted,
}

impl GatewayReport {
    /// The counters of `stream`.
    pub fn stream(&self, stream: Stream) -> Option<&StreamReport> {
        self.streams.iter().find(|s| s.stream == stream)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoint_shapes() {
        for good in ["tcp/127.0.0.1:7447", "tls/robot.lab:7447", "udp/[::1]:7447"] {
            assert!(endpoint_shape_ok(good), "{good}");
        }
        for bad in ["127.0.0.1:7447", "/127.0.0.1:7447", "tcp/", "t c/x", ""] {
            assert!(!endpoint_shape_ok(bad), "{bad}");
        }
    }

    #[test]
    fn settings_errors_name_the_field() {
        let good = GatewayConfig { run_id: "r".into(), export: vec![Stream::Status], ..Default::default() };
        assert!(good.validate().is_ok());
        type Edit = fn(&mut GatewayConfig);
        let cases: [(&str, Edit); 6] = [
            ("run_id", |c| c.run_id = "a b".into()),
            ("ipc_domain", |c| c.ipc_domain = Some(String::new())),
            ("import", |c| c.import = vec![Stream::Status]),
            ("export", |c| c.export = vec![Stream::Control, Stream::Control]),
            ("link_timeout_ms", |c| c.link_timeout_ms = 0),
            ("connect", |c| c.connect = vec!["localhost".into()]),
        ];
        for (field, edit) in cases {
            let mut config = good.clone();
            edit(&mut config);
            assert_eq!(config.validate().unwrap_err().field, field);
        }
    }
}
