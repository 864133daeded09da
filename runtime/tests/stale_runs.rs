//! `clean_stale_runs` after a crash: the files a killed process left in a named iceoryx2 domain
//! are removed, a live run's are not, even where the live run's file prefix begins with the
//! crashed run's (a domain may contain `_`).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime};
use xneck_runtime::ipc::{RunNode, clean_stale_runs, file_prefix, finish_run, leftover_files};
use xneck_runtime::messages::JointState;
use xneck_runtime::services::RunServices;

/// Set in the child process: `<run-id> <domain>` of the run it joins before it is killed.
const CRASHING_NODE: &str = "XNECK_TEST_CRASHING_NODE";

/// Sets every file of `run` to an hour ago, as if the run had ended long before.
fn age(run: &RunServices) {
    let then = SystemTime::now() - Duration::from_secs(3600);
    for path in leftover_files(run) {
        std::fs::File::options().write(true).open(&path).and_then(|f| f.set_modified(then)).unwrap();
    }
}

#[test]
fn a_killed_domain_run_is_cleaned_and_a_live_one_is_not() {
    if let Ok(spec) = std::env::var(CRASHING_NODE) {
        let (id, domain) = spec.split_once(' ').unwrap();
        let run = RunServices::new(id).unwrap().in_domain(Some(domain)).unwrap();
        let node = RunNode::new(&run, "crashing").unwrap();
        let _states = node.outlet::<JointState>(&run.joint_state()).unwrap();
        println!("ready");
        // Killed here by the parent: no destructor runs, the files stay.
        std::thread::sleep(Duration::from_secs(60));
        return;
    }
    let id = format!("test-stale-{}", std::process::id());
    let crashed = RunServices::new(&id).unwrap().in_domain(Some("crashed")).unwrap();
    let live = RunServices::new(&id).unwrap().in_domain(Some("crashed_live")).unwrap();
    assert!(file_prefix(&live).starts_with(&file_prefix(&crashed)));
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "a_killed_domain_run_is_cleaned_and_a_live_one_is_not", "--nocapture"])
        .env(CRASHING_NODE, format!("{id} crashed"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let ready =
        BufReader::new(child.stdout.take().unwrap()).lines().map_while(Result::ok).any(|l| l == "ready");
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(ready, "the child did not join its run");
    assert!(!leftover_files(&crashed).is_empty(), "a killed process leaves its files");

    let node = RunNode::new(&live, "alive").unwrap();
    let states = node.outlet::<JointState>(&live.joint_state()).unwrap();
    // Old files alone do not make a run stale: only dead nodes and no live one do.
    age(&crashed);
    age(&live);
    let live_files = leftover_files(&live);
    assert!(!live_files.is_empty());

    let cleaned = clean_stale_runs(Duration::from_secs(600));
    assert!(cleaned.contains(&format!("{id}.crashed")), "not cleaned: {cleaned:?}");
    assert!(!cleaned.iter().any(|c| c.contains(&id) && c != &format!("{id}.crashed")), "cleaned {cleaned:?}");
    let live_prefix = file_prefix(&live);
    let crashed_left: Vec<_> = leftover_files(&crashed)
        .into_iter()
        .filter(|p| !p.file_name().unwrap().to_string_lossy().starts_with(&live_prefix))
        .collect();
    assert_eq!(crashed_left, Vec::<std::path::PathBuf>::new());
    let mut still = leftover_files(&live);
    still.sort();
    let mut expected = live_files;
    expected.sort();
    assert_eq!(still, expected, "the live run's files changed");

    drop((states, node));
    assert_eq!(finish_run(&live), Vec::<std::path::PathBuf>::new());
}
