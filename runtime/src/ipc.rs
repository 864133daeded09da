//! Thin layer over iceoryx2: one node per process, and for every stream a publisher with the
//! notifier that wakes its readers ([`Outlet`]) or a subscriber with its listener ([`Inlet`]).
//!
//! Each user's runs live under an iceoryx2 root of their own (`/tmp/xneck-<uid>/`, 0700, or
//! [`IPC_ROOT_ENV`]), and each run gets its own iceoryx2 file prefix (`xneck<uid>_<run-id>_`), so
//! the shared-memory and node files of a run can be found, checked for leaks and cleaned after a
//! crash without touching any other run or any other user's, and another user's runs neither
//! block nor see them. The run's files are made private (0600, directories 0700) once iceoryx2
//! created them; each process of a run leaves an owner record under the root, so a run is only
//! cleaned as stale once none of its processes lives ([`clean_stale_runs`]). Sending and
//! receiving allocate nothing; waiting blocks on the listener (no busy polling) unless the
//! [`WaitStrategy`] says otherwise.
//!
//! Waiter flags ([`WaitStrategy::WaiterFlag`], [`WaitStrategy::Predictive`]): a reader that may
//! block announces it on a small side stream of its service (`<service>/waiters`) before it
//! blocks, and announces that it spins again when it stops blocking. A writer skips the notify
//! (a `sendto` on iceoryx2's event socket, and a wake-up of nobody) while every reader of its
//! stream is known to spin. The protocol is the futex one: the reader publishes "waiting", then
//! re-checks its subscriber; the writer publishes the sample, then reads the flags; a SeqCst fence
//! on each side between the two steps means at least one of them sees the other, so a sample is
//! never left without a wake-up. A reader the writer has not heard from (or any reader of another
//! strategy) is always notified.
//!
//! Futex wake-ups ([`WaitStrategy::Futex`]): every stream also has a [`WakeWord`] in a small
//! shared-memory object of the run (`<prefix><tag of the service>.fx`, removed with the run's
//! bookkeeping by [`finish_run`]). Every writer bumps it after each sample and wakes it only
//! while a reader sleeps on it; a futex reader has no iceoryx2 listener and is registered as a
//! reader that never needs the notify, so a stream read only by futex readers (and polled ones)
//! costs its writer no `sendto`. Its sleeps are bounded by the same safety net as a waiter-flag
//! reader's, and a sleep the net ends with a sample waiting and the word unmoved is counted as a
//! lost wake-up.

use crate::futex::{SharedSegment, Waited, WakeWord};
use crate::services::{MAX_PUBLISHERS, MAX_SUBSCRIBERS, RECORDER_BUFFER, RunServices};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::cell::Cell;
use std::fmt::Debug;
use std::path::PathBuf;
use std::sync::atomic::{Ordering, fence};
use std::time::{Duration, Instant};

/// Failures of the IPC layer, with the service they concern.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Creating the node, a service or a port failed, or the run's root directory is unusable.
    #[error("iceoryx2 set-up of '{what}': {detail}{hint}")]
    Setup {
        /// Node or service name.
        what: String,
        /// iceoryx2's message.
        detail: String,
        /// What to check, starting with " — " (the root directory and file prefix used, and
        /// what may be in the way); empty when there is nothing to add.
        hint: String,
    },
    /// Sending or receiving failed at run time.
    #[error("iceoryx2 transfer on '{what}': {detail}")]
    Transfer {
        /// Service name.
        what: String,
        /// iceoryx2's message.
        detail: String,
    },
}

fn setup(what: &str, e: impl Debug) -> IpcError {
    IpcError::Setup { what: what.to_string(), detail: format!("{e:?}"), hint: String::new() }
}

pub use crate::realtime::monotonic_ns;
pub use xneck_common::settings::WaitStrategy;

/// How one reader waited over a run (in its process's report): where it found its samples, and
/// for [`WaitStrategy::Auto`] what it measured and chose.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[serde(deny_unknown_fields)]
pub struct WaitReport {
    /// The reader's strategy.
    pub strategy: WaitStrategy,
    /// Samples already there when the reader asked.
    pub ready: u64,
    /// Samples found while spinning: no wake-up needed.
    pub spun: u64,
    /// Samples found after blocking: a wake-up (notify or timer) was needed.
    pub woken: u64,
    /// `auto`: the measured lateness of its timed wake-ups at the end (decaying maximum, µs);
    /// its lead before a predicted sample is this plus 5 µs, at most half a period.
    pub auto_wake_late_us: Option<f64>,
    /// `auto`: how late samples came past their prediction at the end (decaying maximum, µs);
    /// its spin past the prediction is this plus 5 µs, at most a quarter period.
    pub auto_arrival_late_us: Option<f64>,
    /// `auto`: times it found the stream unpredictable and blocked as `event` for a while.
    pub auto_fallbacks: u64,
}

/// How long [`WaitStrategy::Hybrid`] and [`WaitStrategy::WaiterFlag`] spin before they block.
const HYBRID_SPIN: Duration = Duration::from_micros(50);
/// [`WaitStrategy::Predictive`]: how early before the predicted sample the reader wakes from
/// its sleep (covers the timer's overshoot: 50 µs is the default timer slack of a normal
/// thread). Short enough that at 10 kHz the reader still sleeps for part of the period: a
/// SCHED_FIFO reader that spins the whole period is throttled by the kernel
/// (sched_rt_runtime_us, 95 %) for tens of milliseconds every second.
const PREDICT_MARGIN: Duration = Duration::from_micros(50);
/// [`WaitStrategy::Predictive`]: how long past the predicted time the reader keeps spinning.
const PREDICT_SPIN_AFTER: Duration = Duration::from_micros(20);
/// [`WaitStrategy::Auto`]: added to the measured lateness of wake-ups and arrivals when sizing
/// the lead and the spin (the measurements are of past periods; the next may be a little worse).
const AUTO_GUARD: Duration = Duration::from_micros(5);
/// [`WaitStrategy::Auto`]: the spin past the predicted arrival is at most this fraction of the
/// period (1/4: both readers of a loop spinning their full share take half a core; a SCHED_FIFO
/// reader that spins the whole period is throttled by the kernel).
const AUTO_SPIN_SHARE_OF_PERIOD: u32 = 4;
/// [`WaitStrategy::Auto`]: the lead (how long before the predicted arrival the timer is set) is
/// at most this fraction of the period. It has to cover the timer's lateness (40–75 µs on the
/// project's VM, more than a quarter of a 10 kHz period), and only what is left of it after the
/// late wake-up is spun, so a long lead costs little where timers are late.
const AUTO_LEAD_SHARE_OF_PERIOD: u32 = 2;
/// [`WaitStrategy::Auto`]: the measured lateness decays by 1/16 per observation, so one late
/// wake-up widens the next windows and a few dozen quiet periods narrow them again.
const AUTO_DECAY_SHIFT: u32 = 4;
/// [`WaitStrategy::Auto`]: arrivals per verdict on whether spinning pays: a window in which
/// fewer than half of the samples were found without a wake-up (caught spinning, or already
/// there) sends the reader to block as `event` does
/// for [`AUTO_BLOCKING_ARRIVALS`] arrivals.
const AUTO_WINDOW: u32 = 256;
/// [`WaitStrategy::Auto`]: how many arrivals a reader blocks for before it tries spinning again,
/// after one verdict against spinning; each further verdict against it in a row doubles that,
/// up to [`AUTO_MAX_BACKOFF`] doublings (64 Ki arrivals: 6.5 s at 10 kHz). A trial window costs
/// up to two wake-ups per sample where `event` pays one, so where spinning never pays the trials
/// must become rare (without the doubling, a 10 kHz reader that never caught its samples spent
/// a fifth of its samples in trials: 16–23 fallbacks in 3 s, more misses than `event`).
const AUTO_BLOCKING_ARRIVALS: u32 = 1024;
/// [`WaitStrategy::Auto`]: at most this many doublings of [`AUTO_BLOCKING_ARRIVALS`].
const AUTO_MAX_BACKOFF: u32 = 6;
/// [`WaitStrategy::Auto`]: the wake-up lateness assumed before the first measurement (a normal
/// thread's default timer slack); measurements replace it within a few periods.
const AUTO_INITIAL_WAKE_LATE: Duration = Duration::from_micros(50);
/// Predictions from intervals longer than this are not made (a stream that paused).
const PREDICT_MAX_INTERVAL: Duration = Duration::from_secs(1);
/// Longest single block of a waiter-flag reader: a safety net, should the protocol ever lose a
/// wake-up (counted by [`Inlet::timed_out_with_sample`]).
const WAITER_SAFETY_NET: Duration = Duration::from_millis(10);
/// The file name ending of a stream's [`WakeWord`] object (after the run's prefix and a tag of
/// the service).
const FUTEX_SUFFIX: &str = ".fx";
/// Waiter-flag readers one writer keeps track of (every reader of a stream, with room to spare).
const WAITER_SLOTS: usize = MAX_SUBSCRIBERS + 1;

/// A reader's announcement on `<service>/waiters`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("xneck::WaiterFlag.v1")]
#[repr(C)]
struct WaiterFlag {
    /// Process id << 32 | the reader's number in its process (never 0).
    reader: u64,
    /// [`SPINNING`], [`WAITING`] or [`LEFT`].
    state: u32,
    reserved: u32,
}

const SPINNING: u32 = 0;
const WAITING: u32 = 1;
const LEFT: u32 = 2;

/// Numbers the waiter-flag readers of one process.
static NEXT_READER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);

/// The side stream of `service` that carries its readers' waiter flags.
fn waiters_service(service: &str) -> String {
    format!("{service}/waiters")
}

/// Environment variable: the directory under which this process's runs keep their iceoryx2
/// files (node, service and socket files) instead of the user's default `/tmp/xneck-<uid>/`.
///
/// Read once per process; every process of a run must see the same value (the launcher's
/// children inherit it). A relative path is taken from the working directory at that moment.
/// Tests give each test a directory of its own with it: the shared-memory files of its runs in
/// /dev/shm then carry a tag of the directory too ([`file_prefix`]), so runs under two roots
/// never share a file, and [`leftover_files`], [`finish_run`] and [`clean_stale_runs`] see only
/// the runs under this root.
pub const IPC_ROOT_ENV: &str = "XNECK_IPC_ROOT";

/// The longest iceoryx2 root and file prefix together. An event listener's socket is
/// `<root><prefix><listener id><EVENT_SUFFIX>` and a Unix socket's path has at most 108 bytes;
/// the id is a u128 in decimal whose top bits count the ids the process made: 31 digits in a
/// young process, 32 after about 130 ids, 33 after about 1260, 34 after about 12600. 72 holds up
/// to 33 digits, hundreds of runs of one launcher (measured: at 72 a process failed at its
/// 12600th id, `ResourceCreationFailed`; with `.event`, at 70 at its 1260th).
pub const MAX_ROOT_AND_PREFIX_LEN: usize = 72;

/// The suffix of an event listener's socket: iceoryx2's default `.event` shortened, so the
/// per-user root and prefix still leave room for a 44-character run id under uid 1000.
const EVENT_SUFFIX: &[u8] = b".ev";

/// Where this process's runs live: the iceoryx2 root and the start of every file name.
#[derive(Debug)]
struct IpcRoot {
    /// The directory, absolute, with a trailing `/` (iceoryx2's form).
    dir: String,
    /// `xneck<uid>_` under the default root, `xneck<uid>-<hash of the root>_` under another.
    stem: String,
}

/// The root of this process, resolved once ([`IPC_ROOT_ENV`], else `/tmp/xneck-<uid>/`).
fn ipc_root_state() -> &'static IpcRoot {
    static ROOT: std::sync::OnceLock<IpcRoot> = std::sync::OnceLock::new();
    ROOT.get_or_init(|| {
        let uid = nix::unistd::geteuid().as_raw();
        let chosen = std::env::var_os(IPC_ROOT_ENV).filter(|v| !v.is_empty()).map(PathBuf::from);
        match chosen {
            None => IpcRoot { dir: format!("/tmp/xneck-{uid}/"), stem: format!("xneck{uid}_") },
            Some(path) => {
                let absolute = if path.is_absolute() {
                    path
                } else {
                    std::env::current_dir().unwrap_or_else(|_| PathBuf::from("/")).join(path)
                };
                // `components` drops `.`, repeated and trailing slashes: one directory, one tag.
                let normal: PathBuf = absolute.components().collect();
                let dir = format!("{}/", normal.to_string_lossy().trim_end_matches('/'));
                let stem = format!("xneck{uid}-{:08x}_", fnv1a(dir.as_bytes()));
                IpcRoot { dir, stem }
            }
        }
    })
}

/// FNV-1a, 32 bits: a tag of the root that every process computes alike (std's hashers promise
/// no stable output).
fn fnv1a(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0x811c_9dc5, |h, &b| (h ^ u32::from(b)).wrapping_mul(0x0100_0193))
}

/// The iceoryx2 root directory of this process's runs (see [`IPC_ROOT_ENV`]).
pub fn ipc_root() -> PathBuf {
    PathBuf::from(&ipc_root_state().dir)
}

/// The longest run id (with `.<domain>` in a named domain) whose files fit under this process's
/// root ([`MAX_ROOT_AND_PREFIX_LEN`]), at most [`crate::services::MAX_RUN_ID_LEN`].
pub fn max_run_id_len() -> usize {
    let root = ipc_root_state();
    MAX_ROOT_AND_PREFIX_LEN
        .saturating_sub(root.dir.len() + root.stem.len() + 1)
        .min(crate::services::MAX_RUN_ID_LEN)
}

/// The iceoryx2 file prefix of a run: every file the run creates starts with it, in /dev/shm and
/// under [`ipc_root`]: `xneck<uid>_<run-id>_`, so two users' runs never share a file (with
/// [`IPC_ROOT_ENV`] set, `xneck<uid>-<tag of the root>_<run-id>_`). A named domain adds
/// `.<domain>` to the run id (a character no run id has, so no domain's prefix starts with
/// another's).
pub fn file_prefix(run: &RunServices) -> String {
    let stem = &ipc_root_state().stem;
    match run.domain() {
        None => format!("{stem}{}_", run.run_id()),
        Some(domain) => format!("{stem}{}.{domain}_", run.run_id()),
    }
}

/// What to check when an iceoryx2 set-up under `prefix` fails (appended to its message).
fn root_hint(prefix: &str) -> String {
    let dir = &ipc_root_state().dir;
    // A socket path with the longest id (39 digits) would not fit: the length may be the cause.
    let length = dir.len() + prefix.len();
    let long = if length + 39 + EVENT_SUFFIX.len() > 108 {
        format!(
            "; or an event socket's path is too long (root and prefix take {length} of its 108 \
             characters, the id more the more ids the process made): a shorter run id helps"
        )
    } else {
        String::new()
    };
    format!(
        " — under {dir} (file prefix {prefix}): check that this directory is yours and writable; \
         files of a crashed run there or in /dev/shm may be in the way (the next `xneck run` \
         removes them, or remove {dir} while no run of yours is active; {IPC_ROOT_ENV} chooses \
         another directory){long}"
    )
}

impl IpcError {
    /// A set-up error with the root's hint, unless it has one.
    fn with_hint(self, prefix: &str) -> Self {
        match self {
            IpcError::Setup { what, detail, hint } if hint.is_empty() => {
                IpcError::Setup { what, detail, hint: root_hint(prefix) }
            }
            other => other,
        }
    }
}

/// Creates the root (0700) if it is missing and checks that it is this user's own directory
/// (not a link, no one else's); one that is open to others is closed to 0700.
fn prepare_root(dir: &str) -> Result<(), String> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    // Without its trailing `/`: through that, a link would be looked at as what it points to.
    let trimmed = dir.trim_end_matches('/');
    let path = std::path::Path::new(if trimmed.is_empty() { "/" } else { trimmed });
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(path)
        .map_err(|e| format!("cannot create {dir}: {e}"))?;
    let meta = std::fs::symlink_metadata(path).map_err(|e| format!("cannot look at {dir}: {e}"))?;
    if meta.file_type().is_symlink() {
        return Err(format!("{dir} is a symbolic link, not a directory of its own"));
    }
    if !meta.is_dir() {
        return Err(format!("{dir} is not a directory"));
    }
    let uid = nix::unistd::geteuid().as_raw();
    if meta.uid() != uid {
        return Err(format!("{dir} belongs to uid {}, not to this user (uid {uid})", meta.uid()));
    }
    if meta.mode() & 0o077 != 0 {
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o700))
            .map_err(|e| format!("cannot make {dir} private (0700): {e}"))?;
    }
    Ok(())
}

/// The iceoryx2 settings every run starts from: iceoryx2's defaults, set explicitly rather than
/// looked up in configuration files, so a run does not depend on (or warn about) what the
/// machine has under /etc or the home directory; the root is this process's ([`ipc_root`]).
fn base_config() -> &'static Config {
    static BASE: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    BASE.get_or_init(|| {
        let mut config = Config::default();
        if let Ok(suffix) = FileName::new(EVENT_SUFFIX) {
            config.global.service.event_connection_suffix = suffix;
        }
        let dir = &ipc_root_state().dir;
        // A root iceoryx2 cannot name stays iceoryx2's default; `run_config` refuses it.
        if let Ok(path) = iceoryx2::prelude::Path::new(dir.as_bytes()) {
            config.global.set_root_path(&path);
        }
        config
    })
}

/// The settings of `run`, its root prepared. Fails when the root is unusable or too long for
/// the run's prefix ([`MAX_ROOT_AND_PREFIX_LEN`]).
fn run_config(run: &RunServices) -> Result<Config, IpcError> {
    let root = ipc_root_state();
    let prefix = file_prefix(run);
    let what = || match run.domain() {
        None => format!("run {}", run.run_id()),
        Some(domain) => format!("run {} in domain {domain}", run.run_id()),
    };
    if base_config().global.root_path().as_bytes() != root.dir.as_bytes() {
        return Err(IpcError::Setup {
            what: what(),
            detail: format!("iceoryx2 does not take {} as its root directory", root.dir),
            hint: format!(" — set {IPC_ROOT_ENV} to a plain absolute path"),
        });
    }
    let length = root.dir.len() + prefix.len();
    if length > MAX_ROOT_AND_PREFIX_LEN {
        return Err(IpcError::Setup {
            what: what(),
            detail: format!(
                "the iceoryx2 root {} and the file prefix {prefix} are {length} characters together, \
                 more than the {MAX_ROOT_AND_PREFIX_LEN} that fit a socket path",
                root.dir
            ),
            hint: format!(
                " — use a run id (experiment name) of at most {} characters, or set {IPC_ROOT_ENV} \
                 to a shorter directory",
                max_run_id_len()
            ),
        });
    }
    prepare_root(&root.dir).map_err(|detail| IpcError::Setup {
        what: "the iceoryx2 root".to_string(),
        detail,
        hint: root_hint(&prefix),
    })?;
    let mut config = base_config().clone();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| setup(&prefix, e))?;
    Ok(config)
}

/// Files of `run` still present in /dev/shm or under [`ipc_root`] (for leak checks), its owner
/// records included. They are found by [`file_prefix`], so the files of a run whose prefix begins
/// with this one's (its run id or domain extends this one's after a `_`) are listed too.
pub fn leftover_files(run: &RunServices) -> Vec<PathBuf> {
    let prefix = file_prefix(run);
    let mut found = Vec::new();
    for_each_file(|path, name| {
        if name.starts_with(&prefix) {
            found.push(path.to_path_buf());
        }
    });
    found
}

/// Calls `f` with every file (not directory) in /dev/shm and under [`ipc_root`], and its name.
fn for_each_file(mut f: impl FnMut(&std::path::Path, &str)) {
    let mut stack = vec![PathBuf::from("/dev/shm"), ipc_root()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for entry in entries.flatten() {
            let path = entry.path();
            // Not followed: a link under the root is not the run's.
            let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
            if is_dir {
                stack.push(path);
            } else {
                f(&path, &entry.file_name().to_string_lossy());
            }
        }
    }
}

/// Takes group and other access away from every file of `run` and every directory under the
/// root: iceoryx2 creates its node counter segment in /dev/shm with mode 0666 (no setting turns
/// that off) and its directories with 0750. Only bits are cleared, never set, so a file another
/// process of the run is still initializing is left as it is.
fn restrict_permissions(run: &RunServices) {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let restrict = |path: &std::path::Path| {
        if let Ok(meta) = std::fs::symlink_metadata(path)
            && !meta.file_type().is_symlink()
            && meta.mode() & 0o077 != 0
        {
            let _ = std::fs::set_permissions(path, std::fs::Permissions::from_mode(meta.mode() & 0o700));
        }
    };
    for path in leftover_files(run) {
        restrict(&path);
    }
    let mut stack = vec![ipc_root()];
    while let Some(dir) = stack.pop() {
        restrict(&dir);
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        stack.extend(entries.flatten().filter(|e| e.file_type().is_ok_and(|t| t.is_dir())).map(|e| e.path()));
    }
}

/// Directory under the root of the runs' owner records.
const OWNER_DIR: &str = "owners";
/// Suffix of an owner record, `<prefix><pid>.owner`.
const OWNER_SUFFIX: &str = ".owner";

/// Records this process as one of `run`'s (once per process and run): a run with a live
/// recorded process is never cleaned as stale ([`clean_stale_runs`]), even while it has no node
/// (the launcher before its first or after its last port). The record holds the process id and
/// its start time (so a recycled pid does not count).
fn record_owner(run: &RunServices) -> Result<(), String> {
    use std::io::Write;
    use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
    let dir = ipc_root().join(OWNER_DIR);
    match std::fs::DirBuilder::new().mode(0o700).create(&dir) {
        Err(e) if e.kind() != std::io::ErrorKind::AlreadyExists => {
            return Err(format!("cannot create {}: {e}", dir.display()));
        }
        _ => {}
    }
    let pid = std::process::id();
    let path = dir.join(format!("{}{pid}{OWNER_SUFFIX}", file_prefix(run)));
    let start = process_start_time(pid).map_or_else(String::new, |t| t.to_string());
    match std::fs::OpenOptions::new().write(true).create_new(true).mode(0o600).open(&path) {
        Ok(mut file) => file
            .write_all(format!("{pid} {start}\n").as_bytes())
            .map_err(|e| format!("{}: {e}", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(format!("cannot create {}: {e}", path.display())),
    }
}

/// The owner records of `run` (exactly its own, not those of a run whose prefix extends it):
/// their paths, and whether the process of each may be alive.
fn owners_of(run: &RunServices) -> Vec<(PathBuf, bool)> {
    let prefix = file_prefix(run);
    let Ok(entries) = std::fs::read_dir(ipc_root().join(OWNER_DIR)) else { return Vec::new() };
    entries
        .flatten()
        .filter_map(|entry| {
            let name = entry.file_name().to_string_lossy().into_owned();
            let pid = name.strip_prefix(&prefix)?.strip_suffix(OWNER_SUFFIX)?;
            let pid: u32 = pid.parse().ok().filter(|_| pid.bytes().all(|b| b.is_ascii_digit()))?;
            let path = entry.path();
            // A record that cannot be read or parsed (being written?) counts as alive.
            let alive = match std::fs::read_to_string(&path).ok().and_then(|text| parse_owner(&text)) {
                Some((recorded, start)) if recorded == pid => process_alive(pid, start),
                _ => true,
            };
            Some((path, alive))
        })
        .collect()
}

/// `<pid> <start time or nothing>` of an owner record.
fn parse_owner(text: &str) -> Option<(u32, Option<u64>)> {
    let mut fields = text.split_whitespace();
    let pid = fields.next()?.parse().ok()?;
    let start = match fields.next() {
        None => None,
        Some(t) => Some(t.parse().ok()?),
    };
    Some((pid, start))
}

/// Whether the owner record at `path` is one of `run`'s own (not a longer prefix's).
fn is_owner_record_of(run: &RunServices, path: &std::path::Path) -> bool {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.parent().and_then(|p| p.file_name()).is_some_and(|d| d == OWNER_DIR)
        && name
            .strip_prefix(&file_prefix(run))
            .and_then(|rest| rest.strip_suffix(OWNER_SUFFIX))
            .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// The start time of process `pid` (clock ticks after boot, /proc/<pid>/stat field 22).
fn process_start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold anything: count after it.
    stat.rsplit_once(')')?.1.split_whitespace().nth(19)?.parse().ok()
}

/// Whether process `pid` (started at `start`, when known) may still be alive. Anything not
/// known to be dead counts as alive.
fn process_alive(pid: u32, start: Option<u64>) -> bool {
    if std::path::Path::new("/proc/self/stat").exists() {
        let stat = match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
            Ok(stat) => stat,
            Err(e) => return e.kind() != std::io::ErrorKind::NotFound,
        };
        let Some((_, rest)) = stat.rsplit_once(')') else { return true };
        let mut fields = rest.split_whitespace();
        // A zombie has exited; only its exit status is left for its parent.
        if matches!(fields.next(), Some("Z" | "X" | "x")) {
            return false;
        }
        return match (start, fields.nth(18).and_then(|t| t.parse::<u64>().ok())) {
            (Some(recorded), Some(now)) => recorded == now,
            _ => true,
        };
    }
    let Ok(pid) = i32::try_from(pid) else { return true };
    !matches!(nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), None), Err(nix::errno::Errno::ESRCH))
}

/// Ends a run's iceoryx2 domain once every process of the run has exited: removes what dead
/// processes left, then the domain's node counter (iceoryx2 keeps that 16-byte segment on
/// purpose, one per file prefix, so a per-run prefix would otherwise leave one behind per run)
/// and the run's owner records, and returns any other file of the run still present — a leak,
/// or a process that is still alive (its files are then made private too, and the records
/// stay, so the run is not cleaned as stale while it lives).
pub fn finish_run(run: &RunServices) -> Vec<PathBuf> {
    // A process killed with SIGKILL leaves its node and ports behind: iceoryx2 removes them once
    // it can tell the owner is dead.
    if let Ok(config) = run_config(run) {
        remove_dead_nodes(&config);
    }
    let suffix = base_config().global.node.global_mgmt_suffix.to_string();
    let (bookkeeping, other): (Vec<PathBuf>, Vec<PathBuf>) = leftover_files(run).into_iter().partition(|p| {
        let name = p.to_string_lossy();
        name.ends_with(&suffix) || name.ends_with(FUTEX_SUFFIX) || is_owner_record_of(run, p)
    });
    if other.is_empty() {
        for path in bookkeeping {
            let _ = std::fs::remove_file(path);
        }
    } else {
        restrict_permissions(run);
    }
    other
}

/// A run [`clean_stale_runs`] found files of: its settings, its nodes (`None`: they cannot be
/// listed) and its owner records (path, whether the process may be alive).
struct Candidate {
    run: RunServices,
    config: Config,
    nodes: Option<NodeCount>,
    owners: Vec<(PathBuf, bool)>,
}

/// Cleans what crashed earlier runs under this process's root left behind (any run id, not
/// only the caller's; never another root's or another user's, whose file names differ): a run
/// none of whose processes is alive — no live node, no live process in its owner records — and
/// whose files are all older than `min_age` is over, so every file of it is removed (after
/// iceoryx2's own dead-node cleanup). A run with a younger file is skipped: it may be starting
/// right now (a node being created can look dead for a moment). A run without a dead node or an
/// owner record is not known to be a run, and is left alone. Returns the runs whose files were
/// removed: the run id, followed by `.<domain>` for a run in a named domain.
pub fn clean_stale_runs(min_age: Duration) -> Vec<String> {
    let stem = ipc_root_state().stem.clone();
    let mut candidates = std::collections::BTreeSet::new();
    for_each_file(|_, name| {
        let Some(rest) = name.strip_prefix(&stem) else { return };
        // The prefix (run id, then `.<domain>` in a named domain) ends at one of the
        // underscores; every split that parses is tried (a wrong one matches no node and no
        // record, and leaves the files alone).
        for (i, _) in rest.match_indices('_') {
            if let Some(run) = parse_prefix(&rest[..i]) {
                candidates.insert((run.run_id().to_string(), run.domain().map(str::to_string)));
            }
        }
    });
    let young = |p: &PathBuf| {
        std::fs::symlink_metadata(p)
            .and_then(|m| m.modified())
            .map_or(true, |t| t.elapsed().unwrap_or_default() < min_age)
    };
    let runs: Vec<Candidate> = candidates
        .into_iter()
        .filter_map(|(id, domain)| {
            let run = RunServices::new(&id).ok()?.in_domain(domain.as_deref()).ok()?;
            let config = run_config(&run).ok()?;
            let nodes = count_nodes(&config);
            let owners = owners_of(&run);
            Some(Candidate { run, config, nodes, owners })
        })
        .collect();
    // A run id or domain may contain `_`, so one run's prefix can begin another's (`xneck0_r_`
    // and `xneck0_r_x_`, `xneck0_r.d_` and `xneck0_r.d_x_`): a file under the longer prefix of a
    // run with nodes or owners (or whose nodes cannot be listed) is that run's, never the
    // shorter one's.
    let claimed: Vec<String> = runs
        .iter()
        .filter(|c| !c.owners.is_empty() || c.nodes.as_ref().is_none_or(|n| n.alive + n.dead > 0))
        .map(|c| file_prefix(&c.run))
        .collect();
    let own_files = |run: &RunServices| {
        let prefix = file_prefix(run);
        let mut files = leftover_files(run);
        files.retain(|path| {
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            !claimed.iter().any(|o| o.len() > prefix.len() && o.starts_with(&prefix) && name.starts_with(o))
        });
        files
    };
    let mut cleaned = Vec::new();
    for Candidate { run, config, nodes, owners } in &runs {
        // Nodes that cannot be listed, or one alive: in use. A live recorded process: in use,
        // nodes or not.
        let Some(NodeCount { alive: 0, dead }) = nodes else { continue };
        if owners.iter().any(|(_, alive)| *alive) {
            continue;
        }
        // A candidate that is not a run id (a longer split of a run's file names) has no node
        // and no record: never touched.
        if *dead == 0 && owners.is_empty() {
            continue;
        }
        if own_files(run).iter().any(young) {
            continue;
        }
        remove_dead_nodes(config);
        for file in own_files(run) {
            let _ = std::fs::remove_file(file);
        }
        cleaned.push(match run.domain() {
            None => run.run_id().to_string(),
            Some(domain) => format!("{}.{domain}", run.run_id()),
        });
    }
    cleaned
}

/// The run of a [`file_prefix`] without its `xneck<uid>_` and its final `_`: `<run-id>` or
/// `<run-id>.<domain>`; `None` if either part is not a valid name.
fn parse_prefix(text: &str) -> Option<RunServices> {
    let (id, domain) = match text.split_once('.') {
        None => (text, None),
        Some((id, domain)) => (id, Some(domain)),
    };
    RunServices::new(id).ok()?.in_domain(domain).ok()
}

/// The run's shared-memory object for futex words of `what` (at least `len` bytes):
/// `/dev/shm/<prefix><FNV-1a of what>.fx`, private to the user, removed by [`finish_run`] with
/// the run's bookkeeping (and by [`clean_stale_runs`] with a crashed run's files).
pub fn futex_segment(run: &RunServices, what: &str, len: usize) -> Result<SharedSegment, IpcError> {
    let prefix = file_prefix(run);
    let name = format!("{prefix}{:08x}{FUTEX_SUFFIX}", fnv1a(what.as_bytes()));
    SharedSegment::open(&name, len).map_err(|e| IpcError::Setup {
        what: what.to_string(),
        detail: format!("the futex word /dev/shm/{name}: {e}"),
        hint: root_hint(&prefix),
    })
}

/// One process's node in a run. Its ports are single-threaded (`ipc::Service`) unless `S` says
/// otherwise: an `ipc_threadsafe::Service` node's outlets may be used from any thread (the
/// gateway publishes from Zenoh's callbacks). Both kinds share the same shared memory, so their
/// ports talk to each other.
#[derive(Debug)]
pub struct RunNode<S: Service = ipc::Service> {
    node: Node<S>,
    config: Config,
    depth: usize,
    run: RunServices,
    /// The run's [`file_prefix`], for the hint of a set-up error.
    prefix: String,
}

impl RunNode {
    /// Creates the node `name` in `run` after removing what dead nodes of the same run left behind.
    ///
    /// Prepares the run's root directory ([`ipc_root`], 0700) and records this process as one of
    /// the run's (so [`clean_stale_runs`] leaves the run alone while the process lives); the run's
    /// files are then made private (iceoryx2 creates some of them open to everyone).
    pub fn new(run: &RunServices, name: &str) -> Result<Self, IpcError> {
        Self::create(run, name)
    }
}

impl RunNode<ipc_threadsafe::Service> {
    /// Like [`RunNode::new`], but the node's outlets may be used from any thread (each call
    /// takes iceoryx2's own lock of the port).
    pub fn thread_safe(run: &RunServices, name: &str) -> Result<Self, IpcError> {
        Self::create(run, name)
    }
}

impl<S: Service> RunNode<S> {
    fn create(run: &RunServices, name: &str) -> Result<Self, IpcError> {
        // iceoryx2's messages go to `tracing` (RUST_LOG filters them further); below `warn` it
        // would format messages that the default filter drops.
        set_log_level_from_env_or(LogLevel::Warn);
        let config = run_config(run)?;
        let prefix = file_prefix(run);
        let fail = |e: &dyn Debug| setup(name, e).with_hint(&prefix);
        record_owner(run).map_err(|detail| IpcError::Setup {
            what: name.to_string(),
            detail,
            hint: root_hint(&prefix),
        })?;
        remove_dead_nodes(&config);
        let node_name = NodeName::new(name).map_err(|e| fail(&e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            // Termination is the process's business ([`StopFlag`]): one atomic load per tick.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| fail(&e))?;
        restrict_permissions(run);
        Ok(Self { node, config, depth: RECORDER_BUFFER, run: run.clone(), prefix })
    }

    /// A set-up error of this node's run, with the root's hint.
    fn setup(&self, what: &str, e: impl Debug) -> IpcError {
        setup(what, e).with_hint(&self.prefix)
    }

    /// Streams this node creates or opens allow subscriber buffers of at most `depth` samples
    /// (default [`RECORDER_BUFFER`]; every process of a stream must use the same). Shared memory
    /// is sized for it: large payloads without a recorder (the transport benchmark) want 1.
    pub fn with_stream_depth(mut self, depth: usize) -> Self {
        self.depth = depth;
        self
    }

    /// Removes the stale resources of dead nodes of this run; returns how many were removed.
    pub fn remove_dead_nodes(&self) -> usize {
        remove_dead_nodes(&self.config)
    }

    /// A writer on `service`.
    pub fn outlet<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        service: &str,
    ) -> Result<Outlet<T, S>, IpcError> {
        let (pubsub, event) = self.open::<T>(service)?;
        let waiters = self.open_waiters(service)?;
        Ok(Outlet {
            publisher: pubsub.publisher_builder().create().map_err(|e| self.setup(service, e))?,
            notifier: event.notifier_builder().create().map_err(|e| self.setup(service, e))?,
            waiters: waiters
                .subscriber_builder()
                .buffer_size(WAITER_BUFFER)
                .create()
                .map_err(|e| self.setup(service, e))?,
            known_readers: Cell::new([(0, SPINNING); WAITER_SLOTS]),
            notifies_skipped: Cell::new(0),
            wake: self.wake_word(service)?,
            name: service.to_string(),
            service: pubsub,
        })
    }

    /// The [`WakeWord`] of `service` ([`futex_segment`] named after it). Two services whose
    /// tags collide share a word, which only adds wake-ups that find nothing (every sleeper
    /// looks at its subscriber again).
    fn wake_word(&self, service: &str) -> Result<WakeWord, IpcError> {
        Ok(WakeWord::new(futex_segment(&self.run, service, size_of::<u64>())?))
    }

    /// Both sides open the same QoS, so whichever process comes first creates the service.
    fn open<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        service: &str,
    ) -> Result<(PubSubService<T, S>, iceoryx2::service::port_factory::event::PortFactory<S>), IpcError> {
        let name = ServiceName::new(service).map_err(|e| self.setup(service, e))?;
        let pubsub = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            // The newest sample replaces the oldest in a full buffer: a control loop wants the
            // latest state, and the recorder's deep buffer makes overwrites (visible as sequence
            // gaps) a sign of a stalled recorder rather than normal operation.
            .enable_safe_overflow(true)
            .history_size(0)
            .subscriber_max_buffer_size(self.depth)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_publishers(MAX_PUBLISHERS)
            .open_or_create()
            .map_err(|e| self.setup(service, e))?;
        let event =
            self.node.service_builder(&name).event().open_or_create().map_err(|e| self.setup(service, e))?;
        // The service's files, if this node created them, are private like the node's.
        restrict_permissions(&self.run);
        Ok((pubsub, event))
    }

    /// The waiter-flag side stream of `service`: every waiter-flag reader publishes, the writer
    /// subscribes. Its files carry the run's prefix like every other service of the run.
    fn open_waiters(&self, service: &str) -> Result<PubSubService<WaiterFlag, S>, IpcError> {
        let side = waiters_service(service);
        let name = ServiceName::new(&side).map_err(|e| self.setup(&side, e))?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<WaiterFlag>()
            .enable_safe_overflow(true)
            // A writer that comes later still learns each reader's current state.
            .history_size(1)
            .subscriber_max_buffer_size(WAITER_BUFFER)
            // Every writer of the stream subscribes (the status stream has one per process).
            .max_subscribers(MAX_PUBLISHERS)
            .max_publishers(WAITER_SLOTS + 1)
            .open_or_create()
            .map_err(|e| self.setup(&side, e))
    }
}

/// Readers are single-threaded ports.
impl RunNode {
    /// A reader on `service` keeping the `buffer` newest samples (older ones are overwritten).
    /// A [`WaitStrategy::Auto`] or [`WaitStrategy::Predictive`] reader sets the calling
    /// thread's timer slack to 1 µs.
    pub fn inlet<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        service: &str,
        buffer: usize,
        strategy: WaitStrategy,
    ) -> Result<Inlet<T>, IpcError> {
        let (pubsub, event) = self.open::<T>(service)?;
        if strategy.predicts() {
            // It wakes on a timer shortly before the sample: a normal thread's 50 µs timer
            // slack would move every wake-up up to 50 µs late (measured with 50 µs sleep
            // slices: p50 85–110 µs instead of 3 µs).
            crate::realtime::precise_timers();
        }
        // A futex reader is registered as one that never needs the notify.
        let futex = strategy == WaitStrategy::Futex;
        let flag = if strategy.uses_waiter_flag() || futex {
            Some(
                self.open_waiters(service)?
                    .publisher_builder()
                    .create()
                    .map_err(|e| self.setup(service, e))?,
            )
        } else {
            None
        };
        let waker = if futex {
            Waker::Futex { wake: self.wake_word(service)? }
        } else {
            let listener = Box::new(event.listener_builder().create().map_err(|e| self.setup(service, e))?);
            Waker::Listener { listener, strategy }
        };
        let inlet =
            Inlet::new(service, pubsub, buffer, waker, flag).map_err(|e| e.with_hint(&self.prefix))?;
        // Registered as spinning: a reader that only polls never needs a notify; one that
        // blocks says so first.
        inlet.announce(SPINNING)?;
        Ok(inlet)
    }

    /// A reader on `service` that no writer ever wakes: it has no listener, so a notify costs
    /// nothing on its account, and it looks at its subscriber every `every` while it waits.
    /// For readers that keep their own pace (the recorder, the controller's references, the
    /// shaper's states in real time).
    pub fn polled_inlet<T: Debug + Copy + ZeroCopySend + 'static>(
        &self,
        service: &str,
        buffer: usize,
        every: Duration,
    ) -> Result<Inlet<T>, IpcError> {
        let (pubsub, _) = self.open::<T>(service)?;
        Inlet::new(service, pubsub, buffer, Waker::Polled { every }, None)
            .map_err(|e| e.with_hint(&self.prefix))
    }
}

#[derive(Debug, Clone, Copy)]
struct NodeCount {
    alive: usize,
    dead: usize,
}

/// The nodes of a run; `None` if they cannot be listed (then nothing may be deleted).
fn count_nodes(config: &Config) -> Option<NodeCount> {
    let mut count = NodeCount { alive: 0, dead: 0 };
    Node::<ipc::Service>::list(config, |state| {
        // Anything not known to be dead counts as alive: never delete what might be in use.
        match state {
            NodeState::Dead(_) => count.dead += 1,
            _ => count.alive += 1,
        }
        CallbackProgression::Continue
    })
    .ok()?;
    Some(count)
}

/// Announcements a writer buffers between two sends (only the newest per reader matters).
const WAITER_BUFFER: usize = 16;

fn remove_dead_nodes(config: &Config) -> usize {
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(dead) = state
            && dead.try_remove_stale_resources().is_ok()
        {
            removed += 1;
        }
        CallbackProgression::Continue
    });
    removed
}

type PubSubService<T, S = ipc::Service> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>;

/// Publisher and the notifier that wakes its readers.
#[derive(Debug)]
pub struct Outlet<T: Debug + Copy + ZeroCopySend + 'static, S: Service = ipc::Service> {
    publisher: Publisher<S, T, ()>,
    notifier: Notifier<S>,
    /// The waiter flags of this stream's waiter-flag readers.
    waiters: Subscriber<S, WaiterFlag, ()>,
    /// (reader, state) of every waiter-flag reader heard from; reader 0 is a free slot.
    known_readers: Cell<[(u64, u32); WAITER_SLOTS]>,
    notifies_skipped: Cell<u64>,
    /// Futex readers' wake-up, bumped after every sample.
    wake: WakeWord,
    name: String,
    service: PubSubService<T, S>,
}

impl<T: Debug + Copy + ZeroCopySend + 'static, S: Service> Outlet<T, S> {
    /// Subscribers currently connected to this stream (recorder included).
    pub fn readers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Publishes `value` and wakes the readers: futex readers by the stream's [`WakeWord`]
    /// (a system call only while one sleeps), the others by the notify, unless every one of
    /// them is a waiter-flag reader known to spin (module documentation). Allocates nothing.
    pub fn send(&self, value: T) -> Result<(), IpcError> {
        let transfer =
            |e: &dyn Debug| IpcError::Transfer { what: self.name.clone(), detail: format!("{e:?}") };
        let sample = self.publisher.loan_uninit().map_err(|e| transfer(&e))?;
        sample.write_payload(value).send().map_err(|e| transfer(&e))?;
        // Sample published before the flags are read (pairs with the reader's fence).
        fence(Ordering::SeqCst);
        self.wake.published().map_err(|e| transfer(&e))?;
        if self.must_notify().map_err(|e| transfer(&e))? {
            self.notifier.notify().map_err(|e| transfer(&e))?;
        } else {
            self.notifies_skipped.set(self.notifies_skipped.get() + 1);
        }
        Ok(())
    }

    /// Sends whose notify was skipped because every reader was spinning.
    pub fn notifies_skipped(&self) -> u64 {
        self.notifies_skipped.get()
    }

    /// Takes the newest announcements; true unless every reader is known to spin.
    fn must_notify(&self) -> Result<bool, iceoryx2::port::ReceiveError> {
        let mut known = self.known_readers.get();
        while let Some(flag) = self.waiters.receive()? {
            let flag = *flag.payload();
            let slot = known.iter().position(|(r, _)| *r == flag.reader);
            match (slot, flag.state) {
                (Some(i), LEFT) => known[i] = (0, SPINNING),
                (Some(i), state) => known[i].1 = state,
                (None, LEFT) => {}
                // More flag readers than slots: one stays unknown, and is always notified.
                (None, state) => {
                    if let Some(free) = known.iter().position(|(r, _)| *r == 0) {
                        known[free] = (flag.reader, state);
                    }
                }
            }
        }
        self.known_readers.set(known);
        let flagged = known.iter().filter(|(r, _)| *r != 0).count();
        let waiting = known.iter().any(|(r, state)| *r != 0 && *state == WAITING);
        Ok(waiting || self.readers() > flagged)
    }
}

/// How an [`Inlet`] waits.
#[derive(Debug)]
enum Waker {
    /// On the stream's event listener, by the strategy.
    Listener { listener: Box<Listener<ipc::Service>>, strategy: WaitStrategy },
    /// Sleeping `every` between looks at the subscriber (no listener).
    Polled { every: Duration },
    /// On the stream's futex word ([`WaitStrategy::Futex`], no listener).
    Futex { wake: WakeWord },
}

/// Subscriber and how it waits for the next sample.
#[derive(Debug)]
pub struct Inlet<T: Debug + Copy + ZeroCopySend + 'static> {
    /// Waiter-flag strategies: where this reader announces that it blocks or spins.
    flag: Option<Publisher<ipc::Service, WaiterFlag, ()>>,
    reader: u64,
    /// The state last announced (None: nothing yet).
    announced: Cell<Option<u32>>,
    /// The last three arrival times (newest first), for the predicting strategies.
    arrivals: Cell<[Option<Instant>; 3]>,
    /// What a [`WaitStrategy::Auto`] reader measured.
    tuning: Cell<AutoTuning>,
    /// Samples found ready, while spinning, after blocking ([`WaitReport`]).
    found: Cell<[u64; 3]>,
    timed_out_with_sample: Cell<u64>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    waker: Waker,
    name: String,
    service: PubSubService<T>,
}

impl<T: Debug + Copy + ZeroCopySend + 'static> Inlet<T> {
    fn new(
        service: &str,
        pubsub: PubSubService<T>,
        buffer: usize,
        waker: Waker,
        flag: Option<Publisher<ipc::Service, WaiterFlag, ()>>,
    ) -> Result<Self, IpcError> {
        Ok(Self {
            flag,
            reader: (u64::from(std::process::id()) << 32)
                | (NEXT_READER.fetch_add(1, Ordering::Relaxed) & 0xffff_ffff),
            announced: Cell::new(None),
            arrivals: Cell::new([None; 3]),
            tuning: Cell::new(AutoTuning::default()),
            found: Cell::new([0; 3]),
            timed_out_with_sample: Cell::new(0),
            subscriber: pubsub
                .subscriber_builder()
                .buffer_size(buffer)
                .create()
                .map_err(|e| setup(service, e))?,
            waker,
            name: service.to_string(),
            service: pubsub,
        })
    }

    /// Publishers currently connected to this stream.
    pub fn writers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }

    /// The oldest unread sample, if any, without waiting.
    pub fn try_receive(&self) -> Result<Option<T>, IpcError> {
        if let Some(flag) = &self.flag {
            // Hands this reader's flag (history of one) to a writer that connected since.
            flag.update_connections().map_err(|e| IpcError::Transfer {
                what: waiters_service(&self.name),
                detail: format!("{e:?}"),
            })?;
        }
        self.poll()
    }

    fn poll(&self) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(sample) => Ok(sample.map(|s| *s.payload())),
            Err(e) => Err(IpcError::Transfer { what: self.name.clone(), detail: format!("{e:?}") }),
        }
    }

    /// The next sample, waiting up to `timeout` by the inlet's strategy; `None` on time-out or
    /// when a signal interrupted the wait.
    pub fn receive_within(&self, timeout: Duration) -> Result<Option<T>, IpcError> {
        let start = Instant::now();
        let deadline = start + timeout;
        let (listener, strategy) = match &self.waker {
            Waker::Listener { listener, strategy } => (listener, *strategy),
            Waker::Futex { wake } => return self.sleep_on(wake, deadline),
            Waker::Polled { every } => loop {
                if let Some(value) = self.poll()? {
                    return Ok(Some(value));
                }
                let now = Instant::now();
                if now >= deadline {
                    return Ok(None);
                }
                // A signal (the stop, the launcher's death) ends the wait as it ends a blocking one.
                let pause = (*every).min(deadline - now);
                let pause = nix::sys::time::TimeSpec::from_duration(pause);
                let relative = nix::time::ClockNanosleepFlags::empty();
                if nix::time::clock_nanosleep(nix::time::ClockId::CLOCK_MONOTONIC, relative, &pause)
                    == Err(nix::errno::Errno::EINTR)
                {
                    return Ok(None);
                }
            },
        };
        // Phases: block until `wake_at` (flag set), spin until `spin_until` (flag clear),
        // then block (flag set) until the deadline.
        let plan = match strategy {
            // A futex reader has no listener and never comes here.
            WaitStrategy::Event | WaitStrategy::Futex => None,
            WaitStrategy::BusyPoll => Some(Window::spin(start, deadline)),
            WaitStrategy::Hybrid | WaitStrategy::WaiterFlag => Some(Window::spin(start, start + HYBRID_SPIN)),
            WaitStrategy::Predictive => Some(match self.prediction() {
                Some((due, _)) => Window {
                    due: Some(due),
                    wake_at: due.checked_sub(PREDICT_MARGIN).unwrap_or(start),
                    spin_until: due + PREDICT_SPIN_AFTER,
                },
                None => Window::spin(start, start + HYBRID_SPIN),
            }),
            WaitStrategy::Auto => self.auto_window(start),
        };
        let (wake_at, spin_until) = match plan {
            Some(w) => (w.wake_at.clamp(start, deadline), w.spin_until.min(deadline)),
            None => (start, start),
        };
        let mut found = Found::Ready;
        loop {
            if let Some(value) = self.poll()? {
                self.on_arrival(strategy, plan, found);
                return Ok(Some(value));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            if now >= wake_at && now < spin_until {
                self.announce(SPINNING)?;
                found = Found::Spun;
                std::hint::spin_loop();
                continue;
            }
            if self.flag.is_some() && self.announced.get() != Some(WAITING) {
                self.announce(WAITING)?;
                // Flag published before the subscriber is re-checked (pairs with the writer's).
                fence(Ordering::SeqCst);
                continue;
            }
            let until = if now < wake_at { wake_at } else { deadline };
            let mut wait = until - now;
            if self.flag.is_some() {
                wait = wait.min(WAITER_SAFETY_NET);
            }
            // Wake-ups can be for a sample already consumed; loop re-checks the subscriber.
            let blocked = self.block(listener, wait)?;
            let woke = Instant::now();
            found = Found::Woken;
            if until == wake_at && wait < WAITER_SAFETY_NET && woke >= wake_at {
                // The lead's timer was due at `wake_at`: however the reader woke (the timer, or a
                // sample that came while it was not yet running), it was this late.
                self.on_lead_wake_up(strategy, woke - wake_at);
            }
            match blocked {
                Blocked::TimedOut if self.flag.is_some() && until > now + WAITER_SAFETY_NET => {
                    // The safety net ended the wait, not a notify: a sample now present with
                    // no notification pending was published without a wake-up (should not
                    // happen; a notify that landed just after the time-out is pending).
                    if self.subscriber.has_samples().unwrap_or(false)
                        && !matches!(listener.try_wait(|_| {}), Ok(n) if n > 0)
                    {
                        self.timed_out_with_sample.set(self.timed_out_with_sample.get() + 1);
                    }
                }
                Blocked::Notified | Blocked::TimedOut => {}
                // A signal ends the wait early so the caller can look at its stop flag.
                Blocked::Interrupted => return Ok(None),
            }
        }
    }

    /// [`WaitStrategy::Futex`]: looks for a sample, sleeps on the word while none is there,
    /// each sleep at most the safety net.
    fn sleep_on(&self, wake: &WakeWord, deadline: Instant) -> Result<Option<T>, IpcError> {
        let transfer = |e: rustix::io::Errno| IpcError::Transfer {
            what: self.name.clone(),
            detail: format!("futex: {e}"),
        };
        let mut found = Found::Ready;
        loop {
            // Read before the look: a sample the look misses moves the word on afterwards.
            let seen = wake.sequence();
            if let Some(value) = self.poll()? {
                self.on_arrival(WaitStrategy::Futex, None, found);
                return Ok(Some(value));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let wait = (deadline - now).min(WAITER_SAFETY_NET);
            found = Found::Woken;
            match wake.sleep(seen, wait).map_err(transfer)? {
                Waited::Woken => {}
                Waited::TimedOut => {
                    // The net ended the sleep with a sample there that never moved the word:
                    // published without a wake-up (should not happen).
                    if wait == WAITER_SAFETY_NET
                        && wake.sequence() == seen
                        && self.subscriber.has_samples().unwrap_or(false)
                    {
                        self.timed_out_with_sample.set(self.timed_out_with_sample.get() + 1);
                    }
                }
                // A signal ends the wait early so the caller can look at its stop flag.
                Waited::Interrupted => return Ok(None),
            }
        }
    }

    /// Blocks on the listener's socket for up to `wait`, then takes its notifications.
    ///
    /// `ppoll` sleeps on a high-resolution timer; the listener's own `timed_wait` sets
    /// `SO_RCVTIMEO`, which the kernel counts in scheduler ticks (4 ms at HZ = 250), so a reader
    /// with a deadline a period away would wake milliseconds late when no sample comes. The
    /// socket stays non-blocking, which also saves the `fcntl` and `setsockopt` of each wait.
    #[allow(unsafe_code)] // borrowing the listener's descriptor for the duration of the poll
    fn block(&self, listener: &Listener<ipc::Service>, wait: Duration) -> Result<Blocked, IpcError> {
        use nix::poll::{PollFd, PollFlags, ppoll};
        let transfer = |detail: String| IpcError::Transfer { what: self.name.clone(), detail };
        // SAFETY: the listener owns the descriptor and outlives this call.
        let fd = unsafe { std::os::fd::BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
        let mut fds = [PollFd::new(fd, PollFlags::POLLIN)];
        let ready = match ppoll(&mut fds, Some(wait.into()), None) {
            Ok(ready) => ready,
            Err(nix::errno::Errno::EINTR) => return Ok(Blocked::Interrupted),
            Err(e) => return Err(transfer(format!("ppoll: {e}"))),
        };
        if ready == 0 {
            return Ok(Blocked::TimedOut);
        }
        match listener.try_wait(|_| {}) {
            Ok(0) => Ok(Blocked::TimedOut),
            Ok(_) => Ok(Blocked::Notified),
            Err(ListenerWaitError::InterruptSignal) => Ok(Blocked::Interrupted),
            Err(e) => Err(transfer(format!("{e:?}"))),
        }
    }

    /// Waiter-flag and futex readers: blocks the safety net (not a notify) ended with a sample
    /// waiting — lost wake-ups. Zero unless the protocol is broken.
    pub fn timed_out_with_sample(&self) -> u64 {
        self.timed_out_with_sample.get()
    }

    /// Publishes the reader's state on its waiter flag when it changed (waiter-flag strategies).
    fn announce(&self, state: u32) -> Result<(), IpcError> {
        let Some(flag) = &self.flag else { return Ok(()) };
        if self.announced.get() == Some(state) {
            return Ok(());
        }
        let transfer = |e: &dyn Debug| IpcError::Transfer {
            what: waiters_service(&self.name),
            detail: format!("{e:?}"),
        };
        let sample = flag.loan_uninit().map_err(|e| transfer(&e))?;
        sample
            .write_payload(WaiterFlag { reader: self.reader, state, reserved: 0 })
            .send()
            .map_err(|e| transfer(&e))?;
        self.announced.set(Some(state));
        Ok(())
    }

    /// Records an arrival: how it was found, its time for the prediction, and for `auto` where
    /// it fell.
    fn on_arrival(&self, strategy: WaitStrategy, plan: Option<Window>, found: Found) {
        let mut counts = self.found.get();
        counts[found as usize] += 1;
        self.found.set(counts);
        if !strategy.predicts() {
            return;
        }
        let now = Instant::now();
        let [last, before, _] = self.arrivals.get();
        self.arrivals.set([Some(now), last, before]);
        if strategy == WaitStrategy::Auto {
            let mut tuning = self.tuning.get();
            tuning.on_arrival(now, plan, found);
            self.tuning.set(tuning);
        }
    }

    fn on_lead_wake_up(&self, strategy: WaitStrategy, late: Duration) {
        if strategy == WaitStrategy::Auto {
            let mut tuning = self.tuning.get();
            tuning.wake_late = decaying_max(tuning.wake_late, late);
            self.tuning.set(tuning);
        }
    }

    /// The predicted arrival (the last one plus the shorter of the last two intervals: one
    /// late sample does not push the prediction late) and that interval.
    fn prediction(&self) -> Option<(Instant, Duration)> {
        let [Some(last), Some(before), Some(first)] = self.arrivals.get() else { return None };
        let interval = (last - before).min(before - first);
        (interval <= PREDICT_MAX_INTERVAL).then_some((last + interval, interval))
    }

    /// `auto`'s plan for this wait: `None` (block as `event`) while it has no prediction or
    /// spinning did not pay; else a lead and a spin sized from what it measured.
    fn auto_window(&self, start: Instant) -> Option<Window> {
        let tuning = self.tuning.get();
        if tuning.blocking_for > 0 {
            return None;
        }
        let (due, interval) = self.prediction()?;
        let lead = (tuning.wake_late + AUTO_GUARD).min(interval / AUTO_LEAD_SHARE_OF_PERIOD);
        let spin_after = (tuning.arrival_late + AUTO_GUARD).min(interval / AUTO_SPIN_SHARE_OF_PERIOD);
        Some(Window {
            due: Some(due),
            wake_at: due.checked_sub(lead).unwrap_or(start),
            spin_until: due + spin_after,
        })
    }

    /// How this reader waited so far (samples taken with [`Self::receive_within`]). A polled
    /// inlet has no strategy: it reports `busy-poll` (it looks without being woken) and counts
    /// nothing.
    pub fn wait_report(&self) -> WaitReport {
        let strategy = match self.waker {
            Waker::Listener { strategy, .. } => strategy,
            Waker::Polled { .. } => WaitStrategy::BusyPoll,
            Waker::Futex { .. } => WaitStrategy::Futex,
        };
        let [ready, spun, woken] = self.found.get();
        let tuning = self.tuning.get();
        let auto = strategy == WaitStrategy::Auto;
        let us = |d: Duration| auto.then_some(d.as_secs_f64() * 1e6);
        WaitReport {
            strategy,
            ready,
            spun,
            woken,
            auto_wake_late_us: us(tuning.wake_late),
            auto_arrival_late_us: us(tuning.arrival_late),
            auto_fallbacks: tuning.fallbacks,
        }
    }
}

/// Where [`Inlet::receive_within`] found a sample (an index of [`Inlet::found`]).
#[derive(Debug, Clone, Copy)]
enum Found {
    Ready = 0,
    Spun = 1,
    Woken = 2,
}

/// When a reader spins: from `wake_at` to `spin_until`, around the predicted arrival `due`.
#[derive(Debug, Clone, Copy)]
struct Window {
    due: Option<Instant>,
    wake_at: Instant,
    spin_until: Instant,
}

impl Window {
    /// Spinning from `wake_at` to `spin_until`, with no prediction.
    fn spin(wake_at: Instant, spin_until: Instant) -> Self {
        Self { due: None, wake_at, spin_until }
    }
}

/// What a [`WaitStrategy::Auto`] reader measured, and what it chose from it.
#[derive(Debug, Clone, Copy)]
struct AutoTuning {
    /// How late its timed wake-ups came (decaying maximum).
    wake_late: Duration,
    /// How late samples came past their predicted time (decaying maximum).
    arrival_late: Duration,
    /// Arrivals of the current verdict window, and those found without a wake-up.
    window_arrivals: u32,
    window_caught: u32,
    /// Arrivals left during which it blocks as `event` does.
    blocking_for: u32,
    /// Verdicts against spinning in a row (each doubles the next block).
    failed_in_a_row: u32,
    /// Times it started blocking as `event` does.
    fallbacks: u64,
}

impl Default for AutoTuning {
    fn default() -> Self {
        Self {
            wake_late: AUTO_INITIAL_WAKE_LATE,
            arrival_late: Duration::ZERO,
            window_arrivals: 0,
            window_caught: 0,
            blocking_for: 0,
            failed_in_a_row: 0,
            fallbacks: 0,
        }
    }
}

impl AutoTuning {
    fn on_arrival(&mut self, now: Instant, plan: Option<Window>, found: Found) {
        if self.blocking_for > 0 {
            self.blocking_for -= 1;
            return;
        }
        let Some(Window { due: Some(due), .. }) = plan else { return };
        // Lateness is measured from what the reader saw: an arrival it was blocked for adds
        // the wake-up, which only widens the next spin (bounded by the share of the period).
        self.arrival_late = decaying_max(self.arrival_late, now.saturating_duration_since(due));
        // A sample the spin misses costs two wake-ups (the lead's timer, then the notify)
        // where `event` pays one: spinning pays only while most samples need no wake-up
        // (caught spinning, or already there).
        self.window_arrivals += 1;
        self.window_caught += u32::from(!matches!(found, Found::Woken));
        if self.window_arrivals == AUTO_WINDOW {
            if self.window_caught * 2 < AUTO_WINDOW {
                self.blocking_for = AUTO_BLOCKING_ARRIVALS << self.failed_in_a_row.min(AUTO_MAX_BACKOFF);
                self.failed_in_a_row += 1;
                self.fallbacks += 1;
            } else {
                self.failed_in_a_row = 0;
            }
            self.window_arrivals = 0;
            self.window_caught = 0;
        }
    }
}

/// The larger of `sample` and `estimate` decayed by 1/16.
fn decaying_max(estimate: Duration, sample: Duration) -> Duration {
    sample.max(estimate - estimate / (1 << AUTO_DECAY_SHIFT))
}

impl<T: Debug + Copy + ZeroCopySend + 'static> Drop for Inlet<T> {
    /// A waiter-flag reader says goodbye, so writers stop counting it.
    fn drop(&mut self) {
        if self.announced.get().is_some() {
            self.announced.set(None);
            let _ = self.announce(LEFT);
        }
    }
}

/// How [`Inlet::block`] ended.
enum Blocked {
    /// A notification came.
    Notified,
    /// The time was up (or the socket woke without a notification to take).
    TimedOut,
    /// A signal ended the wait.
    Interrupted,
}

/// Set once SIGINT or SIGTERM arrived; checking it is one atomic load (no system call).
#[derive(Debug, Clone)]
pub struct StopFlag(std::sync::Arc<std::sync::atomic::AtomicBool>);

impl StopFlag {
    /// Registers for SIGINT and SIGTERM.
    pub fn on_termination_signals() -> Result<Self, IpcError> {
        let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(signal, flag.clone()).map_err(|e| setup("signal handler", e))?;
        }
        Ok(Self(flag))
    }

    /// A flag no signal sets (tests, in-process runs).
    pub fn never() -> Self {
        Self(Default::default())
    }

    /// Whether termination was requested.
    pub fn is_set(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Requests termination from inside the process.
    pub fn set(&self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_owner_record_is_its_runs_and_not_a_longer_runs() {
        let run = RunServices::new("r").unwrap();
        let longer = RunServices::new("r_12").unwrap();
        let record = |run: &RunServices, pid: &str| {
            ipc_root().join(OWNER_DIR).join(format!("{}{pid}{OWNER_SUFFIX}", file_prefix(run)))
        };
        assert!(is_owner_record_of(&run, &record(&run, "12")));
        // `r_12`'s record starts with `r`'s prefix, and `r`'s record of pid 12 with `r_12`'s
        // run id: neither is the other's.
        assert!(!is_owner_record_of(&run, &record(&longer, "7")));
        assert!(!is_owner_record_of(&longer, &record(&run, "12")));
        assert!(!is_owner_record_of(&run, &record(&run, "")));
        assert!(!is_owner_record_of(
            &run,
            &ipc_root().join(format!("{}12{OWNER_SUFFIX}", file_prefix(&run)))
        ));
        assert_eq!(parse_owner("12 345\n"), Some((12, Some(345))));
        assert_eq!(parse_owner("12 \n"), Some((12, None)));
        assert_eq!(parse_owner("12 x"), None);
        assert_eq!(parse_owner(""), None);
    }

    #[test]
    fn a_process_is_alive_until_it_exits_and_a_recycled_pid_is_not_it() {
        let me = std::process::id();
        let start = process_start_time(me).expect("this process's start time");
        assert!(process_alive(me, Some(start)));
        assert!(process_alive(me, None));
        assert!(!process_alive(me, Some(start + 1)), "another process under this pid");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        assert!(!process_alive(pid, None));
    }

    #[test]
    fn the_root_tag_is_the_same_in_every_process() {
        // FNV-1a's published test vectors: a tag no std hasher would promise to keep.
        assert_eq!(fnv1a(b""), 0x811c_9dc5);
        assert_eq!(fnv1a(b"a"), 0xe40c_292c);
        assert_eq!(fnv1a(b"foobar"), 0xbf9c_f968);
    }

    fn window(due: Instant, share: Duration) -> Option<Window> {
        Some(Window { due: Some(due), wake_at: due - share, spin_until: due + share })
    }

    #[test]
    fn the_measured_lateness_follows_a_late_sample_and_decays_by_a_sixteenth() {
        let us = Duration::from_micros;
        assert_eq!(decaying_max(us(160), us(10)), us(150));
        assert_eq!(decaying_max(us(160), us(400)), us(400));
        let mut tuning = AutoTuning::default();
        let due = Instant::now();
        tuning.on_arrival(due + us(30), window(due, us(250)), Found::Spun);
        assert_eq!(tuning.arrival_late, us(30));
        tuning.on_arrival(due, window(due, us(250)), Found::Spun);
        assert_eq!(tuning.arrival_late, us(30) - us(30) / 16);
    }

    #[test]
    fn auto_blocks_after_a_window_in_which_its_spin_caught_under_half_twice_as_long_each_time_in_a_row() {
        let due = Instant::now();
        let plan = window(due, Duration::from_micros(20));
        let mut tuning = AutoTuning::default();
        let found = |caught: bool| if caught { Found::Spun } else { Found::Woken };
        let window_of = |tuning: &mut AutoTuning, caught: u32| {
            for i in 0..AUTO_WINDOW {
                tuning.on_arrival(due, plan, found(i < caught));
            }
        };
        // Half of a window caught spinning keeps it spinning …
        window_of(&mut tuning, AUTO_WINDOW / 2);
        assert_eq!((tuning.blocking_for, tuning.fallbacks), (0, 0));
        // … one fewer sends it to block for a while, and again for twice as long, …
        for (fallbacks, blocks) in
            (1..=AUTO_MAX_BACKOFF + 2).map(|n| (n as u64, n.min(AUTO_MAX_BACKOFF + 1) - 1))
        {
            window_of(&mut tuning, AUTO_WINDOW / 2 - 1);
            assert_eq!(
                (tuning.blocking_for, tuning.fallbacks),
                (AUTO_BLOCKING_ARRIVALS << blocks, fallbacks)
            );
            for _ in 0..tuning.blocking_for {
                tuning.on_arrival(due, None, Found::Woken);
            }
            assert_eq!(tuning.blocking_for, 0, "it never tries spinning again");
        }
        // … until a window in which spinning paid: the next block is the first one's length.
        window_of(&mut tuning, AUTO_WINDOW);
        window_of(&mut tuning, 0);
        assert_eq!(tuning.blocking_for, AUTO_BLOCKING_ARRIVALS);
    }
}
