//! A monitoring host's view of a running split experiment (`xneck watch`, binary `xneck-watch`):
//! it joins the run's Zenoh network as one more peer, subscribes to the loop streams the hosts
//! exchange (`xneck/<run-id>/arm/state`, `.../arm/tension`) and the run's control stream, and
//! prints once per second what the loop did in that second. It takes no part in the run: it
//! publishes nothing, answers no gateway's probe (so no host counts it as its partner) and never
//! touches iceoryx2.
//!
//! With a live view (`--live`), the same samples feed the launcher's Foxglove channels
//! (`xneck_live`, as `xneck run --live` serves them): a monitoring host
//! can plot a run it takes no part in.
//!
//! Everything comes from the messages themselves: the round trip is the plant's own
//! (`answer_received_ns` of a state against the previous state's `publish_stamp_ns`, both on the
//! plant's clock), the tracking error is the controller's q − q_d carried by each command. A
//! watcher sees only the streams that cross hosts (a single-host run puts nothing on Zenoh), and
//! a sample dropped by a congested link is missing here, not in the run (counted as
//! `states_unseen`).

use crate::GatewayError;
use crate::wire;
use serde::Serialize;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender, SyncSender, TryRecvError};
use std::time::{Duration, Instant};
use xneck_live::LiveView;
use xneck_runtime::gateway::{GatewaySettingError, Stream, not_an_endpoint};
use xneck_runtime::ipc::StopFlag;
use xneck_runtime::messages::{
    COMMAND_SATURATED, JointState, RunCommand, RunControl, STATE_HELD_COMMAND, STATE_SAFE_MODE,
    TensionCommand,
};
use xneck_runtime::services::RunServices;
use zenoh::Wait;

/// How often the watcher looks at its stop conditions while no sample comes.
const POLL: Duration = Duration::from_millis(20);
/// Samples the subscribers' callbacks may queue for the printing thread (10 kHz for 0.4 s); a
/// full queue drops (counted in `states_unseen`).
const QUEUE: usize = 4096;

/// What to watch and for how long.
#[derive(Debug, Clone)]
pub struct WatchOptions {
    /// Zenoh endpoints to connect to: a host of the run that listens (e.g. `tcp/10.0.0.2:7447`).
    pub connect: Vec<String>,
    /// The run to watch; `None`: the first run whose state arrives.
    pub run_id: Option<String>,
    /// Length of one printed window (s); typical 1.
    pub window_s: f64,
    /// Stop after this long (s) since the first state; `None`: until the run's Stop.
    pub duration_s: Option<f64>,
    /// Give up when no state has come after this long (s).
    pub wait_s: f64,
    /// End when the link to every host of the run has been down this long (s); typical 5.
    pub link_lost_s: f64,
}

/// One window of a run as the watcher saw it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WatchLine {
    /// The run.
    pub run_id: String,
    /// Simulated (or device) time of the window's last state (s).
    pub sim_time_s: f64,
    /// States received in the window.
    pub states: u64,
    /// States the plant published in the window that did not reach the watcher (sequence gaps).
    pub states_unseen: u64,
    /// Commands received in the window.
    pub commands: u64,
    /// α of the window's last state (degrees).
    pub alpha_deg: Vec<f64>,
    /// The tensions the plant applied before the window's last state, [f_L, f_R] (N).
    pub tension_n: [f64; 2],
    /// Smallest and largest tension applied in the window (N).
    pub tension_range_n: [f64; 2],
    /// States in the window with the plant's safe tensions applied (its watchdog).
    pub safe_mode_states: u64,
    /// States in the window after which the plant held its previous command.
    pub held_commands: u64,
    /// Commands in the window with a tension clipped to f_max.
    pub saturated_commands: u64,
    /// The plant's round trip (state published → its answer received), median of the window (µs).
    pub round_trip_p50_us: Option<f64>,
    /// The same, largest of the window (µs).
    pub round_trip_max_us: Option<f64>,
    /// rms of the controlled output's error q − q_d over the window's commands (degrees).
    pub tracking_error_rms_deg: Option<f64>,
    /// Largest |q − q_d| of the window's commands (degrees).
    pub tracking_error_max_deg: Option<f64>,
}

/// Why a watch ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WatchEnd {
    /// The run's Stop crossed.
    RunStopped,
    /// `duration_s` passed.
    Duration,
    /// SIGINT/SIGTERM.
    Interrupted,
    /// No host of the run was linked for `link_lost_s` after the watch began, and no Stop came:
    /// the hosts ended, died or became unreachable.
    LinkLost,
}

/// Accumulates the samples of one window.
#[derive(Debug)]
pub struct Window {
    run_id: String,
    last_state: Option<JointState>,
    states: u64,
    states_unseen: u64,
    commands: u64,
    tension_range_n: [f64; 2],
    safe_mode_states: u64,
    held_commands: u64,
    saturated_commands: u64,
    round_trips_us: Vec<f64>,
    error_sq_sum: f64,
    error_max: f64,
}

impl Window {
    /// An empty window of `run_id`.
    pub fn new(run_id: &str) -> Self {
        Self {
            run_id: run_id.to_string(),
            last_state: None,
            states: 0,
            states_unseen: 0,
            commands: 0,
            tension_range_n: [f64::INFINITY, f64::NEG_INFINITY],
            safe_mode_states: 0,
            held_commands: 0,
            saturated_commands: 0,
            round_trips_us: Vec::new(),
            error_sq_sum: 0.0,
            error_max: 0.0,
        }
    }

    /// Takes one state; `previous` is the last state seen before it (this window or the last).
    pub fn state(&mut self, state: &JointState, previous: Option<&JointState>) {
        self.states += 1;
        if let Some(p) = previous {
            self.states_unseen += state.seq.saturating_sub(p.seq + 1);
        }
        if let Some(round_trip_ns) = loop_round_trip_ns(state, previous) {
            self.round_trips_us.push(round_trip_ns as f64 * 1e-3);
        }
        for t in state.tension_n {
            self.tension_range_n = [self.tension_range_n[0].min(t), self.tension_range_n[1].max(t)];
        }
        self.safe_mode_states += u64::from(state.flags & STATE_SAFE_MODE != 0);
        self.held_commands += u64::from(state.flags & STATE_HELD_COMMAND != 0);
        self.last_state = Some(*state);
    }

    /// Takes one command.
    pub fn command(&mut self, command: &TensionCommand) {
        self.commands += 1;
        let error = (command.q_rad - command.q_d_rad).to_degrees();
        self.error_sq_sum += error * error;
        self.error_max = self.error_max.max(error.abs());
        self.saturated_commands += u64::from(command.flags & COMMAND_SATURATED != 0);
    }

    /// The window's line (`None` before its first state), and a fresh window of the same run.
    pub fn close(&mut self) -> Option<WatchLine> {
        let window = std::mem::replace(self, Self::new(&self.run_id));
        let last = window.last_state?;
        let mut round_trips = window.round_trips_us;
        round_trips.sort_by(f64::total_cmp);
        let joints = (last.joints as usize).min(last.alpha_rad.len());
        let commands = window.commands as f64;
        Some(WatchLine {
            run_id: window.run_id,
            sim_time_s: last.sim_time_s,
            states: window.states,
            states_unseen: window.states_unseen,
            commands: window.commands,
            alpha_deg: last.alpha_rad[..joints].iter().map(|a| a.to_degrees()).collect(),
            tension_n: last.tension_n,
            tension_range_n: window.tension_range_n,
            safe_mode_states: window.safe_mode_states,
            held_commands: window.held_commands,
            saturated_commands: window.saturated_commands,
            round_trip_p50_us: round_trips.get(round_trips.len() / 2).copied(),
            round_trip_max_us: round_trips.last().copied(),
            tracking_error_rms_deg: (window.commands > 0).then(|| (window.error_sq_sum / commands).sqrt()),
            tracking_error_max_deg: (window.commands > 0).then_some(window.error_max),
        })
    }
}

impl WatchLine {
    /// The line for a person: one row per window, fixed columns.
    pub fn human(&self) -> String {
        let us = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.0}"));
        let deg = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
        let alpha: Vec<String> = self.alpha_deg.iter().map(|a| format!("{a:.3}")).collect();
        let mut line = format!(
            "t {:7.3} s  states {:5} (unseen {})  commands {:5}  α [{}]°  f [{:.2}, {:.2}] N  round trip p50 {} max {} µs  error rms {} max {}°",
            self.sim_time_s,
            self.states,
            self.states_unseen,
            self.commands,
            alpha.join(", "),
            self.tension_n[0],
            self.tension_n[1],
            us(self.round_trip_p50_us),
            us(self.round_trip_max_us),
            deg(self.tracking_error_rms_deg),
            deg(self.tracking_error_max_deg),
        );
        for (count, what) in [
            (self.safe_mode_states, "safe-mode states"),
            (self.held_commands, "held commands"),
            (self.saturated_commands, "saturated"),
        ] {
            if count > 0 {
                line.push_str(&format!("  {what} {count}"));
            }
        }
        line
    }
}

/// The plant's round trip that `state` reports: its answer stamp is of the answer to the state
/// before it, so only consecutive states pair (ns, on the plant's clock).
pub fn loop_round_trip_ns(state: &JointState, previous: Option<&JointState>) -> Option<u64> {
    let p = previous?;
    (p.seq + 1 == state.seq && state.answer_received_ns != 0)
        .then(|| state.answer_received_ns.saturating_sub(p.publish_stamp_ns))
}

/// A sample a subscriber's callback hands to the watching thread.
#[derive(Debug, Clone)]
enum Seen {
    State(String, JointState),
    Command(String, TensionCommand),
}

impl Seen {
    /// The run it belongs to.
    fn run_id(&self) -> &str {
        let (Self::State(id, _) | Self::Command(id, _)) = self;
        id
    }
}

/// The run id in a key `xneck/<run-id>/...`.
fn run_of(key: &str) -> String {
    key.split('/').nth(1).unwrap_or_default().to_string()
}

/// The watcher's Zenoh configuration: a client of the hosts at `connect` (a peer would hear only
/// the host it connects to: peers do not route between other peers, clients are served by theirs),
/// trying for up to `wait_s`, scouting nothing.
fn zenoh_config(connect: &[String], wait_s: f64) -> Result<zenoh::Config, GatewayError> {
    let mut z = zenoh::Config::default();
    let json = serde_json::to_string(connect).unwrap_or_default();
    for (key, value) in [
        ("mode", "\"client\"".to_string()),
        ("connect/endpoints", json),
        ("connect/timeout_ms", format!("{}", (wait_s * 1e3) as u64)),
        ("connect/retry", "{period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2}".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ] {
        z.insert_json5(key, &value)
            .map_err(|e| GatewayError::Zenoh { what: key.into(), detail: e.to_string() })?;
    }
    Ok(z)
}

/// Where a subscriber's callback hands what it decoded.
trait Hand<T>: Send + Sync + 'static {
    fn hand(&self, seen: T);
}

impl Hand<Seen> for SyncSender<Seen> {
    /// The loop streams: a full queue drops (the sequence gaps count it).
    fn hand(&self, seen: Seen) {
        let _ = self.try_send(seen);
    }
}

impl Hand<String> for Sender<String> {
    /// The run's Stop: never dropped, whatever the loop streams queued.
    fn hand(&self, run: String) {
        let _ = self.send(run);
    }
}

/// Subscribes to `stream` of `run` (every run: `None`), decoding with `decode` in the callback.
fn subscribe<T: 'static>(
    session: &zenoh::Session,
    run: Option<&RunServices>,
    stream: Stream,
    sender: impl Hand<T>,
    decode: fn(String, &[u8]) -> Option<T>,
) -> Result<zenoh::pubsub::Subscriber<()>, GatewayError> {
    let key = run.map_or_else(|| stream.key_in_every_run(), |run| stream.service(run));
    session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            if let Some(seen) = decode(run_of(sample.key_expr().as_str()), &sample.payload().to_bytes()) {
                sender.hand(seen);
            }
        })
        .wait()
        .map_err(|e| GatewayError::Zenoh { what: key, detail: e.to_string() })
}

/// Whether the session has a link to at least one host (the watcher's peers or routers).
fn linked(session: &zenoh::Session) -> bool {
    let info = session.info();
    info.peers_zid().wait().next().is_some() || info.routers_zid().wait().next().is_some()
}

/// Watches until the run stops, `duration_s` passes or `stop` is set, handing every window's
/// line to `print` and, with `live`, every state and command of the run to the live view.
/// Fails when no state arrived within `wait_s`.
pub fn watch(
    options: &WatchOptions,
    stop: &StopFlag,
    live: Option<&mut LiveView>,
    mut print: impl FnMut(&WatchLine),
) -> Result<WatchEnd, GatewayError> {
    let setting = |field, rule: String| GatewayError::Config(GatewaySettingError { field, rule });
    if options.connect.is_empty() {
        return Err(setting("connect", "name at least one endpoint of a host of the run".into()));
    }
    if let Some(bad) = options.connect.iter().find(|e| e.parse::<zenoh::config::EndPoint>().is_err()) {
        return Err(setting("connect", not_an_endpoint(bad)));
    }
    if !(options.window_s > 0.0 && options.window_s.is_finite()) {
        return Err(setting("window_s", "must be a positive number of seconds".into()));
    }
    if !(options.link_lost_s > 0.0 && options.link_lost_s.is_finite()) {
        return Err(setting("link_lost_s", "must be a positive number of seconds".into()));
    }
    let run = match &options.run_id {
        Some(id) => Some(RunServices::new(id).map_err(|e| setting("run_id", e.to_string()))?),
        None => None,
    };
    let session = zenoh::open(zenoh_config(&options.connect, options.wait_s)?)
        .wait()
        .map_err(|e| GatewayError::Zenoh { what: "opening the session".into(), detail: e.to_string() })?;
    let (sender, queue) = std::sync::mpsc::sync_channel(QUEUE);
    let (stop_sender, stops) = std::sync::mpsc::channel();
    let subscribers = [
        subscribe(&session, run.as_ref(), Stream::JointState, sender.clone(), |run, b| {
            wire::decode::<JointState>(b).ok().map(|(_, s)| Seen::State(run, s))
        })?,
        subscribe(&session, run.as_ref(), Stream::TensionCommand, sender, |run, b| {
            wire::decode::<TensionCommand>(b).ok().map(|(_, c)| Seen::Command(run, c))
        })?,
        subscribe(&session, run.as_ref(), Stream::Control, stop_sender, |run, b| {
            let stop = wire::decode::<RunControl>(b).ok()?.1.command() == Some(RunCommand::Stop);
            stop.then_some(run)
        })?,
    ];
    let queues = Queues { samples: &queue, stops: &stops };
    let ended = follow(options, stop, queues, || linked(&session), live, &mut print);
    drop(subscribers);
    let _ = session.close().wait();
    ended
}

/// What the callbacks queue: the loop streams' samples (bounded) and the runs' Stops (never
/// dropped).
#[derive(Clone, Copy)]
struct Queues<'a> {
    samples: &'a Receiver<Seen>,
    stops: &'a Receiver<String>,
}

/// The run being watched: its open window, when that began, and its newest state.
struct Watched {
    window: Window,
    since: Instant,
    previous: Option<JointState>,
}

impl Watched {
    /// Takes one sample of the run into the window and the live view.
    fn take(&mut self, seen: Seen, live: Option<&mut LiveView>) {
        match seen {
            Seen::State(_, state) => {
                self.window.state(&state, self.previous.as_ref());
                if let Some(live) = live {
                    live.on_state(&state, loop_round_trip_ns(&state, self.previous.as_ref()));
                }
                self.previous = Some(state);
            }
            Seen::Command(_, command) => {
                self.window.command(&command);
                // Timed by the newest state: the one it answers, unless the next one overtook it.
                if let (Some(live), Some(newest)) = (live, &self.previous) {
                    live.on_command(&command, newest.sim_time_s);
                }
            }
        }
    }
}

/// The watching loop over what the callbacks queue; `linked` says whether a host of the run is
/// linked.
fn follow(
    options: &WatchOptions,
    stop: &StopFlag,
    queues: Queues,
    linked: impl Fn() -> bool,
    mut live: Option<&mut LiveView>,
    print: &mut impl FnMut(&WatchLine),
) -> Result<WatchEnd, GatewayError> {
    let started = Instant::now();
    let window_length = Duration::from_secs_f64(options.window_s);
    let link_lost_after = Duration::from_secs_f64(options.link_lost_s);
    let mut run: Option<Watched> = None;
    let mut was_linked = false;
    let mut unlinked_since: Option<Instant> = None;
    let mut link_checked: Option<Instant> = None;
    loop {
        if stop.is_set() {
            return Ok(finish(run, print, WatchEnd::Interrupted));
        }
        // The run's Stop, after every sample queued before it.
        if let Some(watched) = run.as_mut() {
            match queues.stops.try_recv() {
                Ok(id) if id == watched.window.run_id => {
                    while let Ok(seen) = queues.samples.try_recv() {
                        if seen.run_id() == id {
                            watched.take(seen, live.as_deref_mut());
                        }
                    }
                    return Ok(finish(run, print, WatchEnd::RunStopped));
                }
                Ok(_) | Err(TryRecvError::Empty | TryRecvError::Disconnected) => {}
            }
        }
        // Looked at every `POLL`, not per sample (it walks Zenoh's transports).
        if link_checked.is_none_or(|t| t.elapsed() >= POLL) {
            link_checked = Some(Instant::now());
            if linked() {
                (was_linked, unlinked_since) = (true, None);
            } else if was_linked
                && unlinked_since.get_or_insert_with(Instant::now).elapsed() >= link_lost_after
            {
                if run.is_none() {
                    return Err(GatewayError::Zenoh {
                        what: "watching".into(),
                        detail: format!(
                            "the link to the run's host closed and stayed down {} s before any state came",
                            options.link_lost_s
                        ),
                    });
                }
                return Ok(finish(run, print, WatchEnd::LinkLost));
            }
        }
        match &mut run {
            None if started.elapsed().as_secs_f64() > options.wait_s => {
                return Err(GatewayError::Zenoh {
                    what: "watching".into(),
                    detail: format!(
                        "no state of a run within {} s (is the endpoint a host of the run, and does the run's state cross hosts?)",
                        options.wait_s
                    ),
                });
            }
            Some(watched) if watched.since.elapsed() >= window_length => {
                if let Some(line) = watched.window.close() {
                    print(&line);
                }
                watched.since += window_length;
            }
            _ => {}
        }
        if let (Some(limit), Some(watched)) = (options.duration_s, &run)
            && watched.since.elapsed().as_secs_f64() >= limit
        {
            return Ok(finish(run, print, WatchEnd::Duration));
        }
        let seen = match queues.samples.recv_timeout(POLL) {
            Ok(seen) => seen,
            Err(RecvTimeoutError::Timeout) => continue,
            Err(RecvTimeoutError::Disconnected) => return Ok(finish(run, print, WatchEnd::Interrupted)),
        };
        if run.is_none() && matches!(seen, Seen::State(..)) {
            let window = Window::new(seen.run_id());
            run = Some(Watched { window, since: Instant::now(), previous: None });
        }
        if let Some(watched) = run.as_mut().filter(|w| w.window.run_id == seen.run_id()) {
            watched.take(seen, live.as_deref_mut());
        }
    }
}

/// Prints the last, partial window and says why the watch ended.
fn finish(run: Option<Watched>, print: &mut impl FnMut(&WatchLine), end: WatchEnd) -> WatchEnd {
    if let Some(line) = run.and_then(|mut watched| watched.window.close()) {
        print(&line);
    }
    end
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, published_ns: u64, answer_ns: u64, tension: [f64; 2], flags: u32) -> JointState {
        let mut s = JointState::new(seq, seq as f64 * 1e-3, &[0.1, -0.2], &[0.0, 0.0], tension);
        s.publish_stamp_ns = published_ns;
        s.answer_received_ns = answer_ns;
        s.flags = flags;
        s
    }

    fn command(q: f64, q_d: f64, flags: u32) -> TensionCommand {
        TensionCommand { q_rad: q, q_d_rad: q_d, flags, ..bytemuck::Zeroable::zeroed() }
    }

    #[test]
    fn a_window_gives_the_plants_round_trip_the_gaps_and_the_tracking_error() {
        let mut w = Window::new("run");
        assert_eq!(w.close(), None, "no state, no line");
        let s0 = state(0, 1_000_000, 0, [10.0, 20.0], 0);
        // State 1 says the answer to state 0 came 300 µs after state 0 was published.
        let s1 = state(1, 2_000_000, 1_300_000, [12.0, 18.0], 0);
        // States 2 and 3 never reached the watcher; state 4 was after a held command, safe mode.
        let s4 = state(4, 5_000_000, 4_900_000, [5.0, 5.0], STATE_HELD_COMMAND | STATE_SAFE_MODE);
        let s5 = state(5, 6_000_000, 5_100_000, [5.0, 5.0], 0);
        w.state(&s0, None);
        w.state(&s1, Some(&s0));
        w.state(&s4, Some(&s1));
        w.state(&s5, Some(&s4));
        w.command(&command(0.01, 0.0, 0));
        w.command(&command(0.0, 0.02, COMMAND_SATURATED));
        let line = w.close().unwrap();
        assert_eq!((line.states, line.states_unseen, line.commands), (4, 2, 2));
        // Round trips: 300 µs (1 after 0) and 100 µs (5 after 4); none across the gap.
        assert_eq!(line.round_trip_p50_us, Some(300.0));
        assert_eq!(line.round_trip_max_us, Some(300.0));
        assert_eq!(line.tension_range_n, [5.0, 20.0]);
        assert_eq!(line.tension_n, [5.0, 5.0]);
        assert_eq!((line.safe_mode_states, line.held_commands, line.saturated_commands), (1, 1, 1));
        let (e1, e2) = (0.01f64.to_degrees(), 0.02f64.to_degrees());
        assert!((line.tracking_error_max_deg.unwrap() - e2).abs() < 1e-12);
        assert!((line.tracking_error_rms_deg.unwrap() - ((e1 * e1 + e2 * e2) / 2.0).sqrt()).abs() < 1e-12);
        assert_eq!(line.alpha_deg.len(), 2);
        assert!(line.human().contains("safe-mode states 1"), "{}", line.human());
        assert_eq!(w.close(), None, "closing starts an empty window");
    }

    fn options(link_lost_s: f64) -> WatchOptions {
        let connect = vec!["tcp/127.0.0.1:1".into()];
        WatchOptions { connect, run_id: None, window_s: 60.0, duration_s: None, wait_s: 60.0, link_lost_s }
    }

    /// Follows what is queued in `samples` and `stops` with the link as `linked` says; returns
    /// the end and the lines printed.
    fn follow_queued(
        samples: &[Seen],
        stops: &[&str],
        link_lost_s: f64,
        linked: impl Fn() -> bool,
    ) -> (Result<WatchEnd, GatewayError>, Vec<WatchLine>) {
        let (sample_sender, sample_queue) = std::sync::mpsc::sync_channel(samples.len().max(1));
        let (stop_sender, stop_queue) = std::sync::mpsc::channel();
        samples.iter().for_each(|seen| sample_sender.hand(seen.clone()));
        // The sample queue is full: one more state is dropped, the Stops are not.
        if !samples.is_empty() {
            sample_sender.hand(Seen::State("run".into(), state(99, 0, 0, [0.0; 2], 0)));
        }
        stops.iter().for_each(|id| stop_sender.hand(id.to_string()));
        let mut lines = Vec::new();
        let queues = Queues { samples: &sample_queue, stops: &stop_queue };
        let never = StopFlag::never();
        let end = follow(&options(link_lost_s), &never, queues, linked, None, &mut |l| lines.push(l.clone()));
        (end, lines)
    }

    #[test]
    fn the_runs_stop_ends_the_watch_after_every_sample_queued_before_it_even_with_the_queue_full() {
        let states: Vec<Seen> =
            (0..5).map(|k| Seen::State("run".into(), state(k, 0, 0, [1.0; 2], 0))).collect();
        let (end, lines) = follow_queued(&states, &["another-run", "run"], 60.0, || true);
        assert_eq!(end.unwrap(), WatchEnd::RunStopped);
        assert_eq!(lines.len(), 1, "the last, partial window");
        assert_eq!((lines[0].run_id.as_str(), lines[0].states), ("run", 5));
    }

    #[test]
    fn a_link_down_longer_than_link_lost_s_ends_the_watch_and_a_stop_of_another_run_does_not() {
        let linked = std::cell::Cell::new(true);
        let states = [Seen::State("run".into(), state(0, 0, 0, [1.0; 2], 0))];
        let (end, lines) = follow_queued(&states, &["another-run"], 0.1, || linked.replace(false));
        assert_eq!(end.unwrap(), WatchEnd::LinkLost);
        assert_eq!(lines.iter().map(|l| l.states).sum::<u64>(), 1);
        // Linked once, then down before any state came: an error that names the cause.
        let linked = std::cell::Cell::new(true);
        let error = follow_queued(&[], &[], 0.1, || linked.replace(false)).0.unwrap_err();
        assert!(error.to_string().contains("before any state came"), "{error}");
    }

    #[test]
    fn a_link_lost_time_that_is_not_a_positive_number_is_refused_naming_the_field() {
        for link_lost_s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let error = watch(&options(link_lost_s), &StopFlag::never(), None, |_| {}).unwrap_err();
            assert!(error.to_string().contains("link_lost_s"), "{error}");
        }
    }

    #[test]
    fn a_state_without_an_answer_gives_no_round_trip() {
        let mut w = Window::new("run");
        let s0 = state(0, 1_000_000, 0, [10.0, 10.0], 0);
        w.state(&s0, None);
        w.state(&state(1, 2_000_000, 0, [10.0, 10.0], 0), Some(&s0));
        let line = w.close().unwrap();
        assert_eq!((line.round_trip_p50_us, line.tracking_error_rms_deg), (None, None));
        assert!(line.human().contains("round trip p50 - max - µs"), "{}", line.human());
    }

    #[test]
    fn the_run_id_is_the_keys_second_chunk() {
        assert_eq!(run_of("xneck/split-ctrl-1/arm/state"), "split-ctrl-1");
    }
}
