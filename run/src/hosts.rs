//! A run split over hosts: the experiment's `[hosts]` (which roles run where, how the hosts' Zenoh
//! gateways reach each other), its rules, and the settings of each host's gateway derived from the
//! placement (`docs/distributed.md`). No `[hosts]`: every process on this host, no gateway.

use crate::error::ExperimentError;
use crate::kind::ExperimentKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use xneck_runtime::gateway::{GatewayConfig, MAX_WAIT_MS, Stream, ZenohTransport, endpoint_shape_ok};
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::realtime::RealtimeOptions;
use xneck_runtime::services::RunServices;

/// One host of a split run (`[hosts.<name>]`; the name is also its iceoryx2 domain).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HostConfig {
    /// The roles that run on this host: any of "plant", "controller", "shaper" (the fake device
    /// of a UDP experiment goes with the plant). Every role of the experiment is on exactly one
    /// host. Required.
    pub roles: Vec<ProcessRole>,
    /// Zenoh endpoints this host's gateway listens on, e.g. `"tcp/192.168.1.10:7447"`. Default
    /// none; at least one host listens.
    pub listen: Vec<String>,
    /// Zenoh endpoints of the other hosts' gateways this one connects to. Default none.
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5) for this host's gateway, e.g. for TLS
    /// (`docs/distributed.md`); relative to the directory `xneck run` is started in. Default none.
    pub zenoh_config: Option<PathBuf>,
    /// How long this host's gateway waits for the other hosts (ms, 1..=3600000; the
    /// experiment's `ready_timeout_ms`, default 10000, must be longer). Default 5000.
    pub link_timeout_ms: u64,
    /// Real-time settings of this host's gateway's stream threads, e.g. `{ fifo_priority = 40 }`.
    /// Default none.
    pub gateway_realtime: RealtimeOptions,
    /// Real-time settings of its Zenoh threads (they inherit them from the thread that opens
    /// the session; `docs/distributed.md`), e.g. `{ fifo_priority = 30 }`. Default none.
    pub zenoh_realtime: RealtimeOptions,
    /// Zenoh's transport for this host's gateway: "low-latency" (every put written to the link
    /// by the putting thread) or "qos" (Zenoh's queues per priority). Two hosts that differ
    /// link on "qos". Default "low-latency".
    pub zenoh_transport: ZenohTransport,
}

impl Default for HostConfig {
    fn default() -> Self {
        Self {
            roles: Vec::new(),
            listen: Vec::new(),
            connect: Vec::new(),
            zenoh_config: None,
            link_timeout_ms: 5_000,
            gateway_realtime: RealtimeOptions::default(),
            zenoh_realtime: RealtimeOptions::default(),
            zenoh_transport: ZenohTransport::default(),
        }
    }
}

/// The roles that can be placed on a host.
const PLACEABLE: [ProcessRole; 3] = [ProcessRole::Plant, ProcessRole::Controller, ProcessRole::Shaper];

/// The placement of an experiment's roles over its `[hosts]`, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    hosts: BTreeMap<String, HostConfig>,
    kind: ExperimentKind,
    lockstep: bool,
}

impl Placement {
    /// Checks `hosts` against the roles the experiment runs (`roles`: its supervised processes);
    /// errors name the key (`hosts.<name>.roles`, ...). `ready_timeout_ms` must exceed every
    /// host's `link_timeout_ms` (a process's Ready waits for its gateway's link). In a
    /// `lockstep` run the gateways lose no loop sample (the plant waits for each answer).
    pub fn new(
        hosts: &BTreeMap<String, HostConfig>,
        kind: ExperimentKind,
        lockstep: bool,
        roles: &[ProcessRole],
        ready_timeout_ms: u64,
    ) -> Result<Self, ExperimentError> {
        let invalid = |key: &str, rule: String| Err(ExperimentError::rule(key, rule));
        if hosts.len() < 2 {
            return invalid("hosts", "name at least two hosts, or none (every process on this host)".into());
        }
        for (name, host) in hosts {
            let key = |field: &str| format!("hosts.{name}.{field}");
            if !RunServices::new("r").is_ok_and(|r| r.in_domain(Some(name)).is_ok()) {
                return Err(ExperimentError::HostName { name: name.clone() });
            }
            if host.roles.is_empty() {
                return invalid(&key("roles"), "name the roles that run on this host".into());
            }
            if let Some(role) = host.roles.iter().find(|r| !PLACEABLE.contains(r)) {
                return invalid(
                    &key("roles"),
                    format!("'{role}' is not a role to place (plant, controller, shaper)"),
                );
            }
            if let Some(role) = host.roles.iter().find(|r| !roles.contains(r)) {
                return invalid(&key("roles"), format!("this experiment runs no {role} process"));
            }
            for (field, endpoints) in [("listen", &host.listen), ("connect", &host.connect)] {
                if let Some(bad) = endpoints.iter().find(|e| !endpoint_shape_ok(e)) {
                    return Err(ExperimentError::value(
                        key(field),
                        format!("'{bad}'"),
                        "a Zenoh endpoint <protocol>/<address>, e.g. tcp/127.0.0.1:7447",
                    ));
                }
            }
            if host.listen.is_empty() && host.connect.is_empty() {
                return invalid(
                    &format!("hosts.{name}"),
                    "give `listen` or `connect` (how its gateway reaches the others)".into(),
                );
            }
            if !(1..=MAX_WAIT_MS).contains(&host.link_timeout_ms) {
                return Err(ExperimentError::value(
                    key("link_timeout_ms"),
                    host.link_timeout_ms,
                    format!("must be within 1..={MAX_WAIT_MS}"),
                ));
            }
            if ready_timeout_ms <= host.link_timeout_ms {
                return Err(ExperimentError::value(
                    "ready_timeout_ms",
                    ready_timeout_ms,
                    format!(
                        "must exceed `{}` {} (a process gets ready once its gateway is linked)",
                        key("link_timeout_ms"),
                        host.link_timeout_ms
                    ),
                ));
            }
        }
        for role in roles {
            let on: Vec<&String> =
                hosts.iter().filter(|(_, h)| h.roles.contains(role)).map(|(n, _)| n).collect();
            let rule = match on.as_slice() {
                [_] => continue,
                [] => format!("no host runs the {role} (put it in one host's `roles`)"),
                _ => format!("the {role} is on several hosts ({on:?}); put it on one"),
            };
            return invalid("hosts", rule);
        }
        if hosts.values().all(|h| h.listen.is_empty()) {
            return invalid(
                "hosts",
                "no host has `listen` (one gateway must accept the others' connections)".into(),
            );
        }
        Ok(Self { hosts: hosts.clone(), kind, lockstep })
    }

    /// The host names, in order.
    pub fn hosts(&self) -> impl Iterator<Item = &str> {
        self.hosts.keys().map(String::as_str)
    }

    /// The host `role` runs on (the fake device and the launcher's part — handshake, recorder,
    /// record — are on the plant's).
    pub fn host_of(&self, role: ProcessRole) -> &str {
        let role = match role {
            ProcessRole::Controller | ProcessRole::Shaper => role,
            _ => ProcessRole::Plant,
        };
        self.hosts.iter().find(|(_, h)| h.roles.contains(&role)).map(|(n, _)| n.as_str()).unwrap_or_default()
    }

    /// The settings of `host` (`[hosts.<host>]`).
    pub fn host(&self, host: &str) -> Option<&HostConfig> {
        self.hosts.get(host)
    }

    /// The plant's host: it runs the handshake and the recorder, and writes the run's record.
    pub fn plant_host(&self) -> &str {
        self.host_of(ProcessRole::Plant)
    }

    /// What `role` writes and reads among the streams that can cross hosts.
    fn streams_of(&self, role: ProcessRole) -> (Vec<Stream>, Vec<Stream>) {
        let flexible = self.kind == ExperimentKind::FlexibleLoad;
        let (state, command) = if flexible {
            (Stream::FlexibleState, Stream::ToolPose)
        } else {
            (Stream::JointState, Stream::TensionCommand)
        };
        let (mut writes, mut reads) = match role {
            ProcessRole::Plant => (vec![state], vec![command]),
            ProcessRole::Controller => {
                (vec![Stream::TensionCommand], vec![Stream::JointState, Stream::Reference])
            }
            ProcessRole::Shaper if flexible => (vec![Stream::ToolPose], vec![Stream::FlexibleState]),
            ProcessRole::Shaper => (vec![Stream::Reference], vec![Stream::JointState]),
            // The launcher's part: the handshake, and the recorder reads every loop stream.
            _ => {
                let mut reads: Vec<Stream> = Stream::ALL
                    .into_iter()
                    .filter(|s| *s != Stream::Control && *s != Stream::Status)
                    .collect();
                reads.push(Stream::Status);
                return (vec![Stream::Control], reads);
            }
        };
        writes.push(Stream::Status);
        reads.push(Stream::Control);
        (writes, reads)
    }

    /// The streams written and read on `host`, and those written and read on every other host.
    fn uses(&self, host: &str) -> [std::collections::BTreeSet<Stream>; 4] {
        let mut sets: [std::collections::BTreeSet<Stream>; 4] = Default::default();
        let parts = self.hosts.iter().flat_map(|(name, h)| h.roles.iter().map(move |r| (name.as_str(), *r)));
        let launcher = std::iter::once((self.plant_host(), ProcessRole::Launcher));
        for (on, role) in parts.chain(launcher) {
            let (writes, reads) = self.streams_of(role);
            let base = if on == host { 0 } else { 2 };
            sets[base].extend(writes);
            sets[base + 1].extend(reads);
        }
        sets
    }

    /// The settings of `host`'s gateway in run `run_id`: it exports what is written here and read
    /// elsewhere, imports what is read here and written elsewhere.
    pub fn gateway_config(&self, host: &str, run_id: &str) -> GatewayConfig {
        let [writes_here, reads_here, writes_elsewhere, reads_elsewhere] = self.uses(host);
        let export: Vec<Stream> = writes_here.intersection(&reads_elsewhere).copied().collect();
        let import: Vec<Stream> =
            reads_here.intersection(&writes_elsewhere).copied().filter(|s| !export.contains(s)).collect();
        let config = &self.hosts[host];
        GatewayConfig {
            run_id: run_id.to_string(),
            ipc_domain: Some(host.to_string()),
            export,
            import,
            listen: config.listen.clone(),
            connect: config.connect.clone(),
            zenoh_config: config.zenoh_config.clone(),
            link_timeout_ms: config.link_timeout_ms,
            lossless_loop: self.lockstep,
            realtime: config.gateway_realtime,
            zenoh_realtime: config.zenoh_realtime,
            zenoh_transport: config.zenoh_transport,
            ..GatewayConfig::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ProcessRole::{Controller, Plant, Shaper};

    fn hosts(placement: &[(&str, &[ProcessRole])]) -> BTreeMap<String, HostConfig> {
        placement
            .iter()
            .enumerate()
            .map(|(i, (name, roles))| {
                let host = HostConfig {
                    roles: roles.to_vec(),
                    listen: if i == 0 { vec!["tcp/127.0.0.1:7447".into()] } else { vec![] },
                    connect: if i == 0 { vec![] } else { vec!["tcp/127.0.0.1:7447".into()] },
                    ..HostConfig::default()
                };
                (name.to_string(), host)
            })
            .collect()
    }

    fn placed(placement: &[(&str, &[ProcessRole])], kind: ExperimentKind) -> Placement {
        Placement::new(&hosts(placement), kind, false, &[Plant, Controller, Shaper], 20_000).unwrap()
    }

    #[test]
    fn the_controller_alone_exchanges_states_references_and_commands() {
        let p =
            placed(&[("robot", &[Plant, Shaper]), ("rt-pc", &[Controller])], ExperimentKind::ComputedTorque);
        let robot = p.gateway_config("robot", "run");
        assert_eq!(robot.export, [Stream::JointState, Stream::Reference, Stream::Control]);
        assert_eq!(robot.import, [Stream::TensionCommand, Stream::Status]);
        let pc = p.gateway_config("rt-pc", "run");
        assert_eq!(pc.export, [Stream::TensionCommand, Stream::Status]);
        assert_eq!(pc.import, [Stream::JointState, Stream::Reference, Stream::Control]);
        assert_eq!((p.plant_host(), p.host_of(ProcessRole::Device)), ("robot", "robot"));
        assert_eq!(pc.ipc_domain.as_deref(), Some("rt-pc"));
        assert!(robot.validate().is_ok() && pc.validate().is_ok());
    }

    #[test]
    fn every_stream_crosses_one_way_and_reaches_each_reader() {
        // Three hosts, each role alone: the recorder on the plant's host reads the reference too.
        for kind in [ExperimentKind::ComputedTorque, ExperimentKind::FlexibleLoad] {
            let p = placed(&[("a", &[Plant]), ("b", &[Controller]), ("c", &[Shaper])], kind);
            let configs: Vec<GatewayConfig> = p.hosts().map(|h| p.gateway_config(h, "run")).collect();
            for stream in Stream::ALL {
                let exporters = configs.iter().filter(|c| c.export.contains(&stream)).count();
                let importers = configs.iter().filter(|c| c.import.contains(&stream)).count();
                assert!(exporters <= 1 || stream == Stream::Status, "{kind:?} {stream}");
                assert_eq!(exporters == 0, importers == 0, "{kind:?} {stream}: {configs:?}");
                assert!(configs.iter().all(|c| c.validate().is_ok()));
            }
            let a = &configs[0];
            let state =
                if kind == ExperimentKind::FlexibleLoad { Stream::FlexibleState } else { Stream::JointState };
            assert!(a.export.contains(&state) && a.export.contains(&Stream::Control), "{a:?}");
            assert!(a.import.contains(&Stream::Status), "{a:?}");
            if kind == ExperimentKind::ComputedTorque {
                assert!(a.import.contains(&Stream::Reference), "the recorder's reference: {a:?}");
            }
        }
    }

    #[test]
    fn placement_errors_name_the_key() {
        let good = hosts(&[("robot", &[Plant, Shaper]), ("rt-pc", &[Controller])]);
        let all = [Plant, Controller, Shaper];
        type Edit = fn(&mut BTreeMap<String, HostConfig>);
        let cases: [(&str, Edit); 9] = [
            ("at least two hosts", |h| drop(h.remove("rt-pc"))),
            ("`hosts.rt-pc.roles`: name the roles", |h| h.get_mut("rt-pc").unwrap().roles = vec![]),
            ("no host runs the controller", |h| {
                h.get_mut("robot").unwrap().roles = vec![Plant];
                h.get_mut("rt-pc").unwrap().roles = vec![Shaper];
            }),
            ("the shaper is on several hosts", |h| h.get_mut("rt-pc").unwrap().roles.push(Shaper)),
            ("`hosts.rt-pc.roles`: 'device'", |h| {
                h.get_mut("rt-pc").unwrap().roles.push(ProcessRole::Device)
            }),
            ("`hosts.rt-pc.connect` 'localhost'", |h| {
                h.get_mut("rt-pc").unwrap().connect = vec!["localhost".into()]
            }),
            ("host name `a.b`", |h| {
                let host = h.remove("rt-pc").unwrap();
                h.insert("a.b".into(), host);
            }),
            ("`ready_timeout_ms` 20000: must exceed `hosts.robot.link_timeout_ms` 20000", |h| {
                h.get_mut("robot").unwrap().link_timeout_ms = 20_000
            }),
            ("no host has `listen`", |h| {
                let robot = h.get_mut("robot").unwrap();
                (robot.listen, robot.connect) = (vec![], vec!["tcp/127.0.0.1:1".into()]);
            }),
        ];
        for (expected, edit) in cases {
            let mut edited = good.clone();
            edit(&mut edited);
            let e = Placement::new(&edited, ExperimentKind::ComputedTorque, false, &all, 20_000)
                .unwrap_err()
                .to_string();
            assert!(e.contains(expected), "{expected}: {e}");
        }
        let open_loop = Placement::new(&good, ExperimentKind::OpenLoop, false, &[Plant], 20_000).unwrap_err();
        assert!(open_loop.to_string().contains("this experiment runs no"), "{open_loop}");
    }
}
