//! The bare Zenoh row of `xneck bench transport` (`zenoh/peer`, binary `xneck-zenoh-bench`),
//! measured the way Zenoh's own `z_ping`/`z_pong` measure a round trip: the pinging side puts
//! and blocks in a subscriber's FIFO channel for the answer; the answering side puts its answer
//! from inside Zenoh's subscriber callback (no thread of its own). One publisher and subscriber
//! per direction on loopback TCP — no iceoryx2, no gateway — with the gateway's settings: its
//! Zenoh configuration (transport included), its publishers' quality of service and its layout
//! of Zenoh's threads. Unlike the bench's other links this one allocates per message, inside
//! Zenoh (its sample buffers).

use crate::GatewayConfig;
use crate::gateway::zenoh_config;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;
use xneck_pingpong::transport::{EchoReport, LinkStats, PingLink, answer_into, ends_echo, is_measured};
use xneck_pingpong::{BenchError, CpuTime};
use xneck_runtime::ipc::StopFlag;
use xneck_runtime::messages::{JointState, TensionCommand};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::{Locality, Sample};

/// The key of the pings of bench run `run_id`.
pub fn ping_key(run_id: &str) -> String {
    format!("xneck/{run_id}/bench/ping")
}

/// The key of the answers of bench run `run_id`.
pub fn answer_key(run_id: &str) -> String {
    format!("xneck/{run_id}/bench/answer")
}

fn link_error(what: &str) -> impl FnOnce(zenoh::Error) -> BenchError + '_ {
    move |e| BenchError::Link(format!("zenoh, {what}: {e}"))
}

fn open_session(listen: Vec<String>, connect: Vec<String>) -> Result<zenoh::Session, BenchError> {
    let settings = GatewayConfig { listen, connect, ..GatewayConfig::default() };
    let config = zenoh_config(&settings).map_err(|e| BenchError::Link(e.to_string()))?;
    zenoh::open(config).wait().map_err(link_error("opening the session"))
}

/// A publisher with the gateway's loop-stream settings.
fn declare_publisher(session: &zenoh::Session, key: String) -> Result<Publisher<'static>, BenchError> {
    session
        .declare_publisher(key)
        .allowed_destination(Locality::Remote)
        .express(true)
        .priority(Priority::RealTime)
        .congestion_control(CongestionControl::Drop)
        .wait()
        .map_err(link_error("declaring the publisher"))
}

/// The pinging side: a peer session that publishes fixed-size messages on one key and receives
/// on the other.
pub struct ZenohLink {
    session: zenoh::Session,
    publisher: Publisher<'static>,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    out: Vec<u8>,
}

impl std::fmt::Debug for ZenohLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ZenohLink").field("out_len", &self.out.len()).finish_non_exhaustive()
    }
}

impl ZenohLink {
    /// Opens a peer session on `listen` or `connect` (as the gateway's settings say them: no
    /// scouting), publishing `out_len`-byte messages on `out_key` and receiving on `in_key`.
    pub fn open(
        listen: Vec<String>,
        connect: Vec<String>,
        out_key: String,
        in_key: String,
        out_len: usize,
    ) -> Result<Self, BenchError> {
        let session = open_session(listen, connect)?;
        let publisher = declare_publisher(&session, out_key)?;
        let subscriber = session
            .declare_subscriber(in_key)
            .allowed_origin(Locality::Remote)
            .wait()
            .map_err(link_error("declaring the subscriber"))?;
        Ok(Self { session, publisher, subscriber, out: vec![0; out_len] })
    }

    /// Closes the session.
    pub fn close(self) -> Result<(), BenchError> {
        let Self { session, publisher, subscriber, .. } = self;
        drop((publisher, subscriber));
        session.close().wait().map_err(link_error("closing the session"))
    }

    fn put<T: bytemuck::Pod>(&mut self, msg: &T) -> Result<(), BenchError> {
        let bytes = bytemuck::bytes_of(msg);
        self.out[..bytes.len()].copy_from_slice(bytes);
        self.publisher.put(self.out.as_slice()).wait().map_err(link_error("put"))
    }

    fn take<T: bytemuck::Pod>(&mut self, timeout: Duration) -> Result<Option<T>, BenchError> {
        let Some(sample) = self.subscriber.recv_timeout(timeout).map_err(link_error("receive"))? else {
            return Ok(None);
        };
        let payload = sample.payload().to_bytes();
        match payload.get(..size_of::<T>()) {
            Some(bytes) => Ok(Some(bytemuck::pod_read_unaligned(bytes))),
            None => Err(BenchError::Link(format!("short message of {} bytes", payload.len()))),
        }
    }
}

impl PingLink for ZenohLink {
    fn send(&mut self, state: &JointState) -> Result<(), BenchError> {
        self.put(state)
    }
    fn receive(&mut self, timeout: Duration) -> Result<Option<TensionCommand>, BenchError> {
        self.take(timeout)
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
    fn cpu_now(&self) -> CpuTime {
        CpuTime::process()
    }
}

/// The answering side (`z_pong`'s pattern): connects to `peer` and answers every ping on
/// `in_key` with an `out_len`-byte answer on `out_key`, put from Zenoh's subscriber callback,
/// until the stop ping or `stop`.
pub fn pong(
    peer: String,
    in_key: String,
    out_key: String,
    out_len: usize,
    stop: &StopFlag,
) -> Result<EchoReport, BenchError> {
    let session = open_session(Vec::new(), vec![peer])?;
    let publisher = declare_publisher(&session, out_key)?;
    let answered = std::sync::Arc::new(Answered::default());
    let callback = answered.clone();
    let subscriber = session
        .declare_subscriber(in_key)
        .allowed_origin(Locality::Remote)
        .callback(move |sample| {
            let payload = sample.payload().to_bytes();
            let Some(bytes) = payload.get(..size_of::<JointState>()) else { return };
            let state: JointState = bytemuck::pod_read_unaligned(bytes);
            if ends_echo(&state) {
                callback.ended.store(true, Ordering::Release);
                return;
            }
            if is_measured(&state) {
                callback.cpu_start.get_or_init(CpuTime::process);
            }
            let mut command: TensionCommand = bytemuck::Zeroable::zeroed();
            answer_into(&mut command, &state, callback.echoed.fetch_add(1, Ordering::Relaxed));
            let mut out = vec![0; out_len];
            let command = bytemuck::bytes_of(&command);
            out[..command.len()].copy_from_slice(command);
            if publisher.put(out).wait().is_err() {
                callback.failed.store(true, Ordering::Release);
            }
        })
        .wait()
        .map_err(link_error("declaring the subscriber"))?;
    while !stop.is_set()
        && !answered.ended.load(Ordering::Acquire)
        && !answered.failed.load(Ordering::Acquire)
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    let cpu = answered.cpu_start.get().map(|start| CpuTime::process().since(*start)).unwrap_or_default();
    drop(subscriber);
    session.close().wait().map_err(link_error("closing the session"))?;
    if answered.failed.load(Ordering::Acquire) {
        return Err(BenchError::Link("zenoh, put: an answer was refused".into()));
    }
    Ok(EchoReport { echoed: answered.echoed.load(Ordering::Relaxed), cpu, ..EchoReport::default() })
}

/// What the answering callback shares with its thread.
#[derive(Debug, Default)]
struct Answered {
    echoed: AtomicU64,
    ended: AtomicBool,
    failed: AtomicBool,
    cpu_start: OnceLock<CpuTime>,
}
