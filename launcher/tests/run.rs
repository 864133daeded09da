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
        ("kind = \"open-loop\"\n", "", "\"open-loop\" needs either `plant.open_loop_tension_n`"),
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

/// The repository's file `path`.
fn repository_file(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// `experiments/alpha1_inversion_lockstep.toml` written into `dir` with a world and a model of
/// their own beside it, named relative to the experiment file: the plant's masses +10 %, the
/// model of the inversion's model-error study.
fn inversion_with_roles(dir: &Path) -> (PathBuf, String) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::copy(repository_file("docs/params/mass+10.toml"), dir.join("world.toml")).unwrap();
    std::fs::copy(repository_file("docs/params/inversion-model-error.toml"), dir.join("model.toml")).unwrap();
    let text =
        std::fs::read_to_string(repository_file("experiments/alpha1_inversion_lockstep.toml")).unwrap();
    // A short name: the test's iceoryx2 root leaves the run id fewer characters.
    let text = text.replacen("alpha1-inversion-lockstep", "roles", 1);
    let text = text.replacen("[plant]\n", "[plant]\nparams = \"world.toml\"\n", 1)
        + "\n[model]\nparams = \"model.toml\"\n";
    let file = dir.join("experiment.toml");
    std::fs::write(&file, &text).unwrap();
    (file, text)
}

/// The largest |α₁ − y_d| (deg) of a run, from its `joint_state.csv` and `reference.csv`
/// paired by sequence number.
fn alpha1_max_error_from_csv(run_dir: &Path) -> f64 {
    let column = |file: &str, seq_of: &str, value: &str| -> std::collections::BTreeMap<u64, f64> {
        let mut reader = csv::Reader::from_path(run_dir.join(file)).unwrap();
        let header = reader.headers().unwrap().clone();
        let at =
            |name: &str| header.iter().position(|h| h == name).unwrap_or_else(|| panic!("{file}: {name}"));
        let (seq, value) = (at(seq_of), at(value));
        reader
            .records()
            .map(|r| r.unwrap())
            .map(|r| (r[seq].parse().unwrap(), r[value].parse().unwrap()))
            .collect()
    };
    let alpha1 = column("joint_state.csv", "seq", "alpha_rad_1");
    let y_d = column("reference.csv", "seq", "y_d");
    let errors = alpha1.iter().map(|(seq, a)| (y_d[seq] - a).abs());
    errors.fold(0.0, f64::max).to_degrees()
}

#[test]
fn a_world_and_a_model_of_their_own_run_as_offline_and_the_summary_reports_the_target() {
    let dir = results_dir("roles");
    let root = Isolated::new();
    let (file, text) = inversion_with_roles(&dir);
    let results = dir.join("results");
    let out = root
        .xneck()
        .args(["run", file.to_str().unwrap(), "--results", results.to_str().unwrap()])
        .output()
        .unwrap();
    let printed = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{printed}{}", String::from_utf8_lossy(&out.stderr));
    let run_dir = std::fs::read_dir(&results).unwrap().flatten().find(|e| e.path().is_dir()).unwrap().path();
    let s: RunSummary =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap()).unwrap();

    // The world and the model are each the file next to the experiment, and they differ.
    let experiment = xneck_run::experiment::Experiment::from_toml(&text).unwrap();
    let roles = experiment.role_params(&dir).unwrap();
    let world = xneck_common::ArmParams::from_toml(&std::fs::read_to_string(dir.join("world.toml")).unwrap());
    assert_eq!(roles.plant.params, world.unwrap());
    assert_ne!(roles.plant.params, roles.model.params);
    // Lockstep: the process set is the offline run on the same two sets, bit for bit.
    let offline = experiment.offline(&roles.sets()).unwrap();
    let bits = |a: &[f64]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&plant_report(&s).final_alpha_rad), bits(&offline.final_alpha_rad), "{s:?}");
    let defaults = experiment.offline(&xneck_run::params::RoleParams::default()).unwrap();
    assert_ne!(bits(&offline.final_alpha_rad), bits(&defaults.final_alpha_rad), "the sets were used");

    // The summary names both files and the hashes of the sets the processes were handed.
    assert_eq!((s.params.plant.file.as_str(), s.params.model.file.as_str()), ("world.toml", "model.toml"));
    assert_eq!(s.params, roles.record());
    assert_ne!(s.params.plant.sha256, s.params.model.sha256);
    for (name, resolved) in [("plant_params.toml", &roles.plant), ("model_params.toml", &roles.model)] {
        assert_eq!(std::fs::read_to_string(run_dir.join(name)).unwrap(), resolved.toml(), "{name}");
    }

    // The target α₁ against y_d is the offline figure, and the recorded CSVs' too; the
    // controlled row's figures are apart.
    let tracking = s.record.as_ref().and_then(|r| r.tracking.clone()).expect("tracking figures");
    let target = &tracking.target;
    let offline_rms_deg = offline.closed_loop.unwrap().rms_error_rad.to_degrees();
    assert_eq!((target.output.as_str(), target.samples), ("alpha1", 2001), "{tracking:?}");
    assert!((target.rms_error_deg - offline_rms_deg).abs() <= 1e-9 * offline_rms_deg, "{tracking:?}");
    let csv_max_deg = alpha1_max_error_from_csv(&run_dir);
    assert!(
        (target.max_error_deg - csv_max_deg).abs() <= 1e-9 * csv_max_deg,
        "{tracking:?} vs {csv_max_deg}"
    );
    let row = tracking.controlled_row.as_ref().expect("the controlled row apart");
    assert_eq!(row.output, "q = J·α (via auto)");
    assert!((row.rms_error_deg - target.rms_error_deg).abs() > 1e-3 * target.rms_error_deg, "{tracking:?}");
    let line = |label: &str| printed.lines().find(|l| l.starts_with(label)).unwrap_or_default().to_string();
    assert!(line("tracking ").contains(&format!("alpha1: rms {:.4} deg", target.rms_error_deg)), "{printed}");
    assert!(
        line("controlled row").contains(&format!("q = J·α (via auto): rms {:.4} deg", row.rms_error_deg))
    );
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_missing_or_refused_parameter_file_is_named_by_its_key_and_the_command_line_overrides_the_file() {
    let dir = results_dir("bad-params");
    let (file, text) = inversion_with_roles(&dir);
    std::fs::write(dir.join("refused.toml"), "pulley_radius_m = -0.005\n").unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["run", file.to_str().unwrap(), "--results", dir.to_str().unwrap()];
        args.extend(extra);
        Command::new(env!("CARGO_BIN_EXE_xneck")).args(args).output().unwrap()
    };
    let missing = dir.join("missing.toml");
    let refused = dir.join("refused.toml");
    let cases = [
        (
            vec!["--model-params", missing.to_str().unwrap()],
            "invalid `model.params`",
            &missing,
            "No such file",
        ),
        (
            vec!["--plant-params", refused.to_str().unwrap()],
            "invalid `plant.params`",
            &refused,
            "pulley_radius_m",
        ),
        (
            vec!["--offline", "--model-params", refused.to_str().unwrap()],
            "invalid `model.params`",
            &refused,
            "must be >= 0",
        ),
    ];
    for (args, key, path, why) in cases {
        let out = run(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            stderr.contains(&format!("{key} {}: ", path.display())) && stderr.contains(why),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    // The experiment's own key, relative to the experiment file.
    std::fs::write(&file, text.replace("params = \"model.toml\"", "params = \"gone.toml\"")).unwrap();
    let stderr = String::from_utf8_lossy(&run(&[]).stderr).to_string();
    assert!(
        stderr.contains(&format!("invalid `model.params` {}: ", dir.join("gone.toml").display())),
        "{stderr}"
    );
    std::fs::write(&file, &text).unwrap();
    // --offline honours the command line: the defaults as the model give the defaults' run.
    let defaults = dir.join("defaults.toml");
    std::fs::write(&defaults, "").unwrap();
    let offline = |extra: &[&str]| -> serde_json::Value {
        let out = run(&[&["--offline"], extra].concat());
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let experiment = xneck_run::experiment::Experiment::from_toml(&text).unwrap();
    let world = experiment.role_params(&dir).unwrap().plant.params;
    let expected = experiment
        .offline(&xneck_run::params::RoleParams { plant: world, model: xneck_common::ArmParams::default() })
        .unwrap();
    let got = offline(&["--model-params", defaults.to_str().unwrap()]);
    assert_eq!(got["final_alpha_rad"], serde_json::to_value(&expected.final_alpha_rad).unwrap());
    assert_ne!(offline(&[])["final_alpha_rad"], got["final_alpha_rad"]);
    assert!(std::fs::read_dir(&dir).unwrap().flatten().all(|e| !e.path().is_dir()), "nothing was run");
    std::fs::remove_dir_all(dir).unwrap();
}
