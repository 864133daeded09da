//! The Zenoh peer-to-peer rows of `xneck bench transport` (`xneck-zenoh-bench`): the bench's
//! own ping and echo loops (`xneck_pingpong::transport`) over one Zenoh publisher and
//! subscriber per direction on loopback TCP — no iceoryx2, no gateway. The publishers have the
//! gateway's loop-stream settings (express, real-time priority, dropped on congestion); a
//! receiver blocks in Zenoh's FIFO channel. Unlike the bench's other links this one allocates
//! per message, inside Zenoh (its sample buffers).

use crate::GatewayConfig;
use crate::gateway::zenoh_config;
use std::time::Duration;
use xneck_pingpong::transport::{EchoLink, LinkStats, PingLink};
use xneck_pingpong::{BenchError, CpuTime};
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

/// One side of the ping-pong: a peer session that publishes fixed-size messages on one key
/// and receives on the other.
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
    /// Opens a peer session on `endpoints` (`listen` or `connect`, as the gateway's settings
    /// say them: no scouting), publishing `out_len`-byte messages on `out_key` and receiving on
    /// `in_key`.
    pub fn open(
        listen: Vec<String>,
        connect: Vec<String>,
        out_key: String,
        in_key: String,
        out_len: usize,
    ) -> Result<Self, BenchError> {
        let settings = GatewayConfig { listen, connect, ..GatewayConfig::default() };
        let config = zenoh_config(&settings).map_err(|e| BenchError::Link(e.to_string()))?;
        let session = zenoh::open(config).wait().map_err(link_error("opening the session"))?;
        let publisher = session
            .declare_publisher(out_key)
            .allowed_destination(Locality::Remote)
            .express(true)
            .priority(Priority::RealTime)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(link_error("declaring the publisher"))?;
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

impl EchoLink for ZenohLink {
    fn receive(&mut self, timeout: Duration) -> Result<Option<JointState>, BenchError> {
        self.take(timeout)
    }
    fn send(&mut self, command: &TensionCommand) -> Result<(), BenchError> {
        self.put(command)
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
}
