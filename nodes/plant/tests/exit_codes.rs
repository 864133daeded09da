//! The plant binary's exit code is its fault cause's code (docs/processes.md), and its error
//! names what failed.

use std::process::{Command, Output};
use xneck_runtime::control::FaultCause;

fn plant(run_id: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xneck-plant")).args(["--run-id", run_id]).args(extra).output().unwrap()
}

fn code(cause: FaultCause) -> Option<i32> {
    Some(cause.code() as i32)
}

/// Runs the plant with `flag` pointing at a file holding `text`: its exit code and stderr.
fn with_file(flag: &str, name: &str, text: &str) -> (Option<i32>, String) {
    let dir = std::env::temp_dir().join(format!("xneck-exit-codes-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(name);
    std::fs::write(&file, text).unwrap();
    let out = plant(&format!("exit-{}", std::process::id()), &[flag, file.to_str().unwrap()]);
    std::fs::remove_dir_all(dir).unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn a_broken_setting_is_a_setup_fault_naming_the_file_and_field() {
    let (exit, stderr) = with_file("--config", "plant.toml", "answer_timeout_ms = 1e30\n");
    assert_eq!(exit, code(FaultCause::Setup), "{stderr}");
    assert!(stderr.contains("error (setup)") && stderr.contains("plant.toml"), "{stderr}");
    assert!(stderr.contains("`answer_timeout_ms`: must be at most 60000"), "{stderr}");
    let (exit, stderr) = with_file("--params", "params.toml", "bar_length_m = -1.0\n");
    assert_eq!(exit, code(FaultCause::Setup), "{stderr}");
    assert!(stderr.contains("params.toml") && stderr.contains("bar_length_m"), "{stderr}");
}

#[test]
fn no_partner_within_the_ready_time_out_is_a_timeout_fault() {
    let run_id = format!("exit-timeout-{}", std::process::id());
    let out = plant(&run_id, &["--ready-timeout-ms", "100"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), code(FaultCause::Timeout), "{stderr}");
    assert!(
        stderr.contains("error (timeout)") && stderr.contains("not every port was connected"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn a_time_out_beyond_an_hour_is_refused_by_the_command_line() {
    let out = plant("exit-cli", &["--ready-timeout-ms", "18446744073709551615"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("--ready-timeout-ms"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}
