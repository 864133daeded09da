//! Structured logs of a process: one `tracing` subscriber per process ([`init`]), compact lines
//! on stderr and, once the run is known ([`log_run`]), JSON lines to `<log-dir>/<role>.jsonl`.
//! The terminal gets warnings and errors only, unless asked for more ([`VERBOSE_ENV`], `xneck
//! -v`, or a `RUST_LOG` of one's own): the events of every process stay in their files.
//!
//! Both writers are non-blocking and lossy: an event is handed to a writer thread through a
//! bounded channel, and a full channel drops the line (counted, [`lines_dropped`]) instead of
//! making the caller wait, so a slow terminal or disk never stalls a control loop. Events are
//! filtered by `RUST_LOG` (default [`DEFAULT_FILTER`]: xneck's crates at `info`, dependencies —
//! iceoryx2's log among them — at `warn`).
//!
//! Every line written while the run's span is entered carries that span's `run_id`, `role` and
//! `pid` (under `span` in the JSON lines). The span has its own target ([`RUN_SPAN_TARGET`]),
//! always enabled, so a `RUST_LOG` that silences xneck's `info` still leaves its lines labelled.

use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicBool, Ordering};
use tracing_appender::non_blocking::{ErrorCounter, NonBlocking, NonBlockingBuilder, WorkerGuard};
use tracing_subscriber::filter::{EnvFilter, filter_fn};
use tracing_subscriber::fmt::writer::OptionalWriter;
use tracing_subscriber::prelude::*;

/// The environment variable through which the launcher tells its processes where the run's logs
/// go (`results/<run-id>/logs`).
pub const LOG_DIR_ENV: &str = "XNECK_LOG_DIR";

/// Set to `1` (by `xneck -v` for the processes it starts): stderr gets every event the filter
/// lets through, not only warnings and errors.
pub const VERBOSE_ENV: &str = "XNECK_VERBOSE";

/// The filter without `RUST_LOG`: xneck's crates (every target starting with `xneck`) at `info`,
/// everything else at `warn`.
pub const DEFAULT_FILTER: &str = "warn,xneck=info";

/// The target of the run's span; enabled whatever `RUST_LOG` says, so that its fields label
/// every line that is written. No other target starts with it (a directive matches every target
/// it is a prefix of).
pub const RUN_SPAN_TARGET: &str = "xneck_log_span";

/// Lines buffered per writer before new ones are dropped.
const BUFFERED_LINES: usize = 16_384;

/// Why the run's log file could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum LoggingError {
    /// [`init`] did not install this crate's subscriber (another one was installed first).
    #[error("the process's log subscriber is not installed")]
    NotInstalled,
    /// A run's log file is open already: one per process.
    #[error("a run log is open already")]
    AlreadyOpen,
    /// Creating the directory or the file failed.
    #[error("{path}: {detail}")]
    File {
        /// The directory or file.
        path: PathBuf,
        /// The system's message.
        detail: String,
    },
}

static INSTALLED: AtomicBool = AtomicBool::new(false);
static FILE: OnceLock<NonBlocking> = OnceLock::new();
static STDERR_DROPPED: OnceLock<ErrorCounter> = OnceLock::new();
static FILE_DROPPED: OnceLock<ErrorCounter> = OnceLock::new();

/// The subscriber of a process, from [`init`] until dropped; dropping it flushes stderr's writer.
#[derive(Debug)]
#[must_use = "dropping it stops the log writer"]
pub struct Logging {
    _stderr: WorkerGuard,
}

/// The run's span entered and its log file open, until dropped; dropping it leaves the span
/// and flushes the file.
#[derive(Debug)]
#[must_use = "dropping it closes the run's log"]
pub struct RunLog {
    _span: tracing::span::EnteredSpan,
    _file: Option<WorkerGuard>,
}

/// What a process of a run keeps until it ends: see [`init_process`].
#[derive(Debug)]
#[must_use = "dropping it stops the process's logging"]
pub struct ProcessLog {
    // Declared first: the file is flushed before stderr's writer goes.
    _run: RunLog,
    _logging: Option<Logging>,
}

/// `RUST_LOG`'s filter ([`DEFAULT_FILTER`] when unset or empty; unparsable directives are left
/// out), with the run's span always enabled.
fn env_filter() -> EnvFilter {
    let directives = std::env::var("RUST_LOG").ok().filter(|v| !v.trim().is_empty());
    let filter = EnvFilter::builder().parse_lossy(directives.as_deref().unwrap_or(DEFAULT_FILTER));
    match format!("{RUN_SPAN_TARGET}=trace").parse() {
        Ok(directive) => filter.add_directive(directive),
        Err(_) => filter,
    }
}

fn lossy<W: std::io::Write + Send + 'static>(writer: W, name: &str) -> (NonBlocking, WorkerGuard) {
    NonBlockingBuilder::default()
        .lossy(true)
        .buffered_lines_limit(BUFFERED_LINES)
        .thread_name(name)
        .finish(writer)
}

/// Whether stderr shows every event: [`VERBOSE_ENV`] is `1` or `RUST_LOG` is set.
pub fn verbose_from_env() -> bool {
    std::env::var(VERBOSE_ENV).is_ok_and(|v| v == "1")
        || std::env::var("RUST_LOG").is_ok_and(|v| !v.trim().is_empty())
}

/// Installs this process's subscriber: `RUST_LOG`'s filter, compact lines on stderr (warnings
/// and errors only unless `verbose`), and the JSON lines of the run's file once [`log_run`]
/// opened it. `None` if a subscriber was installed already (a test harness's): events then go
/// there.
pub fn init(verbose: bool) -> Option<Logging> {
    let (stderr, guard) = lossy(std::io::stderr(), "xneck-log-stderr");
    let stderr_dropped = stderr.error_counter();
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let json = tracing_subscriber::fmt::layer()
        .json()
        .with_current_span(true)
        .with_span_list(false)
        .with_writer(|| OptionalWriter::<NonBlocking>::from(FILE.get().cloned()))
        .with_filter(filter_fn(|_| FILE.get().is_some()));
    let subscriber = tracing_subscriber::registry()
        .with(env_filter())
        .with(
            tracing_subscriber::fmt::layer()
                .compact()
                .with_target(false)
                .with_ansi(ansi)
                .with_writer(stderr)
                .with_filter(filter_fn(move |meta| verbose || *meta.level() <= tracing::Level::WARN)),
        )
        .with(json);
    tracing::subscriber::set_global_default(subscriber).ok()?;
    INSTALLED.store(true, Ordering::Release);
    let _ = STDERR_DROPPED.set(stderr_dropped);
    Some(Logging { _stderr: guard })
}

/// Opens `<dir>/<role>.jsonl` (appending: a restarted process adds to its predecessor's lines)
/// and enters the run's span with `run_id` (if any), `role` and `pid`. Needs [`init`]'s
/// subscriber; once per process.
pub fn log_run(dir: &Path, role: &str, run_id: Option<&str>) -> Result<RunLog, LoggingError> {
    if !INSTALLED.load(Ordering::Acquire) {
        return Err(LoggingError::NotInstalled);
    }
    if FILE.get().is_some() {
        return Err(LoggingError::AlreadyOpen);
    }
    let error = |path: &Path, e: std::io::Error| LoggingError::File {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| error(dir, e))?;
    let path = dir.join(format!("{role}.jsonl"));
    let file = OpenOptions::new().create(true).append(true).open(&path).map_err(|e| error(&path, e))?;
    let (writer, guard) = lossy(file, "xneck-log-file");
    let dropped = writer.error_counter();
    FILE.set(writer).map_err(|_| LoggingError::AlreadyOpen)?;
    let _ = FILE_DROPPED.set(dropped);
    Ok(RunLog { _span: run_span(role, run_id).entered(), _file: Some(guard) })
}

/// The span that labels a process's lines.
pub fn run_span(role: &str, run_id: Option<&str>) -> tracing::Span {
    let span = tracing::span!(
        target: RUN_SPAN_TARGET,
        tracing::Level::ERROR,
        "run",
        run_id = tracing::field::Empty,
        role,
        pid = std::process::id()
    );
    if let Some(id) = run_id {
        span.record("run_id", id);
    }
    span
}

/// The logging of a process of a run: [`init`], and the run's file in the directory of
/// [`LOG_DIR_ENV`] when the launcher set it (otherwise, or when the file cannot be opened, stderr
/// only, with the run's span).
pub fn init_process(role: &str, run_id: Option<&str>) -> ProcessLog {
    let logging = init(verbose_from_env());
    let stderr_only = || RunLog { _span: run_span(role, run_id).entered(), _file: None };
    let run = match std::env::var_os(LOG_DIR_ENV) {
        Some(dir) => log_run(Path::new(&dir), role, run_id).unwrap_or_else(|e| {
            let run = stderr_only();
            tracing::warn!(error = %e, "no log file: logging to stderr only");
            run
        }),
        None => stderr_only(),
    };
    ProcessLog { _run: run, _logging: logging }
}

/// Log lines dropped so far because a writer's buffer was full (stderr's and the file's).
pub fn lines_dropped() -> u64 {
    [&STDERR_DROPPED, &FILE_DROPPED].iter().filter_map(|c| c.get()).map(|c| c.dropped_lines() as u64).sum()
}
