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
