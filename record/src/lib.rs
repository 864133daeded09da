//! The record of a run: the recorder subscribes to every stream of a run and writes
//! `results/<run-id>/`; the PNG charts every subcommand draws ([`plot`]).
//!
//! - one CSV per stream that published (`joint_state.csv`, `tension_command.csv`, …),
//! - `run.mcap` (JSON messages with a JSON schema per channel; Foxglove Studio opens it),
//! - `ros2/`, a ROS 2 bag of the arm's streams in standard message types ([`ros2`]),
//! - `angles.png`, `tensions.png`, `tracking.png` (the target and its desired value, the error;
//!   with a stand-in controlled row, that row and its reference apart), `latency.png` (CCDFs on log axes), `jitter.png` (real time: the plant's tick jitter),
//! - flexible-load runs: `tip_error.png`, `tilt.png` and the case figures (`flexible.rs`),
//! - `summary.json` ([`RecordSummary`]): samples and sequence gaps per stream, round trips, period
//!   jitter, deadline misses (per simulated second too), the tracking figures of the target
//!   (and of the controlled row, where it is a stand-in for the target);
//! - with [`RecorderConfig::live`], the live view: a decimated copy of the arm's streams served
//!   to Foxglove over WebSocket (`xneck-live`).
//!
//! Rows are flushed to the files every [`RecorderConfig::flush_interval`] (MCAP: a closed chunk),
//! so whatever process dies later — another one or the recorder itself — the samples recorded
//! before the last flush are on disk. See `docs/recording.md`.
#![warn(missing_docs)]

mod fields;
mod flexible;
mod mcap_file;
pub mod plot;
mod plots;
pub mod ros2;
mod sequence;
mod stats;
mod stream;
mod tracking;
mod yielding;

pub use sequence::Segment;
pub use stats::{LatencySummary, PeriodJitter, RoundTrip};
pub use tracking::{OutputTracking, TrackedTarget, TrackingSummary};

use fields::Recorded;
use mcap_file::McapFile;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use stream::{Sinks, StreamRecorder};
use xneck_live::{LiveConfig, LiveError, LiveHandle, LiveView};
use xneck_runtime::ipc::{IpcError, RunNode};
use xneck_runtime::messages::{FlexibleLoadState, JointState, Reference, TensionCommand, ToolPoseCommand};
use xneck_runtime::services::RunServices;

/// What stopped the recorder from writing its record.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// [`RecorderConfig::fail_after`] passed.
    #[error("an injected failure of the recorder")]
    Injected,
    /// Subscribing or receiving failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A file or directory could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Writing a CSV file failed.
    #[error("writing {path}: {source}")]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// The csv crate's error.
        source: csv::Error,
    },
    /// Writing the MCAP file failed.
    #[error("writing {path}: {source}")]
    Mcap {
        /// The MCAP file.
        path: PathBuf,
        /// The mcap crate's error.
        source: mcap::McapError,
    },
    /// Drawing a PNG failed.
    #[error("plotting {path}: {detail}")]
    Plot {
        /// The PNG file.
        path: PathBuf,
        /// What the plot helper said.
        detail: String,
    },
    /// The live view did not start.
    #[error(transparent)]
    Live(#[from] LiveError),
    /// The recorder's thread panicked (a bug); what it had flushed is on disk.
    #[error("the recorder thread panicked")]
    ThreadPanicked,
    /// Writing `summary.json` failed.
    #[error("writing {path}: {source}")]
    Json {
        /// The summary file.
        path: PathBuf,
        /// serde_json's error.
        source: serde_json::Error,
    },
}

/// Settings of a recorder.
#[derive(Debug, Clone, PartialEq)]
pub struct RecorderConfig {
    /// The plant's nominal tick period (real time), for period jitter; `None` in lockstep.
    pub nominal_period: Option<Duration>,
    /// How often buffered rows are pushed to the files.
    pub flush_interval: Duration,
    /// How often [`Recorder::run`] drains the streams. The recorder has no listeners, so no
    /// writer spends a notify on it; its buffers (16384 samples) hold 1.6 s at 10 kHz.
    pub poll_interval: Duration,
    /// A flexible-load run's move target (m): where the motion ends, for the case figures
    /// (`None`, the default: the whole run counts as motion).
    pub tool_target_m: Option<[f64; 3]>,
    /// What the tracking figures follow: the controlled output (the default, named `q`), or a
    /// target moved through a stand-in row.
    pub target: TrackedTarget,
    /// Serve the live view (`None`, the default: no server).
    pub live: Option<LiveConfig>,
    /// Fail with [`RecorderError::Injected`] this long after the start (the run guard's tests;
    /// `None`, the default: never).
    pub fail_after: Option<Duration>,
}

impl Default for RecorderConfig {
    fn default() -> Self {
        Self {
            nominal_period: None,
            flush_interval: Duration::from_millis(100),
            poll_interval: Duration::from_millis(1),
            tool_target_m: None,
            target: TrackedTarget::default(),
            live: None,
            fail_after: None,
        }
    }
}

/// One stream in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StreamSummary {
    /// Service name; the MCAP topic is it with a leading `/`.
    pub topic: String,
    /// CSV file name, if the stream published.
    pub csv: Option<PathBuf>,
    /// Samples recorded.
    pub samples: u64,
    /// Sequence numbers that never arrived, over all segments.
    pub missing: u64,
    /// Publisher restarts seen (a sequence number that went backward).
    pub restarts: usize,
    /// One segment per publisher life.
    pub segments: Vec<Segment>,
}

/// `summary.json`: what was recorded and the loop statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RecordSummary {
    /// The run id.
    pub run_id: String,
    /// No sequence number is missing from any stream.
    pub complete: bool,
    /// First to last sample read by the recorder (s, monotonic clock).
    pub duration_s: f64,
    /// Simulated time of the first and last plant state (s): the joint states', or the
    /// flexible-load states' when no joint state was recorded.
    pub sim_time_s: Option<[f64; 2]>,
    /// Per stream, keyed by file stem.
    pub streams: BTreeMap<String, StreamSummary>,
    /// State → command round trips.
    pub round_trip: RoundTrip,
    /// Deviation of the plant's tick intervals from the nominal period (real time only).
    pub period_jitter: Option<PeriodJitter>,
    /// States flagged `STATE_HELD_COMMAND`: ticks without an answer in time.
    pub deadline_misses: u64,
    /// The deadline misses per second of simulated time (entry k: k ≤ t < k + 1).
    pub deadline_misses_per_s: Vec<u64>,
    /// How well the target followed its desired value, and a stand-in controlled row its
    /// reference (computed-torque runs).
    pub tracking: Option<TrackingSummary>,
    /// The case figures of a flexible-load run (`xneck shaper table1`'s), from the recorded
    /// states and poses.
    pub flexible: Option<xneck_offline::table1::CaseFigures>,
    /// States flagged `STATE_SAFE_MODE`.
    pub safe_mode_states: u64,
    /// Every file written, relative to the run directory.
    pub files: Vec<PathBuf>,
}

/// Live counters of a recording, for a progress display (read from any thread).
#[derive(Debug, Default)]
pub struct RecordProgress {
    states: std::sync::atomic::AtomicU64,
    sim_time_bits: std::sync::atomic::AtomicU64,
    deadline_misses: std::sync::atomic::AtomicU64,
}

impl RecordProgress {
    /// Joint states recorded so far.
    pub fn states(&self) -> u64 {
        self.states.load(Ordering::Relaxed)
    }

    /// Simulated time of the newest joint state (s).
    pub fn sim_time_s(&self) -> f64 {
        f64::from_bits(self.sim_time_bits.load(Ordering::Relaxed))
    }

    /// States flagged as deadline misses so far.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses.load(Ordering::Relaxed)
    }

    fn update(&self, states: u64, sim_time_s: f64, deadline_misses: u64) {
        self.states.store(states, Ordering::Relaxed);
        self.sim_time_bits.store(sim_time_s.to_bits(), Ordering::Relaxed);
        self.deadline_misses.store(deadline_misses, Ordering::Relaxed);
    }
}

/// Records one run; see the module documentation.
#[derive(Debug)]
pub struct Recorder {
    run_id: String,
    out_dir: PathBuf,
    config: RecorderConfig,
    states: StreamRecorder<JointState>,
    commands: StreamRecorder<TensionCommand>,
    references: StreamRecorder<Reference>,
    tool_poses: StreamRecorder<ToolPoseCommand>,
    flexible_states: StreamRecorder<FlexibleLoadState>,
    mcap: McapFile,
    ros2: ros2::Bag,
    /// Reused buffers for CSV cells and MCAP messages.
    text: String,
    json: Vec<u8>,
    stats: stats::LoopStats,
    trace: plots::StateTrace,
    tracking: tracking::Tracking,
    /// Pairs states and references into the target's samples (a target by row only).
    target_join: Option<tracking::TargetJoin>,
    tracking_trace: plots::TrackingTrace,
    jitter_trace: plots::JitterTrace,
    flexible: flexible::FlexibleRecord,
    /// (seq, sim time) of the recent joint states at `seq % STATE_TIMES`: the time of the state
    /// each command answers.
    state_times: Vec<(u64, f64)>,
    /// Commands of this poll, timed once their states are drained.
    pending: Vec<TensionCommand>,
    arrivals_ns: Option<[u64; 2]>,
    sim_time_s: Option<[f64; 2]>,
    load_sim_time_s: Option<[f64; 2]>,
    last_flush: Instant,
    progress: Arc<RecordProgress>,
    live: Option<LiveView>,
    // Declared last: dropped after the ports it created.
    _node: RunNode,
}

/// States whose times are kept for the commands answering them: more than a poll reads.
const STATE_TIMES: usize = 1 << 15;

/// The MCAP file name in the run directory.
pub const MCAP_FILE: &str = "run.mcap";
/// The summary file name in the run directory.
pub const SUMMARY_FILE: &str = "summary.json";

impl Recorder {
    /// Subscribes to every stream of `run` and writes into `out_dir` (created if missing;
    /// normally `results/<run-id>`). Subscribe before the publishers start: samples published
    /// earlier are not delivered (and show up as gaps).
    pub fn new(run: &RunServices, out_dir: &Path, config: RecorderConfig) -> Result<Self, RecorderError> {
        std::fs::create_dir_all(out_dir)
            .map_err(|source| RecorderError::Io { path: out_dir.to_path_buf(), source })?;
        let node = RunNode::new(run, "recorder")?;
        let every = config.poll_interval;
        let mcap = McapFile::create(&out_dir.join(MCAP_FILE), "")?;
        let live = config.live.as_ref().map(LiveView::start).transpose()?;
        Ok(Self {
            run_id: run.run_id().to_string(),
            out_dir: out_dir.to_path_buf(),
            states: StreamRecorder::subscribe(&node, run, out_dir, every)?,
            commands: StreamRecorder::subscribe(&node, run, out_dir, every)?,
            references: StreamRecorder::subscribe(&node, run, out_dir, every)?,
            tool_poses: StreamRecorder::subscribe(&node, run, out_dir, every)?,
            flexible_states: StreamRecorder::subscribe(&node, run, out_dir, every)?,
            mcap,
            ros2: ros2::Bag::create(out_dir, run.run_id())?,
            text: String::new(),
            json: Vec::new(),
            stats: stats::LoopStats::new(config.nominal_period),
            trace: plots::StateTrace::default(),
            tracking: tracking::Tracking::new(config.target.clone()),
            target_join: match &config.target {
                TrackedTarget::ByRow { row, .. } => Some(tracking::TargetJoin::new(row)),
                TrackedTarget::Controlled { .. } | TrackedTarget::Untracked => None,
            },
            tracking_trace: plots::TrackingTrace::default(),
            jitter_trace: plots::JitterTrace::default(),
            flexible: flexible::FlexibleRecord::new(config.tool_target_m),
            state_times: vec![(u64::MAX, 0.0); STATE_TIMES],
            pending: Vec::new(),
            arrivals_ns: None,
            sim_time_s: None,
            load_sim_time_s: None,
            last_flush: Instant::now(),
            progress: Arc::default(),
            live,
            config,
            _node: node,
        })
    }

    /// Records every waiting sample of every stream without blocking; flushes when due.
    /// Returns the number of samples recorded.
    pub fn poll(&mut self) -> Result<u64, RecorderError> {
        let Self { states, commands, references, tool_poses, flexible_states, stats, trace, pending, .. } =
            self;
        let mut sinks = Sinks { mcap: &mut self.mcap, text: &mut self.text, json: &mut self.json };
        let (sim_time, arrivals) = (&mut self.sim_time_s, &mut self.arrivals_ns);
        let load_sim_time = &mut self.load_sim_time_s;
        let flexible = &mut self.flexible;
        let live = &mut self.live;
        let ros2 = &mut self.ros2;
        let (state_times, jitter_trace) = (&mut self.state_times, &mut self.jitter_trace);
        let (tracking, tracking_trace) = (&mut self.tracking, &mut self.tracking_trace);
        let target_join = &mut self.target_join;
        // Commands before states: every command read now answers a state published before it,
        // which the states' drain below then takes.
        let mut count = commands.drain(&mut sinks, |c, arrival| {
            on_command(stats, arrivals, c, arrival);
            pending.push(*c);
        })?;
        count += states.drain(&mut sinks, |s, arrival| {
            if let Some(deviation_ns) = on_state(stats, trace, sim_time, s) {
                jitter_trace.push(s.sim_time_s, deviation_ns as f64 * 1e-3);
            }
            state_times[s.seq as usize % STATE_TIMES] = (s.seq, s.sim_time_s);
            ros2.on_state(s);
            if let Some(join) = target_join.as_mut() {
                on_target(tracking, tracking_trace, join.on_state(s));
            }
            note_arrival(arrivals, arrival);
            if let Some(live) = live {
                live.on_state(s, stats.newest_round_trip_ns());
            }
        })?;
        for command in self.pending.drain(..) {
            let (seq, time_s) = self.state_times[command.state_seq as usize % STATE_TIMES];
            // A command whose state is not in the record is timed by the newest state.
            let time_s =
                if seq == command.state_seq { time_s } else { self.sim_time_s.map_or(0.0, |[_, t]| t) };
            if self.config.target != TrackedTarget::Untracked {
                tracking.push(&command, time_s);
                tracking_trace.push(&command, time_s);
            }
            if let Some(live) = &mut self.live {
                live.on_command(&command, time_s);
            }
        }
        count += references.drain(&mut sinks, |r, arrival| {
            if let Some(join) = target_join.as_mut() {
                on_target(tracking, tracking_trace, join.on_reference(r));
            }
            ros2.on_reference(r);
            note_arrival(arrivals, arrival);
        })?;
        count += tool_poses.drain(&mut sinks, |p, arrival| {
            flexible.on_pose(p);
            ros2.on_tool_pose(p);
            note_arrival(arrivals, arrival);
        })?;
        count += flexible_states.drain(&mut sinks, |s, arrival| {
            let first = load_sim_time.map_or(s.sim_time_s, |[first, _]| first);
            *load_sim_time = Some([first, s.sim_time_s]);
            flexible.on_state(s);
            note_arrival(arrivals, arrival);
        })?;
        self.ros2.take_error()?;
        let sim_time = self.plant_sim_time_s().map_or(0.0, |[_, last]| last);
        // One of the two state streams carries the run (arm or flexible load).
        let states = self.states.sequence().samples() + self.flexible_states.sequence().samples();
        self.progress.update(states, sim_time, self.stats.deadline_misses());
        if self.last_flush.elapsed() >= self.config.flush_interval {
            self.flush()?;
        }
        Ok(count)
    }

    /// Records until `stop()` returns true, then takes what was published before the stop.
    /// Drains every stream each [`RecorderConfig::poll_interval`].
    pub fn run(&mut self, stop: impl Fn() -> bool) -> Result<(), RecorderError> {
        let started = Instant::now();
        while !stop() {
            std::thread::sleep(self.config.poll_interval);
            self.poll()?;
            if self.config.fail_after.is_some_and(|after| started.elapsed() > after) {
                self.flush()?;
                return Err(RecorderError::Injected);
            }
        }
        self.poll()?;
        self.flush()
    }

    /// Pushes every buffered row to its file; MCAP closes its current chunk.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.states.flush()?;
        self.commands.flush()?;
        self.references.flush()?;
        self.tool_poses.flush()?;
        self.flexible_states.flush()?;
        self.mcap.flush()?;
        self.ros2.flush()?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// The plant's simulated time span: the arm's, else the flexible load's.
    fn plant_sim_time_s(&self) -> Option<[f64; 2]> {
        self.sim_time_s.or(self.load_sim_time_s)
    }

    /// The live counters of this recording.
    pub fn progress(&self) -> Arc<RecordProgress> {
        self.progress.clone()
    }

    /// The live view's handle, when it serves one.
    pub fn live(&self) -> Option<LiveHandle> {
        self.live.as_ref().map(LiveView::handle)
    }

    /// Takes the last samples, closes the files, draws the plots and writes `summary.json`.
    pub fn finish(mut self) -> Result<RecordSummary, RecorderError> {
        self.poll()?;
        self.flush()?;
        self.mcap.finish()?;
        let mut files = vec![PathBuf::from(MCAP_FILE)];
        files.extend(self.ros2.finish()?);
        if self.trace.len() > 0 {
            for (name, save) in [
                ("angles.png", plots::StateTrace::save_angles as fn(&_, &Path) -> _),
                ("tensions.png", plots::StateTrace::save_tensions),
            ] {
                save(&self.trace, &self.out_dir.join(name))?;
                files.push(name.into());
            }
        }
        if self.tracking_trace.len() > 0 {
            self.tracking_trace.save(&self.out_dir.join("tracking.png"), &self.config.target)?;
            files.push("tracking.png".into());
        }
        if self.jitter_trace.len() > 0 {
            self.jitter_trace.save(&self.out_dir.join("jitter.png"))?;
            files.push("jitter.png".into());
        }
        let (flexible, flexible_files) = self.flexible.finish(&self.out_dir)?;
        files.extend(flexible_files);
        let histograms = self.stats.latency_histograms();
        if histograms.iter().any(|(_, h)| !h.is_empty()) {
            plots::save_latency(&self.out_dir.join("latency.png"), &histograms)?;
            files.push("latency.png".into());
        }
        let streams = BTreeMap::from([
            (JointState::STREAM.to_string(), summarize_stream(&self.states)),
            (TensionCommand::STREAM.to_string(), summarize_stream(&self.commands)),
            (Reference::STREAM.to_string(), summarize_stream(&self.references)),
            (ToolPoseCommand::STREAM.to_string(), summarize_stream(&self.tool_poses)),
            (FlexibleLoadState::STREAM.to_string(), summarize_stream(&self.flexible_states)),
        ]);
        files.extend(streams.values().filter_map(|s| s.csv.clone()));
        files.push(SUMMARY_FILE.into());
        let summary = RecordSummary {
            run_id: self.run_id.clone(),
            complete: streams.values().all(|s| s.missing == 0),
            duration_s: self.arrivals_ns.map_or(0.0, |[first, last]| (last - first) as f64 * 1e-9),
            sim_time_s: self.plant_sim_time_s(),
            streams,
            round_trip: self.stats.round_trip(),
            period_jitter: self.stats.period_jitter(),
            deadline_misses: self.stats.deadline_misses(),
            deadline_misses_per_s: self.stats.misses_per_s().to_vec(),
            tracking: self.tracking.summary(),
            flexible,
            safe_mode_states: self.stats.safe_mode_states(),
            files,
        };
        let path = self.out_dir.join(SUMMARY_FILE);
        let io_error = |source| RecorderError::Io { path: path.clone(), source };
        let mut out = BufWriter::new(File::create(&path).map_err(io_error)?);
        serde_json::to_writer_pretty(&mut out, &summary)
            .map_err(|source| RecorderError::Json { path: path.clone(), source })?;
        out.flush().map_err(io_error)?;
        Ok(summary)
    }
}

/// A [`Recorder`] running [`Recorder::run`] on a thread of its own. (iceoryx2 ports stay on the
/// thread that created them, so the recorder is created there.)
#[derive(Debug)]
pub struct RecorderThread {
    stop: Arc<AtomicBool>,
    progress: Arc<RecordProgress>,
    live: Option<LiveHandle>,
    /// `None` only if the recorder could not be created, and then `start` returned the error.
    handle: JoinHandle<Option<Result<RecordSummary, RecorderError>>>,
}

impl RecorderThread {
    /// Starts recording; returns once every stream is subscribed (start the publishers after).
    pub fn start(run: &RunServices, out_dir: &Path, config: RecorderConfig) -> Result<Self, RecorderError> {
        let stop = Arc::new(AtomicBool::new(false));
        let (subscribed_tx, subscribed_rx) = std::sync::mpsc::channel();
        let (run, out_dir, thread_stop) = (run.clone(), out_dir.to_path_buf(), stop.clone());
        // The recorder's events (record gaps) carry the launcher's run span.
        let span = tracing::Span::current();
        let handle = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let _span = span.entered();
                let mut recorder = match Recorder::new(&run, &out_dir, config) {
                    Ok(recorder) => recorder,
                    Err(e) => {
                        let _ = subscribed_tx.send(Err(e));
                        return None;
                    }
                };
                let _ = subscribed_tx.send(Ok((recorder.progress(), recorder.live())));
                Some(recorder.run(|| thread_stop.load(Ordering::Acquire)).and_then(|()| recorder.finish()))
            })
            .map_err(|source| RecorderError::Io { path: "recorder thread".into(), source })?;
        match subscribed_rx.recv() {
            Ok(Ok((progress, live))) => Ok(Self { stop, progress, live, handle }),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(RecorderError::ThreadPanicked),
        }
    }

    /// The live counters of the recording.
    pub fn progress(&self) -> Arc<RecordProgress> {
        self.progress.clone()
    }

    /// The live view's handle, when it serves one.
    pub fn live(&self) -> Option<&LiveHandle> {
        self.live.as_ref()
    }

    /// The recorder thread has ended (on its own, it ends only by failing).
    pub fn has_ended(&self) -> bool {
        self.handle.is_finished()
    }

    /// Stops the recorder after it has taken what was published so far (stop it before the
    /// publishers exit: see `docs/recording.md`) and returns the summary it wrote.
    pub fn finish(self) -> Result<RecordSummary, RecorderError> {
        // Release: the samples sent before this store are visible to the final drain.
        self.stop.store(true, Ordering::Release);
        self.handle.join().ok().flatten().unwrap_or(Err(RecorderError::ThreadPanicked))
    }
}

fn summarize_stream<T: Recorded>(stream: &StreamRecorder<T>) -> StreamSummary {
    let sequence = stream.sequence();
    StreamSummary {
        topic: stream.topic().to_string(),
        csv: stream.csv_path().and_then(Path::file_name).map(PathBuf::from),
        samples: sequence.samples(),
        missing: sequence.missing(),
        restarts: sequence.restarts(),
        segments: sequence.segments().to_vec(),
    }
}

fn on_state(
    stats: &mut stats::LoopStats,
    trace: &mut plots::StateTrace,
    sim_time: &mut Option<[f64; 2]>,
    state: &JointState,
) -> Option<u64> {
    trace.push(state);
    let first = sim_time.map_or(state.sim_time_s, |[first, _]| first);
    *sim_time = Some([first, state.sim_time_s]);
    stats.on_state(state)
}

fn on_command(
    stats: &mut stats::LoopStats,
    arrivals: &mut Option<[u64; 2]>,
    command: &TensionCommand,
    arrival_ns: u64,
) {
    stats.on_command(command, arrival_ns);
    note_arrival(arrivals, arrival_ns);
}

/// A sample of a target by row, once its state and its reference are both recorded.
fn on_target(
    tracking: &mut tracking::Tracking,
    trace: &mut plots::TrackingTrace,
    sample: Option<tracking::TargetSample>,
) {
    if let Some(sample) = sample {
        tracking.push_target(&sample);
        trace.push_target(&sample);
    }
}

fn note_arrival(arrivals: &mut Option<[u64; 2]>, arrival_ns: u64) {
    let first = arrivals.map_or(arrival_ns, |[first, _]| first);
    *arrivals = Some([first, arrival_ns]);
}
