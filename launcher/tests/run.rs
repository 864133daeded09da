//! `xneck run` end to end: the process set completes an experiment, a killed controller ends
//! the run with a report naming it, and no shared-memory file of the run remains either way;
//! every summary is read as the typed `RunSummary`, and a real one is checked against the
//! published schema (`docs/summary.schema.json`, which must equal the generated one).

#[path = "support/isolated.rs"]
mod isolated;

use isolated::Isolated;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use xneck_plant_node::arm::PlantReport;
use xneck_run::supervisor::{ProcessOutcome, ProcessReport, RunOutcome, RunSummary, summary_schema};
use xneck_runtime::messages::ProcessRole;

fn results_dir(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("xneck-run-{tag}-{}", std::process::id()))
}

fn start(root: &Isolated, experiment: &Path, results: &Path) -> Child {
    root.xneck()
        .args(["run", "--json", experiment.to_str().unwrap(), "--results", results.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn summary(child: Child) -> (bool, RunSummary) {
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    (out.status.success(), serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}")))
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

fn process(summary: &RunSummary, role: ProcessRole) -> &ProcessOutcome {
    summary.processes.iter().find(|p| p.name == role).unwrap_or_else(|| panic!("no {role}: {summary:?}"))
}

fn plant_report(summary: &RunSummary) -> &PlantReport {
    match &process(summary, ProcessRole::Plant).report {
        Some(ProcessReport::Plant(r)) => r,
        other => panic!("not an arm plant's report: {other:?}"),
    }
}

#[test]
fn lockstep_experiment_completes_without_leftovers() {
    let dir = results_dir("ok");
    let root = Isolated::new();
    let (ok, s) = summary(start(&root, &experiment(&dir, "lockstep", 2.0, 2000.0), &dir));
    assert!(ok, "{s:?}");
    assert_eq!(s.outcome, RunOutcome::Completed);
    assert!(s.leftover_files.is_empty() && s.faults.is_empty(), "{s:?}");
    assert_eq!(plant_report(&s).commands_applied, 2000);
    assert!(root.files_of_run(&s.run_id).is_empty());
    // summary.json is the printed summary, of the published schema.
    let text = std::fs::read_to_string(dir.join(&s.run_id).join("summary.json")).unwrap();
    let written: RunSummary = serde_json::from_str(&text).unwrap();
    assert_eq!(written, s);
    let schema = serde_json::to_value(summary_schema()).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    let errors: Vec<String> =
        validator.iter_errors(&value).map(|e| format!("{e} at {}", e.instance_path())).collect();
    assert!(errors.is_empty(), "{errors:#?}");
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
    let root = Isolated::new();
    let launcher = start(&root, &experiment(&dir, "real-time", 60.0, 500.0), &dir);
    let controller = child_pid(&launcher, "__controller", Duration::from_millis(500));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(controller), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let (ok, s) = summary(launcher);
    assert!(!ok, "the run must fail: {s:?}");
    assert_eq!(s.outcome, RunOutcome::Failed);
    // What was published up to the fault and after it is all in the record.
    assert!(s.record_complete, "{s:?}");
    assert_eq!(s.failed_process, Some(ProcessRole::Controller), "{s:?}");
    let controller = process(&s, ProcessRole::Controller);
    assert!(controller.exit.contains("signal: 9"), "{controller:?}");
    assert!(controller.report.is_none(), "a killed process prints no report: {controller:?}");
    assert!(s.leftover_files.is_empty(), "{s:?}");
    assert!(root.files_of_run(&s.run_id).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_crashed_earlier_run_is_cleaned_at_the_next_start() {
    let run = xneck_runtime::services::RunServices::new(&format!("stale-{}", std::process::id())).unwrap();
    // A plant alone waits for its controller; killing it leaves its node and ports behind.
    let root = Isolated::new();
    let mut orphan = root
        .xneck()
        .args(["__plant", "--run-id", run.run_id(), "--ready-timeout-ms", "60000"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let give_up = Instant::now() + Duration::from_secs(30);
    while root.files_of_run(run.run_id()).len() < 3 {
        assert!(Instant::now() < give_up, "the plant never created its ports");
        std::thread::sleep(Duration::from_millis(20));
    }
    orphan.kill().unwrap();
    orphan.wait().unwrap();
    let left = root.files_of_run(run.run_id());
    // Age them past the launcher's guard for runs that may be starting.
    let old = nix::sys::time::TimeVal::new(1_000_000_000, 0);
    for file in &left {
        // Some are sockets: set the times by path, not through an open file.
        nix::sys::stat::utimes(file, &old, &old).unwrap();
    }

    let dir = results_dir("stale");
    let (ok, s) = summary(start(&root, &experiment(&dir, "lockstep", 0.2, 2000.0), &dir));
    assert!(ok, "{s:?}");
    let cleaned = &s.stale_runs_cleaned;
    assert!(cleaned.iter().any(|id| id == run.run_id()), "{cleaned:?} (files were {left:?})");
    assert_eq!(root.files_of_run(run.run_id()), Vec::<PathBuf>::new());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn short_real_time_run_completes_with_a_full_record() {
    let dir = results_dir("rt");
    let root = Isolated::new();
    let (ok, s) = summary(start(&root, &experiment(&dir, "real-time", 0.5, 2000.0), &dir));
    assert!(ok, "{s:?}");
    assert_eq!(s.outcome, RunOutcome::Completed);
    assert!(s.record_complete, "{s:?}");
    let record = s.record.as_ref().unwrap();
    assert_eq!(record.streams["joint_state"].samples, 501);
    assert_eq!(record.streams["joint_state"].missing, 0);
    // Every reference the shaper published is in the record, too.
    let Some(ProcessReport::Shaper(shaper)) = &process(&s, ProcessRole::Shaper).report else {
        panic!("no shaper report: {s:?}")
    };
    assert_eq!(record.streams["reference"].samples, shaper.references_published);
    for file in ["run.mcap", "joint_state.csv", "tension_command.csv", "reference.csv", "angles.png"] {
        let path = dir.join(&s.run_id).join(file);
        assert!(path.is_file(), "{} missing", path.display());
    }
    for p in &s.processes {
        assert!(p.success && p.cpu_user_s >= 0.0, "{p:?}");
    }
    assert!(root.files_of_run(&s.run_id).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_killed_controller_is_restarted_while_the_plant_holds_safe_tensions() {
    let dir = results_dir("restart");
    let root = Isolated::new();
    let file = experiment_with(
        &dir,
        "restart = \"on-failure\"\n",
        "pacing = \"real-time\"\nduration_s = 3.0\nwatchdog_periods = 5\nsafe_tension_n = [12.0, 12.0]\n",
    );
    let launcher = start(&root, &file, &dir);
    let controller = child_pid(&launcher, "__controller", Duration::from_millis(800));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(controller), nix::sys::signal::Signal::SIGKILL)
        .unwrap();
    let (ok, s) = summary(launcher);
    assert!(ok, "{s:?}");
    assert_eq!(s.outcome, RunOutcome::Completed, "{s:?}");
    let c = process(&s, ProcessRole::Controller);
    assert_eq!(c.restarts, 1, "{c:?}");
    assert!(c.earlier_exits[0].contains("signal: 9"), "{c:?}");
    let plant = plant_report(&s);
    // Safe tensions within 5 missed periods of the fault, control again after the restart.
    assert!(plant.watchdog_trips >= 1, "{plant:?}");
    assert_eq!(plant.watchdog_recoveries, plant.watchdog_trips, "{plant:?}");
    assert!(plant.safe_mode_ticks >= 1, "{plant:?}");
    assert!(plant.commands_applied > plant.safe_mode_ticks, "{plant:?}");
    // Every sample is in the record, the safe-mode states flagged; the restarted controller's
    // commands are a second segment of the command stream.
    assert!(s.record_complete, "{s:?}");
    let record = s.record.as_ref().unwrap();
    assert_eq!(record.safe_mode_states, plant.safe_mode_ticks, "{s:?}");
    assert_eq!(record.streams["tension_command"].restarts, 1, "{s:?}");
    assert!(s.leftover_files.is_empty(), "{s:?}");
    // The logs: the plant's trip and recovery and one summary per second of the 3 s loop (its
    // ticks add up to the run's), the launcher's restart.
    let logs = dir.join(&s.run_id).join("logs");
    let events = |role: &str| -> Vec<serde_json::Value> {
        let text = std::fs::read_to_string(logs.join(format!("{role}.jsonl"))).unwrap();
        text.lines().map(|l| serde_json::from_str(l).unwrap()).collect()
    };
    let plant_log = events("plant");
    let named = |lines: &[serde_json::Value], message: &str| -> Vec<serde_json::Value> {
        lines.iter().filter(|l| l["fields"]["message"] == message).map(|l| l["fields"].clone()).collect()
    };
    let seconds = named(&plant_log, "loop second");
    assert_eq!(seconds.len(), 3, "{seconds:?}");
    let ticks: u64 = seconds.iter().map(|f| f["ticks"].as_u64().unwrap()).sum();
    assert_eq!(ticks, plant.states_published - 1, "{seconds:?}");
    let misses: u64 = seconds.iter().map(|f| f["deadline_misses"].as_u64().unwrap()).sum();
    assert_eq!(misses, plant.deadline_misses, "{seconds:?}");
    assert!(
        seconds[0]["round_trip_p50_us"].as_f64().unwrap()
            <= seconds[0]["round_trip_max_us"].as_f64().unwrap()
    );
    let trips = named(&plant_log, "watchdog tripped: safe mode entered");
    assert_eq!(trips.len() as u64, plant.watchdog_trips, "{plant_log:?}");
    let recoveries = named(&plant_log, "watchdog recovered: safe mode left, commands apply again");
    assert_eq!(recoveries.len() as u64, plant.watchdog_recoveries, "{plant_log:?}");
    let restarts = named(&events("launcher"), "process died: restarted");
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert_eq!(restarts[0]["role"], "controller");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_killed_plant_stops_the_others_cleanly() {
    let dir = results_dir("plantkill");
    let root = Isolated::new();
    let launcher = start(&root, &experiment(&dir, "real-time", 60.0, 500.0), &dir);
    let plant = child_pid(&launcher, "__plant", Duration::from_millis(500));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(plant), nix::sys::signal::Signal::SIGKILL).unwrap();
    let (ok, s) = summary(launcher);
    assert!(!ok, "{s:?}");
    assert_eq!(s.failed_process, Some(ProcessRole::Plant), "{s:?}");
    for role in [ProcessRole::Controller, ProcessRole::Shaper] {
        let p = process(&s, role);
        assert!(p.success, "{p:?}");
        assert!(p.report.is_some(), "{role} left no report: {p:?}");
    }
    assert!(s.leftover_files.is_empty(), "{s:?}");
    assert!(root.files_of_run(&s.run_id).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn ctrl_c_interrupts_the_run_cleanly() {
    let dir = results_dir("sigint");
    let root = Isolated::new();
    let launcher = start(&root, &experiment(&dir, "real-time", 60.0, 500.0), &dir);
    child_pid(&launcher, "__plant", Duration::from_millis(800));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(launcher.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let (ok, s) = summary(launcher);
    assert!(ok, "{s:?}");
    assert_eq!(s.outcome, RunOutcome::Interrupted, "{s:?}");
    assert!(s.record_complete, "{s:?}");
    for p in &s.processes {
        assert!(p.success, "{p:?}");
    }
    assert!(s.leftover_files.is_empty(), "{s:?}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_experiment_files_are_refused_with_the_field_and_the_rule() {
    let dir = results_dir("bad");
    for (top, plant, expected) in [
        ("", "joints = 9\n", "`plant.joints`: must be 1..=8"),
        ("", "rate_hz = 0.0\n", "`plant.rate_hz`: must be within 1..=10000"),
        ("", "f_min_n = 60.0\nf_max_n = 50.0\n", "`plant.f_max_n`: must be finite and > f_min_n"),
        ("", "watchdog_periods = 0\n", "`plant.watchdog_periods`: must be >= 1"),
        ("", "answer_timeout_ms = 1e30\n", "`plant.answer_timeout_ms`: must be at most 60000"),
        ("", "duration_s = 1e300\n", "`plant.duration_s`: must be at most 86400"),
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

#[test]
fn summary_schema_is_checked_in() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/summary.schema.json");
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    let out = Command::new(env!("CARGO_BIN_EXE_xneck")).args(["run", "--print-schema"]).output().unwrap();
    assert!(out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stdout) == checked_in,
        "{} differs from the generated schema; regenerate it: \
         cargo run -p xneck-launcher -- run --print-schema > docs/summary.schema.json",
        path.display()
    );
}

#[test]
fn a_lockstep_run_prints_its_figures_and_tracks_like_the_offline_run() {
    let dir = results_dir("human");
    let root = Isolated::new();
    let file = experiment(&dir, "lockstep", 2.0, 2000.0);
    let out = root
        .xneck()
        .args(["run", file.to_str().unwrap(), "--results", dir.to_str().unwrap()])
        .stderr(Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    for label in [
        "outcome",
        "tracking",
        "settle time",
        "tensions",
        "final angles",
        "deadline misses",
        "answer",
        "waiting",
        "restarts/faults",
        "files",
    ] {
        assert!(text.lines().any(|l| l.starts_with(label)), "no '{label}' line in\n{text}");
    }
    // Aligned: every value starts in the same column.
    let columns: Vec<usize> =
        text.lines().map(|l| l.len() - l.split_once("  ").unwrap().1.trim_start().len()).collect();
    assert!(columns.windows(2).all(|w| w[0] == w[1]), "{text}");
    let run_dir = std::fs::read_dir(&dir).unwrap().flatten().find(|e| e.path().is_dir()).unwrap().path();
    let s: RunSummary =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap()).unwrap();
    let tracking = s.record.as_ref().and_then(|r| r.tracking.clone()).expect("tracking figures");
    assert!(text.contains(&format!("rms {:.4} deg", tracking.target.rms_error_deg)), "{text}");
    assert_eq!(tracking.controlled_row, None, "the target is the controlled output: one figure");
    assert_eq!(s.record.as_ref().unwrap().deadline_misses_per_s, [0, 0], "one entry per simulated second");
    // The lockstep run is the offline closed loop, bit for bit.
    let experiment =
        xneck_run::experiment::Experiment::from_toml(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let offline = experiment.offline(&xneck_run::params::RoleParams::default()).unwrap();
    let verdict = offline.closed_loop.unwrap();
    let rms_deg = verdict.rms_error_rad.to_degrees();
    assert!(
        (tracking.target.rms_error_deg - rms_deg).abs() <= 1e-9 * rms_deg.max(1e-6),
        "{tracking:?} vs {rms_deg}"
    );
    assert_eq!(tracking.saturated, verdict.saturated);
    let target = &tracking.target;
    assert!(target.max_error_deg >= target.rms_error_deg && target.max_error_deg > 0.0, "{tracking:?}");
    // Every answer the plant waited for is counted where it was found (ready, spun or woken).
    let plant = s.processes.iter().find_map(|p| match &p.report {
        Some(ProcessReport::Plant(r)) => Some(r.clone()),
        _ => None,
    });
    let plant = plant.expect("a plant report");
    let waited = plant.wait.ready + plant.wait.spun + plant.wait.woken;
    assert!(
        waited >= plant.commands_applied && waited > 0,
        "{:?}, {} applied",
        plant.wait,
        plant.commands_applied
    );
    for plot in ["tracking.png", "latency.png", "angles.png", "tensions.png"] {
        assert!(std::fs::metadata(run_dir.join(plot)).unwrap().len() > 0, "{plot}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}
