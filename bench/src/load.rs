//! The load of `xneck bench latency --load`: a busy thread on one CPU, SCHED_OTHER at nice 0, for as
//! long as its [`CpuHog`] lives. It walks a buffer larger than the caches, so it takes the core's
//! time slices and its share of cache and memory bandwidth, like a build or a browser on a lab PC.
//! It is a thread of the bench process: it ends with the variant's sweep, on an error, on
//! Ctrl-C and when the bench dies.

use super::BenchError;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// Bytes the hog walks: more than this VM's last-level cache, so it also evicts the loop's data.
const HOG_BUFFER_BYTES: usize = 32 << 20;
/// Stride of the walk: one cache line.
const CACHE_LINE: usize = 64;

/// What else the machine does during a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Load {
    /// Nothing but the bench.
    Quiet,
    /// A [`CpuHog`] on one CPU.
    Hog,
}

impl Load {
    /// `quiet` or `hog`.
    pub fn name(self) -> &'static str {
        match self {
            Load::Quiet => "quiet",
            Load::Hog => "hog",
        }
    }

    /// Parses [`Self::name`].
    pub fn from_name(name: &str) -> Result<Self, BenchError> {
        match name {
            "quiet" => Ok(Load::Quiet),
            "hog" => Ok(Load::Hog),
            other => Err(BenchError::Option(format!("--load: unknown load '{other}' (use quiet, hog)"))),
        }
    }
}

/// The CPU the hog takes by default: the highest-numbered one the plant is not pinned to.
pub fn default_hog_cpu(plant_cpu: Option<usize>) -> usize {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    (0..cpus).rev().find(|&c| Some(c) != plant_cpu).unwrap_or(0)
}

/// A busy thread pinned to one CPU until dropped.
#[derive(Debug)]
pub struct CpuHog {
    cpu: usize,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<u64>>,
}

impl CpuHog {
    /// Starts the hog on `cpu`; fails when the thread cannot start or be pinned there.
    pub fn start(cpu: usize) -> Result<Self, BenchError> {
        let stop = Arc::new(AtomicBool::new(false));
        let (pinned_tx, pinned_rx) = std::sync::mpsc::channel();
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name(format!("cpu-hog-{cpu}"))
            .spawn(move || {
                let mut set = nix::sched::CpuSet::new();
                let pinned = set
                    .set(cpu)
                    .and_then(|()| nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set))
                    .map_err(|e| e.to_string())
                    .and_then(|()| xneck_runtime::realtime::normal_scheduling());
                let ok = pinned.is_ok();
                let _ = pinned_tx.send(pinned);
                let mut buffer = vec![0u8; HOG_BUFFER_BYTES];
                let mut sweeps = 0u64;
                while ok && (sweeps == 0 || !flag.load(Ordering::Relaxed)) {
                    for i in (0..buffer.len()).step_by(CACHE_LINE) {
                        buffer[i] = buffer[i].wrapping_add(1);
                    }
                    sweeps += 1;
                }
                std::hint::black_box(&buffer);
                sweeps
            })
            .map_err(BenchError::io("starting the CPU hog"))?;
        let mut hog = Self { cpu, stop, thread: Some(thread) };
        match pinned_rx.recv() {
            Ok(Ok(())) => Ok(hog),
            Ok(Err(e)) => {
                hog.stop_now();
                Err(BenchError::Option(format!(
                    "--hog-cpu {cpu}: pinning the hog or setting its normal scheduling refused: {e}"
                )))
            }
            Err(_) => Err(BenchError::Option(format!("--hog-cpu {cpu}: the hog thread ended at start"))),
        }
    }

    /// The CPU it runs on.
    pub fn cpu(&self) -> usize {
        self.cpu
    }

    /// Stops the thread and returns how many times it walked its buffer (at least once; 0 when it
    /// was stopped already).
    pub fn stop_now(&mut self) -> u64 {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok()).unwrap_or(0)
    }
}

impl Drop for CpuHog {
    fn drop(&mut self) {
        self.stop_now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hog_works_while_it_lives_and_stops_when_told() {
        let mut hog = CpuHog::start(0).unwrap();
        assert_eq!(hog.cpu(), 0);
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(hog.thread.as_ref().is_some_and(|t| !t.is_finished()), "it runs until told to stop");
        // It walks its whole buffer at least once (how often depends on the machine).
        assert!(hog.stop_now() >= 1);
        assert!(hog.thread.is_none());
        assert_eq!(hog.stop_now(), 0, "stopped once");
    }

    #[test]
    fn the_hog_runs_on_the_normal_scheduler_at_nice_0_whatever_its_creator_runs_at() {
        // Started from a SCHED_FIFO thread where the machine allows one (CI runs as root).
        let hog = std::thread::spawn(|| {
            let fifo =
                xneck_runtime::realtime::RealtimeOptions { fifo_priority: Some(10), ..Default::default() };
            let _ = xneck_runtime::realtime::apply(&fifo);
            CpuHog::start(0).unwrap()
        })
        .join()
        .unwrap();
        let tid = std::fs::read_dir("/proc/self/task")
            .unwrap()
            .flatten()
            .find(|t| std::fs::read_to_string(t.path().join("comm")).is_ok_and(|c| c.trim() == "cpu-hog-0"))
            .expect("the hog's thread");
        // /proc/<tid>/stat: field 19 is nice, field 41 the policy (0 = SCHED_OTHER).
        let stat = std::fs::read_to_string(tid.path().join("stat")).unwrap();
        let fields: Vec<&str> = stat.rsplit_once(')').unwrap().1.split_whitespace().collect();
        assert_eq!((fields[16], fields[38]), ("0", "0"), "nice and policy: {stat}");
        drop(hog);
    }

    #[test]
    fn a_cpu_that_does_not_exist_is_refused_by_name() {
        let e = CpuHog::start(4095).unwrap_err().to_string();
        assert!(e.contains("--hog-cpu 4095"), "{e}");
    }

    #[test]
    fn loads_parse_and_the_default_cpu_avoids_the_plants() {
        assert_eq!(Load::from_name("hog").unwrap(), Load::Hog);
        assert_eq!(Load::from_name(Load::Quiet.name()).unwrap(), Load::Quiet);
        assert!(Load::from_name("heavy").unwrap_err().to_string().contains("quiet, hog"));
        let cpus = std::thread::available_parallelism().unwrap().get();
        if cpus > 1 {
            assert_ne!(default_hog_cpu(Some(cpus - 1)), cpus - 1);
        }
        assert_eq!(default_hog_cpu(None), cpus - 1);
    }
}
