//! The live view of a run: a Foxglove WebSocket server fed by the recorder (`xneck run --live`).
//!
//! The recorder already drains every stream off the control loop; it hands each joint state and
//! each command to [`LiveView`], which passes at most `rate_hz` of them per second of simulated
//! time to five JSON channels:
//!
//! | channel | from | fields |
//! | --- | --- | --- |
//! | `/live/joint_state` | joint states | `alpha_deg`, `alpha_dot_deg_s` |
//! | `/live/tensions` | joint states | applied `left_n`, `right_n` |
//! | `/live/safe_mode` | joint states | safe mode / held command since the last message, totals |
//! | `/live/output` | commands | controlled output `q_deg`, its reference `q_d_deg`, `error_deg` |
//! | `/live/round_trip_us` | both | largest loop round trip and controller answer since the last message |
//!
//! Every message has `sim_time_s`, and its log time is that simulated time: Foxglove plots a run
//! over its own clock, which in real time is the wall clock's pace and in lockstep is faster (a
//! lockstep run reaches the client at the same density, in a burst). Nothing is encoded for a
//! channel no client subscribed to, and a message for a subscribed one goes into the SDK's
//! per-client queue, which drops its oldest entry when full: a slow or absent client never holds
//! the recorder up. The full-rate data stay in the MCAP file.
//!
//! Clients of the published protocol (`foxglove.websocket.v1`) and of the SDK's
//! (`foxglove.sdk.v1`, `v1.1`) are both served: the SDK's server listens on a loopback port and
//! [`front`] on the address asked for.

#![warn(missing_docs)]

pub mod front;
pub mod ros2;

use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{
    Context, FoxgloveError, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use schemars::JsonSchema;
use schemars::generate::SchemaSettings;
use serde::Serialize;
use std::marker::PhantomData;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;
use xneck_common::MAX_JOINTS;
use xneck_runtime::messages::{
    COMMAND_SATURATED, JointState, STATE_HELD_COMMAND, STATE_SAFE_MODE, TensionCommand,
};

/// Where the live view listens unless told otherwise: Foxglove's default port, this host only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// The highest message rate of a live channel (Hz).
pub const MAX_RATE_HZ: f64 = 200.0;

/// What the live view could not do.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// `rate_hz` is out of range.
    #[error("invalid live view rate_hz {0}: must be > 0 and at most {MAX_RATE_HZ} (Hz)")]
    Rate(f64),
    /// The WebSocket server did not start (address in use, not an address of this host, …).
    #[error("starting the live view on {addr}: {source}")]
    Server {
        /// The address asked for.
        addr: SocketAddr,
        /// The SDK's error.
        source: FoxgloveError,
    },
    /// The front (the address clients connect to) could not listen.
    #[error("starting the live view on {addr}: {source}")]
    Listen {
        /// The address asked for.
        addr: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// A channel could not be created.
    #[error("live view channel {topic}: {source}")]
    Channel {
        /// The channel's topic.
        topic: &'static str,
        /// The SDK's error.
        source: FoxgloveError,
    },
}

/// Settings of the live view.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Address of the WebSocket server; port 0 takes a free port (the launcher prints the one it
    /// got). Default [`DEFAULT_ADDR`].
    pub addr: SocketAddr,
    /// Messages per second of simulated time on each channel, at most (Hz; > 0 and ≤
    /// [`MAX_RATE_HZ`]). Default 200.
    pub rate_hz: f64,
    /// The launcher starts the run's processes only once a client subscribed to a channel, so
    /// that a client sees the run from its first state (a lockstep run may be over in a second).
    /// Default false.
    pub wait_for_client: bool,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            addr: DEFAULT_ADDR.parse().expect("the default address is an address"),
            rate_hz: MAX_RATE_HZ,
            wait_for_client: false,
        }
    }
}

impl LiveConfig {
    /// Checks `rate_hz`.
    pub fn validate(&self) -> Result<(), LiveError> {
        if self.rate_hz > 0.0 && self.rate_hz <= MAX_RATE_HZ {
            Ok(())
        } else {
            Err(LiveError::Rate(self.rate_hz))
        }
    }

    /// The shortest interval between two messages of a channel (ns, rounded up).
    fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).ceil() as u64
    }
}

/// `/live/joint_state`.
#[derive(Debug, Default, Serialize, JsonSchema)]
struct JointAngles {
    /// Simulated time of the state (s).
    sim_time_s: f64,
    /// The state's tick number.
    seq: u64,
    /// Joint angles α (deg), one per joint.
    alpha_deg: Vec<f64>,
    /// Joint rates α̇ (deg/s), one per joint.
    alpha_dot_deg_s: Vec<f64>,
}

/// `/live/tensions`.
#[derive(Debug, Serialize, JsonSchema)]
struct Tensions {
    /// Simulated time of the state (s).
    sim_time_s: f64,
    /// Tension of the left tendon applied over the step to the state (N).
    left_n: f64,
    /// Tension of the right tendon (N).
    right_n: f64,
}

/// `/live/safe_mode`.
#[derive(Debug, Serialize, JsonSchema)]
struct SafeMode {
    /// Simulated time of the state (s).
    sim_time_s: f64,
    /// Some state since the previous message was in safe mode (the plant held safe tensions).
    safe_mode: bool,
    /// Some state since the previous message held the last command (a deadline miss).
    held_command: bool,
    /// States in safe mode so far.
    safe_mode_states: u64,
    /// Deadline misses so far.
    deadline_misses: u64,
}

/// `/live/output`.
#[derive(Debug, Serialize, JsonSchema)]
struct Output {
    /// Simulated time of the state the command answers (s).
    sim_time_s: f64,
    /// The controlled output q (deg).
    q_deg: f64,
    /// Its reference q_d (deg).
    q_d_deg: f64,
    /// Tracking error q_d − q (deg).
    error_deg: f64,
    /// The command hit a tension limit.
    saturated: bool,
}

/// `/live/round_trip_us`.
#[derive(Debug, Serialize, JsonSchema)]
struct RoundTrip {
    /// Simulated time of the state the newest command answers (s).
    sim_time_s: f64,
    /// Largest loop round trip since the previous message: state published → its answer
    /// received by the plant (µs; real time only, absent when none was measured).
    #[serde(skip_serializing_if = "Option::is_none")]
    loop_max_us: Option<f64>,
    /// Largest controller answer since the previous message: state published → command
    /// published (µs; absent when no command was stamped).
    #[serde(skip_serializing_if = "Option::is_none")]
    answer_max_us: Option<f64>,
}

/// The JSON schema of `T` as Foxglove reads it: draft 7, every definition inlined.
fn schema_of<T: JsonSchema>() -> Vec<u8> {
    let generator = SchemaSettings::draft07().with(|s| s.inline_subschemas = true).into_generator();
    serde_json::to_vec(&generator.into_root_schema_for::<T>()).expect("a schema always serializes")
}

/// A JSON channel of messages `T`, with its encoding buffer.
struct LiveChannel<T> {
    raw: Arc<RawChannel>,
    buffer: Vec<u8>,
    message: PhantomData<fn(&T)>,
}

impl<T> std::fmt::Debug for LiveChannel<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveChannel").field("topic", &self.raw.topic()).finish_non_exhaustive()
    }
}

impl<T: Serialize + JsonSchema> LiveChannel<T> {
    fn new(context: &Arc<Context>, topic: &'static str, schema_name: &str) -> Result<Self, LiveError> {
        let raw = context
            .channel_builder(topic)
            .message_encoding("json")
            .schema(Schema::new(schema_name, "jsonschema", schema_of::<T>()))
            .build_raw()
            .map_err(|source| LiveError::Channel { topic, source })?;
        Ok(Self { raw, buffer: Vec::new(), message: PhantomData })
    }

    /// Some client subscribed: only then is a message worth encoding.
    fn subscribed(&self) -> bool {
        self.raw.has_sinks()
    }

    /// Sends `message` stamped `time_ns` to the subscribed clients' queues.
    fn log(&mut self, message: &T, time_ns: u64) {
        self.buffer.clear();
        serde_json::to_writer(&mut self.buffer, message).expect("a live message always serializes");
        self.raw.log_with_meta(&self.buffer, PartialMetadata::with_log_time(time_ns));
    }
}

/// A simulated time as the messages' log time (ns; negative times as 0).
fn time_ns(sim_time_s: f64) -> u64 {
    (sim_time_s * 1e9).round() as u64
}

/// Passes one sample per period of simulated time.
#[derive(Debug)]
struct Decimator {
    period_ns: u64,
    last_ns: Option<u64>,
}

impl Decimator {
    fn new(period_ns: u64) -> Self {
        Self { period_ns, last_ns: None }
    }

    /// The sample of time `now_ns` is to be sent: the first, or a period after the last one sent.
    /// A time before the last one sent (a restarted plant starts again at 0) starts over.
    fn due(&mut self, now_ns: u64) -> bool {
        let due = self.last_ns.is_none_or(|last| now_ns < last || now_ns - last >= self.period_ns);
        if due {
            self.last_ns = Some(now_ns);
        }
        due
    }
}

/// Counts the channel subscriptions of the server's clients.
#[derive(Debug)]
struct Subscriptions(Arc<AtomicUsize>);

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.fetch_add(1, Ordering::AcqRel);
    }

    fn on_unsubscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// What the launcher needs of a running live view, from any thread.
#[derive(Debug, Clone)]
pub struct LiveHandle {
    addr: SocketAddr,
    subscriptions: Arc<AtomicUsize>,
}

impl LiveHandle {
    /// The address the server listens on (the port it got, when asked for port 0).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The URL a Foxglove client opens.
    pub fn url(&self) -> String {
        format!("ws://{}", self.addr)
    }

    /// Some client is subscribed to some channel.
    pub fn subscribed(&self) -> bool {
        self.subscriptions.load(Ordering::Acquire) > 0
    }

    /// Waits until a client subscribed to a channel (true) or `abandon()` (false).
    pub fn wait_for_subscriber(&self, mut abandon: impl FnMut() -> bool) -> bool {
        while !self.subscribed() {
            if abandon() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        true
    }
}

/// What happened between two messages of a channel.
#[derive(Debug, Default)]
struct Window {
    safe_mode: bool,
    held_command: bool,
    loop_max_ns: Option<u64>,
    answer_max_ns: Option<u64>,
}

/// The server, its channels and their decimation; fed by the recorder.
#[derive(Debug)]
pub struct LiveView {
    /// `None` only while dropping.
    server: Option<WebSocketServerHandle>,
    /// Where clients connect; dropped (stops accepting) after the server stopped.
    _front: front::Front,
    handle: LiveHandle,
    joint_state: LiveChannel<JointAngles>,
    tensions: LiveChannel<Tensions>,
    safe_mode: LiveChannel<SafeMode>,
    output: LiveChannel<Output>,
    round_trip: LiveChannel<RoundTrip>,
    states: Decimator,
    commands: Decimator,
    /// The joint-state message, refilled in place.
    angles: JointAngles,
    window: Window,
    safe_mode_states: u64,
    deadline_misses: u64,
    // Declared last: dropped after the channels and the server.
    _context: Arc<Context>,
}

/// Where the SDK's server listens, on a port of its own, behind the front.
const SDK_HOST: &str = "127.0.0.1";
/// The server's name in Foxglove's connection panel.
const SERVER_NAME: &str = "xneck";
/// Messages queued per client before the oldest is dropped: 16 s of the five channels at 200 Hz,
/// so that a client keeps up with a lockstep run's burst (a few MB at most).
const BACKLOG: usize = 16 * 1024;

impl LiveView {
    /// Creates the channels and starts the server (on the SDK's own tokio runtime).
    pub fn start(config: &LiveConfig) -> Result<Self, LiveError> {
        config.validate()?;
        let context = Context::new();
        // Channels before the server: a client's first advertisement lists them all.
        let joint_state = LiveChannel::new(&context, "/live/joint_state", "xneck.live.JointState")?;
        let tensions = LiveChannel::new(&context, "/live/tensions", "xneck.live.Tensions")?;
        let safe_mode = LiveChannel::new(&context, "/live/safe_mode", "xneck.live.SafeMode")?;
        let output = LiveChannel::new(&context, "/live/output", "xneck.live.Output")?;
        let round_trip = LiveChannel::new(&context, "/live/round_trip_us", "xneck.live.RoundTrip")?;
        let subscriptions = Arc::new(AtomicUsize::new(0));
        let server = WebSocketServer::new()
            .name(SERVER_NAME)
            .message_backlog_size(BACKLOG)
            .context(&context)
            .bind(SDK_HOST, 0)
            .listener(Arc::new(Subscriptions(subscriptions.clone())))
            .start_blocking()
            .map_err(|source| LiveError::Server { addr: config.addr, source })?;
        let backend = SocketAddr::new(SDK_HOST.parse().expect("an address"), server.port());
        let front = front::Front::start(config.addr, backend)
            .map_err(|source| LiveError::Listen { addr: config.addr, source })?;
        let addr = front.addr();
        let period_ns = config.period_ns();
        Ok(Self {
            server: Some(server),
            _front: front,
            handle: LiveHandle { addr, subscriptions },
            joint_state,
            tensions,
            safe_mode,
            output,
            round_trip,
            states: Decimator::new(period_ns),
            commands: Decimator::new(period_ns),
            angles: JointAngles {
                alpha_deg: Vec::with_capacity(MAX_JOINTS),
                alpha_dot_deg_s: Vec::with_capacity(MAX_JOINTS),
                ..JointAngles::default()
            },
            window: Window::default(),
            safe_mode_states: 0,
            deadline_misses: 0,
            _context: context,
        })
    }

    /// The handle the launcher waits on.
    pub fn handle(&self) -> LiveHandle {
        self.handle.clone()
    }

    /// One joint state; `round_trip_ns` is the loop round trip it measures, if any.
    pub fn on_state(&mut self, state: &JointState, round_trip_ns: Option<u64>) {
        let held = state.flags & STATE_HELD_COMMAND != 0;
        let safe = state.flags & STATE_SAFE_MODE != 0;
        self.deadline_misses += u64::from(held);
        self.safe_mode_states += u64::from(safe);
        self.window.held_command |= held;
        self.window.safe_mode |= safe;
        self.window.loop_max_ns = self.window.loop_max_ns.max(round_trip_ns);
        let (sim_time_s, stamp) = (state.sim_time_s, time_ns(state.sim_time_s));
        if !self.states.due(stamp) {
            return;
        }
        if self.joint_state.subscribed() {
            let n = (state.joints as usize).min(MAX_JOINTS);
            let angles = &mut self.angles;
            angles.sim_time_s = sim_time_s;
            angles.seq = state.seq;
            angles.alpha_deg.clear();
            angles.alpha_deg.extend(state.alpha_rad[..n].iter().map(|a| a.to_degrees()));
            angles.alpha_dot_deg_s.clear();
            angles.alpha_dot_deg_s.extend(state.alpha_dot_rad_s[..n].iter().map(|a| a.to_degrees()));
            self.joint_state.log(angles, stamp);
        }
        if self.tensions.subscribed() {
            let [left_n, right_n] = state.tension_n;
            self.tensions.log(&Tensions { sim_time_s, left_n, right_n }, stamp);
        }
        if self.safe_mode.subscribed() {
            let message = SafeMode {
                sim_time_s,
                safe_mode: self.window.safe_mode,
                held_command: self.window.held_command,
                safe_mode_states: self.safe_mode_states,
                deadline_misses: self.deadline_misses,
            };
            self.safe_mode.log(&message, stamp);
        }
        self.window.safe_mode = false;
        self.window.held_command = false;
    }

    /// One command, answering the state of simulated time `sim_time_s`.
    pub fn on_command(&mut self, command: &TensionCommand, sim_time_s: f64) {
        self.window.answer_max_ns = self.window.answer_max_ns.max(command.answer_ns());
        let stamp = time_ns(sim_time_s);
        if !self.commands.due(stamp) {
            return;
        }
        if self.output.subscribed() {
            let (q_deg, q_d_deg) = (command.q_rad.to_degrees(), command.q_d_rad.to_degrees());
            let message = Output {
                sim_time_s,
                q_deg,
                q_d_deg,
                error_deg: q_d_deg - q_deg,
                saturated: command.flags & COMMAND_SATURATED != 0,
            };
            self.output.log(&message, stamp);
        }
        if self.round_trip.subscribed() {
            let us = |ns: u64| ns as f64 * 1e-3;
            let message = RoundTrip {
                sim_time_s,
                loop_max_us: self.window.loop_max_ns.map(us),
                answer_max_us: self.window.answer_max_ns.map(us),
            };
            self.round_trip.log(&message, stamp);
        }
        self.window.loop_max_ns = None;
        self.window.answer_max_ns = None;
    }
}

/// How long a dropped live view waits for its clients to get the server's close.
const CLOSE_WAIT: Duration = Duration::from_secs(1);

impl Drop for LiveView {
    /// Stops the server: clients get a close frame and are disconnected. Waits at most
    /// `CLOSE_WAIT` for that (a process exiting right after would otherwise reset the
    /// connections before the close is out), then the front drains the same way; a stalled
    /// client does not hold up the end of the run.
    fn drop(&mut self) {
        if let Some(server) = self.server.take() {
            let shutdown = server.stop();
            let (done, stopped) = std::sync::mpsc::channel();
            let waited = std::thread::Builder::new().name("live-stop".into()).spawn(move || {
                shutdown.wait_blocking();
                let _ = done.send(());
            });
            if waited.is_ok() {
                let _ = stopped.recv_timeout(CLOSE_WAIT);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_outside_its_range_is_refused_naming_the_field() {
        for rate_hz in [0.0, -1.0, 200.5, f64::NAN, f64::INFINITY] {
            let error = LiveConfig { rate_hz, ..LiveConfig::default() }.validate().unwrap_err();
            assert!(error.to_string().contains("rate_hz"), "{error}");
        }
        for rate_hz in [0.1, 50.0, MAX_RATE_HZ] {
            LiveConfig { rate_hz, ..LiveConfig::default() }.validate().unwrap();
        }
    }

    #[test]
    fn decimator_passes_one_sample_per_period() {
        let mut d = Decimator::new(LiveConfig { rate_hz: 200.0, ..LiveConfig::default() }.period_ns());
        // 1 kHz states over 100 ms (times as a plant computes them): every fifth.
        let passed: Vec<u64> = (0..100).map(|k| time_ns(k as f64 * 1e-3)).filter(|&t| d.due(t)).collect();
        assert_eq!(passed.len(), 20);
        assert!(passed.windows(2).all(|w| w[1] - w[0] == 5_000_000), "{passed:?}");
        // A restarted plant's time starts over.
        assert!(d.due(0));
        assert!(!d.due(1_000_000));
    }

    #[test]
    fn schemas_describe_the_messages() {
        let schema: serde_json::Value = serde_json::from_slice(&schema_of::<Output>()).unwrap();
        let properties = schema["properties"].as_object().unwrap();
        for field in ["sim_time_s", "q_deg", "q_d_deg", "error_deg", "saturated"] {
            assert!(properties.contains_key(field), "{schema}");
        }
        let schema: serde_json::Value = serde_json::from_slice(&schema_of::<RoundTrip>()).unwrap();
        let required = schema["required"].as_array().unwrap();
        assert_eq!(required, &[serde_json::json!("sim_time_s")], "{schema}");
    }
}
