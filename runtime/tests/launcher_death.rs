//! A supervised process stops when its launcher dies: the kernel's parent-death signal (SIGTERM)
//! sets its stop flag, so its loop leaves by the normal stop path within 100 ms; a launcher that
//! was already gone when the process started stops it at once.

mod common;

use common::{TempRoot, files_of_this_root, part, run_part, say, supervised, tagged};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use xneck_runtime::control::Handshake;
use xneck_runtime::ipc::{IPC_ROOT_ENV, finish_run, monotonic_ns};
use xneck_runtime::messages::ProcessRole;
use xneck_runtime::process::{PARENT_PID_ENV, ProcessContext};
use xneck_runtime::services::RunServices;

/// The run id a part joins.
const RUN_ID: &str = "XNECK_TEST_RUN_ID";
/// Where the supervised process leaves its marks (`ready`, `stopped`, `exited`).
const MARKS: &str = "XNECK_TEST_MARKS";

/// Writes `text` to `dir/name` at once (write, then rename).
fn mark(dir: &Path, name: &str, text: &str) {
    let part = dir.join(format!("{name}.part"));
    std::fs::write(&part, text).unwrap();
    std::fs::rename(part, dir.join(name)).unwrap();
}

/// Waits up to `limit` for `dir/name`; its text.
fn wait_for_mark(dir: &Path, name: &str, limit: Duration) -> Option<String> {
    let give_up = Instant::now() + limit;
    while Instant::now() < give_up {
        if let Ok(text) = std::fs::read_to_string(dir.join(name)) {
            return Some(text);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

#[test]
fn a_supervised_process_stops_within_100_ms_of_its_launchers_death() {
    const TEST: &str = "a_supervised_process_stops_within_100_ms_of_its_launchers_death";
    match part().as_deref() {
        // Plays the launcher: spawns the process (from this thread, which lives until the
        // test kills this process), says its pid, waits to be killed.
        Some("launcher") => {
            // Never waited for: this process is killed first (its death is the test).
            #[allow(clippy::zombie_processes)]
            let child = Command::new(std::env::current_exe().unwrap())
                .args([TEST, "--exact", "--nocapture", "--test-threads=1"])
                .env(common::PART, "process")
                .env(PARENT_PID_ENV, std::process::id().to_string())
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .unwrap();
            say("launcher", &child.id().to_string());
            std::thread::sleep(Duration::from_secs(60));
        }
        // A supervised process's loop: the per-cycle stop check.
        Some("process") => {
            let marks = PathBuf::from(std::env::var(MARKS).unwrap());
            let mut context =
                ProcessContext::new(&supervised(&std::env::var(RUN_ID).unwrap()), ProcessRole::Plant)
                    .unwrap();
            let launcher = context.launcher().expect("a supervised process watches its launcher");
            assert!(!launcher.is_gone());
            mark(&marks, "ready", "");
            while !context.should_stop() {
                std::thread::sleep(Duration::from_millis(1));
            }
            let stopped = monotonic_ns();
            // The signal comes when the thread that spawned this process exits; the launcher's
            // other threads may take a moment more.
            let give_up = Instant::now() + Duration::from_secs(1);
            while !launcher.is_gone() && Instant::now() < give_up {
                std::thread::sleep(Duration::from_millis(1));
            }
            let gone = launcher.is_gone();
            drop(context);
            mark(&marks, "stopped", &format!("{stopped} {gone}"));
        }
        Some("finish") => {
            let run = RunServices::new(&std::env::var(RUN_ID).unwrap()).unwrap();
            assert_eq!(finish_run(&run), Vec::<PathBuf>::new());
            assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
            say("finish", "passed");
        }
        Some(_) => unreachable!(),
        None => {
            let (root, marks) = (TempRoot::new("death"), TempRoot::new("marks"));
            let run_id = format!("death-{}", std::process::id());
            let mut launcher = common::child(TEST, "launcher");
            launcher.env(IPC_ROOT_ENV, &root.0).env(RUN_ID, &run_id).env(MARKS, &marks.0);
            let mut launcher = launcher.spawn().unwrap();
            let lines = BufReader::new(launcher.stdout.take().unwrap()).lines().map_while(Result::ok);
            let process: u32 = lines
                .filter_map(|l| {
                    // Its stem is the process's: should this test fail, dropping the root
                    // removes what the run left in /dev/shm.
                    common::note_stems(&root.0, &l);
                    l.strip_prefix("launcher ").and_then(|pid| pid.parse().ok())
                })
                .next()
                .expect("the launcher did not start its process");
            let ready = wait_for_mark(&marks.0, "ready", Duration::from_secs(20));
            let killed = monotonic_ns();
            launcher.kill().unwrap();
            launcher.wait().unwrap();
            assert!(ready.is_some(), "the process did not join its run");
            let stopped = wait_for_mark(&marks.0, "stopped", Duration::from_secs(5));
            let Some(stopped) = stopped else {
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(process as i32),
                    nix::sys::signal::Signal::SIGKILL,
                );
                panic!("the process did not stop when its launcher died");
            };
            let (at, gone) = stopped.split_once(' ').unwrap();
            let after_ms = (at.parse::<u64>().unwrap().saturating_sub(killed)) as f64 * 1e-6;
            eprintln!("stopped {after_ms:.2} ms after its launcher was killed");
            assert_eq!(gone, "true", "it did not see its launcher gone");
            assert!(after_ms < 100.0, "stopped {after_ms:.1} ms after its launcher's death");
            // It exits by itself (reaped by whoever adopted it).
            let give_up = Instant::now() + Duration::from_secs(5);
            while std::fs::read_to_string(format!("/proc/{process}/stat"))
                .is_ok_and(|s| s.rsplit_once(')').is_some_and(|(_, r)| !r.trim_start().starts_with('Z')))
            {
                assert!(Instant::now() < give_up, "the process did not exit");
                std::thread::sleep(Duration::from_millis(5));
            }
            let out = run_part(TEST, "finish", &root.0, &[(RUN_ID, run_id)]);
            assert_eq!(tagged(&out, "finish"), ["passed"]);
        }
    }
}

#[test]
fn a_process_whose_launcher_is_already_gone_stops_at_once() {
    const TEST: &str = "a_process_whose_launcher_is_already_gone_stops_at_once";
    match part().as_deref() {
        Some(which @ ("gone" | "present")) => {
            let run = format!("{which}-{}", std::process::id());
            {
                let mut context = ProcessContext::new(&supervised(&run), ProcessRole::Controller).unwrap();
                if which == "gone" {
                    assert!(context.launcher().unwrap().is_gone());
                    assert!(context.should_stop(), "a process whose launcher is gone must stop at once");
                    // The handshake's wait (an hour) ends at once.
                    let start = Instant::now();
                    assert_eq!(context.begin(|| true).unwrap(), Handshake::Stopped);
                    assert!(start.elapsed() < Duration::from_secs(1));
                } else {
                    assert!(!context.launcher().unwrap().is_gone());
                    assert!(!context.should_stop());
                }
            }
            assert_eq!(finish_run(&RunServices::new(&run).unwrap()), Vec::<PathBuf>::new());
            assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
            say(which, "passed");
        }
        Some(_) => unreachable!(),
        None => {
            let root = TempRoot::new("gone");
            // A launcher that exited before its process looked: its pid is not the parent's.
            let mut exited = Command::new("true").spawn().unwrap();
            let dead = exited.id();
            exited.wait().unwrap();
            let out = run_part(TEST, "gone", &root.0, &[(PARENT_PID_ENV, dead.to_string())]);
            assert_eq!(tagged(&out, "gone"), ["passed"]);
            // The real parent (this test) is no reason to stop.
            let out = run_part(TEST, "present", &root.0, &[(PARENT_PID_ENV, std::process::id().to_string())]);
            assert_eq!(tagged(&out, "present"), ["passed"]);
        }
    }
}
