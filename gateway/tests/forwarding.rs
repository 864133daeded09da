//! Two "hosts" on this machine: two iceoryx2 domains of one run (their shared memory cannot
//! meet), a gateway on each, joined only by Zenoh over loopback TCP.

use std::net::TcpListener;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use xneck_gateway::{GatewayConfig, GatewayReport, Stream, wire};
use xneck_runtime::gateway::Direction;
use xneck_runtime::ipc::{Inlet, Outlet, RunNode, StopFlag, WaitStrategy, finish_run};
use xneck_runtime::messages::{JointState, ProcessRole, RunCommand, RunControl, TensionCommand};
use xneck_runtime::services::{CONTROL_BUFFER, CONTROL_MESSAGES, RunServices};
use zenoh::Wait;

/// Every wait of these tests gives up after this long (a broken link fails, never hangs).
const PATIENCE: Duration = Duration::from_secs(10);

fn unique_run(tag: &str) -> String {
    format!("gw-{tag}-{}", std::process::id())
}

fn free_tcp_endpoint() -> String {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", listener.local_addr().unwrap().port())
}

fn state(seq: u64) -> JointState {
    let x = seq as f64;
    let mut s =
        JointState::new(seq, x * 1e-3, &[0.1 * x, -0.2 * x], &[x.sqrt(), 1.0 / (x + 1.0)], [20.0, 10.0]);
    s.publish_stamp_ns = 1_000 + seq;
    s
}

fn command(state: &JointState) -> TensionCommand {
    TensionCommand {
        seq: state.seq,
        state_seq: state.seq,
        state_stamp_ns: state.publish_stamp_ns,
        publish_stamp_ns: 0,
        tension_n: [state.alpha_rad[0] * 3.0, state.alpha_dot_rad_s[1] + 1.0],
        q_rad: state.alpha_rad[1],
        q_d_rad: 0.5,
        flags: 0,
        reserved: 0,
    }
}

/// A gateway running in a thread, with the flag that stops it (a hard stop if the test fails
/// before the run's Stop ends it).
struct Running {
    stop: StopFlag,
    thread: JoinHandle<GatewayReport>,
}

fn start(config: GatewayConfig) -> Running {
    let run = config.validate().unwrap();
    let stop = StopFlag::never();
    let flag = stop.clone();
    let thread = std::thread::spawn(move || xneck_gateway::run(&config, &run, &flag).unwrap());
    Running { stop, thread }
}

impl Running {
    /// The report, once the gateway ended by itself (the run's Stop) or within `PATIENCE`.
    fn report(self) -> GatewayReport {
        let give_up = Instant::now() + PATIENCE;
        while !self.thread.is_finished() && Instant::now() < give_up {
            std::thread::sleep(Duration::from_millis(10));
        }
        self.stop.set();
        self.thread.join().unwrap()
    }
}

fn wait_until(what: &str, condition: impl Fn() -> bool) {
    let give_up = Instant::now() + PATIENCE;
    while !condition() {
        assert!(Instant::now() < give_up, "{what} within {PATIENCE:?}");
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Host A plays the plant and the launcher (it exports states and the control stream, imports
/// commands); host B the controller.
fn configs(run_id: &str, endpoint: &str) -> (GatewayConfig, GatewayConfig) {
    let a = GatewayConfig {
        run_id: run_id.into(),
        ipc_domain: Some("host-a".into()),
        export: vec![Stream::JointState, Stream::Control],
        import: vec![Stream::TensionCommand],
        listen: vec![endpoint.into()],
        linger_after_stop_ms: 100,
        // Every sample must cross: the loop streams block rather than drop (the real-time
        // default may drop one on a busy machine, which a real-time loop tolerates and this
        // count of exchanges does not).
        lossless_loop: true,
        ..GatewayConfig::default()
    };
    let b = GatewayConfig {
        ipc_domain: Some("host-b".into()),
        export: vec![Stream::TensionCommand],
        import: vec![Stream::JointState, Stream::Control],
        listen: vec![],
        connect: vec![endpoint.into()],
        ..a.clone()
    };
    (a, b)
}

/// A Zenoh peer that is not a gateway, joined to host A's gateway: what a foreign or broken
/// sender could put on the run's keys.
fn foreign_session(endpoint: &str, config: Option<zenoh::Config>) -> zenoh::Session {
    let mut config = config.unwrap_or_default();
    config.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    zenoh::open(config).wait().unwrap()
}

/// Puts `samples` on `key` from `session` once host A's gateway subscribes to it.
fn foreign_puts(session: &zenoh::Session, key: &str, samples: &[Vec<u8>]) {
    let publisher = session.declare_publisher(key.to_string()).wait().unwrap();
    wait_until("the foreign peer sees the gateway's subscriber", || {
        publisher.matching_status().wait().unwrap().matching()
    });
    for sample in samples {
        publisher.put(sample.as_slice()).wait().unwrap();
    }
}

/// The test's ports: host A plays the plant and the launcher, host B the controller.
struct Hosts {
    states_a: Outlet<JointState>,
    commands_a: Inlet<TensionCommand>,
    control_a: Outlet<RunControl>,
    states_b: Inlet<JointState>,
    control_b: Inlet<RunControl>,
    commands_b: Outlet<TensionCommand>,
    _nodes: [RunNode; 2],
}

impl Hosts {
    fn open(run_a: &RunServices, run_b: &RunServices) -> Self {
        let plant = RunNode::new(run_a, "plant").unwrap();
        let controller = RunNode::new(run_b, "controller").unwrap();
        let hosts = Self {
            commands_a: plant.inlet(&run_a.tension_command(), CONTROL_BUFFER, WaitStrategy::Event).unwrap(),
            states_a: plant.outlet(&run_a.joint_state()).unwrap(),
            control_a: plant.outlet(&run_a.control()).unwrap(),
            states_b: controller.inlet(&run_b.joint_state(), CONTROL_BUFFER, WaitStrategy::Event).unwrap(),
            control_b: controller.inlet(&run_b.control(), CONTROL_MESSAGES, WaitStrategy::Event).unwrap(),
            commands_b: controller.outlet(&run_b.tension_command()).unwrap(),
            _nodes: [plant, controller],
        };
        // Same run, same service names, separate domains: shared memory does not join them.
        assert_eq!(
            (hosts.states_a.readers(), hosts.states_b.writers(), hosts.commands_a.writers()),
            (0, 0, 0)
        );
        hosts
    }

    /// Waits until both gateways have their ports on both hosts.
    fn wait_linked(&self) {
        wait_until("both gateways' ports", || {
            self.states_a.readers() > 0
                && self.commands_a.writers() > 0
                && self.states_b.writers() > 0
                && self.commands_b.readers() > 0
        });
    }

    /// `rounds` states from A to B, each answered from B to A, every byte unchanged.
    fn exchange(&self, rounds: u64) {
        for seq in 0..rounds {
            let sent = state(seq);
            self.states_a.send(sent).unwrap();
            let got = self.states_b.receive_within(PATIENCE).unwrap().expect("the state crossed to host B");
            assert_eq!(bytemuck::bytes_of(&got), bytemuck::bytes_of(&sent), "state {seq} changed on the way");
            self.commands_b.send(command(&got)).unwrap();
            let answer =
                self.commands_a.receive_within(PATIENCE).unwrap().expect("the command crossed to host A");
            assert_eq!(answer, command(&sent));
        }
    }

    /// The launcher's Stop crosses on the control stream (and ends both gateways).
    fn stop(&self) {
        self.control_a.send(RunControl::new(0, RunCommand::Stop, ProcessRole::Launcher, 0)).unwrap();
        let stop = self.control_b.receive_within(PATIENCE).unwrap().expect("the stop crossed to host B");
        assert_eq!(stop.command(), Some(RunCommand::Stop));
    }
}

/// (direction, forwarded, refused, dropped) of `stream` in `report`.
fn counts(report: &GatewayReport, stream: Stream) -> (Direction, u64, u64, u64) {
    let s = report.stream(stream).unwrap();
    (s.direction, s.forwarded, s.refused.total(), s.dropped.total())
}

/// Both gateways forwarded `rounds` states and commands and the one Stop, refusing nothing.
fn assert_clean_exchange(a: &GatewayReport, b: &GatewayReport, rounds: u64) {
    assert_eq!((a.ended_by.as_str(), b.ended_by.as_str()), ("the run's stop", "the run's stop"));
    assert_eq!(counts(a, Stream::JointState), (Direction::Export, rounds, 0, 0));
    assert_eq!(counts(b, Stream::JointState), (Direction::Import, rounds, 0, 0));
    assert_eq!(counts(b, Stream::TensionCommand), (Direction::Export, rounds, 0, 0));
    assert_eq!(counts(a, Stream::Control), (Direction::Export, 1, 0, 0));
    assert_eq!(counts(b, Stream::Control), (Direction::Import, 1, 0, 0));
}

#[test]
fn states_and_commands_cross_and_bad_samples_are_refused() {
    let run_id = unique_run("fwd");
    let endpoint = free_tcp_endpoint();
    let (config_a, config_b) = configs(&run_id, &endpoint);
    let run_a = config_a.validate().unwrap();
    let run_b = config_b.validate().unwrap();
    let rounds = 50u64;
    {
        let hosts = Hosts::open(&run_a, &run_b);
        let gateway_a = start(config_a);
        let gateway_b = start(config_b);
        hosts.wait_linked();
        hosts.exchange(rounds);

        // Host A's gateway imports commands: samples that are not a TensionCommand.v1 of its size
        // are refused, and nothing reaches host A's reader.
        let mut wrong_type = Vec::new();
        wire::encode(&state(0), 0, &mut wrong_type);
        let mut wrong_version = Vec::new();
        wire::encode(&command(&state(1)), 0, &mut wrong_version);
        let v1 = wrong_version.windows(3).position(|w| w == b".v1").unwrap();
        wrong_version[v1 + 2] = b'9';
        let mut wrong_size = Vec::new();
        wire::encode(&command(&state(2)), 0, &mut wrong_size);
        wrong_size[8..12].copy_from_slice(&16u32.to_le_bytes());
        let garbage = b"not an xneck sample".to_vec();
        let foreign = foreign_session(&endpoint, None);
        foreign_puts(&foreign, &run_a.tension_command(), &[wrong_type, wrong_version, wrong_size, garbage]);
        foreign.close().wait().unwrap();
        let after_foreign = hosts.commands_a.receive_within(Duration::from_millis(300)).unwrap();
        assert_eq!(after_foreign, None, "a refused sample was applied");

        hosts.stop();
        let (a, b) = (gateway_a.report(), gateway_b.report());
        assert_clean_exchange(&a, &b, rounds);
        let commands = a.stream(Stream::TensionCommand).unwrap();
        assert_eq!((commands.forwarded, commands.dropped.total()), (rounds, 0));
        let r = commands.refused;
        assert_eq!((r.type_, r.version, r.size, r.malformed, r.format), (1, 1, 1, 1, 0), "{r:?}");
        assert_eq!(commands.key, format!("xneck/{run_id}/arm/tension"));
        let json = serde_json::to_value(&a).unwrap();
        assert_eq!(json["streams"][2]["refused"]["version"], 1, "{json}");
    }
    // Gateways and test ports gone: neither host keeps shared memory.
    assert_eq!(finish_run(&run_a), Vec::<std::path::PathBuf>::new());
    assert_eq!(finish_run(&run_b), Vec::<std::path::PathBuf>::new());
}

/// Mutual TLS between the gateways (`--features tls`), with the test certificates of
/// `tests/tls` (README there): a lab CA that signed `robot` and `rt-pc`, another CA that signed
/// `stranger`.
#[cfg(feature = "tls")]
mod tls {
    use super::*;

    /// The Zenoh configuration file of a host presenting certificate `name`, trusting `ca`.
    fn zenoh_file(dir: &std::path::Path, name: &str, ca: &str) -> std::path::PathBuf {
        let pem = |file: &str| format!("{}/tests/tls/{file}.pem", env!("CARGO_MANIFEST_DIR"));
        let text = format!(
            "{{ transport: {{ link: {{ tls: {{ root_ca_certificate: {ca:?}, enable_mtls: true, \
             listen_certificate: {cert:?}, listen_private_key: {key:?}, connect_certificate: {cert:?}, \
             connect_private_key: {key:?}, verify_name_on_connect: true }} }} }} }}",
            ca = pem(ca),
            cert = pem(name),
            key = pem(&format!("{name}-key")),
        );
        let path = dir.join(format!("{name}.json5"));
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn gateways_linked_by_mutual_tls_forward_and_a_peer_of_another_ca_is_not_linked() {
        let run_id = unique_run("tls");
        let endpoint = free_tcp_endpoint().replace("tcp/", "tls/");
        let dir = std::env::temp_dir().join(&run_id);
        std::fs::create_dir_all(&dir).unwrap();
        let (mut config_a, mut config_b) = configs(&run_id, &endpoint);
        config_a.zenoh_config = Some(zenoh_file(&dir, "robot", "lab-ca"));
        config_b.zenoh_config = Some(zenoh_file(&dir, "rt-pc", "lab-ca"));
        let run_a = config_a.validate().unwrap();
        let run_b = config_b.validate().unwrap();
        let rounds = 20u64;
        {
            let hosts = Hosts::open(&run_a, &run_b);
            let gateway_a = start(config_a);
            let gateway_b = start(config_b);
            hosts.wait_linked();
            hosts.exchange(rounds);

            // A host whose certificate another CA signed: the TLS handshake fails, so its
            // publisher never meets host A's subscriber and nothing it puts arrives.
            let stranger = zenoh::Config::from_file(zenoh_file(&dir, "stranger", "lab-ca")).unwrap();
            let session = foreign_session(&endpoint, Some(stranger));
            let publisher = session.declare_publisher(run_a.tension_command()).wait().unwrap();
            let give_up = Instant::now() + Duration::from_secs(2);
            while Instant::now() < give_up {
                assert!(!publisher.matching_status().wait().unwrap().matching(), "the stranger was linked");
                publisher.put(b"not from the lab".as_slice()).wait().unwrap();
                std::thread::sleep(Duration::from_millis(50));
            }
            drop(publisher);
            session.close().wait().unwrap();
            assert_eq!(hosts.commands_a.receive_within(Duration::from_millis(100)).unwrap(), None);

            hosts.stop();
            let (a, b) = (gateway_a.report(), gateway_b.report());
            assert_clean_exchange(&a, &b, rounds);
            // Nothing of the stranger's reached the gateway, not even to be refused.
            assert_eq!(counts(&a, Stream::TensionCommand), (Direction::Import, rounds, 0, 0));
        }
        assert_eq!(finish_run(&run_a), Vec::<std::path::PathBuf>::new());
        assert_eq!(finish_run(&run_b), Vec::<std::path::PathBuf>::new());
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn a_gateway_without_its_peer_names_the_streams_and_cleans_up() {
    let (mut config, _) = configs(&unique_run("alone"), &free_tcp_endpoint());
    config.link_timeout_ms = 200;
    let run = config.validate().unwrap();
    let e = xneck_gateway::run(&config, &run, &StopFlag::never()).unwrap_err().to_string();
    assert!(e.starts_with("no reader on another host for joint-state, control within 200 ms"), "{e}");
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new());
}

#[test]
fn settings_errors_name_the_field() {
    let base = configs("r", "tcp/127.0.0.1:7447").0;
    type Edit = Box<dyn Fn(&mut GatewayConfig)>;
    let cases: [(&str, Edit); 7] = [
        ("run_id", Box::new(|c| c.run_id = "a/b".into())),
        ("ipc_domain", Box::new(|c| c.ipc_domain = Some("a.b".into()))),
        ("import", Box::new(|c| c.import.push(Stream::JointState))),
        ("export", Box::new(|c| c.export.push(Stream::Control))),
        ("listen", Box::new(|c| c.listen = vec!["127.0.0.1".into()])),
        ("link_timeout_ms", Box::new(|c| c.link_timeout_ms = 0)),
        ("linger_after_stop_ms", Box::new(|c| c.linger_after_stop_ms = 3_600_001)),
    ];
    for (field, edit) in cases {
        let mut config = base.clone();
        edit(&mut config);
        let e = xneck_gateway::check(&config).unwrap_err().to_string();
        assert!(e.starts_with(&format!("gateway settings: {field}: ")), "{field}: {e}");
    }
    let mut nothing = base.clone();
    (nothing.export, nothing.import) = (vec![], vec![]);
    assert!(
        xneck_gateway::check(&nothing).unwrap_err().to_string().starts_with("gateway settings: export: ")
    );
    let unknown: Result<GatewayConfig, _> = toml::from_str("run_id = \"r\"\nexports = [\"status\"]");
    assert!(unknown.unwrap_err().to_string().contains("unknown field `exports`"));
    let parsed: GatewayConfig =
        toml::from_str("run_id = \"r\"\nexport = [\"joint-state\"]\nimport = [\"tension-command\"]").unwrap();
    assert_eq!((parsed.export, parsed.import), (vec![Stream::JointState], vec![Stream::TensionCommand]));
}
