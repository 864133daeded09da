//! A lab PC is shared: a run of another user after root's neither fails on root's files nor sees
//! them, and the files of a run are not writable by others. Needs root (to become another user):
//! `.ci/run` runs it with `--run-ignored`; elsewhere it fails instead of passing unchecked.

use std::path::Path;
use std::process::Command;
use xneck_run::supervisor::{RunOutcome, RunSummary};

const OTHER_USER: &str = "nobody";

/// A short lockstep run of the process set.
fn experiment(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("experiment.toml");
    std::fs::write(
        &path,
        "name = \"other-user\"\n[plant]\npacing = \"lockstep\"\nduration_s = 0.5\n[controller]\noutput = \"alpha2\"\n",
    )
    .unwrap();
    path
}

fn run_as(user: Option<&str>, experiment: &Path, results: &Path) -> RunSummary {
    let xneck = env!("CARGO_BIN_EXE_xneck");
    let args = ["run", "--json", experiment.to_str().unwrap(), "--results", results.to_str().unwrap()];
    let out = match user {
        Some(user) => Command::new("runuser").args(["-u", user, "--", xneck]).args(args).output(),
        None => Command::new(xneck).args(args).output(),
    }
    .expect("xneck starts");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "xneck run as {user:?}: {stderr}");
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"))
}

#[test]
#[ignore = "needs root to run xneck as another user: .ci/run runs it with --run-ignored"]
fn another_user_runs_after_root_ran() {
    assert!(nix::unistd::geteuid().is_root(), "this test needs root (it runs xneck as {OTHER_USER})");
    let other = nix::unistd::User::from_name(OTHER_USER).unwrap().expect("the user nobody exists");
    // Where nobody may read the experiment and write its results.
    let dir = std::env::temp_dir().join(format!("xneck-other-user-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let experiment = experiment(&dir);
    let (root_results, other_results) = (dir.join("root"), dir.join("other"));
    std::fs::create_dir_all(&other_results).unwrap();
    nix::unistd::chown(&other_results, Some(other.uid), Some(other.gid)).unwrap();

    let root_run = run_as(None, &experiment, &root_results);
    assert_eq!(root_run.outcome, RunOutcome::Completed, "{root_run:?}");
    let other_run = run_as(Some(OTHER_USER), &experiment, &other_results);
    assert_eq!(other_run.outcome, RunOutcome::Completed, "{other_run:?}");
    assert!(other_run.leftover_files.is_empty(), "{other_run:?}");
    assert!(
        other_run.stale_runs_cleaned.is_empty(),
        "another user's runs are not this user's: {other_run:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
