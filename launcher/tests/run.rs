//! `xneck run` end to end: the process set completes an experiment, a killed controller ends
//! the run with a report naming it, and no shared-memory file of the run remains either way.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn results_dir(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("xneck-run-{tag}-{}", std::process::id()))
}

fn start(experiment: &Path, results: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_xneck"))
        .args(["run", experiment.to_str().unwrap(), "--results", results.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn summary(child: Child) -> (bool, Value) {
    let out = child.wait_with_output().unwrap();
    (out.status.success(), serde_json::from_slice(&out.stdout).expect("summary JSON on stdout"))
}

fn xneck_files_in_dev_shm(run_id: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(run_id))
        .collect()
}

fn experiment(dir: &Path, pacing: &str, duration_s: f64, timeout_ms: f64) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("experiment.toml");
    let text = format!(
        "name = \"test\"\n[plant]\npacing = \"{pacing}\"\nduration_s = {duration_s:?}\nanswer_timeout_ms = {timeout_ms:?}\n[controller]\noutput = \"alpha2\"\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn lockstep_experiment_completes_without_leftovers() {
    let dir = results_dir("ok");
    let (ok, s) = summary(start(&experiment(&dir, "lockstep", 2.0, 2000.0), &dir));
    assert!(ok, "{s}");
    assert_eq!(s["outcome"], "completed");
    assert_eq!(s["leftover_files"].as_array().unwrap().len(), 0);
    let plant = s["processes"].as_array().unwrap().iter().find(|p| p["name"] == "plant").unwrap();
    assert_eq!(plant["report"]["commands_applied"], 2000);
    assert!(xneck_files_in_dev_shm(s["run_id"].as_str().unwrap()).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

/// The launcher's children, by the hidden subcommand they run.
fn child_running(parent: u32, subcommand: &str) -> Option<i32> {
    for entry in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else { continue };
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let ppid = stat
            .rsplit(')')
            .next()
            .and_then(|rest| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        let cmdline = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if ppid == Some(parent) && cmdline.contains(subcommand) {
            return Some(pid);
        }
    }
    None
}

#[test]
fn killed_controller_is_named_and_leaves_no_files() {
    let dir = results_dir("kill");
    let launcher = start(&experiment(&dir, "real-time", 60.0, 500.0), &dir);
    let give_up = Instant::now() + Duration::from_secs(30);
    let controller = loop {
        if let Some(pid) = child_running(launcher.id(), "__controller") {
            break pid;
        }
        assert!(Instant::now() < give_up, "controller never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(500));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(controller), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let (ok, s) = summary(launcher);
    assert!(!ok, "the run must fail: {s}");
    assert_eq!(s["outcome"], "failed");
    assert_eq!(s["failed_process"], "controller", "{s}");
    let controller = s["processes"].as_array().unwrap().iter().find(|p| p["name"] == "controller").unwrap();
    assert!(controller["exit"].as_str().unwrap().contains("signal: 9"), "{controller}");
    assert_eq!(s["leftover_files"].as_array().unwrap().len(), 0, "{s}");
    assert!(xneck_files_in_dev_shm(s["run_id"].as_str().unwrap()).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_crashed_earlier_run_is_cleaned_at_the_next_start() {
    let run = xneck_common::services::RunServices::new(&format!("stale-{}", std::process::id())).unwrap();
    // A plant alone waits for its controller; killing it leaves its node and ports behind.
    let mut orphan = Command::new(env!("CARGO_BIN_EXE_xneck"))
        .args(["__plant", "--run-id", run.run_id(), "--ready-timeout-ms", "60000"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let give_up = Instant::now() + Duration::from_secs(30);
    while xneck_common::ipc::leftover_files(&run).len() < 3 {
        assert!(Instant::now() < give_up, "the plant never created its ports");
        std::thread::sleep(Duration::from_millis(20));
    }
    orphan.kill().unwrap();
    orphan.wait().unwrap();
    let left = xneck_common::ipc::leftover_files(&run);
    // Age them past the launcher's guard for runs that may be starting.
    let old = nix::sys::time::TimeVal::new(1_000_000_000, 0);
    for file in &left {
        // Some are sockets: set the times by path, not through an open file.
        nix::sys::stat::utimes(file, &old, &old).unwrap();
    }

    let dir = results_dir("stale");
    let (ok, s) = summary(start(&experiment(&dir, "lockstep", 0.2, 2000.0), &dir));
    assert!(ok, "{s}");
    let cleaned: Vec<&str> =
        s["stale_runs_cleaned"].as_array().unwrap().iter().filter_map(|v| v.as_str()).collect();
    assert!(cleaned.contains(&run.run_id()), "{cleaned:?} (files were {left:?})");
    assert_eq!(xneck_common::ipc::leftover_files(&run), Vec::<PathBuf>::new());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn short_real_time_run_completes_with_a_full_record() {
    let dir = results_dir("rt");
    let (ok, s) = summary(start(&experiment(&dir, "real-time", 0.5, 2000.0), &dir));
    assert!(ok, "{s}");
    assert_eq!(s["outcome"], "completed");
    assert_eq!(s["record_complete"], true, "{s}");
    let record = &s["record"];
    assert_eq!(record["streams"]["joint_state"]["samples"], 501);
    assert_eq!(record["streams"]["joint_state"]["missing"], 0);
    // Every reference the shaper published is in the record, too.
    let shaper = s["processes"].as_array().unwrap().iter().find(|p| p["name"] == "shaper").unwrap();
    assert_eq!(record["streams"]["reference"]["samples"], shaper["report"]["references_published"]);
    for file in ["run.mcap", "joint_state.csv", "tension_command.csv", "reference.csv", "angles.png"] {
        let path = dir.join(s["run_id"].as_str().unwrap()).join(file);
        assert!(path.is_file(), "{} missing", path.display());
    }
    for p in s["processes"].as_array().unwrap() {
        assert!(p["success"].as_bool().unwrap() && p["cpu_user_s"].as_f64().unwrap() >= 0.0, "{p}");
    }
    assert!(xneck_files_in_dev_shm(s["run_id"].as_str().unwrap()).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}
