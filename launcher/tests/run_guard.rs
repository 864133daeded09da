//! A run always cleans up: whatever stage the launcher fails at after its first spawn (a set-up
//! error, a spawn that fails, the ready time-out, the recorder's failure, a panic of its own),
//! on Ctrl-C, and when it is killed outright, no process of the run is left and no file of the
//! run stays in shared memory. Each test runs its launcher under an iceoryx2 root of its own
//! (`support/isolated.rs`) and finds the run's processes by a mark in their environment, so tests
//! beside it cannot interfere.

#[path = "support/isolated.rs"]
mod isolated;

use isolated::Isolated;
use std::path::{Path, PathBuf};
use std::process::{Child, Output, Stdio};
use std::time::{Duration, Instant};
use xneck_run::supervisor::{RunOutcome, RunSummary};

/// The environment variable that marks the processes of one test's run.
const MARK: &str = "XNECK_TEST_RUN_GUARD_MARK";

/// A directory of this test's own (removed first if an earlier run left it).
fn test_dir(tag: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("run-guard-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A real-time computed-torque experiment long enough to be caught running (no real-time
/// requests: the tests run beside others).
fn experiment(dir: &Path, extra: &str) -> PathBuf {
    let path = dir.join("experiment.toml");
    let text = format!(
        "name = \"guard\"\nready_timeout_ms = 20000\n{extra}\n[plant]\npacing = \"real-time\"\nduration_s = 20.0\n\
         [controller]\noutput = \"alpha2\"\n"
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// `xneck run --json` of `experiment` under `dir` and `root`, its processes marked with `mark`.
fn launch(root: &Isolated, dir: &Path, experiment: &Path, mark: &str, extra: &[&str]) -> Child {
    root.xneck()
        .args(["run", "--json", experiment.to_str().unwrap(), "--results"])
        .arg(dir.join("results"))
        .args(extra)
        .env(MARK, mark)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for `child` to end within `limit` (killed and failed otherwise).
fn finish(mut child: Child, limit: Duration) -> Output {
    let give_up = Instant::now() + limit;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > give_up {
            let _ = child.kill();
            panic!("the launcher did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Processes alive (not zombies) whose environment carries `mark`, with their command lines.
fn marked_processes(mark: &str) -> Vec<String> {
    let needle = format!("{MARK}={mark}");
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let name = entry.file_name();
        let Ok(pid) = name.to_string_lossy().parse::<u32>() else { continue };
        let Ok(environ) = std::fs::read(format!("/proc/{pid}/environ")) else { continue };
        if !environ.split(|b| *b == 0).any(|var| var == needle.as_bytes()) {
            continue;
        }
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let state = stat.rsplit(')').next().and_then(|rest| rest.split_whitespace().next());
        if state != Some("Z") {
            let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            found.push(format!("{pid}: {}", String::from_utf8_lossy(&cmdline).replace('\0', " ")));
        }
    }
    found
}

/// The pid of the launcher's child that runs `subcommand` (waits until it is there).
fn child_running(launcher: u32, subcommand: &str) -> u32 {
    let give_up = Instant::now() + Duration::from_secs(30);
    loop {
        for entry in std::fs::read_dir("/proc").unwrap().flatten() {
            let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else { continue };
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            let ppid = stat.rsplit(')').next().and_then(|rest| rest.split_whitespace().nth(1));
            let cmdline = std::fs::read_to_string(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            if ppid == Some(&launcher.to_string()) && cmdline.contains(subcommand) {
                return pid;
            }
        }
        assert!(Instant::now() < give_up, "{subcommand} never started");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Runs the launcher with `--inject-fault stage` and checks that it failed with a cause naming
/// `cause`, and left no process and no file of the run.
fn fails_cleanly(stage: &str, cause: &str) {
    let (root, dir) = (Isolated::new(), test_dir(stage));
    let mark = format!("{stage}-{}", std::process::id());
    let launcher = launch(&root, &dir, &experiment(&dir, ""), &mark, &["--inject-fault", stage]);
    let out = finish(launcher, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the launcher must fail: {stderr}");
    assert_eq!(marked_processes(&mark), Vec::<String>::new(), "processes of the run are left: {stderr}");
    let summary: RunSummary = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    assert_eq!(summary.outcome, RunOutcome::Failed, "{summary:?}");
    let error = summary.error.clone().unwrap_or_default();
    assert!(error.contains(cause), "the cause is named ({cause}): {error}");
    assert!(summary.leftover_files.is_empty(), "{summary:?}");
    assert_eq!(root.files_of_run(&summary.run_id), Vec::<PathBuf>::new());
    let written: RunSummary = serde_json::from_str(
        &std::fs::read_to_string(dir.join("results").join(&summary.run_id).join("summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(written, summary, "summary.json is what was printed");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_set_up_error_after_the_first_spawn_stops_it() {
    fails_cleanly("setup-after-spawn", "after the first spawn");
}

#[test]
fn a_spawn_that_fails_stops_the_processes_already_started() {
    fails_cleanly("spawn", "starting the");
}

#[test]
fn the_ready_time_out_stops_every_process() {
    fails_cleanly("ready-timeout", "ready");
}

#[test]
fn a_recorder_that_fails_stops_the_run() {
    fails_cleanly("recorder", "recorder");
}

#[test]
fn a_panic_of_the_launcher_stops_the_run() {
    fails_cleanly("panic", "panicked");
}

#[test]
fn ctrl_c_stops_every_process_and_removes_the_files() {
    let (root, dir) = (Isolated::new(), test_dir("ctrl-c"));
    let mark = format!("ctrl-c-{}", std::process::id());
    let launcher = launch(&root, &dir, &experiment(&dir, ""), &mark, &[]);
    child_running(launcher.id(), "__controller");
    std::thread::sleep(Duration::from_millis(500));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(launcher.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let out = finish(launcher, Duration::from_secs(60));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(marked_processes(&mark), Vec::<String>::new(), "processes of the run are left: {stderr}");
    let summary: RunSummary = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    assert_eq!(summary.outcome, RunOutcome::Interrupted, "{summary:?}");
    assert!(summary.leftover_files.is_empty(), "{summary:?}");
    assert_eq!(root.files_of_run(&summary.run_id), Vec::<PathBuf>::new());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `kill -9` of the launcher of a run through the bridge: every process of the run (bridge,
/// fake device, shaper, controller) stops on its parent's death, within half a second.
#[test]
fn the_launchers_death_stops_every_process_of_the_run() {
    let (root, dir) = (Isolated::new(), test_dir("kill-9"));
    let mark = format!("kill-9-{}", std::process::id());
    let port = 20_000 + (std::process::id() % 20_000) as u16;
    let bridge = format!(
        "[bridge]\nbind_address = \"127.0.0.1\"\nport = {port}\ndevice_address = \"127.0.0.1:{}\"\n[fake_device]\nseed = 1\n",
        port + 1
    );
    let mut text = std::fs::read_to_string(experiment(&dir, "")).unwrap();
    text = text.replace("[plant]\n", "[plant]\nkind = \"udp\"\n") + &bridge;
    let path = dir.join("udp.toml");
    std::fs::write(&path, text).unwrap();
    let mut launcher = launch(&root, &dir, &path, &mark, &[]);
    child_running(launcher.id(), "__controller");
    child_running(launcher.id(), "__fake-device");
    std::thread::sleep(Duration::from_millis(500));
    assert!(marked_processes(&mark).len() >= 4, "{:?}", marked_processes(&mark));
    launcher.kill().unwrap();
    launcher.wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(marked_processes(&mark), Vec::<String>::new(), "alive 0.5 s after the launcher's death");
    // The killed launcher removed nothing; the next run under the same root does.
    let killed = std::fs::read_dir(dir.join("results")).unwrap().flatten().next().unwrap().file_name();
    let killed = killed.to_string_lossy().into_owned();
    assert!(!root.files_of_run(&killed).is_empty(), "the killed run left its files");
    std::thread::sleep(Duration::from_secs(2));
    let next = dir.join("next.toml");
    let text = "name = \"next\"\n[plant]\nduration_s = 0.2\n[controller]\noutput = \"alpha2\"\n";
    std::fs::write(&next, text).unwrap();
    let out = finish(launch(&root, &dir, &next, &mark, &[]), Duration::from_secs(60));
    let summary: RunSummary = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary.outcome, RunOutcome::Completed, "{summary:?}");
    assert_eq!(summary.stale_runs_cleaned, vec![killed.clone()]);
    assert_eq!(root.files_of_run(&killed), Vec::<PathBuf>::new());
    std::fs::remove_dir_all(&dir).unwrap();
}
