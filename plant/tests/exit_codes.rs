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

#[test]
fn a_broken_setting_is_a_setup_fault_naming_the_file_and_field() {
    let dir = std::env::temp_dir().join(format!("xneck-exit-codes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("plant.toml");
    std::fs::write(&config, "answer_timeout_ms = 1e30\n").unwrap();
    let out = plant("exit-setup", &["--config", config.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), code(FaultCause::Setup), "{stderr}");
    assert!(stderr.contains("error (setup)") && stderr.contains("plant.toml"), "{stderr}");
    assert!(stderr.contains("`answer_timeout_ms`: must be at most 60000"), "{stderr}");

    let params = dir.join("params.toml");
    std::fs::write(&params, "bar_length_m = -1.0\n").unwrap();
    let out = plant("exit-params", &["--params", params.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), code(FaultCause::Setup), "{stderr}");
    assert!(stderr.contains("params.toml") && stderr.contains("bar_length_m"), "{stderr}");
    std::fs::remove_dir_all(dir).unwrap();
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
