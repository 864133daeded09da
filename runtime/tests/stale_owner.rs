//! `clean_stale_runs` cleans a run only when none of its processes is alive, and only under the
//! caller's root. Each run here looks stale to the old rule (files an hour old, only dead
//! nodes, or none); what tells them apart is who recorded itself as the run's: a live process
//! (this test's) keeps its run, dead ones do not; and the same run id under another root is that
//! root's alone.

mod common;

use common::{TempRoot, age, files_of_this_root, part, run_part, say, tagged};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;
use xneck_runtime::ipc::{RunNode, clean_stale_runs, finish_run, leftover_files};
use xneck_runtime::messages::JointState;
use xneck_runtime::services::RunServices;

const TEST: &str = "only_a_run_whose_processes_are_all_dead_is_cleaned_and_only_under_the_cleaners_root";
/// The run id a part works on.
const RUN_ID: &str = "XNECK_TEST_RUN_ID";

/// Joins `run` in a child that is killed once its ports exist: its node is left dead, its owner
/// record names a process that has exited. Returns the child's pid.
fn crash_in(run: &RunServices) -> u32 {
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([TEST, "--exact", "--nocapture", "--test-threads=1"])
        .env(common::PART, "crash")
        .env(RUN_ID, run.run_id())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ready = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map_while(Result::ok)
        .any(|l| l == "crash ready");
    let pid = child.id();
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(ready, "the child did not join {}", run.run_id());
    pid
}

/// Joins `run` in a child that leaves without `finish_run`: its node is gone, its owner record
/// (and the run's node counter) stay, naming a process that has exited.
fn leave_in(run: &RunServices) {
    let status = Command::new(std::env::current_exe().unwrap())
        .args([TEST, "--exact", "--nocapture", "--test-threads=1"])
        .env(common::PART, "leave")
        .env(RUN_ID, run.run_id())
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
}

fn sorted(mut files: Vec<PathBuf>) -> Vec<PathBuf> {
    files.sort();
    files
}

#[test]
fn only_a_run_whose_processes_are_all_dead_is_cleaned_and_only_under_the_cleaners_root() {
    match part().as_deref() {
        Some("crash") => {
            let run = RunServices::new(&std::env::var(RUN_ID).unwrap()).unwrap();
            let node = RunNode::new(&run, "crashing").unwrap();
            let _states = node.outlet::<JointState>(&run.joint_state()).unwrap();
            say("crash", "ready");
            // Killed here by its parent: no destructor runs, the files stay.
            std::thread::sleep(Duration::from_secs(60));
        }
        Some("leave") => {
            let run = RunServices::new(&std::env::var(RUN_ID).unwrap()).unwrap();
            let node = RunNode::new(&run, "leaving").unwrap();
            drop(node.outlet::<JointState>(&run.joint_state()).unwrap());
        }
        // Under the other root: a crashed run with the id of this root's dead one.
        Some("other-root-crash") => {
            let run = RunServices::new(&std::env::var(RUN_ID).unwrap()).unwrap();
            crash_in(&run);
            let files = leftover_files(&run);
            assert!(!files.is_empty());
            age(&files);
            say("files", &files.len().to_string());
        }
        Some("this-root") => {
            let parent = std::env::var("XNECK_TEST_OUTER_PID").unwrap();
            let (dead, live, left) = (
                RunServices::new(&format!("dead-{parent}")).unwrap(),
                RunServices::new(&format!("live-{parent}")).unwrap(),
                RunServices::new(&format!("left-{parent}")).unwrap(),
            );
            // `dead`: its one process was killed.
            let dead_pid = crash_in(&dead);
            assert!(!std::path::Path::new(&format!("/proc/{dead_pid}")).exists(), "pid {dead_pid} lives");
            // `live`: this process joined it (and left its ports), then a process of it was
            // killed: a dead node and no live one, as for `dead`, but this process lives.
            drop(RunNode::new(&live, "launcher").unwrap());
            crash_in(&live);
            // `left`: its process exited without finishing the run: no node at all, its record
            // and the node counter left.
            leave_in(&left);
            let (dead_files, live_files, left_files) =
                (leftover_files(&dead), leftover_files(&live), leftover_files(&left));
            let records =
                |files: &[PathBuf]| files.iter().filter(|p| p.to_string_lossy().ends_with(".owner")).count();
            assert_eq!(records(&dead_files), 1, "{dead_files:?}");
            assert_eq!(records(&live_files), 2, "{live_files:?}");
            assert_eq!(records(&left_files), 1, "{left_files:?}");
            assert!(left_files.len() > 1, "no node counter left: {left_files:?}");
            age(&dead_files);
            age(&live_files);
            age(&left_files);

            let cleaned = clean_stale_runs(Duration::from_secs(600));
            let mut expected = vec![dead.run_id().to_string(), left.run_id().to_string()];
            expected.sort();
            let mut cleaned = cleaned;
            cleaned.sort();
            assert_eq!(cleaned, expected);
            assert_eq!(leftover_files(&dead), Vec::<PathBuf>::new());
            assert_eq!(leftover_files(&left), Vec::<PathBuf>::new());
            assert_eq!(sorted(leftover_files(&live)), sorted(live_files), "the live run's files changed");
            // A second pass finds nothing more to clean, however old.
            assert_eq!(clean_stale_runs(Duration::ZERO), Vec::<String>::new());

            // Its last process done, the live run is finished by it like any run.
            assert_eq!(finish_run(&live), Vec::<PathBuf>::new());
            assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
            say("this-root", "passed");
        }
        Some("other-root-check") => {
            // Untouched by the other root's cleaning; cleaned by its own.
            let run = RunServices::new(&std::env::var(RUN_ID).unwrap()).unwrap();
            let expected: usize = std::env::var("XNECK_TEST_FILES").unwrap().parse().unwrap();
            assert_eq!(
                leftover_files(&run).len(),
                expected,
                "another root's cleaning touched this root's run"
            );
            assert_eq!(clean_stale_runs(Duration::from_secs(600)), [run.run_id().to_string()]);
            assert_eq!(files_of_this_root(), Vec::<PathBuf>::new());
            say("other-root", "passed");
        }
        Some(_) => unreachable!(),
        None => {
            let pid = std::process::id();
            let dead = format!("dead-{pid}");
            let (this_root, other_root) = (TempRoot::new("stale-a"), TempRoot::new("stale-b"));
            let out = run_part(TEST, "other-root-crash", &other_root.0, &[(RUN_ID, dead.clone())]);
            let files = tagged(&out, "files").concat();
            let outer = [("XNECK_TEST_OUTER_PID", pid.to_string())];
            let out = run_part(TEST, "this-root", &this_root.0, &outer);
            assert_eq!(tagged(&out, "this-root"), ["passed"]);
            let out = run_part(
                TEST,
                "other-root-check",
                &other_root.0,
                &[(RUN_ID, dead), ("XNECK_TEST_FILES", files)],
            );
            assert_eq!(tagged(&out, "other-root"), ["passed"]);
        }
    }
}
