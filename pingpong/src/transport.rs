//! The bare transport ping-pong: no model, no controller. The pinging side (this process)
//! publishes a [`JointState`]; a separate answering process (this executable's hidden
//! `__bench-echo` subcommand, [`echo_main`]) answers each with a [`TensionCommand`] echoing the
//! state's stamp. Transports: iceoryx2 through xneck's own IPC layer with each
//! [`WaitStrategy`], UDP on loopback and a Unix datagram socket (the same struct bytes), a bare
//! futex on shared memory (the limit: a copy and one `FUTEX_WAKE` each way, nothing else), and
//! Zenoh: the gateway path between two hosts on this machine, and Zenoh peer to peer. Zenoh is
//! linked by the gateway crate only: its rows run its executables (`xneck-gateway`,
//! `xneck-zenoh-bench`, beside this one) and are skipped, with the reason, when they are not
//! built; the Zenoh peer-to-peer side runs this module's loops through [`PingLink`] and
//! [`EchoLink`].
//!
//! Stamps (CLOCK_MONOTONIC, one clock for both processes): t0 when the ping is sent, t1 when the
//! echo sends its answer, t2 when the answer is read back. Round trip t2 − t0, forward one-way
//! t1 − t0 (includes the echo's wake-up), return one-way t2 − t1.
//!
//! Modes: back to back (the next ping as soon as the answer is in) and periodic (pings at
//! absolute deadlines start + k·period, the pinging side sleeping with `clock_nanosleep`
//! TIMER_ABSTIME in between). Periodic round trips are recorded with the coordinated-omission
//! correction (`record_correct` with the period): a round trip longer than the period delays the
//! pings after it, and the correction adds the latencies those pings would have seen.
//!
//! The measuring loops allocate nothing, take no lock and log nothing: histograms and the
//! time series are allocated before the first ping.

use crate::{BenchError, CpuTime};
use bytemuck::Zeroable;
use hdrhistogram::Histogram;
use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};
use std::fmt::Debug;
use std::io::ErrorKind;
use std::net::UdpSocket;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};
use xneck_runtime::futex::{SharedSegment, Waited, wait, wake_all};
use xneck_runtime::gateway::{
    GATEWAY_EXECUTABLE as GATEWAY, GatewayConfig, GatewayReport, Stream, free_loopback_endpoint,
};
use xneck_runtime::ipc::{
    Inlet, Outlet, RunNode, StopFlag, WaitReport, WaitStrategy, finish_run, futex_segment, monotonic_ns,
};
use xneck_runtime::latency::{Distribution, histogram};
use xneck_runtime::messages::{JointState, TensionCommand};
use xneck_runtime::realtime::{RealtimeGranted, RealtimeOptions, sleep_until_ns};
use xneck_runtime::services::{CONTROL_BUFFER, RunServices};

/// A transport under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Transport {
    /// iceoryx2 shared memory through `xneck_runtime::ipc`, both sides waiting by the strategy.
    Iceoryx2(WaitStrategy),
    /// UDP datagrams on 127.0.0.1, blocking receives.
    Udp,
    /// Unix datagram sockets, blocking receives.
    Unix,
    /// The physical limit: the message bytes copied into a shared-memory object, a sequence
    /// word beside them bumped and woken (`FUTEX_WAKE` every time), the reader sleeping in
    /// `FUTEX_WAIT` on it. No iceoryx2, no socket.
    Futex,
    /// The path between two hosts of a split run, on this machine: iceoryx2 at both ends (each
    /// side waiting for its gateway as a split run's loop does), in two iceoryx2 domains joined
    /// only by two `xneck-gateway` processes over Zenoh on loopback TCP. The run's own message
    /// types only (natural size).
    Gateway,
    /// Zenoh peer to peer on loopback TCP, no iceoryx2: both sides are `xneck-zenoh-bench`
    /// processes, Zenoh's blocking FIFO receive, the gateway's loop-stream publisher settings.
    Zenoh,
}

/// The domain of the answering side of [`Transport::Gateway`]: its "other host".
const ECHO_DOMAIN: &str = "echo";

impl Transport {
    /// Every transport: the iceoryx2 strategies, the sockets, then Zenoh.
    pub fn all() -> Vec<Transport> {
        WaitStrategy::ALL
            .into_iter()
            .map(Self::Iceoryx2)
            .chain([Self::Udp, Self::Unix, Self::Futex, Self::Gateway, Self::Zenoh])
            .collect()
    }

    /// `iceoryx2/<strategy>`, `udp`, `unix`, `zenoh/gateway` or `zenoh/peer`.
    pub fn name(&self) -> String {
        match self {
            Self::Iceoryx2(s) => format!("iceoryx2/{}", s.name()),
            Self::Udp => "udp".into(),
            Self::Unix => "unix".into(),
            Self::Futex => "futex".into(),
            Self::Gateway => "zenoh/gateway".into(),
            Self::Zenoh => "zenoh/peer".into(),
        }
    }

    /// Parses [`Self::name`].
    pub fn from_name(name: &str) -> Result<Self, BenchError> {
        match name {
            "udp" => Ok(Self::Udp),
            "unix" => Ok(Self::Unix),
            "futex" => Ok(Self::Futex),
            "zenoh/gateway" => Ok(Self::Gateway),
            "zenoh/peer" => Ok(Self::Zenoh),
            other => other
                .strip_prefix("iceoryx2/")
                .and_then(WaitStrategy::from_name)
                .map(Self::Iceoryx2)
                .ok_or_else(|| {
                    let known: Vec<String> = Self::all().iter().map(Self::name).collect();
                    BenchError::Option(format!("unknown transport '{other}' (known: {})", known.join(", ")))
                }),
        }
    }
}

impl From<Transport> for String {
    fn from(t: Transport) -> Self {
        t.name()
    }
}

impl TryFrom<String> for Transport {
    type Error = BenchError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        Self::from_name(&s)
    }
}

/// How pings are paced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "mode")]
pub enum Mode {
    /// The next ping as soon as the answer is in.
    BackToBack,
    /// Pings at absolute deadlines, `rate_hz` per second.
    Periodic {
        /// Pings per second.
        rate_hz: f64,
    },
}

impl Mode {
    /// `back-to-back` or `<rate> Hz`.
    pub fn label(&self) -> String {
        match self {
            Self::BackToBack => "back-to-back".into(),
            Self::Periodic { rate_hz } => format!("{rate_hz} Hz"),
        }
    }
}

/// Payload sizes (bytes, each direction) the ping-pong can pad to; 0 = the messages as they
/// are (184 B state, 72 B command). Padding is a fixed-size array after the message.
pub const PAYLOAD_SIZES: [usize; 6] = [0, 256, 1024, 4096, 16_384, 65_536];

/// Largest UDP payload on IPv4.
const UDP_MAX_PAYLOAD: usize = 65_507;

/// The (state, command) message sizes for a requested payload size.
pub fn message_sizes(size: usize) -> (usize, usize) {
    let natural = (size_of::<JointState>(), size_of::<TensionCommand>());
    (size.max(natural.0), size.max(natural.1))
}

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransportPlan {
    /// Transports, in order.
    pub transports: Vec<Transport>,
    /// Modes, in order (each transport runs each mode).
    pub modes: Vec<Mode>,
    /// Payload sizes, each one of [`PAYLOAD_SIZES`].
    pub sizes: Vec<usize>,
    /// Measured time per variant.
    pub duration: Duration,
    /// Unmeasured time before it (same mode): caches, connections, waiter-flag registration.
    pub warmup: Duration,
    /// Real-time settings of the pinging side (this process's thread).
    pub ping_realtime: RealtimeOptions,
    /// Real-time settings of the answering process.
    pub echo_realtime: RealtimeOptions,
    /// The name of the layout `ping_realtime` and `echo_realtime` make (e.g. "default
    /// experiment"), carried into every variant's [`VariantResult::layout`].
    #[serde(default)]
    pub layout: String,
    /// Where the Unix sockets live (a short path; removed after each variant).
    pub socket_dir: PathBuf,
}

/// The real-time layout a variant ran in: its name and what each side asked for. What each
/// side got is the variant's [`VariantResult::ping_realtime`] and its echo's
/// [`EchoReport::realtime`] (the gateway path: also each gateway's report).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Layout {
    /// Where the settings come from (the plan's [`TransportPlan::layout`]).
    pub name: String,
    /// What the pinging side asked for.
    pub ping: RealtimeOptions,
    /// What the answering side asked for.
    pub echo: RealtimeOptions,
}

impl TransportPlan {
    /// The layout every variant of the plan runs in.
    pub fn layout(&self) -> Layout {
        Layout { name: self.layout.clone(), ping: self.ping_realtime, echo: self.echo_realtime }
    }

    /// Checks the sizes and rates.
    pub fn validate(&self) -> Result<(), BenchError> {
        for size in &self.sizes {
            if !PAYLOAD_SIZES.contains(size) {
                return Err(BenchError::Option(format!("payload size {size}: use one of {PAYLOAD_SIZES:?}")));
            }
        }
        for mode in &self.modes {
            if let Mode::Periodic { rate_hz } = mode
                && !(*rate_hz >= 1.0 && *rate_hz <= 100_000.0)
            {
                return Err(BenchError::Option(format!("rate {rate_hz} Hz: use 1..=100000")));
            }
        }
        if self.transports.is_empty() || self.modes.is_empty() || self.sizes.is_empty() {
            return Err(BenchError::Option("nothing to run: no transport, mode or size".into()));
        }
        Ok(())
    }
}

/// The echo process's side of a variant (passed to it as JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EchoSpec {
    /// Transport.
    pub transport: Transport,
    /// Payload size (one of [`PAYLOAD_SIZES`]).
    pub size: usize,
    /// iceoryx2: the run id of the variant's services.
    pub run_id: String,
    /// Sockets: the pinging side's address (UDP `ip:port`) or socket path.
    pub peer: String,
    /// Unix socket: the echo's own path.
    pub own: String,
    /// iceoryx2: the echo's domain (the gateway path: the other "host"); none: the default.
    #[serde(default)]
    pub domain: Option<String>,
    /// Real-time settings.
    pub realtime: RealtimeOptions,
}

/// What the echo process reports on stdout when it ends.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EchoReport {
    /// Pings answered (warm-up included).
    pub echoed: u64,
    /// The real-time settings granted.
    pub realtime: RealtimeGranted,
    /// CPU time of the echo process while measuring (from the first measured ping to the end).
    pub cpu: CpuTime,
    /// iceoryx2: answers sent without a notify (waiter-flag strategies).
    pub notifies_skipped: u64,
    /// iceoryx2 waiter-flag strategies: blocks ended by the safety net with a sample waiting.
    pub lost_wakeups: u64,
    /// iceoryx2: how the echo's reader of the pings waited (none for sockets).
    #[serde(default)]
    pub wait: Option<WaitReport>,
}

/// One variant's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VariantResult {
    /// Transport.
    pub transport: Transport,
    /// Mode.
    #[serde(flatten)]
    pub mode: Mode,
    /// Requested payload size (0 = natural).
    pub payload_size: usize,
    /// Bytes of the state and command messages as sent.
    pub message_bytes: (usize, usize),
    /// Why the variant did not run (e.g. the payload exceeds UDP's datagram limit).
    pub skipped: Option<String>,
    /// Measured exchanges.
    pub exchanges: u64,
    /// Pings whose answer did not come within 1 s.
    pub lost: u64,
    /// Measured time (s).
    pub measured_s: f64,
    /// Round trip t2 − t0; periodic: coordinated-omission corrected.
    pub round_trip: Option<Distribution>,
    /// Periodic: the round trips as measured, without the correction.
    pub round_trip_uncorrected: Option<Distribution>,
    /// Whether `round_trip` is coordinated-omission corrected.
    pub coordinated_omission_corrected: bool,
    /// Forward one-way t1 − t0 (ping sent → answer being sent).
    pub forward: Option<Distribution>,
    /// Return one-way t2 − t1.
    pub back: Option<Distribution>,
    /// Periodic: how late the pinging side woke for its deadline.
    pub send_lateness: Option<Distribution>,
    /// The real-time layout the variant ran in (what was asked; what was granted:
    /// `ping_realtime`, `echo.realtime`, and each gateway's `realtime` and `zenoh_realtime`).
    #[serde(default)]
    pub layout: Layout,
    /// Real-time settings granted to the pinging side.
    pub ping_realtime: RealtimeGranted,
    /// The echo process's report.
    pub echo: EchoReport,
    /// CPU time of the pinging thread while measuring (Zenoh peer to peer: of the pinging
    /// process, Zenoh's threads included).
    pub ping_cpu: CpuTime,
    /// iceoryx2: pings sent without a notify.
    pub ping_notifies_skipped: u64,
    /// iceoryx2: how the pinging side's reader of the answers waited (none for sockets).
    #[serde(default)]
    pub ping_wait: Option<WaitReport>,
    /// The gateway path: both gateways' reports (forwarded, refused and dropped samples).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gateways: Vec<GatewayReport>,
    /// iceoryx2: shared-memory files of the variant left after both sides ended (should be none).
    pub leftover_files: Vec<PathBuf>,
    /// (µs since the first measured ping, round trip µs) of the first measured exchanges (at
    /// most [`SERIES_CAPACITY`]); not in `bench.json` (plots only).
    #[serde(skip)]
    pub series: Vec<(f64, f64)>,
}

/// Exchanges kept in a variant's time series.
pub const SERIES_CAPACITY: usize = 200_000;
/// `JointState.flags` of a measured ping (the echo starts its CPU clock at the first).
const MEASURING: u32 = 1 << 31;
/// `JointState.seq` that ends the echo process.
const STOP_SEQ: u64 = u64::MAX;
/// `TensionCommand.seq` of the echo's hello on sockets.
const HELLO_SEQ: u64 = u64::MAX - 1;
/// How long the pinging side waits for one answer before counting it lost.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(1);
/// How long the echo waits without a ping before it gives up (the pinging side died).
const ECHO_IDLE: Duration = Duration::from_secs(20);
/// `JointState.seq` of the probe pings before the warm-up.
const PROBE_SEQ: u64 = u64::MAX - 2;
/// How long the pinging side waits for the echo to connect and answer a probe.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// State and command padded to a fixed size (`PAD` bytes after the message).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
pub struct Padded<T: Debug + Copy + ZeroCopySend, const PAD: usize> {
    /// The message.
    pub msg: T,
    /// Zeros.
    pub pad: [u8; PAD],
}

/// A bench message as it crosses iceoryx2: the run's own type at the natural size (the type a
/// gateway forwards), or the message padded to a larger size.
trait OnWire<T>: Debug + Copy + ZeroCopySend + 'static {
    fn carrying(msg: T) -> Self;
    fn set(&mut self, msg: T);
    fn msg(&self) -> T;
}

macro_rules! natural_on_wire {
    ($($t:ty),*) => {$(
        impl OnWire<$t> for $t {
            fn carrying(msg: $t) -> Self {
                msg
            }
            fn set(&mut self, msg: $t) {
                *self = msg;
            }
            fn msg(&self) -> $t {
                *self
            }
        }
    )*};
}
natural_on_wire!(JointState, TensionCommand);

impl<T: Debug + Copy + ZeroCopySend + 'static, const PAD: usize> OnWire<T> for Padded<T, PAD> {
    fn carrying(msg: T) -> Self {
        Padded { msg, pad: [0; PAD] }
    }
    fn set(&mut self, msg: T) {
        self.msg = msg;
    }
    fn msg(&self) -> T {
        self.msg
    }
}

/// Calls `$f::<State, Command>($args)` with the (padded) message types of a payload size of
/// [`PAYLOAD_SIZES`].
macro_rules! with_padding {
    ($size:expr, $f:ident($($arg:expr),*)) => {{
        macro_rules! padded {
            ($bytes:literal) => {
                $f::<
                    Padded<JointState, { $bytes - size_of::<JointState>() }>,
                    Padded<TensionCommand, { $bytes - size_of::<TensionCommand>() }>,
                >($($arg),*)
            };
        }
        match $size {
            256 => padded!(256),
            1024 => padded!(1024),
            4096 => padded!(4096),
            16_384 => padded!(16_384),
            65_536 => padded!(65_536),
            _ => $f::<JointState, TensionCommand>($($arg),*),
        }
    }};
}

/// Counters a link keeps.
#[derive(Debug, Clone, Copy, Default)]
pub struct LinkStats {
    /// Messages sent without a notify (iceoryx2 waiter-flag strategies).
    pub notifies_skipped: u64,
    /// Blocks ended by the safety net with a sample waiting (iceoryx2 waiter-flag strategies).
    pub lost_wakeups: u64,
    /// How the link's reader waited (iceoryx2).
    pub wait: Option<WaitReport>,
}

/// The pinging side of a transport. `receive` returns `None` when nothing came within
/// `timeout` (or the link's own read time-out).
pub trait PingLink {
    /// Sends a ping.
    fn send(&mut self, state: &JointState) -> Result<(), BenchError>;
    /// The next answer, if one comes in time.
    fn receive(&mut self, timeout: Duration) -> Result<Option<TensionCommand>, BenchError>;
    /// The link's counters.
    fn stats(&self) -> LinkStats;
    /// The CPU clock this side is measured on: the pinging thread, or the whole process for a
    /// link with threads of its own (Zenoh's runtime).
    fn cpu_now(&self) -> CpuTime {
        CpuTime::thread()
    }
}

/// The answering side of a transport.
pub trait EchoLink {
    /// The next ping, if one comes in time.
    fn receive(&mut self, timeout: Duration) -> Result<Option<JointState>, BenchError>;
    /// Sends an answer.
    fn send(&mut self, command: &TensionCommand) -> Result<(), BenchError>;
    /// The link's counters.
    fn stats(&self) -> LinkStats;
}

struct IcePing<S: OnWire<JointState>, C: OnWire<TensionCommand>> {
    states: Outlet<S>,
    commands: Inlet<C>,
    value: S,
}

impl<S: OnWire<JointState>, C: OnWire<TensionCommand>> PingLink for IcePing<S, C> {
    fn send(&mut self, state: &JointState) -> Result<(), BenchError> {
        self.value.set(*state);
        Ok(self.states.send(self.value)?)
    }
    fn receive(&mut self, timeout: Duration) -> Result<Option<TensionCommand>, BenchError> {
        Ok(self.commands.receive_within(timeout)?.map(|p| p.msg()))
    }
    fn stats(&self) -> LinkStats {
        LinkStats {
            notifies_skipped: self.states.notifies_skipped(),
            lost_wakeups: self.commands.timed_out_with_sample(),
            wait: Some(self.commands.wait_report()),
        }
    }
}

struct IceEcho<S: OnWire<JointState>, C: OnWire<TensionCommand>> {
    states: Inlet<S>,
    commands: Outlet<C>,
    value: C,
}

impl<S: OnWire<JointState>, C: OnWire<TensionCommand>> EchoLink for IceEcho<S, C> {
    fn receive(&mut self, timeout: Duration) -> Result<Option<JointState>, BenchError> {
        Ok(self.states.receive_within(timeout)?.map(|p| p.msg()))
    }
    fn send(&mut self, command: &TensionCommand) -> Result<(), BenchError> {
        self.value.set(*command);
        Ok(self.commands.send(self.value)?)
    }
    fn stats(&self) -> LinkStats {
        LinkStats {
            notifies_skipped: self.commands.notifies_skipped(),
            lost_wakeups: self.states.timed_out_with_sample(),
            wait: Some(self.states.wait_report()),
        }
    }
}

/// A connected datagram socket of either kind with its fixed buffers.
enum Socket {
    Udp(UdpSocket),
    Unix(UnixDatagram),
}

impl Socket {
    fn send(&self, bytes: &[u8]) -> std::io::Result<usize> {
        match self {
            Self::Udp(s) => s.send(bytes),
            Self::Unix(s) => s.send(bytes),
        }
    }
    fn recv(&self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Self::Udp(s) => s.recv(buf),
            Self::Unix(s) => s.recv(buf),
        }
    }
    fn set_read_timeout(&self, t: Duration) -> std::io::Result<()> {
        match self {
            Self::Udp(s) => s.set_read_timeout(Some(t)),
            Self::Unix(s) => s.set_read_timeout(Some(t)),
        }
    }
}

/// Sends `msg`'s bytes padded with zeros to the buffer's length; receives into a buffer of the
/// other direction's length.
struct SocketLink {
    socket: Socket,
    out: Vec<u8>,
    input: Vec<u8>,
}

impl SocketLink {
    fn new(socket: Socket, out_len: usize, in_len: usize, timeout: Duration) -> Result<Self, BenchError> {
        // One read time-out for the whole variant: no system call per receive to set it.
        socket.set_read_timeout(timeout).map_err(BenchError::io("socket read time-out"))?;
        Ok(Self { socket, out: vec![0; out_len], input: vec![0; in_len] })
    }

    fn send_pod<T: bytemuck::Pod>(&mut self, msg: &T) -> Result<(), BenchError> {
        let bytes = bytemuck::bytes_of(msg);
        self.out[..bytes.len()].copy_from_slice(bytes);
        self.socket.send(&self.out).map_err(BenchError::io("socket send"))?;
        Ok(())
    }

    fn receive_pod<T: bytemuck::Pod>(&mut self) -> Result<Option<T>, BenchError> {
        match self.socket.recv(&mut self.input) {
            Ok(n) if n >= size_of::<T>() => {
                Ok(Some(bytemuck::pod_read_unaligned(&self.input[..size_of::<T>()])))
            }
            Ok(n) => Err(BenchError::Echo(format!("short datagram of {n} bytes"))),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(BenchError::Io { what: "socket receive".into(), source: e }),
        }
    }
}

impl PingLink for SocketLink {
    fn send(&mut self, state: &JointState) -> Result<(), BenchError> {
        self.send_pod(state)
    }
    fn receive(&mut self, _timeout: Duration) -> Result<Option<TensionCommand>, BenchError> {
        self.receive_pod()
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

impl EchoLink for SocketLink {
    fn receive(&mut self, _timeout: Duration) -> Result<Option<JointState>, BenchError> {
        self.receive_pod()
    }
    fn send(&mut self, command: &TensionCommand) -> Result<(), BenchError> {
        self.send_pod(command)
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

/// [`Transport::Futex`]: one slot per direction in one shared-memory object, each a sequence
/// word (its own cache line) and the message bytes after it. The writer copies the bytes, bumps
/// the word (Release) and wakes it; the reader sleeps while the word holds what it last saw,
/// then copies the bytes out (after an Acquire load). A ping-pong writes a direction again only
/// after the answer, so a slot is never written while it is read.
struct FutexLink {
    segment: SharedSegment,
    /// The slot this side writes (0: pings, 1: answers) and the one it reads.
    out_slot: usize,
    in_slot: usize,
    /// Bytes from one slot's start to the next's.
    stride: usize,
    /// The sequence last read from `in_slot`.
    seen: u32,
    out: Vec<u8>,
    input: Vec<u8>,
}

/// The sequence word's cache line before a slot's bytes.
const FUTEX_SLOT_HEADER: usize = 64;

impl FutexLink {
    /// This side of the variant's object: the pinging side writes slot 0, the echo slot 1.
    fn open(services: &RunServices, size: usize, pinging: bool) -> Result<Self, BenchError> {
        let (state, command) = message_sizes(size);
        let stride = FUTEX_SLOT_HEADER + state.max(command).next_multiple_of(FUTEX_SLOT_HEADER);
        let segment = futex_segment(services, "bench/futex", 2 * stride)?;
        let (out_len, in_len, out_slot) = if pinging { (state, command, 0) } else { (command, state, 1) };
        let in_slot = 1 - out_slot;
        let seen = segment.word(in_slot * stride / 4).load(Ordering::Acquire);
        Ok(Self { segment, out_slot, in_slot, stride, seen, out: vec![0; out_len], input: vec![0; in_len] })
    }

    fn word(&self, slot: usize) -> &AtomicU32 {
        self.segment.word(slot * self.stride / 4)
    }

    fn send_pod<T: bytemuck::Pod>(&mut self, msg: &T) -> Result<(), BenchError> {
        let bytes = bytemuck::bytes_of(msg);
        self.out[..bytes.len()].copy_from_slice(bytes);
        self.segment.write_at(self.out_slot * self.stride + FUTEX_SLOT_HEADER, &self.out);
        let word = self.word(self.out_slot);
        word.fetch_add(1, Ordering::Release);
        wake_all(word).map_err(|e| BenchError::Echo(format!("futex wake: {e}")))?;
        Ok(())
    }

    fn receive_pod<T: bytemuck::Pod>(&mut self, timeout: Duration) -> Result<Option<T>, BenchError> {
        let give_up = Instant::now() + timeout;
        loop {
            let now = self.word(self.in_slot).load(Ordering::Acquire);
            if now != self.seen {
                self.seen = now;
                let offset = self.in_slot * self.stride + FUTEX_SLOT_HEADER;
                self.segment.read_at(offset, &mut self.input);
                return Ok(Some(bytemuck::pod_read_unaligned(&self.input[..size_of::<T>()])));
            }
            let left = give_up.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match wait(self.word(self.in_slot), now, left) {
                Ok(Waited::Woken | Waited::TimedOut) => {}
                Ok(Waited::Interrupted) => return Ok(None),
                Err(e) => return Err(BenchError::Echo(format!("futex wait: {e}"))),
            }
        }
    }
}

impl PingLink for FutexLink {
    fn send(&mut self, state: &JointState) -> Result<(), BenchError> {
        self.send_pod(state)
    }
    fn receive(&mut self, timeout: Duration) -> Result<Option<TensionCommand>, BenchError> {
        self.receive_pod(timeout)
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

impl EchoLink for FutexLink {
    fn receive(&mut self, timeout: Duration) -> Result<Option<JointState>, BenchError> {
        self.receive_pod(timeout)
    }
    fn send(&mut self, command: &TensionCommand) -> Result<(), BenchError> {
        self.send_pod(command)
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}

/// Runs every variant of `plan`, calling `progress` after each; `stop` (Ctrl-C) ends early.
///
/// The pinging side runs on a thread of its own, which alone gets `ping_realtime`: the caller's
/// thread keeps its scheduling, so what it starts afterwards (`xneck bench latency`'s process
/// set and recorder, its CPU hog) does not inherit a SCHED_FIFO priority or a CPU.
pub fn run_plan(
    plan: &TransportPlan,
    stop: &StopFlag,
    progress: impl FnMut(&VariantResult) + Send,
) -> Result<Vec<VariantResult>, BenchError> {
    std::thread::scope(|scope| {
        let ping = std::thread::Builder::new()
            .name("bench-ping".into())
            .spawn_scoped(scope, || ping_side(plan, stop, progress))
            .map_err(BenchError::io("starting the pinging thread"))?;
        ping.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })
}

fn ping_side(
    plan: &TransportPlan,
    stop: &StopFlag,
    mut progress: impl FnMut(&VariantResult),
) -> Result<Vec<VariantResult>, BenchError> {
    plan.validate()?;
    std::fs::create_dir_all(&plan.socket_dir).map_err(BenchError::io("creating the socket directory"))?;
    let ping_realtime = xneck_runtime::realtime::apply(&plan.ping_realtime);
    let mut results = Vec::new();
    let mut n = 0;
    'all: for &size in &plan.sizes {
        for &transport in &plan.transports {
            for &mode in &plan.modes {
                if stop.is_set() {
                    break 'all;
                }
                n += 1;
                let result = run_variant(plan, transport, mode, size, n, &ping_realtime, stop)?;
                progress(&result);
                results.push(result);
            }
        }
    }
    let _ = std::fs::remove_dir(&plan.socket_dir);
    Ok(results)
}

/// The answering process of a variant; its [`EchoReport`] comes as JSON on its stdout.
#[derive(Debug)]
pub struct EchoProcess {
    child: std::process::Child,
}

impl EchoProcess {
    /// Starts `exe args… --spec <spec as JSON>`.
    pub fn start(exe: &Path, args: &[&str], spec: &EchoSpec) -> Result<Self, BenchError> {
        let json = serde_json::to_string(spec).map_err(|e| BenchError::Echo(e.to_string()))?;
        let child = off_the_loop(|| {
            Command::new(exe).args(args).args(["--spec", &json]).stdout(Stdio::piped()).spawn()
        })
        .map_err(BenchError::io("starting the echo process"))?;
        Ok(Self { child })
    }

    /// This executable's echo (`__bench-echo`).
    fn own(spec: &EchoSpec) -> Result<Self, BenchError> {
        let exe = std::env::current_exe().map_err(BenchError::io("locating this executable"))?;
        Self::start(&exe, &["__bench-echo"], spec)
    }

    /// Waits for the echo to end (it was sent the stop ping) and reads its report.
    fn finish(mut self) -> Result<EchoReport, BenchError> {
        let text = finish_child(&mut self.child, "the echo process", Duration::from_secs(5))?;
        serde_json::from_str(text.trim()).map_err(|e| BenchError::Echo(format!("report '{text}': {e}")))
    }

    fn kill(mut self) {
        kill_and_reap(&mut self.child);
    }
}

/// Runs `f` — starting or reaping a child process — on a helper thread on the normal scheduler,
/// and returns what it returns (an error if no thread could be started).
///
/// The pinging thread runs at SCHED_FIFO on the loop's CPU. A child started from it would begin
/// life at that priority, on that CPU. A child reaped from it can livelock the CPU: the kernel's
/// clean-up of the dead child's /proc entries loops until whoever still holds one (a `ps`, a
/// `perf`) lets go, and at SCHED_FIFO that loop never leaves the CPU to a normal thread (seen:
/// a bench stuck for minutes in `release_task` → `shrink_dcache_parent`).
fn off_the_loop<R: Send>(f: impl FnOnce() -> std::io::Result<R> + Send) -> std::io::Result<R> {
    std::thread::scope(|scope| {
        let helper = std::thread::Builder::new().name("bench-children".into()).spawn_scoped(scope, || {
            let _ = xneck_runtime::realtime::normal_scheduling();
            f()
        })?;
        helper.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    })
}

/// Kills `child` and reaps it ([`off_the_loop`]).
fn kill_and_reap(child: &mut std::process::Child) {
    let _ = off_the_loop(|| {
        let _ = child.kill();
        child.wait()
    });
}

/// Waits up to `within` for `child` to end (killing it after that) and returns its stdout; an
/// error unless it ended by itself with success.
fn finish_child(child: &mut std::process::Child, what: &str, within: Duration) -> Result<String, BenchError> {
    off_the_loop(|| Ok(wait_for_child(child, what, within)))
        .map_err(BenchError::io(format!("waiting for {what}")))?
}

fn wait_for_child(
    child: &mut std::process::Child,
    what: &str,
    within: Duration,
) -> Result<String, BenchError> {
    let give_up = Instant::now() + within;
    loop {
        match child.try_wait().map_err(BenchError::io(format!("waiting for {what}")))? {
            Some(_) => break,
            None if Instant::now() > give_up => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(BenchError::Echo(format!("{what} did not end within {} s", within.as_secs())));
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    let mut text = String::new();
    use std::io::Read as _;
    if let Some(mut out) = child.stdout.take() {
        out.read_to_string(&mut text).map_err(BenchError::io(format!("reading the report of {what}")))?;
    }
    let status = child.wait().map_err(BenchError::io(format!("waiting for {what}")))?;
    if !status.success() {
        return Err(BenchError::Echo(format!("{what} exited with {status}")));
    }
    Ok(text)
}

/// The executable `name` beside this one, if it was built.
fn beside_this(name: &str) -> Option<PathBuf> {
    let path = std::env::current_exe().ok()?.with_file_name(name);
    path.is_file().then_some(path)
}

/// The log filter of the bench's Zenoh processes: the user's `RUST_LOG`, else warnings and
/// errors (their start-up and link lines, and Zenoh's warning that gossip is off, which it is
/// on purpose, would interleave with the bench's progress).
fn quiet_log() -> String {
    std::env::var("RUST_LOG").unwrap_or_else(|_| "warn,zenoh=error".into())
}

/// The Zenoh peer-to-peer bench's executable (the gateway crate).
pub const ZENOH_BENCH: &str = "xneck-zenoh-bench";

impl VariantResult {
    /// A variant about to run: what it is, nothing measured yet.
    pub fn planned(transport: Transport, mode: Mode, size: usize, ping_realtime: RealtimeGranted) -> Self {
        Self {
            transport,
            mode,
            payload_size: size,
            message_bytes: message_sizes(size),
            skipped: None,
            exchanges: 0,
            lost: 0,
            measured_s: 0.0,
            round_trip: None,
            round_trip_uncorrected: None,
            coordinated_omission_corrected: matches!(mode, Mode::Periodic { .. }),
            forward: None,
            back: None,
            send_lateness: None,
            layout: Layout::default(),
            ping_realtime,
            echo: EchoReport::default(),
            ping_cpu: CpuTime::default(),
            ping_notifies_skipped: 0,
            ping_wait: None,
            gateways: Vec::new(),
            leftover_files: Vec::new(),
            series: Vec::new(),
        }
    }
}

/// Why a variant cannot run here, if it cannot.
fn skip_reason(transport: Transport, size: usize) -> Option<String> {
    let sizes = message_sizes(size);
    match transport {
        Transport::Udp if sizes.0.max(sizes.1) > UDP_MAX_PAYLOAD => {
            Some(format!("{} B exceeds UDP's datagram limit of {UDP_MAX_PAYLOAD} B", sizes.0))
        }
        Transport::Gateway if size != 0 => {
            Some("the gateway forwards the run's own message types only (payload size 0)".into())
        }
        Transport::Gateway if beside_this(GATEWAY).is_none() => {
            Some(format!("{GATEWAY} is not built beside this executable (cargo build -p xneck-gateway)"))
        }
        Transport::Zenoh if beside_this(ZENOH_BENCH).is_none() => {
            Some(format!("{ZENOH_BENCH} is not built beside this executable (cargo build -p xneck-gateway)"))
        }
        _ => None,
    }
}

fn run_variant(
    plan: &TransportPlan,
    transport: Transport,
    mode: Mode,
    size: usize,
    n: usize,
    ping_realtime: &RealtimeGranted,
    stop: &StopFlag,
) -> Result<VariantResult, BenchError> {
    let mut result = VariantResult::planned(transport, mode, size, ping_realtime.clone());
    result.layout = plan.layout();
    if let Some(reason) = skip_reason(transport, size) {
        result.skipped = Some(reason);
        return Ok(result);
    }
    let run_id = format!("bench-{}-{n}", std::process::id());
    // Both sides on one CPU: `auto` blocks as `futex` on both (the report's waits say so).
    let transport = match transport {
        Transport::Iceoryx2(strategy) if plan.ping_realtime.shares_cpu_with(&plan.echo_realtime) => {
            Transport::Iceoryx2(strategy.beside_its_writer())
        }
        other => other,
    };
    let mut spec = EchoSpec {
        transport,
        size,
        run_id: run_id.clone(),
        peer: String::new(),
        own: String::new(),
        domain: None,
        realtime: plan.echo_realtime,
    };
    match transport {
        Transport::Iceoryx2(strategy) => {
            let services = RunServices::new(&run_id).map_err(|e| BenchError::Option(e.to_string()))?;
            let outcome = with_padding!(size, ice_ping(&services, strategy, &spec, plan, &mut result, stop));
            // Both sides have ended (or been killed): the run's files must all be gone.
            result.leftover_files = finish_run(&services);
            outcome?;
        }
        Transport::Gateway => {
            let services = RunServices::new(&run_id).map_err(|e| BenchError::Option(e.to_string()))?;
            let far = services
                .clone()
                .in_domain(Some(ECHO_DOMAIN))
                .map_err(|e| BenchError::Option(e.to_string()))?;
            spec.domain = Some(ECHO_DOMAIN.into());
            let gateways = Gateways::start(plan, &run_id, n)?;
            let outcome = ice_ping::<JointState, TensionCommand>(
                &services,
                gateway_side_wait(&plan.ping_realtime),
                &spec,
                plan,
                &mut result,
                stop,
            );
            let reports = gateways.finish();
            result.leftover_files = finish_run(&services);
            result.leftover_files.extend(finish_run(&far));
            outcome?;
            result.gateways = reports?;
        }
        Transport::Zenoh => zenoh_variant(plan, &run_id, &mut result)?,
        Transport::Futex => {
            let services = RunServices::new(&run_id).map_err(|e| BenchError::Option(e.to_string()))?;
            let outcome = FutexLink::open(&services, size, true).and_then(|mut link| {
                let echo = EchoProcess::own(&spec)?;
                ping_over(&mut link, echo, plan, &mut result, stop)
            });
            result.leftover_files = finish_run(&services);
            outcome?;
        }
        Transport::Udp | Transport::Unix => {
            let (socket, own_path) = match transport {
                Transport::Udp => {
                    let s = UdpSocket::bind("127.0.0.1:0").map_err(BenchError::io("binding UDP"))?;
                    spec.peer = s.local_addr().map_err(BenchError::io("UDP address"))?.to_string();
                    (Socket::Udp(s), None)
                }
                _ => {
                    let own = plan.socket_dir.join(format!("p{n}.sock"));
                    let _ = std::fs::remove_file(&own);
                    let s = UnixDatagram::bind(&own).map_err(BenchError::io("binding the Unix socket"))?;
                    spec.peer = own.display().to_string();
                    spec.own = plan.socket_dir.join(format!("e{n}.sock")).display().to_string();
                    (Socket::Unix(s), Some(own))
                }
            };
            let outcome = socket_ping(socket, &spec, plan, &mut result, stop);
            if let Some(path) = own_path {
                let _ = std::fs::remove_file(path);
            }
            let _ = std::fs::remove_file(&spec.own);
            outcome?;
        }
    }
    Ok(result)
}

/// The real-time settings of the gateway beside a side of the ping-pong (its stream threads
/// and Zenoh's), as `experiments/split_controller.toml` places a host's gateway beside its
/// loop process: the side's CPU and memory locking, one SCHED_FIFO priority below it.
fn gateway_beside(side: &RealtimeOptions) -> RealtimeOptions {
    RealtimeOptions {
        cpu: side.cpu,
        lock_memory: side.lock_memory,
        fifo_priority: one_below(side.fifo_priority),
        max_wakeup_latency_us: None,
    }
}

fn one_below(priority: Option<u8>) -> Option<u8> {
    priority.map(|p| p.saturating_sub(1).max(1))
}

/// How a side of [`Transport::Gateway`] waits for what its gateway writes: as a split run's loop
/// process waits for its host's gateway (`auto`, which blocks as `futex` beside a writer pinned
/// to its CPU).
fn gateway_side_wait(side: &RealtimeOptions) -> WaitStrategy {
    let auto = WaitStrategy::default();
    if side.shares_cpu_with(&gateway_beside(side)) { auto.beside_its_writer() } else { auto }
}

/// The two gateways of [`Transport::Gateway`]: this side's (default domain) listens on a free
/// loopback port, the echo's ([`ECHO_DOMAIN`]) connects to it.
struct Gateways {
    children: Vec<std::process::Child>,
    files: Vec<PathBuf>,
}

impl Gateways {
    fn start(plan: &TransportPlan, run_id: &str, n: usize) -> Result<Self, BenchError> {
        let exe = beside_this(GATEWAY).ok_or_else(|| BenchError::Echo(format!("{GATEWAY} is missing")))?;
        let endpoint = free_loopback_endpoint().map_err(BenchError::io("finding a free loopback port"))?;
        let (near_realtime, far_realtime) =
            (gateway_beside(&plan.ping_realtime), gateway_beside(&plan.echo_realtime));
        let near = GatewayConfig {
            run_id: run_id.into(),
            export: vec![Stream::JointState],
            import: vec![Stream::TensionCommand],
            listen: vec![endpoint.clone()],
            linger_after_stop_ms: 0,
            realtime: near_realtime,
            zenoh_realtime: near_realtime,
            ..GatewayConfig::default()
        };
        let far = GatewayConfig {
            ipc_domain: Some(ECHO_DOMAIN.into()),
            export: vec![Stream::TensionCommand],
            import: vec![Stream::JointState],
            listen: Vec::new(),
            connect: vec![endpoint],
            realtime: far_realtime,
            // Below every other gateway thread, as rt-pc's Zenoh threads in the split experiment:
            // the worker the echo preempts inside its callback finishes after the answer crossed.
            zenoh_realtime: RealtimeOptions {
                fifo_priority: one_below(near_realtime.fifo_priority),
                ..far_realtime
            },
            ..near.clone()
        };
        let mut gateways = Self { children: Vec::new(), files: Vec::new() };
        for (side, config) in [("near", near), ("far", far)] {
            let file = plan.socket_dir.join(format!("gateway-{side}-{n}.toml"));
            let text = toml::to_string(&config).map_err(|e| BenchError::Echo(e.to_string()))?;
            std::fs::write(&file, text).map_err(BenchError::io("writing a gateway's settings"))?;
            gateways.files.push(file.clone());
            let child = off_the_loop(|| {
                Command::new(&exe)
                    .arg("--config")
                    .arg(&file)
                    .env("RUST_LOG", quiet_log())
                    .stdout(Stdio::piped())
                    .spawn()
            })
            .map_err(BenchError::io("starting a gateway"))?;
            gateways.children.push(child);
        }
        Ok(gateways)
    }

    /// Stops both (SIGTERM) and returns their reports.
    fn finish(mut self) -> Result<Vec<GatewayReport>, BenchError> {
        for child in &self.children {
            let pid = nix::unistd::Pid::from_raw(child.id() as i32);
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        }
        let mut reports = Vec::new();
        for child in &mut self.children {
            let text = finish_child(child, "a gateway", Duration::from_secs(10))?;
            reports.push(
                serde_json::from_str(text.trim())
                    .map_err(|e| BenchError::Echo(format!("gateway report '{text}': {e}")))?,
            );
        }
        Ok(reports)
    }
}

impl Drop for Gateways {
    fn drop(&mut self) {
        for child in &mut self.children {
            kill_and_reap(child);
        }
        for file in &self.files {
            let _ = std::fs::remove_file(file);
        }
    }
}

/// [`Transport::Zenoh`]: the pinging side runs in [`ZENOH_BENCH`] (it links Zenoh), which
/// measures this variant alone and prints its [`VariantResult`].
fn zenoh_variant(plan: &TransportPlan, run_id: &str, result: &mut VariantResult) -> Result<(), BenchError> {
    let exe =
        beside_this(ZENOH_BENCH).ok_or_else(|| BenchError::Echo(format!("{ZENOH_BENCH} is missing")))?;
    let single = TransportPlan {
        transports: vec![result.transport],
        modes: vec![result.mode],
        sizes: vec![result.payload_size],
        ..plan.clone()
    };
    let json = serde_json::to_string(&single).map_err(|e| BenchError::Echo(e.to_string()))?;
    let mut child = off_the_loop(|| {
        Command::new(exe)
            .args(["ping", "--run-id", run_id, "--plan", &json])
            .env("RUST_LOG", quiet_log())
            .stdout(Stdio::piped())
            .spawn()
    })
    .map_err(BenchError::io("starting the Zenoh bench"))?;
    let within = plan.warmup + plan.duration + Duration::from_secs(30);
    let text = finish_child(&mut child, ZENOH_BENCH, within)?;
    *result = serde_json::from_str(text.trim())
        .map_err(|e| BenchError::Echo(format!("{ZENOH_BENCH} report '{text}': {e}")))?;
    // Its own result knows the plan's settings, not this plan's name for them.
    result.layout = plan.layout();
    Ok(())
}

fn ice_ping<S: OnWire<JointState>, C: OnWire<TensionCommand>>(
    services: &RunServices,
    strategy: WaitStrategy,
    spec: &EchoSpec,
    plan: &TransportPlan,
    result: &mut VariantResult,
    stop: &StopFlag,
) -> Result<(), BenchError> {
    let node = bench_node(services, "bench-ping", spec.transport)?;
    // Inlet first (the plant's convention): the echo's answers have a reader when it starts.
    let commands = node.inlet::<C>(&services.tension_command(), CONTROL_BUFFER, strategy)?;
    let states = node.outlet::<S>(&services.joint_state())?;
    let echo = EchoProcess::own(spec)?;
    let give_up = Instant::now() + CONNECT_TIMEOUT;
    while commands.writers() == 0 || states.readers() == 0 {
        if Instant::now() > give_up || stop.is_set() {
            echo.kill();
            return Err(BenchError::Echo(format!("did not connect within {} s", CONNECT_TIMEOUT.as_secs())));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let value = S::carrying(JointState::zeroed());
    ping_over(&mut IcePing { states, commands, value }, echo, plan, result, stop)
}

fn socket_ping(
    socket: Socket,
    spec: &EchoSpec,
    plan: &TransportPlan,
    result: &mut VariantResult,
    stop: &StopFlag,
) -> Result<(), BenchError> {
    let sizes = result.message_bytes;
    let echo = EchoProcess::own(spec)?;
    // The echo's hello tells its address; from then on the socket talks to it only.
    socket.set_read_timeout(CONNECT_TIMEOUT).map_err(BenchError::io("socket read time-out"))?;
    let mut hello = vec![0; sizes.1];
    let connected = match &socket {
        Socket::Udp(s) => s.recv_from(&mut hello).and_then(|(_, from)| s.connect(from)),
        Socket::Unix(s) => s.recv_from(&mut hello).and_then(|(_, from)| match from.as_pathname() {
            Some(path) => s.connect(path),
            None => Err(std::io::Error::other("the echo's socket has no path")),
        }),
    };
    if let Err(e) = connected {
        echo.kill();
        return Err(BenchError::Echo(format!("no hello from the echo process: {e}")));
    }
    let mut link = SocketLink::new(socket, sizes.0, sizes.1, ANSWER_TIMEOUT)?;
    ping_over(&mut link, echo, plan, result, stop)
}

/// The pinging side of a variant once `link` is set up and `echo` started: probe pings until
/// one is answered (a path through gateways carries nothing until every hop is up), the
/// warm-up and measured pings, the stop ping, then the echo's report and the link's counters
/// into `result`. The echo is killed on any error.
pub fn ping_over(
    link: &mut impl PingLink,
    echo: EchoProcess,
    plan: &TransportPlan,
    result: &mut VariantResult,
    stop: &StopFlag,
) -> Result<(), BenchError> {
    let mut recording = Recording::new(result.mode, plan.duration);
    let measured = first_answer(link, stop).and_then(|()| ping_loop(link, plan, &mut recording, stop));
    let stats = link.stats();
    let stopped = link.send(&stop_ping());
    if let Err(e) = measured.and(stopped) {
        echo.kill();
        return Err(e);
    }
    result.echo = echo.finish()?;
    result.ping_notifies_skipped = stats.notifies_skipped;
    result.ping_wait = stats.wait;
    result.echo.lost_wakeups += stats.lost_wakeups;
    recording.finish(result);
    Ok(())
}

/// Sends probe pings until one is answered, for at most [`CONNECT_TIMEOUT`].
fn first_answer(link: &mut impl PingLink, stop: &StopFlag) -> Result<(), BenchError> {
    let give_up = Instant::now() + CONNECT_TIMEOUT;
    let probe = JointState { seq: PROBE_SEQ, ..JointState::zeroed() };
    while Instant::now() < give_up && !stop.is_set() {
        link.send(&probe)?;
        while let Some(answer) = link.receive(Duration::from_millis(100))? {
            if answer.state_seq == PROBE_SEQ {
                return Ok(());
            }
        }
    }
    Err(BenchError::Echo(format!("no answer to a probe ping within {} s", CONNECT_TIMEOUT.as_secs())))
}

fn stop_ping() -> JointState {
    JointState { seq: STOP_SEQ, ..JointState::zeroed() }
}

/// The histograms and series of one variant, allocated before its first ping.
struct Recording {
    mode: Mode,
    duration: Duration,
    round_trip: Histogram<u64>,
    uncorrected: Histogram<u64>,
    forward: Histogram<u64>,
    back: Histogram<u64>,
    lateness: Histogram<u64>,
    series: Vec<(f64, f64)>,
    exchanges: u64,
    lost: u64,
    measured_ns: u64,
    cpu: CpuTime,
}

impl Recording {
    fn new(mode: Mode, duration: Duration) -> Self {
        let expected = match mode {
            Mode::Periodic { rate_hz } => (duration.as_secs_f64() * rate_hz) as usize + 1,
            Mode::BackToBack => SERIES_CAPACITY,
        };
        Self {
            mode,
            duration,
            round_trip: histogram(),
            uncorrected: histogram(),
            forward: histogram(),
            back: histogram(),
            lateness: histogram(),
            series: Vec::with_capacity(expected.min(SERIES_CAPACITY)),
            exchanges: 0,
            lost: 0,
            measured_ns: 0,
            cpu: CpuTime::default(),
        }
    }

    fn finish(self, result: &mut VariantResult) {
        let periodic = matches!(self.mode, Mode::Periodic { .. });
        result.exchanges = self.exchanges;
        result.lost = self.lost;
        result.measured_s = self.measured_ns as f64 * 1e-9;
        result.round_trip = Distribution::of(&self.round_trip);
        result.round_trip_uncorrected = periodic.then(|| Distribution::of(&self.uncorrected)).flatten();
        result.forward = Distribution::of(&self.forward);
        result.back = Distribution::of(&self.back);
        result.send_lateness = periodic.then(|| Distribution::of(&self.lateness)).flatten();
        result.ping_cpu = self.cpu;
        result.series = self.series;
    }
}

/// Warm-up, then the measured pings. No allocation, lock or log inside the loop.
fn ping_loop(
    link: &mut impl PingLink,
    plan: &TransportPlan,
    rec: &mut Recording,
    stop: &StopFlag,
) -> Result<(), BenchError> {
    let period_ns = match rec.mode {
        Mode::Periodic { rate_hz } => Some((1e9 / rate_hz).round() as u64),
        Mode::BackToBack => None,
    };
    let mut state = JointState::new(0, 0.0, &[0.0; 2], &[0.0; 2], [0.0; 2]);
    let start = monotonic_ns() + 1_000_000;
    let measure_from = start + plan.warmup.as_nanos() as u64;
    let end = measure_from + rec.duration.as_nanos() as u64;
    let mut cpu_start = None;
    let mut seq = 0u64;
    loop {
        if stop.is_set() {
            break;
        }
        let deadline = match period_ns {
            Some(p) => {
                let d = start + seq * p;
                if d >= end {
                    break;
                }
                // Timer only: the pinging side does not spin (its lateness is measured).
                sleep_until_ns(d, Duration::ZERO);
                d
            }
            None => 0,
        };
        let t0 = monotonic_ns();
        if period_ns.is_none() && t0 >= end {
            break;
        }
        // Periodic: a ping belongs to the measurement by its deadline (a late pinging side does
        // not add pings); back to back by its send time.
        let measuring = if period_ns.is_some() { deadline >= measure_from } else { t0 >= measure_from };
        if measuring && cpu_start.is_none() {
            cpu_start = Some((link.cpu_now(), t0));
        }
        state.seq = seq;
        state.publish_stamp_ns = t0;
        state.flags = if measuring { MEASURING } else { 0 };
        link.send(&state)?;
        let answer = loop {
            match link.receive(ANSWER_TIMEOUT)? {
                Some(c) if c.state_seq == seq => break Some(c),
                Some(_) => continue, // a late answer to an earlier (lost) ping
                None => break None,
            }
        };
        let t2 = monotonic_ns();
        seq += 1;
        if !measuring {
            continue;
        }
        let Some(answer) = answer else {
            rec.lost += 1;
            continue;
        };
        rec.exchanges += 1;
        let rt = t2.saturating_sub(t0).max(1);
        rec.uncorrected.saturating_record(rt);
        match period_ns {
            Some(p) => {
                let _ = rec.round_trip.record_correct(rt, p);
                rec.lateness.saturating_record(t0.saturating_sub(deadline).max(1));
            }
            None => rec.round_trip.saturating_record(rt),
        }
        let t1 = answer.publish_stamp_ns.clamp(t0, t2);
        rec.forward.saturating_record((t1 - t0).max(1));
        rec.back.saturating_record((t2 - t1).max(1));
        if rec.series.len() < rec.series.capacity() {
            let since = t0 - cpu_start.map_or(t0, |(_, s)| s);
            rec.series.push((since as f64 * 1e-3, rt as f64 * 1e-3));
        }
    }
    if let Some((cpu, t)) = cpu_start {
        rec.cpu = link.cpu_now().since(cpu);
        rec.measured_ns = monotonic_ns() - t;
    }
    Ok(())
}

/// The echo process (`__bench-echo`): answers pings until the stop ping; prints an
/// [`EchoReport`] as JSON.
pub fn echo_main(spec_json: &str) -> Result<(), BenchError> {
    serve_echo(spec_json, |spec, stop| match spec.transport {
        Transport::Iceoryx2(_) | Transport::Gateway => {
            let strategy = match spec.transport {
                Transport::Iceoryx2(strategy) => strategy,
                _ => gateway_side_wait(&spec.realtime),
            };
            let option = |e: &dyn std::fmt::Display| BenchError::Option(e.to_string());
            let services = RunServices::new(&spec.run_id)
                .map_err(|e| option(&e))?
                .in_domain(spec.domain.as_deref())
                .map_err(|e| option(&e))?;
            with_padding!(spec.size, ice_echo(&services, spec.transport, strategy, stop))
        }
        Transport::Udp | Transport::Unix => {
            let sizes = message_sizes(spec.size);
            let socket = match spec.transport {
                Transport::Udp => {
                    let s = UdpSocket::bind("127.0.0.1:0").map_err(BenchError::io("binding UDP"))?;
                    s.connect(&spec.peer).map_err(BenchError::io("connecting UDP"))?;
                    Socket::Udp(s)
                }
                _ => {
                    let _ = std::fs::remove_file(&spec.own);
                    let s =
                        UnixDatagram::bind(&spec.own).map_err(BenchError::io("binding the Unix socket"))?;
                    s.connect(&spec.peer).map_err(BenchError::io("connecting the Unix socket"))?;
                    Socket::Unix(s)
                }
            };
            let mut link = SocketLink::new(socket, sizes.1, sizes.0, Duration::from_millis(100))?;
            EchoLink::send(&mut link, &TensionCommand { seq: HELLO_SEQ, ..TensionCommand::zeroed() })?;
            let report = echo_loop(&mut link, stop)?;
            if !spec.own.is_empty() {
                let _ = std::fs::remove_file(&spec.own);
            }
            Ok(report)
        }
        Transport::Futex => {
            let services = RunServices::new(&spec.run_id).map_err(|e| BenchError::Option(e.to_string()))?;
            echo_loop(&mut FutexLink::open(&services, spec.size, false)?, stop)
        }
        Transport::Zenoh => Err(BenchError::Option(format!("the Zenoh echo is {ZENOH_BENCH}'s"))),
    })
}

/// The frame of an answering process: parses its [`EchoSpec`], drops the scheduling inherited
/// from the pinging side and applies its own, answers through `answer`, then prints the
/// [`EchoReport`] as one JSON line.
pub fn serve_echo(
    spec_json: &str,
    answer: impl FnOnce(&EchoSpec, &StopFlag) -> Result<EchoReport, BenchError>,
) -> Result<(), BenchError> {
    let spec: EchoSpec =
        serde_json::from_str(spec_json).map_err(|e| BenchError::Option(format!("echo spec: {e}")))?;
    let stop = StopFlag::on_termination_signals()?;
    // Spawned by the pinging thread: its SCHED_FIFO and CPU are not this side's settings.
    let granted = xneck_runtime::realtime::apply_own(&spec.realtime);
    let answered = answer(&spec, &stop);
    // Before the log writer's shutdown handshake, which spins until the writer thread answers.
    let _ = xneck_runtime::realtime::normal_scheduling();
    let mut report = answered?;
    report.realtime = granted;
    println!("{}", serde_json::to_string(&report).map_err(|e| BenchError::Report(e.to_string()))?);
    Ok(())
}

/// A node of the bench: streams one sample deep (shared memory for large payloads), except on
/// the gateway path, whose streams are the run's (the gateway opens them as a run's process).
fn bench_node(services: &RunServices, name: &str, transport: Transport) -> Result<RunNode, BenchError> {
    let node = RunNode::new(services, name)?;
    Ok(if transport == Transport::Gateway { node } else { node.with_stream_depth(CONTROL_BUFFER) })
}

fn ice_echo<S: OnWire<JointState>, C: OnWire<TensionCommand>>(
    services: &RunServices,
    transport: Transport,
    strategy: WaitStrategy,
    stop: &StopFlag,
) -> Result<EchoReport, BenchError> {
    let node = bench_node(services, "bench-echo", transport)?;
    let states = node.inlet::<S>(&services.joint_state(), CONTROL_BUFFER, strategy)?;
    let commands = node.outlet::<C>(&services.tension_command())?;
    let value = C::carrying(TensionCommand::zeroed());
    echo_loop(&mut IceEcho { states, commands, value }, stop)
}

/// Answers every ping at once. No allocation, lock or log per ping (in this loop: a Zenoh
/// link allocates inside Zenoh).
pub fn echo_loop(link: &mut impl EchoLink, stop: &StopFlag) -> Result<EchoReport, BenchError> {
    let mut report = EchoReport::default();
    let mut cpu_start = None;
    let mut idle_since: Option<Instant> = None;
    let mut command = TensionCommand::zeroed();
    while !stop.is_set() {
        let Some(state) = link.receive(Duration::from_millis(100))? else {
            let since = *idle_since.get_or_insert_with(Instant::now);
            if since.elapsed() > ECHO_IDLE {
                return Err(BenchError::Echo(format!("no ping for {} s", ECHO_IDLE.as_secs())));
            }
            continue;
        };
        idle_since = None;
        if ends_echo(&state) {
            break;
        }
        if is_measured(&state) && cpu_start.is_none() {
            cpu_start = Some(CpuTime::process());
        }
        answer_into(&mut command, &state, report.echoed);
        link.send(&command)?;
        report.echoed += 1;
    }
    if let Some(cpu) = cpu_start {
        report.cpu = CpuTime::process().since(cpu);
    }
    let stats = link.stats();
    report.notifies_skipped = stats.notifies_skipped;
    report.lost_wakeups = stats.lost_wakeups;
    report.wait = stats.wait;
    Ok(report)
}

/// Whether `state` is the ping that ends the echo.
pub fn ends_echo(state: &JointState) -> bool {
    state.seq == STOP_SEQ
}

/// Whether `state` is a measured ping (not a warm-up one).
pub fn is_measured(state: &JointState) -> bool {
    state.flags & MEASURING != 0
}

/// Makes `command` the echo's `echoed`-th answer, to `state`.
pub fn answer_into(command: &mut TensionCommand, state: &JointState, echoed: u64) {
    command.seq = echoed;
    command.state_seq = state.seq;
    command.state_stamp_ns = state.publish_stamp_ns;
    command.publish_stamp_ns = monotonic_ns();
}

/// The directory for a benchmark's Unix sockets: short (socket paths are limited to 107 bytes).
pub fn default_socket_dir() -> PathBuf {
    Path::new("/tmp").join(format!("xneck-bench-{}", std::process::id()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scheduling policy (`/proc/<stat>`'s 41st field: 0 normal, 1 FIFO) of the stat file's
    /// thread or process.
    fn policy_in(stat: &str) -> u32 {
        let after_name = &stat[stat.rfind(')').unwrap() + 2..];
        after_name.split(' ').nth(38).unwrap().parse().unwrap()
    }

    #[test]
    fn children_are_started_and_reaped_on_the_normal_scheduler_from_a_fifo_thread() {
        std::thread::spawn(|| {
            let fifo = RealtimeOptions { fifo_priority: Some(10), ..RealtimeOptions::default() };
            let granted = xneck_runtime::realtime::apply(&fifo);
            let own = policy_in(&std::fs::read_to_string("/proc/thread-self/stat").unwrap());
            if granted.fifo_priority.is_some() {
                assert_eq!(own, 1, "the calling thread is at SCHED_FIFO");
            }
            let helper = off_the_loop(|| std::fs::read_to_string("/proc/thread-self/stat")).unwrap();
            assert_eq!(policy_in(&helper), 0, "the helper thread is on the normal scheduler");
            let child = off_the_loop(|| Command::new("cat").arg("/proc/self/stat").output()).unwrap();
            assert!(child.status.success());
            assert_eq!(policy_in(&String::from_utf8_lossy(&child.stdout)), 0, "a child starts on it too");
            assert_eq!(policy_in(&std::fs::read_to_string("/proc/thread-self/stat").unwrap()), own);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn transport_names_round_trip() {
        for t in Transport::all() {
            assert_eq!(Transport::from_name(&t.name()).unwrap(), t);
        }
        assert!(Transport::from_name("iceoryx2/nope").is_err());
        assert_eq!(Transport::all().len(), 12);
    }

    #[test]
    fn padded_sizes_have_no_hidden_bytes() {
        assert_eq!(size_of::<Padded<JointState, { 1024 - size_of::<JointState>() }>>(), 1024);
        assert_eq!(size_of::<Padded<TensionCommand, { 65_536 - size_of::<TensionCommand>() }>>(), 65_536);
        assert_eq!(message_sizes(0), (184, 72));
        assert_eq!(message_sizes(256), (256, 256));
    }
}
