//! Helpers for the tests in `tests/tests/` that launch the real xneck processes: finding (and
//! building once) the process binaries, unique run ids, and a hard time-out on every child.
#![warn(missing_docs)]

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The process binaries and the packages that own them.
const BINARIES: [(&str, &str); 4] = [
    ("xneck", "xneck-launcher"),
    ("xneck-plant", "xneck-plant-node"),
    ("xneck-controller", "xneck-controller-node"),
    ("xneck-shaper", "xneck-shaper-node"),
];

/// Path of process binary `name` in this test's target directory.
///
/// `cargo test --workspace` / `cargo nextest run --workspace` already build them (their packages
/// have integration tests, so cargo builds their binaries). Only when one is
/// missing (e.g. `-p xneck-tests` alone) are they built here, once per test process — with the
/// features of those packages alone, which can mean a long rebuild of dependencies.
pub fn binary(name: &str) -> PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    let dir = BUILT.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        // target/<profile>/deps/<test> → target/<profile>
        let dir = exe.parent().and_then(|d| d.parent()).expect("target dir").to_path_buf();
        if BINARIES.iter().all(|(bin, _)| dir.join(bin).is_file()) {
            return dir;
        }
        let profile = dir.file_name().and_then(|p| p.to_str()).unwrap_or("debug").to_string();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "--quiet", "--profile", if profile == "debug" { "dev" } else { &profile }]);
        for (bin, package) in BINARIES {
            cmd.args(["-p", package, "--bin", bin]);
        }
        let status = cmd.status().expect("cargo runs");
        assert!(status.success(), "building the process binaries failed");
        dir
    });
    dir.join(name)
}

/// A run id no other test (or concurrent test run) uses.
pub fn unique_run_id(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("t-{tag}-{}-{nanos}", std::process::id())
}

/// Waits for `child` at most `limit`; kills it (and fails the test) past that.
pub fn wait_with_timeout(child: &mut Child, limit: Duration, name: &str) -> ExitStatus {
    wait_or_kill(child, limit).unwrap_or_else(|| panic!("{name} did not finish within {limit:?}"))
}

/// Waits for `child` at most `limit`; past that kills it and returns `None` (the caller can
/// still read what the child wrote before failing the test).
pub fn wait_or_kill(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let give_up = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("child status") {
            return Some(status);
        }
        if Instant::now() > give_up {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
