//! The forwarding itself: a Zenoh session, a publisher per exported stream and a subscriber per
//! imported one; a thread per stream on the iceoryx2 side.
//!
//! Exported stream: its thread reads the host's iceoryx2 service (a subscriber like any other
//! reader) and puts every sample to Zenoh; on the low-latency transport that put writes the link
//! itself, on this thread. Imported stream: Zenoh's own thread runs the subscriber's callback,
//! which checks the header and publishes the message on the host's iceoryx2 service itself
//! (a thread-safe iceoryx2 writer, `ipc_threadsafe`), once the stream's thread has opened that
//! writer after the link; samples that come earlier wait in a bounded queue. Zenoh's threads
//! (its tokio runtime) exist only in this process: the plant, controller and shaper see iceoryx2
//! services and nothing else.

use crate::GatewayError;
use crate::config::{Class, GatewayConfig, Stream};
use crate::wire::{self, Gaps, Refusal};
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::prelude::ipc_threadsafe;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use xneck_runtime::gateway::{Direction, Dropped, GatewayReport, Refused, StreamReport, ZenohTransport};
use xneck_runtime::ipc::{Outlet, RunNode, StopFlag, WaitStrategy};
use xneck_runtime::messages::{
    FlexibleLoadState, JointState, Reference, RunCommand, RunControl, TensionCommand, ToolPoseCommand,
};
use xneck_runtime::realtime::{RealtimeGranted, RealtimeOptions};
use xneck_runtime::services::RunServices;
use zenoh::Wait;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Locality;

/// How often a waiting stream thread and the main thread look at the stop conditions.
const STOP_POLL: Duration = Duration::from_millis(20);
/// How often the link is checked while the gateway waits for it.
const LINK_POLL: Duration = Duration::from_millis(1);
/// Samples an imported stream may have waiting before its writer is open; a full queue drops
/// the sample (counted).
const IMPORT_QUEUE: usize = 64;
/// Samples an exported loop stream's iceoryx2 reader keeps while the gateway is behind (the
/// loop's own readers keep the newest only): a few periods of a held link cross late rather
/// than not at all; the far side's readers still take only the newest.
const EXPORT_BUFFER: usize = 16;
/// How an exported stream's thread waits for its host's samples: on the stream's futex word (one
/// system call each side, no spin that could hold off a writer on the same CPU) rather than
/// iceoryx2's event socket.
const EXPORT_WAIT: WaitStrategy = WaitStrategy::Futex;

/// A message the gateway forwards.
pub trait Message: ZeroCopySend + bytemuck::Pod + std::fmt::Debug + Send + 'static {
    /// Whether this message ends the run (the launcher's Stop on the control stream).
    fn ends_run(&self) -> bool {
        false
    }
    /// Its writer's sequence number (one writer per loop stream: 0, 1, 2, ...).
    fn seq(&self) -> u64;
}

macro_rules! numbered {
    ($($T:ty),*) => {$(
        impl Message for $T {
            fn seq(&self) -> u64 {
                self.seq
            }
        }
    )*};
}
numbered!(JointState, TensionCommand, Reference, ToolPoseCommand, FlexibleLoadState);

impl Message for RunControl {
    fn ends_run(&self) -> bool {
        self.command() == Some(RunCommand::Stop)
    }
    fn seq(&self) -> u64 {
        self.seq
    }
}

/// Runs `$body` with `$T` the message type of `$stream`.
macro_rules! with_message {
    ($stream:expr, $T:ident => $body:expr) => {
        match $stream {
            Stream::JointState => {
                type $T = JointState;
                $body
            }
            Stream::TensionCommand => {
                type $T = TensionCommand;
                $body
            }
            Stream::Reference => {
                type $T = Reference;
                $body
            }
            Stream::ToolPose => {
                type $T = ToolPoseCommand;
                $body
            }
            Stream::FlexibleState => {
                type $T = FlexibleLoadState;
                $body
            }
            Stream::Control | Stream::Status => {
                type $T = RunControl;
                $body
            }
        }
    };
}

/// Counters shared by a stream's thread and Zenoh's callback.
#[derive(Debug, Default)]
struct Counters {
    forwarded: AtomicU64,
    refused: [AtomicU64; Refusal::ALL.len()],
    overwritten: AtomicU64,
    put_failed: AtomicU64,
    link: AtomicU64,
    queue_full: AtomicU64,
}

impl Counters {
    fn report(&self, stream: Stream, direction: Direction, key: String) -> StreamReport {
        let refused = |r: Refusal| self.refused[r as usize].load(Ordering::Relaxed);
        StreamReport {
            stream,
            direction,
            key,
            forwarded: self.forwarded.load(Ordering::Relaxed),
            refused: Refused {
                malformed: refused(Refusal::Malformed),
                format: refused(Refusal::Format),
                type_: refused(Refusal::Type),
                version: refused(Refusal::Version),
                size: refused(Refusal::Size),
            },
            dropped: Dropped {
                overwritten: self.overwritten.load(Ordering::Relaxed),
                put_failed: self.put_failed.load(Ordering::Relaxed),
                link: self.link.load(Ordering::Relaxed),
                queue_full: self.queue_full.load(Ordering::Relaxed),
            },
        }
    }
}

/// What every stream thread shares with the main thread.
#[derive(Debug, Default)]
struct Shared {
    /// Set by the main thread once every exported stream has a reader on another host.
    linked: AtomicBool,
    /// Exported streams whose iceoryx2 reader is open, of `exports`.
    exports_open: AtomicUsize,
    /// Exported streams.
    exports: usize,
    /// Set by the main thread: every stream thread leaves its loop.
    quit: AtomicBool,
    /// When a Stop crossed on the control stream.
    stop_seen: OnceLock<Instant>,
    /// Real-time settings of every stream thread.
    realtime: RealtimeOptions,
    /// What the first stream thread got of them.
    granted: OnceLock<RealtimeGranted>,
}

impl Shared {
    /// Waits until `linked` and every exported stream's reader is open (true), or `quit` (false).
    ///
    /// An imported stream's writer is what this host's processes wait for before they report
    /// Ready (the plant for commands, the controller for states): opened only after every export
    /// reads, no process starts publishing before the gateway hears it. (A process's other
    /// readers on this host — the recorder, the shaper — do not make its stream linked: without
    /// this order a plant's state 0 could leave before the gateway's reader of it was open.)
    fn wait_linked(&self) -> bool {
        while !(self.linked.load(Ordering::Acquire)
            && self.exports_open.load(Ordering::Acquire) == self.exports)
        {
            if self.quit.load(Ordering::Relaxed) {
                return false;
            }
            std::thread::sleep(LINK_POLL);
        }
        true
    }
}

fn zenoh_error(what: impl Into<String>, e: impl std::fmt::Display) -> GatewayError {
    GatewayError::Zenoh { what: what.into(), detail: e.to_string() }
}

/// The Zenoh configuration of `config`: its file (or Zenoh's defaults), then peer mode, the
/// endpoints and the scouting switch on top.
pub fn zenoh_config(config: &GatewayConfig) -> Result<zenoh::Config, GatewayError> {
    let mut z = match &config.zenoh_config {
        Some(path) => {
            zenoh::Config::from_file(path).map_err(|e| zenoh_error(path.display().to_string(), e))?
        }
        None => zenoh::Config::default(),
    };
    let mut set = |key: &str, value: String| z.insert_json5(key, &value).map_err(|e| zenoh_error(key, e));
    set("mode", "\"peer\"".into())?;
    let json = |list: &Vec<String>| serde_json::to_string(list).unwrap_or_default();
    if !config.listen.is_empty() {
        set("listen/endpoints", json(&config.listen))?;
    }
    if !config.connect.is_empty() {
        set("connect/endpoints", json(&config.connect))?;
    }
    set("scouting/multicast/enabled", config.scouting.to_string())?;
    set("scouting/gossip/enabled", config.scouting.to_string())?;
    if config.zenoh_transport == ZenohTransport::LowLatency {
        set("transport/unicast/lowlatency", "true".into())?;
        set("transport/unicast/qos/enabled", "false".into())?;
    }
    if config.zenoh_config.is_none() {
        // The hosts of a run start in any order: a peer not up yet is tried again soon.
        set("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into())?;
    }
    Ok(z)
}

/// An exported stream: its Zenoh publisher, until its thread takes it.
struct Export {
    stream: Stream,
    publisher: zenoh::pubsub::Publisher<'static>,
}

/// Declares the Zenoh publisher of an exported stream with its class's quality of service (the
/// low-latency transport has none: it writes every put to the link as it comes).
fn declare_export(
    session: &zenoh::Session,
    stream: Stream,
    key: String,
    lossless_loop: bool,
) -> Result<Export, GatewayError> {
    let builder = session.declare_publisher(key.clone()).allowed_destination(Locality::Remote);
    let builder = match stream.class() {
        Class::Loop => {
            let congestion = if lossless_loop { CongestionControl::Block } else { CongestionControl::Drop };
            builder.express(true).congestion_control(congestion).priority(Priority::RealTime)
        }
        // Zenoh's default reliability is reliable; blocking keeps a congested link from
        // dropping a Ready or a Stop.
        Class::Protocol => builder.congestion_control(CongestionControl::Block),
    };
    let publisher = builder.wait().map_err(|e| zenoh_error(key, e))?;
    Ok(Export { stream, publisher })
}

/// Where an imported stream's callback puts the samples it accepted: its iceoryx2 writer once
/// the stream's thread has opened it (after the link), the queue before that.
///
/// The callback publishes itself, on Zenoh's receiving thread: no hop to another thread between
/// the socket and the host's readers. The lock is the callback's alone once the writer is in
/// (the stream's thread takes it only to put the writer in and take it out), so it never waits.
struct ImportSink<T: Message> {
    writer: Mutex<Option<Outlet<T, ipc_threadsafe::Service>>>,
    /// Samples that came before the writer was open; the stream's thread publishes them first.
    early: SyncSender<T>,
    /// Why the writer failed (the first failure), for the stream's thread to report; locked
    /// only on a failure and by that thread's check every [`STOP_POLL`].
    failure: Mutex<Option<GatewayError>>,
}

impl<T: Message> ImportSink<T> {
    /// Publishes `message` (or queues it while the writer is not open yet).
    fn accept(&self, message: T, counters: &Counters, shared: &Shared) {
        let writer = self.writer.lock().unwrap_or_else(PoisonError::into_inner);
        let Some(outlet) = writer.as_ref() else {
            if let Err(TrySendError::Full(_)) = self.early.try_send(message) {
                counters.queue_full.fetch_add(1, Ordering::Relaxed);
            }
            return;
        };
        match outlet.send(message) {
            Ok(()) => forwarded(&message, counters, shared),
            Err(e) => {
                self.failure.lock().unwrap_or_else(PoisonError::into_inner).get_or_insert(e.into());
            }
        }
    }
}

/// Counts a sample forwarded to its host, and notes the run's Stop.
fn forwarded<T: Message>(message: &T, counters: &Counters, shared: &Shared) {
    counters.forwarded.fetch_add(1, Ordering::Relaxed);
    if message.ends_run() {
        let _ = shared.stop_seen.set(Instant::now());
    }
}

/// Declares the Zenoh subscriber of an imported stream, whose callback checks each sample and
/// publishes the good ones ([`ImportSink`]), and starts the stream's thread, which opens the
/// stream's iceoryx2 writer once `shared.linked` is set.
fn start_import<T: Message>(
    session: &zenoh::Session,
    run: &RunServices,
    stream: Stream,
    counters: Arc<Counters>,
    shared: Arc<Shared>,
) -> Result<(zenoh::pubsub::Subscriber<()>, StreamThread), GatewayError> {
    let key = stream.service(run);
    let (early, queue): (SyncSender<T>, Receiver<T>) = std::sync::mpsc::sync_channel(IMPORT_QUEUE);
    let sink = Arc::new(ImportSink { writer: Mutex::new(None), early, failure: Mutex::new(None) });
    let (callback_counters, callback_shared, callback_sink) =
        (counters.clone(), shared.clone(), sink.clone());
    let gaps = Gaps::default();
    let (ack_session, ack_key) = (session.clone(), ack_key(&key));
    let subscriber = session
        .declare_subscriber(key.clone())
        .allowed_origin(Locality::Remote)
        .callback(move |sample| match wire::decode::<T>(&sample.payload().to_bytes()) {
            _ if sample.payload().to_bytes().as_ref() == PROBE => {
                // Answered every time: the exporter probes until one answer reaches it.
                let _ = ack_session
                    .put(&ack_key, PROBE)
                    .congestion_control(CongestionControl::Drop)
                    .allowed_destination(Locality::Remote)
                    .wait();
            }
            Ok((number, message)) => {
                callback_counters.link.fetch_add(gaps.lost_before(number), Ordering::Relaxed);
                callback_sink.accept(message, &callback_counters, &callback_shared);
            }
            Err(reason) => {
                // Logged once per reason: a flood of foreign samples must not flood the log.
                if callback_counters.refused[reason as usize].fetch_add(1, Ordering::Relaxed) == 0 {
                    tracing::warn!(stream = %stream, ?reason, "refused a sample (counted, never applied)");
                }
            }
        })
        .wait()
        .map_err(|e| zenoh_error(key, e))?;
    let run = run.clone();
    let thread = spawn(stream, &shared.clone(), move || {
        if !shared.wait_linked() {
            return Ok(());
        }
        import_writer::<T>(&run, stream, &sink, &queue, &counters, &shared)
    })?;
    Ok((subscriber, thread))
}

/// Opens `stream`'s writer on this host, publishes what came before it, hands it to the callback
/// and takes it back at `shared.quit` (or ends with the writer's failure).
fn import_writer<T: Message>(
    run: &RunServices,
    stream: Stream,
    sink: &ImportSink<T>,
    early: &Receiver<T>,
    counters: &Counters,
    shared: &Shared,
) -> Result<(), GatewayError> {
    let node = RunNode::thread_safe(run, "gateway")?;
    let outlet = node.outlet::<T>(&stream.service(run))?;
    {
        // Under the lock, so that no sample the callback takes meanwhile overtakes these.
        let mut writer = sink.writer.lock().unwrap_or_else(PoisonError::into_inner);
        while let Ok(message) = early.try_recv() {
            outlet.send(message)?;
            forwarded(&message, counters, shared);
        }
        *writer = Some(outlet);
    }
    let failure = loop {
        if let Some(e) = sink.failure.lock().unwrap_or_else(PoisonError::into_inner).take() {
            break Some(e);
        }
        if shared.quit.load(Ordering::Relaxed) {
            break None;
        }
        std::thread::sleep(STOP_POLL);
    };
    drop(sink.writer.lock().unwrap_or_else(PoisonError::into_inner).take());
    failure.map_or(Ok(()), Err)
}

/// Reads `stream` on this host and puts every sample to Zenoh until `shared.quit`.
fn export_loop<T: Message>(
    run: &RunServices,
    stream: Stream,
    publisher: &zenoh::pubsub::Publisher<'static>,
    counters: &Counters,
    shared: &Shared,
) -> Result<(), GatewayError> {
    let node = RunNode::new(run, "gateway")?;
    let buffer = match stream.class() {
        Class::Loop => stream.buffer().max(EXPORT_BUFFER),
        Class::Protocol => stream.buffer(),
    };
    let inlet = node.inlet::<T>(&stream.service(run), buffer, EXPORT_WAIT)?;
    shared.exports_open.fetch_add(1, Ordering::Release);
    let mut bytes = Vec::new();
    // A loop stream has one writer numbering its samples: a gap is what the reader overwrote.
    // (The status stream has a writer per process, each numbering its own.)
    let gaps = Gaps::default();
    let mut number = 0u64;
    while !shared.quit.load(Ordering::Relaxed) {
        let Some(message) = inlet.receive_within(STOP_POLL)? else { continue };
        if stream.class() == Class::Loop {
            counters.overwritten.fetch_add(gaps.lost_before(message.seq()), Ordering::Relaxed);
        }
        wire::encode(&message, number, &mut bytes);
        number += 1;
        match publisher.put(bytes.as_slice()).wait() {
            Ok(()) => counters.forwarded.fetch_add(1, Ordering::Relaxed),
            Err(_) => counters.put_failed.fetch_add(1, Ordering::Relaxed),
        };
        if message.ends_run() {
            let _ = shared.stop_seen.set(Instant::now());
        }
    }
    Ok(())
}

type StreamThread = JoinHandle<Result<(), GatewayError>>;

/// Forwards the streams of `config` between this host's iceoryx2 domain (`run`, from
/// [`GatewayConfig::validate`]) and Zenoh until `stop` is set, or `linger_after_stop_ms` after a
/// Stop crossed on the control stream. Waits first until every exported stream has a reader on
/// another host (bounded by `link_timeout_ms`): only then are the iceoryx2 ports opened, so no
/// process of this host sees its partners before the link can carry their samples.
pub fn run(
    config: &GatewayConfig,
    run: &RunServices,
    stop: &StopFlag,
) -> Result<GatewayReport, GatewayError> {
    let opened = Instant::now();
    let (session, zenoh_granted) = open_session(config)?;
    let result = forward(config, run, stop, &session, opened, zenoh_granted);
    let closed = session.close().wait().map_err(|e| zenoh_error("closing the session", e));
    let report = result?;
    closed?;
    Ok(report)
}

/// Opens the Zenoh session on a thread with `zenoh_realtime` applied: the runtime threads Zenoh
/// starts for its first session inherit that thread's policy, priority and CPU set.
fn open_session(config: &GatewayConfig) -> Result<(zenoh::Session, RealtimeGranted), GatewayError> {
    let zenoh = zenoh_config(config)?;
    let options = config.zenoh_realtime;
    std::thread::Builder::new()
        .name("gateway-zenoh".into())
        .spawn(move || {
            let granted = xneck_runtime::process::apply_realtime("gateway-zenoh", &options);
            let session = zenoh::open(zenoh).wait().map_err(|e| zenoh_error("opening the session", e))?;
            Ok((session, granted))
        })
        .map_err(|e| GatewayError::Thread(e.to_string()))?
        .join()
        .map_err(|_| GatewayError::Thread("the thread opening the Zenoh session panicked".into()))?
}

fn forward(
    config: &GatewayConfig,
    run: &RunServices,
    stop: &StopFlag,
    session: &zenoh::Session,
    opened: Instant,
    zenoh_realtime: RealtimeGranted,
) -> Result<GatewayReport, GatewayError> {
    let shared =
        Arc::new(Shared { exports: config.export.len(), realtime: config.realtime, ..Shared::default() });
    let mut reports = Vec::new();
    let mut threads: Vec<StreamThread> = Vec::new();
    let mut exports = Vec::new();
    for &stream in &config.export {
        exports.push(declare_export(session, stream, stream.service(run), config.lossless_loop)?);
        reports.push((stream, Direction::Export, Arc::<Counters>::default()));
    }
    let mut subscribers = Vec::new();
    let started = config.import.iter().try_for_each(|&stream| {
        let counters = Arc::<Counters>::default();
        reports.push((stream, Direction::Import, counters.clone()));
        let (subscriber, thread) =
            with_message!(stream, T => start_import::<T>(session, run, stream, counters, shared.clone()))?;
        subscribers.push(subscriber);
        threads.push(thread);
        Ok(())
    });
    let linked = started.and_then(|()| wait_for_link(session, config, &exports, stop));
    let link_wait_ms = opened.elapsed().as_secs_f64() * 1e3;
    let linked = linked.and_then(|linked| {
        for (export, (.., counters)) in exports.into_iter().zip(&reports) {
            let Export { stream, publisher } = export;
            let (run, counters, shared) = (run.clone(), counters.clone(), shared.clone());
            threads.push(spawn(stream, &shared.clone(), move || {
                with_message!(stream, T => export_loop::<T>(&run, stream, &publisher, &counters, &shared))
            })?);
        }
        shared.linked.store(linked, Ordering::Release);
        Ok(linked)
    });
    let ended_by = match linked {
        Ok(true) => supervise(config, stop, &shared, &threads),
        _ => "stop request",
    };
    shared.quit.store(true, Ordering::Relaxed);
    let mut failure = linked.err();
    for thread in threads {
        let result = thread.join().unwrap_or(Err(GatewayError::Panicked));
        failure = failure.or(result.err());
    }
    drop(subscribers);
    if let Some(e) = failure {
        return Err(e);
    }
    let streams = reports.iter().map(|(s, d, c)| c.report(*s, *d, s.service(run))).collect();
    Ok(GatewayReport {
        run_id: run.run_id().to_string(),
        ipc_domain: run.domain().map(str::to_string),
        link_wait_ms,
        ended_by: ended_by.to_string(),
        streams,
        zenoh_transport: config.zenoh_transport,
        realtime: shared.granted.get().cloned().unwrap_or_default(),
        zenoh_realtime,
    })
}

/// Forwards until `stop`, a failed stream, or `linger_after_stop_ms` after the run's Stop
/// crossed; says which.
fn supervise(
    config: &GatewayConfig,
    stop: &StopFlag,
    shared: &Shared,
    threads: &[StreamThread],
) -> &'static str {
    let linger = Duration::from_millis(config.linger_after_stop_ms);
    loop {
        if stop.is_set() {
            return "stop request";
        }
        if shared.stop_seen.get().is_some_and(|t| t.elapsed() >= linger) {
            return "the run's stop";
        }
        if threads.iter().any(|t| t.is_finished()) {
            return "a stream failed";
        }
        std::thread::sleep(STOP_POLL);
    }
}

/// Starts `stream`'s thread, which takes the real-time settings before `body`.
fn spawn(
    stream: Stream,
    shared: &Arc<Shared>,
    body: impl FnOnce() -> Result<(), GatewayError> + Send + 'static,
) -> Result<StreamThread, GatewayError> {
    let shared = shared.clone();
    std::thread::Builder::new()
        .name(format!("gateway-{stream}"))
        .spawn(move || {
            let granted =
                xneck_runtime::process::apply_realtime(&format!("gateway-{stream}"), &shared.realtime);
            let _ = shared.granted.set(granted);
            drop(shared);
            body()
        })
        .map_err(|e| GatewayError::Thread(e.to_string()))
}

/// The sample a gateway puts on an exported stream until the other side answers it: Zenoh may
/// drop the first puts of a publisher even after it reports a matching subscriber (seen here:
/// the first state and references of a lockstep run lost, which stalls its plant), so a stream
/// counts as linked only once a sample put on it has crossed. No message has this encoding.
const PROBE: &[u8] = b"XNGW probe";

/// The key on which an importer answers the probes of `key`.
fn ack_key(key: &str) -> String {
    format!("{key}/@probe-ack")
}

/// Waits until every exported stream has a reader on another host and a probe put on it has been
/// answered from there (true), or `stop` came first (false); an error naming the streams still
/// without one after `link_timeout_ms`.
fn wait_for_link(
    session: &zenoh::Session,
    config: &GatewayConfig,
    exports: &[Export],
    stop: &StopFlag,
) -> Result<bool, GatewayError> {
    let give_up = Instant::now() + Duration::from_millis(config.link_timeout_ms);
    let answered: Vec<Arc<AtomicBool>> = exports.iter().map(|_| Arc::default()).collect();
    let mut answers = Vec::new();
    for (export, flag) in exports.iter().zip(&answered) {
        let (key, flag) = (ack_key(export.publisher.key_expr().as_str()), flag.clone());
        let answer = session
            .declare_subscriber(key.clone())
            .allowed_origin(Locality::Remote)
            .callback(move |_| flag.store(true, Ordering::Release))
            .wait()
            .map_err(|e| zenoh_error(key, e))?;
        answers.push(answer);
    }
    loop {
        let mut unmatched = Vec::new();
        for export in exports {
            let status = export
                .publisher
                .matching_status()
                .wait()
                .map_err(|e| zenoh_error(export.stream.name(), e))?;
            if !status.matching() {
                unmatched.push(export.stream);
            }
        }
        if unmatched.is_empty() {
            for (export, flag) in exports.iter().zip(&answered) {
                if !flag.load(Ordering::Acquire) {
                    unmatched.push(export.stream);
                    let _ = export.publisher.put(PROBE).wait();
                }
            }
        }
        if unmatched.is_empty() {
            tracing::info!("every exported stream has a reader on another host that hears it");
            return Ok(true);
        }
        if stop.is_set() {
            return Ok(false);
        }
        if Instant::now() > give_up {
            return Err(GatewayError::NoPeer { streams: unmatched, timeout_ms: config.link_timeout_ms });
        }
        std::thread::sleep(LINK_POLL);
    }
}
