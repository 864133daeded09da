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
    experiment_with(
        dir,
        "",
        &format!("pacing = \"{pacing}\"\nduration_s = {duration_s:?}\nanswer_timeout_ms = {timeout_ms:?}\n"),
    )
}

/// An experiment with `top` keys and `plant` keys added.
fn experiment_with(dir: &Path, top: &str, plant: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("experiment.toml");
    let text = format!("name = \"test\"\n{top}[plant]\n{plant}[controller]\noutput = \"alpha2\"\n");
    std::fs::write(&path, text).unwrap();
    path
}

/// Waits for the launcher's child running `subcommand`, then for `after`.
fn child_pid(launcher: &Child, subcommand: &str, after: Duration) -> i32 {
    let give_up = Instant::now() + Duration::from_secs(30);
    let pid = loop {
        if let Some(pid) = child_running(launcher.id(), subcommand) {
            break pid;
        }
        assert!(Instant::now() < give_up, "{subcommand} never started");
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(after);
    pid
}

fn process<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["processes"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap()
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
    let controller = child_pid(&launcher, "__controller", Duration::from_millis(500));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(controller), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let (ok, s) = summary(launcher);
    assert!(!ok, "the run must fail: {s}");
    assert_eq!(s["outcome"], "failed");
    // What was published up to the fault and after it is all in the record.
    assert_eq!(s["record_complete"], true, "{s}");
    assert_eq!(s["failed_process"], "controller", "{s}");
    let controller = s["processes"].as_array().unwrap().iter().find(|p| p["name"] == "controller").unwrap();
    assert!(controller["exit"].as_str().unwrap().contains("signal: 9"), "{controller}");
    assert_eq!(s["leftover_files"].as_array().unwrap().len(), 0, "{s}");
    assert!(xneck_files_in_dev_shm(s["run_id"].as_str().unwrap()).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_crashed_earlier_run_is_cleaned_at_the_next_start() {
    let run = xneck_runtime::services::RunServices::new(&format!("stale-{}", std::process::id())).unwrap();
    // A plant alone waits for its controller; killing it leaves its node and ports behind.
    let mut orphan = Command::new(env!("CARGO_BIN_EXE_xneck"))
        .args(["__plant", "--run-id", run.run_id(), "--ready-timeout-ms", "60000"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let give_up = Instant::now() + Duration::from_secs(30);
    while xneck_runtime::ipc::leftover_files(&run).len() < 3 {
        assert!(Instant::now() < give_up, "the plant never created its ports");
        std::thread::sleep(Duration::from_millis(20));
    }
    orphan.kill().unwrap();
    orphan.wait().unwrap();
    let left = xneck_runtime::ipc::leftover_files(&run);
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
    assert_eq!(xneck_runtime::ipc::leftover_files(&run), Vec::<PathBuf>::new());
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

#[test]
fn a_killed_controller_is_restarted_while_the_plant_holds_safe_tensions() {
    let dir = results_dir("restart");
    let file = experiment_with(
        &dir,
        "restart = \"on-failure\"\n",
        "pacing = \"real-time\"\nduration_s = 3.0\nwatchdog_periods = 5\nsafe_tension_n = [12.0, 12.0]\n",
    );
    let launcher = start(&file, &dir);
    let controller = child_pid(&launcher, "__controller", Duration::from_millis(800));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(controller), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let (ok, s) = summary(launcher);
    assert!(ok, "{s}");
    assert_eq!(s["outcome"], "completed", "{s}");
    let c = process(&s, "controller");
    assert_eq!(c["restarts"], 1, "{c}");
    assert!(c["earlier_exits"][0].as_str().unwrap().contains("signal: 9"), "{c}");
    let plant = &process(&s, "plant")["report"];
    // Safe tensions within 5 missed periods of the fault, control again after the restart.
    assert!(plant["watchdog_trips"].as_u64().unwrap() >= 1, "{plant}");
    assert_eq!(plant["watchdog_recoveries"], plant["watchdog_trips"], "{plant}");
    assert!(plant["safe_mode_ticks"].as_u64().unwrap() >= 1, "{plant}");
    assert!(
        plant["commands_applied"].as_u64().unwrap() > plant["safe_mode_ticks"].as_u64().unwrap(),
        "{plant}"
    );
    // Every sample is in the record, the safe-mode states flagged; the restarted controller's
    // commands are a second segment of the command stream.
    assert_eq!(s["record_complete"], true, "{s}");
    assert_eq!(s["record"]["safe_mode_states"], plant["safe_mode_ticks"], "{s}");
    assert_eq!(s["record"]["streams"]["tension_command"]["restarts"], 1, "{s}");
    assert_eq!(s["leftover_files"].as_array().unwrap().len(), 0, "{s}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_killed_plant_stops_the_others_cleanly() {
    let dir = results_dir("plantkill");
    let launcher = start(&experiment(&dir, "real-time", 60.0, 500.0), &dir);
    let plant = child_pid(&launcher, "__plant", Duration::from_millis(500));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(plant), nix::sys::signal::Signal::SIGKILL).unwrap();
    let (ok, s) = summary(launcher);
    assert!(!ok, "{s}");
    assert_eq!(s["failed_process"], "plant", "{s}");
    for name in ["controller", "shaper"] {
        let p = process(&s, name);
        assert_eq!(p["success"], true, "{p}");
        assert!(p["report"].is_object(), "{name} left no report: {p}");
    }
    assert_eq!(s["leftover_files"].as_array().unwrap().len(), 0, "{s}");
    assert!(xneck_files_in_dev_shm(s["run_id"].as_str().unwrap()).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn ctrl_c_interrupts_the_run_cleanly() {
    let dir = results_dir("sigint");
    let launcher = start(&experiment(&dir, "real-time", 60.0, 500.0), &dir);
    child_pid(&launcher, "__plant", Duration::from_millis(800));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(launcher.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let (ok, s) = summary(launcher);
    assert!(ok, "{s}");
    assert_eq!(s["outcome"], "interrupted", "{s}");
    assert_eq!(s["record_complete"], true, "{s}");
    for p in s["processes"].as_array().unwrap() {
        assert_eq!(p["success"], true, "{p}");
    }
    assert_eq!(s["leftover_files"].as_array().unwrap().len(), 0, "{s}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_experiment_files_are_refused_with_the_field_and_the_rule() {
    let dir = results_dir("bad");
    for (top, plant, expected) in [
        ("", "joints = 9\n", "`joints`: must be 1..=8"),
        ("", "rate_hz = 0.0\n", "`rate_hz`: must be within 1..=10000"),
        ("", "f_min_n = 60.0\nf_max_n = 50.0\n", "`f_max_n`: must be finite and > f_min_n"),
        ("", "watchdog_periods = 0\n", "`watchdog_periods`: must be >= 1"),
        ("", "colour = 1\n", "unknown field `colour`"),
        ("bogus = 1\n", "", "unknown field `bogus`"),
        ("ready_timeout_ms = 1\n", "", "`ready_timeout_ms` 1: must be within 100..=600000"),
        ("kind = \"open-loop\"\n", "", "`plant.open_loop_tension_n` go together"),
    ] {
        let file = experiment_with(&dir, top, plant);
        let out = Command::new(env!("CARGO_BIN_EXE_xneck"))
            .args(["run", file.to_str().unwrap(), "--results", dir.to_str().unwrap()])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(expected), "{top}{plant}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    // The arm's own rules (here L ≤ b) come from the parameter check.
    let params = dir.join("params.toml");
    std::fs::write(&params, "bar_length_m = 0.1\ndiagonal_length_m = 0.05\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_xneck"))
        .args(["params", "--params", params.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("`diagonal_length_m`: must be > bar_length_m"),
        "{stderr}"
    );
    std::fs::remove_dir_all(dir).unwrap();
}
