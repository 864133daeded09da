//! The real `xneck-fake-device`, `xneck-bridge` and `xneck-controller` binaries in lockstep
//! reproduce the sim plant's in-process run bit for bit (f64 crosses the UDP protocol
//! unchanged), and leave no shared-memory files behind.

mod common;

use common::{MOVE_S, TARGET_DEG, bits, in_process_final_alpha};
use std::process::{Command, Stdio};
use std::time::Duration;
use xneck_common::Output;
use xneck_common::ipc::finish_run;
use xneck_common::services::RunServices;
use xneck_controller::ControllerConfig;
use xneck_tests::{binary, unique_run_id, wait_with_timeout};

const DURATION_S: f64 = 3.0;

/// A UDP port free right now (the system picks it; released for the process to bind).
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn read_report(child: &mut std::process::Child) -> serde_json::Value {
    let mut text = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut text).unwrap();
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("report {text:?}: {e}"))
}

fn alpha_bits(report: &serde_json::Value) -> Vec<u64> {
    bits(
        &report["final_alpha_rad"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_f64().unwrap())
            .collect::<Vec<_>>(),
    )
}

#[test]
fn lockstep_through_the_bridge_binaries_equals_the_in_process_run() {
    let output = Output::Joint(2);
    let expected = in_process_final_alpha(&output, DURATION_S);
    let run_id = unique_run_id("bridge");
    let dir = std::env::temp_dir().join(&run_id);
    std::fs::create_dir_all(&dir).unwrap();
    let (device_port, bridge_port) = (free_port(), free_port());
    let f_min = ControllerConfig::default().f_min_n;
    let write = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let device_toml = write(
        "device.toml",
        format!(
            "duration_s = {DURATION_S:?}\ninitial_tension_n = [{f_min:?}, {f_min:?}]\nport = {device_port}\n\
             host_address = \"127.0.0.1:{bridge_port}\"\n"
        ),
    );
    // A watchdog far beyond any stall of a shared machine: lockstep must stay exact.
    let bridge_toml = write(
        "bridge.toml",
        format!(
            "port = {bridge_port}\ndevice_address = \"127.0.0.1:{device_port}\"\nwatchdog_periods = 100000\n\
             idle_timeout_ms = 500.0\n"
        ),
    );
    let controller_toml = write(
        "controller.toml",
        format!(
            "[controller]\noutput = \"{output}\"\n[reference]\ntarget_deg = {TARGET_DEG:?}\nmove_time_s = {MOVE_S:?}\n"
        ),
    );
    let spawn = |exe: std::path::PathBuf, args: &[&str]| {
        Command::new(exe).args(args).stdout(Stdio::piped()).spawn().unwrap()
    };
    let path = |p: &std::path::Path| p.to_str().unwrap().to_string();
    // Inlets before outlets: the controller first, then the bridge, then the device it waits for.
    let mut controller = spawn(
        binary("xneck-controller"),
        &["--run-id", &run_id, "--joints", "2", "--config", &path(&controller_toml), "--idle-ms", "500"],
    );
    let mut bridge = spawn(
        env!("CARGO_BIN_EXE_xneck-bridge").into(),
        &["--run-id", &run_id, "--config", &path(&bridge_toml)],
    );
    let mut device =
        spawn(env!("CARGO_BIN_EXE_xneck-fake-device").into(), &["--config", &path(&device_toml)]);
    let limit = Duration::from_secs(120);
    let device_status = wait_with_timeout(&mut device, limit, "xneck-fake-device");
    let bridge_status = wait_with_timeout(&mut bridge, limit, "xneck-bridge");
    let controller_status = wait_with_timeout(&mut controller, limit, "xneck-controller");
    assert!(
        device_status.success() && bridge_status.success() && controller_status.success(),
        "{device_status} / {bridge_status} / {controller_status}"
    );
    let (device_report, bridge_report) = (read_report(&mut device), read_report(&mut bridge));
    let summary = format!("device {device_report}\nbridge {bridge_report}");
    assert_eq!(alpha_bits(&device_report), expected, "{summary}");
    assert_eq!(alpha_bits(&bridge_report), expected, "{summary}");
    let ticks = (DURATION_S * 1000.0) as u64;
    assert_eq!(device_report["commands_applied"], ticks, "{summary}");
    assert_eq!(bridge_report["states_published"], ticks + 1, "{summary}");
    assert_eq!(bridge_report["watchdog_trips"], 0, "{summary}");
    let run = RunServices::new(&run_id).unwrap();
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
    std::fs::remove_dir_all(dir).unwrap();
}
