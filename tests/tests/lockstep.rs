//! The real plant and controller processes in lockstep reproduce the in-process closed loop
//! bit for bit, for a stable output (α₂) and for the diverging one (α₁).

use std::process::{Command, Stdio};
use std::time::Duration;
use xneck_common::ipc::finish_run;
use xneck_common::services::RunServices;
use xneck_common::{ArmParams, Output, TendonArm};
use xneck_controller::{ComputedTorque, ControllerConfig};
use xneck_plant::arm::DEFAULT_STEP_S;
use xneck_plant::closed_loop::{ClosedLoopSettings, RestToRest, StabilityCriterion, rest_to_rest};
use xneck_tests::{binary, unique_run_id, wait_with_timeout};

const DURATION_S: f64 = 3.0;
const TARGET_DEG: f64 = 10.0;
const MOVE_S: f64 = 1.0;

fn in_process(output: &Output) -> (Vec<u64>, bool) {
    let config = ControllerConfig { output: output.to_string(), ..ControllerConfig::default() };
    let arm = TendonArm::<2>::new(ArmParams::default()).unwrap();
    let mut ctc = ComputedTorque::new(arm.clone(), &config).unwrap();
    let experiment = RestToRest {
        target_rad: TARGET_DEG.to_radians(),
        move_time_s: MOVE_S,
        settings: ClosedLoopSettings {
            duration_s: DURATION_S,
            plant_step_s: DEFAULT_STEP_S,
            criterion: StabilityCriterion::default(),
        },
    };
    let run = rest_to_rest(arm, &mut ctc, &experiment).unwrap();
    (run.summary.final_alpha.iter().map(|a| a.to_bits()).collect(), run.summary.saturated)
}

fn process_set(output: &Output, tag: &str) -> (Vec<u64>, serde_json::Value) {
    let run_id = unique_run_id(tag);
    let dir = std::env::temp_dir().join(&run_id);
    std::fs::create_dir_all(&dir).unwrap();
    let f_min = ControllerConfig::default().f_min_n;
    let plant_toml = dir.join("plant.toml");
    std::fs::write(
        &plant_toml,
        format!("duration_s = {DURATION_S}\ninitial_tension_n = [{f_min:?}, {f_min:?}]\n"),
    )
    .unwrap();
    let controller_toml = dir.join("controller.toml");
    std::fs::write(
        &controller_toml,
        format!("[controller]\noutput = \"{output}\"\n[reference]\ntarget_deg = {TARGET_DEG:?}\nmove_time_s = {MOVE_S:?}\n"),
    )
    .unwrap();
    let spawn = |name: &str, config: &std::path::Path| {
        Command::new(binary(name))
            .args(["--run-id", &run_id, "--config", config.to_str().unwrap()])
            .args(if name == "xneck-controller" { vec!["--idle-ms", "500"] } else { vec![] })
            .stdout(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut controller = spawn("xneck-controller", &controller_toml);
    let mut plant = spawn("xneck-plant", &plant_toml);
    let limit = Duration::from_secs(120);
    let plant_status = wait_with_timeout(&mut plant, limit, "xneck-plant");
    let controller_status = wait_with_timeout(&mut controller, limit, "xneck-controller");
    assert!(plant_status.success() && controller_status.success(), "{plant_status} / {controller_status}");
    let mut report = String::new();
    std::io::Read::read_to_string(&mut plant.stdout.take().unwrap(), &mut report).unwrap();
    let report: serde_json::Value = serde_json::from_str(&report).unwrap();
    let alpha =
        report["final_alpha_rad"].as_array().unwrap().iter().map(|a| a.as_f64().unwrap().to_bits()).collect();
    let run = RunServices::new(&run_id).unwrap();
    assert_eq!(finish_run(&run), Vec::<std::path::PathBuf>::new(), "shared-memory files left behind");
    std::fs::remove_dir_all(dir).unwrap();
    (alpha, report)
}

#[test]
fn alpha2_lockstep_run_equals_the_in_process_run() {
    let output = Output::Joint(2);
    let (expected, saturated) = in_process(&output);
    assert!(!saturated);
    let (got, report) = process_set(&output, "alpha2");
    assert_eq!(got, expected, "process set {report} differs from the in-process run");
    assert_eq!(report["commands_applied"], (DURATION_S * 1000.0) as u64);
}

#[test]
fn alpha1_lockstep_run_diverges_exactly_like_the_in_process_run() {
    let output = Output::Joint(1);
    let (expected, saturated) = in_process(&output);
    assert!(saturated, "alpha1 must saturate in process");
    let (got, report) = process_set(&output, "alpha1");
    assert_eq!(got, expected, "process set {report} differs from the in-process run");
    // Diverged: α₁ ends far from its 10° target, on the other side.
    assert!(f64::from_bits(got[0]) < 0.0);
}
